"""``ez3d bench tracker``: the stock FaceLandmarker and :class:`FastTracker` side by side.

Both trackers see the same frames in VIDEO mode with the same increasing timestamps, taking
turns every 10 frames (so a busy machine slows both alike, and neither runs on caches the other
has just filled with its own copy of the networks). Default frames: every video in
``../shared/data/videos`` (up to ``--frames`` each), else a take of the built-in synthetic
performer (both views), else the astronaut photo. Prints one JSON object:

- per tracker: wall ms per view (p50, p99), CPU ms per view (``cpu_ms``: the whole process'
  CPU time during the call — MediaPipe works on its own threads; ``thread_cpu_ms``: the calling
  thread's ``time.thread_time``, which for the stock graph misses its worker threads);
- ``stock_over_fast``: the ratio of the p50 wall times (and of the CPU times);
- agreement on the views both found a face in: landmark distance in pixels (median, p99, max),
  blendshape score MAE, yaw/pitch differences (deg, from ``turn_of``), and the share of the views
  where the stock graph found a face that the fast tracker found too;
- the CPU model (``/proc/cpuinfo``) and the runtime used.

``--precision`` (default ``float,int8-blendshapes``; ``float`` on OpenVINO): the fast tracker at each of these network
precisions (``runtime.PRECISIONS``), every one taking its turn on each chunk against the same
stock run. The top-level ``fast``, ``stock_over_fast`` and ``agreement`` are the first one's;
``by_precision`` (and each source's ``by_precision``) has them all side by side.
"""
from __future__ import annotations

import contextlib
import itertools
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ez3d.solver.core.fasttrack.runtime import PRECISIONS

from .show import cpu_model

VIDEO_EXT = (".mp4", ".avi", ".mov", ".mkv")
IMAGE_EXT = (".png", ".jpg", ".jpeg")
CHUNK = 10                      # frames each tracker runs before the other takes its turn
DEFAULT_VIDEOS = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "videos"
BENCH_PRECISIONS = ("float", "int8-blendshapes")    # --precision's default: both, side by side


def add_arguments(p) -> None:
    p.add_argument("--source", help="a video, a folder of videos or of images, 'performer' or 'astronaut' "
                                    "(default: ../shared/data/videos if present, else the performer)")
    p.add_argument("--frames", type=int, default=300, help="frames per video at most (default 300)")
    p.add_argument("--backend", default="litert", help="fast tracker's runtime: litert (the default), auto (the mesh "
                   "network on the cheaper of litert and an installed openvino), openvino or openvino-bf16")
    p.add_argument("--precision",
                   help="fast tracker's network precisions, comma-separated, each run side by side against the "
                        f"same stock run: {', '.join(PRECISIONS)} (default {','.join(BENCH_PRECISIONS)} on litert, "
                        "float on openvino; the first is reported at the top level)")
    p.add_argument("--no-blendshapes", action="store_true", help="fast tracker without the blendshape network")
    p.add_argument("--out", help="also write the JSON result to this file")


# -- frames ------------------------------------------------------------------------------------
def _video(path: Path, limit: int):
    import cv2

    cap = cv2.VideoCapture(str(path))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    try:
        for i in range(limit):
            ok, bgr = cap.read()
            if not ok:
                return
            yield i / fps, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


def _images(folder: Path, limit: int):
    import cv2

    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXT)[:limit]
    for i, p in enumerate(files):
        bgr = cv2.imread(str(p))
        if bgr is not None:
            yield i / 30.0, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _performer(limit: int, side: str):
    from ez3d.capture.performer.stage import Performer

    perf = Performer()
    try:
        for i in range(limit):
            f = perf.frame(i)
            img = f.left if side == "left" else f.right
            if img is not None:
                yield i / perf.fps, img
    finally:
        perf.close()


def _astronaut(limit: int):
    from ez3d.capture.faces import builtin_photo

    img = builtin_photo("astronaut")
    for i in range(limit):                      # a slow drift so the track has something to follow
        dx = int(round(8 * np.sin(i / 15)))
        yield i / 30.0, np.ascontiguousarray(np.roll(img, dx, axis=1))


def sources(spec: str | None, limit: int) -> list[tuple[str, object]]:
    """``[(name, frames)]``: each ``frames`` yields ``(t, RGB image)``; one tracker pair per item."""
    if spec in (None, ""):
        spec = str(DEFAULT_VIDEOS) if DEFAULT_VIDEOS.is_dir() else "performer"
    if spec == "performer":
        return [(f"performer:{s}", _performer(min(limit, 120), s)) for s in ("left", "right")]
    if spec == "astronaut":
        return [("astronaut", _astronaut(min(limit, 120)))]
    p = Path(spec)
    if p.is_file():
        return [(p.name, _video(p, limit))]
    if p.is_dir():
        vids = sorted(q for q in p.iterdir() if q.suffix.lower() in VIDEO_EXT)
        if vids:
            return [(q.name, _video(q, limit)) for q in vids]
        return [(p.name, _images(p, limit))]
    raise ValueError(f"--source {spec!r}: not a video, a folder, 'performer' or 'astronaut'")


