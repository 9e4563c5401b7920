"""``ez3d bench TARGET``: performance benchmarks (figures for BENCHMARKS.md; never timed tests).

Targets: ``web`` (audience fan-out over /ws, one server or several behind nginx), ``desktop``
(the desktop renderer's frame rate, CPU and shader blending side by side), ``performer`` (the
synthetic performer: stereo pairs rendered per second at its rig's resolution (wall clock, and
CPU time of all the process' threads per pair, which a busy shared machine disturbs less), with
and without camera effects, and the JPEG encoding the capture service adds),
``performer-truth`` (the solver's pipeline on a performer take against its ground truth: found
ratio, 2D/3D landmark error, head pose error, weight errors, the tracker's own scores at each
pose's peak) and ``performer-depth`` (the thesis' Table 4.4 on a still face at 40–80 cm).
"""
from __future__ import annotations

import json
import os
import platform
import time

import numpy as np


def register(sub) -> None:
    b = sub.add_parser("bench", help="performance benchmarks: web, desktop, performer (JSON)")
    t = b.add_subparsers(dest="target", metavar="TARGET", required=True)
    w = t.add_parser("web", help="audience fan-out: sockets, frame rate, delivery latency")
    w.add_argument("--clients", type=int, default=200, help="WebSocket clients (default 200)")
    w.add_argument("--rate", type=float, default=60.0, help="frames per second published (default 60)")
    w.add_argument("--seconds", type=float, default=10.0, help="measuring time (default 10)")
    w.add_argument("--servers", type=int, default=1, help="ez3d web processes; more than 1 puts nginx in front")
    w.add_argument("--procs", type=int, default=2, help="client processes (default 2)")
    w.set_defaults(func=run_web)
    d = t.add_parser("desktop", help="desktop renderer frames/s, CPU and shader blending side by side")
    d.add_argument("--avatar", help="pose-set folder or GLB (default: the built-in head)")
    d.add_argument("--size", default="1280x720", help="WxH (default 1280x720)")
    d.add_argument("--frames", type=int, default=240)
    d.add_argument("--blend", choices=["both", "cpu", "gpu"], default="both")
    d.add_argument("--data-dir", dest="data_dir", default=".ez3d")
    d.set_defaults(func=run_desktop)
    for name, fn, helptext, frames in (
            ("performer", bench_performer, "synthetic performer: stereo pairs/s, CPU per pair, effects, JPEG", 300),
            ("performer-truth", bench_performer_truth, "the solver's pipeline on a performer take against its truth", 90),
            ("performer-depth", bench_performer_depth, "the thesis' Table 4.4 on a still performer at 40-80 cm", 6)):
        p = t.add_parser(name, help=helptext)
        p.add_argument("--frames", type=int, default=frames, help=f"pairs to render (default {frames})")
        p.add_argument("--repeat", type=int, default=3, help="measurements; the median is reported (performer)")
        p.add_argument("--photo", help="performer photo (default astronaut)")
        p.add_argument("--script", help="performer script for performer-truth (default: default)")
        p.set_defaults(func=_printing(fn))


def run_web(args) -> int:
    from ez3d.renderer.web.bench import main
    return main(args)


def run_desktop(args) -> int:
    from pathlib import Path

    from ez3d.renderer.avatar.loader import load_avatar
    from ez3d.renderer.desktop.app import bench_scene
    from ez3d.shared.gl import headless_context

    size = tuple(int(v) for v in args.size.split("x"))
    ctx = headless_context()
    av = load_avatar(args.avatar, cache_dir=Path(args.data_dir) / "cache" / "avatars")
    fbo = ctx.simple_framebuffer(size, samples=0)
    modes = ["cpu", "gpu"] if args.blend == "both" else [args.blend]
    res = {m: bench_scene(ctx, fbo, av, size, args.frames, m) for m in modes}
    out = {"avatar": av.name, "vertices": av.n_vertices, "shapes": len(av.shape_names), "size": list(size),
           "renderer": ctx.info.get("GL_RENDERER"),
           **{m: {k: r[k] for k in ("fps", "ms_p50", "ms_p99")} for m, r in res.items()}}
    if len(res) == 2:
        out["cpu_over_gpu"] = round(res["cpu"]["fps"] / res["gpu"]["fps"], 2)
    print(json.dumps(out), flush=True)
    return 0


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
