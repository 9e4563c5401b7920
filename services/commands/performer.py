"""``ez3d performer``: render a synthetic stereo take with its ground truth into a folder.

Writes ``DIR/left/NNNNNN.png``, ``DIR/right/NNNNNN.png`` (frame order = name order),
``DIR/calibration.json`` (the rig, calibration file format), ``DIR/truth.jsonl`` (one line per
frame: ``frame``, ``t``, ``segment``, ``weights``, ``head`` {q, t}, ``landmarks3d`` (68 × [x, y, z]
cm, left camera frame), ``landmarks2d`` {left, right} (68 × [x, y] px), ``distance_cm``; plus
``late`` / ``dropped`` for faulty frames) and ``DIR/script.json`` (the script played).
A dropped view is written as no file for that frame (the truth line says ``dropped``).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ez3d.shared import settings as S

from ._common import add_common, settings_from


def register(sub) -> None:
    p = sub.add_parser("performer", help="render a synthetic stereo take with ground truth into a folder")
    add_common(p)
    p.add_argument("--out", required=True, help="output folder (made if missing)")
    p.add_argument("--frames", type=int, default=90, help="frames to render (per distance with --distances)")
    p.add_argument("--script", help="built-in script (default, calibration, expressions, head, talk, still) or a "
                                    "JSON/CSV timeline (see docs/performer.md)")
    p.add_argument("--still", action="store_true", help="hold a neutral, frontal face (the 'still' script)")
    p.add_argument("--distances", help="comma-separated cm, e.g. 40,50,60,70,80: --frames frames at each in turn")
    p.add_argument("--photo", help="performer photo: astronaut (default), grace_hopper, or an image file")
    p.add_argument("--fps", type=float, help="frame rate of the take (default 30)")
    p.add_argument("--start", type=float, default=0.0, help="script time of the first frame (seconds)")
    p.add_argument("--rig", dest="performer_rig", help="cameras: thesis (default), ideal, thesis:k1=-0.2,... or a "
                                                       "calibration file")
    p.add_argument("--effects", dest="performer_effects", help="camera faults, e.g. noise=2,blur=0.6,exposure=0.15")
    p.add_argument("--shapes", choices=("builtin", "ict"), default="builtin",
                   help="expression shapes: builtin (default; jawOpen and blinks learned from MediaPipe) or ict "
                        "(the ICT FaceKit's, independent of MediaPipe; see docs/performer.md)")
    p.add_argument("--jpeg", action="store_true", help="write JPEG (quality 95) instead of PNG")
    p.set_defaults(func=run)


def _distances(spec: str | None) -> list[float | None]:
    if not spec:
        return [None]
    try:
        out = [float(x) for x in spec.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--distances {spec!r}: expected comma-separated numbers (cm)") from None
    if not out or any(not 10 <= d <= 500 for d in out):
        raise ValueError(f"--distances {spec!r}: each distance must be 10..500 cm")
    return out


def run(args) -> int:
    import cv2

    from ez3d.capture.performer.script import ScriptError
    from ez3d.shared import atomic, calibfile

    if args.still:
        args.script = "still"
    s = settings_from(S.CaptureSettings, args)
    try:
        distances = _distances(args.distances)
        if args.frames < 1:
            raise ValueError("--frames must be at least 1")
        from ez3d.capture.performer.stage import Performer
        perf = Performer(photo=s.photo, script=s.script, rig=s.performer_rig, effects=s.performer_effects,
                         fps=s.fps, cache_dir=s.data_dir / "performer", shapes=args.shapes)
    except (ValueError, ScriptError, OSError, RuntimeError) as e:
        print(f"ez3d performer: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    for side in ("left", "right"):
        (out / side).mkdir(parents=True, exist_ok=True)
    calibfile.save(out / "calibration.json", perf.calib)
    sc = perf.script
    atomic.write_json(out / "script.json", {
        "name": sc.name, "loop": sc.loop, "loop_from": sc.loop_from,
        "keys": [{"t": k.t, "segment": k.segment, "ease": k.ease, "weights": k.weights, "head": k.head} for k in sc.keys]})
    ext, params = (".jpg", [cv2.IMWRITE_JPEG_QUALITY, 95]) if args.jpeg else (".png", [cv2.IMWRITE_PNG_COMPRESSION, 1])
    total = args.frames * len(distances)
    t0 = time.monotonic()
    n = 0
    with open(out / "truth.jsonl", "w") as tf:
        for d in distances:
            for i in range(args.frames):
                sample = sc.sample(args.start + i / perf.fps)
                if d is not None:
                    sample.head["distance"] = d
                f = perf.frame_of(sample, n)
                for side, img in (("left", f.left), ("right", f.right)):
                    if img is not None:
                        cv2.imwrite(str(out / side / f"{n:06d}{ext}"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), params)
                tf.write(json.dumps(f.truth, separators=(",", ":")) + "\n")
                n += 1
                if sys.stderr.isatty() and (n % 10 == 0 or n == total):
                    print(f"\rrendered {n}/{total}", end="", file=sys.stderr, flush=True)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    perf.close()
    print(json.dumps({"out": str(out), "frames": n, "seconds": round(time.monotonic() - t0, 2),
                      "photo": perf.face.name, "script": sc.name, "baseline_cm": round(perf.calib.baseline_cm, 3)}))
    return 0