# -- measuring ---------------------------------------------------------------------------------
def _timed(tracker, img, t):
    w, c, p = time.perf_counter(), time.thread_time(), time.process_time()
    r = tracker.predict(img, t)
    return r, (time.perf_counter() - w, time.thread_time() - c, time.process_time() - p)


def compare(frames, fast_kwargs, chunk: int = CHUNK):
    """Stock and fast on the same ``frames``: raw per-view timings and agreement samples. The
    trackers take turns every ``chunk`` frames (each sees every frame, in order), so both meet
    the same load on a shared machine while neither runs with caches its rival just emptied.
    ``fast_kwargs``: one dict (→ one result) or a list of them (→ one result each, side by side:
    every fast tracker takes its turn on each chunk, all against the same stock run)."""
    from ez3d.solver.core.tracking import FaceTracker

    from ez3d.solver.core.fasttrack.tracker import FastTracker

    variants = [fast_kwargs] if isinstance(fast_kwargs, dict) else list(fast_kwargs)
    outs = [{"stock_t": [], "fast_t": [], "px": [], "mae": [], "yaw": [], "pitch": [],
             "views": 0, "stock_found": 0, "fast_found": 0, "both": 0, "detections": 0} for _ in variants]
    frames = iter(frames)
    with contextlib.ExitStack() as stack:
        stock = stack.enter_context(FaceTracker(name="stock"))
        fasts = [stack.enter_context(FastTracker(name=f"fast{i}", **kw)) for i, kw in enumerate(variants)]
        while batch := list(itertools.islice(frames, chunk)):
            ra = [_timed(stock, img, t) for t, img in batch]
            for out, fast in zip(outs, fasts):
                rb = [_timed(fast, img, t) for t, img in batch]
                for (a, ta), (b, tb) in zip(ra, rb):
                    _tally(out, a, ta, b, tb)
        for out, fast in zip(outs, fasts):
            out["detections"] = fast.detections
    return outs[0] if isinstance(fast_kwargs, dict) else outs


def _tally(out: dict, a, ta, b, tb) -> None:
    out["views"] += 1
    out["stock_t"].append(ta)
    out["fast_t"].append(tb)
    out["stock_found"] += a.ok
    out["fast_found"] += b.ok
    if a.ok and b.ok:
        out["both"] += 1
        out["px"].append(np.linalg.norm(a.mesh[:, :2] - b.mesh[:, :2], axis=1))
        if b.scores:
            out["mae"].append(np.mean([abs(a.scores[k] - b.scores[k]) for k in b.scores]))
        out["yaw"].append(abs(a.yaw_deg - b.yaw_deg))
        out["pitch"].append(abs(a.pitch_deg - b.pitch_deg))


def _timing(samples: list) -> dict:
    a = np.asarray(samples, np.float64) * 1000.0
    if not len(a):
        return {}
    a = a[min(3, len(a) - 1):]                  # the first calls warm caches up
    r = lambda v: round(float(v), 2)  # noqa: E731
    return {"ms_p50": r(np.percentile(a[:, 0], 50)), "ms_p99": r(np.percentile(a[:, 0], 99)),
            "cpu_ms_p50": r(np.percentile(a[:, 2], 50)), "cpu_ms_p99": r(np.percentile(a[:, 2], 99)),
            "thread_cpu_ms_p50": r(np.percentile(a[:, 1], 50))}


def _agreement(res: dict) -> dict:
    px = np.concatenate(res["px"]) if res["px"] else np.zeros(0)
    r = lambda v, n=3: round(float(v), n)  # noqa: E731
    out = {"views": res["views"], "stock_found": res["stock_found"], "fast_found": res["fast_found"],
           "both_found": res["both"],
           "found_ratio": r(res["both"] / res["stock_found"], 4) if res["stock_found"] else None}
    if len(px):
        out.update(px_median=r(np.median(px)), px_p99=r(np.percentile(px, 99)), px_max=r(px.max()),
                   yaw_deg_max=r(max(res["yaw"]), 2), pitch_deg_max=r(max(res["pitch"]), 2),
                   yaw_deg_median=r(np.median(res["yaw"]), 3))
    if res["mae"]:
        out["score_mae"] = r(np.mean(res["mae"]), 4)
    return out


