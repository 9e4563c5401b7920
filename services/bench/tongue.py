"""``ez3d bench tongue``: the tongueOut detector (:mod:`ez3d.solver.core.tongue`) on the real
Twente frames, and its cost (docs/solver.md, "tongueOut").

    ez3d bench tongue [--folder DIR] [--repeat 500] [--json OUT]

Per frame of ``stereo-faces-twente/subject1`` (each image tracked afresh by the default tracker):
the detector's score, areas and protrusion. Per stereo pair (Left–Middle, Middle–Right) and
moment: the two views' scores fused as the pipeline fuses them (by quality and frontality) and the
weight once calibrated on the neutral moment (neutral → 0, the default peak 1 → 1). Then ms per
view (p50, p99) over ``--repeat`` runs on each tongue-out frame. Reads ../shared/data only.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

CAMERAS = ("Left", "Middle", "Right")


def add_arguments(p) -> None:
    p.add_argument("--folder", type=Path, help="the Twente set (default ../shared/data/stereo-faces-twente)")
    p.add_argument("--repeat", type=int, default=500, help="runs per frame for the timing (default 500)")
    p.add_argument("--json", type=Path, help="also write the figures here")


def measure(folder: Path, repeat: int) -> dict:
    import cv2
    from ez3d.bench.solvers import TWENTE_MOMENTS
    from ez3d.solver.core import score_fusion, tongue, trackers
    from ez3d.solver.expression.poses import MIN_SCORE_SPAN

    subj = folder / "subject1"
    tracker = trackers.make(trackers.DEFAULT, name="tongue")
    frames, views, images = {}, {}, {}
    try:
        for m, files in TWENTE_MOMENTS.items():
            for cam, f in zip(CAMERAS, files):
                img = cv2.cvtColor(cv2.imread(str(subj / f"subject1_{cam}_{f}.jpg")), cv2.COLOR_BGR2RGB)
                tracker.reset()
                r = tracker.predict(img, 0.0)
                v = tongue.measure(img, r.xy) if r.ok else tongue.NONE
                views[(cam, m)] = (r, v.score)
                images[(cam, m)] = (img, r.xy if r.ok else None)
                frames[f"{cam}_{f}"] = {"moment": m, "ok": r.ok, "score": round(v.score, 3),
                                        "out_area": round(v.out_area, 4), "in_area": round(v.in_area, 4),
                                        "protrusion": round(v.protrusion, 3)}
    finally:
        tracker.close()
    pairs = {}
    for a, b in (("Left", "Middle"), ("Middle", "Right")):
        fused = {}
        for m in TWENTE_MOMENTS:
            rs = [(views[(c, m)][0], views[(c, m)][1]) for c in (a, b)]
            f = score_fusion.fuse(({tongue.SHAPE: s}, r.quality, r.frontal, r.yaw_deg) for r, s in rs if r.ok)
            fused[m] = f.get(tongue.SHAPE, float("nan"))
        n = fused["neutral_b"]
        table = {tongue.SHAPE: (n, max(1.0, n + MIN_SCORE_SPAN))}
        pairs[a[0] + b[0]] = {m: {"fused": round(s, 3),
                                  "weight": round(score_fusion.normalise({tongue.SHAPE: s}, table)[tongue.SHAPE], 3)}
                              for m, s in fused.items()}
    ms = []
    for (cam, m), (img, xy) in images.items():
        if m != "tongue_out" or xy is None:
            continue
        for _ in range(repeat):
            t0 = time.perf_counter()
            tongue.measure(img, xy)
            ms.append((time.perf_counter() - t0) * 1000)
    cost = {"p50": round(float(np.percentile(ms, 50)), 3), "p99": round(float(np.percentile(ms, 99)), 3), "runs": len(ms)}
    return {"frames": frames, "pairs": pairs, "ms_per_view": cost}


def run(args) -> int:
    from ez3d.bench.expressions import DATA

    folder = args.folder or DATA / "stereo-faces-twente"
    if not (folder / "subject1").is_dir():
        print(f"the Twente set is not at {folder}: nothing to measure")
        return 1
    out = measure(folder, args.repeat)
    print("| frame | moment | score | out area (IOD²) | in area (IOD²) | protrusion (IOD) |\n|---|---|---|---|---|---|")
    for name, f in out["frames"].items():
        print(f"| {name} | {f['moment']} | {f['score']} | {f['out_area']} | {f['in_area']} | {f['protrusion']} |")
    moments = list(next(iter(out["pairs"].values())))
    print("\n| pair | " + " | ".join(moments) + " |\n|---|" + "---|" * len(moments))
    for pair, by in out["pairs"].items():
        print(f"| {pair} fused / weight | " + " | ".join(f"{by[m]['fused']} / {by[m]['weight']}" for m in moments) + " |")
    c = out["ms_per_view"]
    print(f"\nms per view: p50 {c['p50']}, p99 {c['p99']} ({c['runs']} runs)")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0
