"""Benchmarks of the synthetic performer (``ez3d bench performer|performer-truth|performer-depth``):
rendering speed, and the solver's pipeline against the performer's truth. Figures go into
BENCHMARKS.md and docs/accuracy.md; tests never time anything.
"""
from __future__ import annotations

import json
import os
import platform
import time

import numpy as np

DEFAULT_FRAMES = {"performer": 300, "performer-truth": 90, "performer-depth": 6}


def add_arguments(p, frames: int = 300) -> None:
    p.add_argument("--frames", type=int, default=frames, help=f"pairs to render (default {frames})")
    p.add_argument("--repeat", type=int, default=3, help="measurements; the median is reported (performer)")
    p.add_argument("--photo", help="performer photo (default astronaut)")
    p.add_argument("--script", help="performer script for performer-truth (default: default)")


def add_speed_arguments(p) -> None:
    add_arguments(p, DEFAULT_FRAMES["performer"])


def add_truth_arguments(p) -> None:
    add_arguments(p, DEFAULT_FRAMES["performer-truth"])


def add_depth_arguments(p) -> None:
    add_arguments(p, DEFAULT_FRAMES["performer-depth"])


def _printing(fn):
    def run(args) -> int:
        print(json.dumps(fn(args)), flush=True)
        return 0
    return run


def machine() -> dict:
    info = {"cpus": os.cpu_count(), "python": platform.python_version(), "machine": platform.machine(),
            "date": time.strftime("%Y-%m-%d")}
    try:
        info["load_1min"] = round(os.getloadavg()[0], 2)
    except OSError:
        pass
    return info


def bench_performer(args) -> dict:
    from ez3d.capture.performer.stage import Performer
    from ez3d.shared.codec import encode_image

    t0 = time.perf_counter()
    perf = Performer(photo=args.photo)
    startup = time.perf_counter() - t0
    gl = perf.ctx.info.get("GL_RENDERER", "?")
    W, H = perf.calib.image_size

    def run_once(effects: str | None):
        if effects is not None:
            from ez3d.capture.performer.effects import CameraEffects
            perf.effects = CameraEffects.parse(effects)
        times = []
        c0 = time.process_time()
        for i in range(args.frames):
            a = time.perf_counter()
            perf.frame(i)
            times.append(time.perf_counter() - a)
        cpu = (time.process_time() - c0) / len(times)        # all threads (llvmpipe's too)
        return float(np.median(times)), len(times) / sum(times), cpu

    run_once(None)                                   # warm up (shader compiles, caches)
    clean = [run_once("") for _ in range(max(1, args.repeat))]
    noisy = [run_once("noise=2,exposure=0.15,vignette=0.2") for _ in range(max(1, args.repeat))]
    f = perf.frame(0)
    enc = []
    for _ in range(50):
        a = time.perf_counter()
        encode_image("left", f.left, "jpeg", 85)
        encode_image("right", f.right, "jpeg", 85)
        enc.append(time.perf_counter() - a)
    perf.close()
    med = lambda xs, k: float(np.median([x[k] for x in xs]))
    return {
        "target": "performer", "size": [W, H], "frames": args.frames, "repeat": args.repeat,
        "renderer": gl, "startup_s": round(startup, 2),
        "pairs_per_s": round(med(clean, 1), 1), "pair_ms_median": round(1000 * med(clean, 0), 2),
        "cpu_ms_per_pair": round(1000 * med(clean, 2), 2),
        "pairs_per_s_effects": round(med(noisy, 1), 1), "pair_ms_median_effects": round(1000 * med(noisy, 0), 2),
        "cpu_ms_per_pair_effects": round(1000 * med(noisy, 2), 2),
        "jpeg_pair_ms_median": round(1000 * float(np.median(enc)), 2),
        "machine": machine(),
    }


def _take(perf, frames: int, distances=(None,)):
    """Render ``frames`` of the performer's script (per distance) in memory."""
    out, n = [], 0
    for d in distances:
        for i in range(frames):
            sample = perf.script.sample(i / perf.fps)
            if d is not None:
                sample.head["distance"] = d
            f = perf.frame_of(sample, n)
            out.append((f.left, f.right, f.truth))
            n += 1
    return out


def bench_performer_truth(args) -> dict:
    """The solver's pipeline (two trackers + StereoPipeline) on a take of the default script."""
    from ez3d.capture.performer.evaluate import evaluate
    from ez3d.capture.performer.stage import Performer
    from ez3d.solver.tracking import FaceTracker

    perf = Performer(photo=args.photo, script=args.script or "default")
    take = _take(perf, args.frames)
    perf.close()
    rep = evaluate(take, perf.calib, lambda name: FaceTracker(name=name))
    return {"target": "performer-truth", "script": args.script or "default", **rep.summary(), "machine": machine()}


def bench_performer_depth(args) -> dict:
    """The thesis' Table 4.4: lip width (48-54) of a still face at 40, 50, ..., 80 cm, each distance
    its own recording (as in the thesis), tracked as a sequence and also with the tracker fresh
    on every frame (as ``ez3d solve`` reads a folder of images)."""
    from ez3d.capture.performer.evaluate import evaluate
    from ez3d.capture.performer.stage import Performer
    from ez3d.solver.tracking import FaceTracker

    perf = Performer(photo=args.photo, script="still")
    dists = (40.0, 50.0, 60.0, 70.0, 80.0)
    out = {"target": "performer-depth", "frames_per_distance": args.frames}
    takes = {d: _take(perf, args.frames, (d,)) for d in dists}
    perf.close()
    truth = takes[40.0][0][2]["landmarks3d"]
    out["truth_lip_width_cm"] = round(float(np.linalg.norm(np.subtract(truth[48], truth[54]))), 4)
    for mode in ("sequence", "fresh"):
        by = {}
        for d, take in takes.items():
            if mode == "sequence":
                by.update(evaluate(take, perf.calib, lambda name: FaceTracker(name=name)).lip_width_by_distance())
            else:
                widths = [w for f in take for w in
                          [evaluate([f], perf.calib, lambda name: FaceTracker(name=name)).lip_width_cm[0][1]]]
                by[d] = (float(np.mean(widths)), float(np.std(widths)))
        means = [m for m, _ in by.values()]
        out[mode] = {"lip_width_cm": {str(int(d)): [round(m, 4), round(sd, 4)] for d, (m, sd) in by.items()},
                     "spread_percent": round(100 * (max(means) - min(means)) / float(np.mean(means)), 3),
                     "worst_std_cm": round(max(sd for _, sd in by.values()), 4)}
    out["machine"] = machine()
    return out


run_speed = _printing(bench_performer)
run_truth = _printing(bench_performer_truth)
run_depth = _printing(bench_performer_depth)