def merge(results: list[dict]) -> dict:
    """All sources' raw samples together."""
    m = {k: [] for k in ("stock_t", "fast_t", "px", "mae", "yaw", "pitch")}
    m.update({k: 0 for k in ("views", "stock_found", "fast_found", "both", "detections")})
    for r in results:
        for k in m:
            m[k] = m[k] + r[k]
    return m


def runtime_name(backend: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    pkg = "ai-edge-litert" if backend == "litert" else "openvino" if backend.startswith("openvino") else backend
    try:
        v = version(pkg)
    except PackageNotFoundError:
        v = "?"
    extra = {"litert": " (XNNPACK, 1 thread)", "openvino": " (CPU plugin, fp32, 1 thread)",
             "openvino-bf16": " (CPU plugin, bf16, 1 thread)"}.get(backend, "")
    return f"{pkg} {v}{extra}"


def _runtime_label(backend: str) -> str:
    """What ran the mesh network; for ``auto``, what it chose and the CPU ms it measured."""
    from ez3d.solver.core import tracker_model
    from ez3d.solver.core.fasttrack import runtime

    if backend != runtime.AUTO:
        return runtime_name(backend)
    chosen, cpu = runtime.fastest_backend(runtime.read_task(tracker_model.resolve()).landmarks)
    measured = ", ".join(f"{b} {ms} ms" for b, ms in cpu.items()) or "openvino not installed"
    return f"auto: mesh network on {runtime_name(chosen)} (measured: {measured}), the rest on litert"


def _summary(results: list[dict], stock: dict) -> dict:
    allr = merge(results)
    fast = _timing(allr["fast_t"])
    return {"fast": fast,
            "stock_over_fast": {"wall": round(stock["ms_p50"] / fast["ms_p50"], 2) if fast.get("ms_p50") else None,
                                "cpu": round(stock["cpu_ms_p50"] / fast["cpu_ms_p50"], 2) if fast.get("cpu_ms_p50") else None},
            "agreement": _agreement(allr)}


def run(args) -> int:
    from ez3d.solver.core.fasttrack import runtime

    on_litert = args.backend in ("litert", runtime.AUTO)
    spec = getattr(args, "precision", None) or (",".join(BENCH_PRECISIONS) if on_litert else "float")
    precisions = [p.strip() for p in str(spec).split(",") if p.strip()]
    try:
        if args.backend not in (runtime.AUTO, *runtime.BACKENDS):
            raise ValueError(f"--backend {args.backend!r}: one of {', '.join((runtime.AUTO, *runtime.BACKENDS))}")
        if not on_litert and not runtime.openvino_available():
            raise ValueError(f"--backend {args.backend}: the openvino package is not installed")
        bad = [p for p in precisions if p not in runtime.PRECISIONS]
        if bad or not precisions or len(set(precisions)) != len(precisions):
            raise ValueError(f"--precision {spec!r}: distinct names from {', '.join(runtime.PRECISIONS)}")
        if not on_litert and precisions != ["float"]:
            raise ValueError(f"--backend {args.backend}: only --precision float")
        items = sources(args.source, max(1, args.frames))
    except ValueError as e:
        print(f"ez3d bench tracker: {e}", file=sys.stderr, flush=True)
        return 2
    variants = [{"backend": args.backend, "blendshapes": not args.no_blendshapes, "precision": p} for p in precisions]
    per_source, results = {}, []
    for name, frames in items:
        res = compare(frames, variants)
        results.append(res)
        per_source[name] = {**_agreement(res[0]), "stock_ms_p50": _timing(res[0]["stock_t"]).get("ms_p50"),
                            "fast_ms_p50": _timing(res[0]["fast_t"]).get("ms_p50"), "detector_runs": res[0]["detections"],
                            "by_precision": {p: {**_agreement(r), "fast_ms_p50": _timing(r["fast_t"]).get("ms_p50")}
                                             for p, r in zip(precisions, res)}}
    stock = _timing(merge([r[0] for r in results])["stock_t"])
    by_precision = {p: _summary([r[k] for r in results], stock) for k, p in enumerate(precisions)}
    from importlib.metadata import version

    out = {"cpu": cpu_model(), "cores": os.cpu_count(), "runtime": _runtime_label(args.backend),
           "mediapipe": version("mediapipe"), "blendshapes": not args.no_blendshapes,
           "source": args.source or (str(DEFAULT_VIDEOS) if DEFAULT_VIDEOS.is_dir() else "performer"),
           "precision": precisions[0], "stock": stock, **by_precision[precisions[0]],
           "by_precision": by_precision, "per_source": per_source}
    text = json.dumps(out)
    print(text, flush=True)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0
