"""The performer's ICT shapes (issue 13, step 1b): derive them, check them, ship them, look at them.

    ez3d bench ict-shapes [--photo NAME ...] [--write] [--sheet OUT.png] [--ict FOLDER]

Per built-in photo: the ICT FaceKit's expressions transferred onto its lifted head
(:func:`ez3d.capture.performer.ict_shapes.derive`; needs ``../shared/data/avatars/ict-facekit``),
and the figures that say whether they landed: the warp's residual at the 68 landmarks, how far the
head is from the warped ICT face, and per checked shape what it does to this head (the chin's drop
and the lips' parting at jawOpen, each smile's corner, each blink's closing). ``--write`` ships
them as ``faces/<name>.ict_shapes.npz``. ``--sheet`` renders a contact sheet of the performer
(frontal, left camera) with both shape sets side by side. Prints one JSON object.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

PHOTOS = ("astronaut", "grace_hopper")
# (label, weights) of the contact sheet
SHEET = (("neutral", {}), ("jawOpen", {"jawOpen": 1.0}), ("smileLeft", {"mouthSmileLeft": 1.0}),
         ("smileRight", {"mouthSmileRight": 1.0}), ("blinkLeft", {"eyeBlinkLeft": 1.0}),
         ("blinkRight", {"eyeBlinkRight": 1.0}),
         ("browsUp", {"browInnerUp": 1.0, "browOuterUpLeft": 1.0, "browOuterUpRight": 1.0}),
         ("browDown", {"browDownLeft": 1.0, "browDownRight": 1.0}), ("pucker", {"mouthPucker": 1.0}),
         ("funnel", {"mouthFunnel": 1.0}), ("cheekPuff", {"cheekPuff": 1.0}), ("jawForward", {"jawForward": 1.0}))


def add_arguments(p) -> None:
    p.add_argument("--photo", action="append", choices=PHOTOS, help="a built-in photo (repeatable; default both)")
    p.add_argument("--write", action="store_true", help="write faces/<name>.ict_shapes.npz")
    p.add_argument("--sheet", metavar="PNG", help="a contact sheet per photo (PNG; the photo's name is added)")
    p.add_argument("--ict", default=None, help="the ICT FaceKit folder (default ../shared/data/avatars/ict-facekit)")


def _no_tracker(*a, **k):
    raise RuntimeError("the built-in photo's prepared head should have been used")


def checks(neutral: np.ndarray, fields: dict[str, np.ndarray]) -> dict:
    """What the shapes do to this head (cm, head frame: y down, x to the performer's left)."""
    from ez3d.capture.performer import topology as T

    P = neutral
    jaw = fields["jawOpen"]
    out = {"jawOpen": {"chin_drop_cm": round(float(jaw[T.CHIN, 1]), 3),
                       "lips_parting_cm": round(float(jaw[14, 1] - jaw[13, 1]), 3)}}
    for suffix, corner, sx in (("Left", 291, 1.0), ("Right", 61, -1.0)):
        f = fields["mouthSmile" + suffix]
        out["mouthSmile" + suffix] = {"corner_out_cm": round(float(sx * f[corner, 0]), 3),
                                      "corner_up_cm": round(float(-f[corner, 1]), 3)}
    for suffix, side in (("Left", "left"), ("Right", "right")):
        e, f = T.EYES[side], fields["eyeBlink" + suffix]
        up, lo = list(e["upper"][2:-2]), list(e["lower"][2:-2])
        o0 = float(np.mean(P[lo, 1] - P[up, 1]))
        o1 = float(np.mean((P + f)[lo, 1] - (P + f)[up, 1]))
        out["eyeBlink" + suffix] = {"opening_cm": round(o0, 3), "closed_fraction": round(1.0 - o1 / o0, 3)}
    return out


def one(name: str, folder, write: bool) -> dict:
    from ez3d.capture.faces import builtin_photo
    from ez3d.capture.performer import anchors, ict_shapes as S
    from ez3d.capture.performer.face import build

    photo = builtin_photo(name)
    face = build(photo, name, None, _no_tracker)
    anc = anchors.load(name, photo, face.model, face.record)
    if anc is None:
        return {"error": f"no anchors for {name}: run ez3d bench anchors --write"}
    fields, info = S.derive(face.model, anc, folder)
    out = {"transfer": {k: (round(v, 4) if isinstance(v, float) else {a: round(b, 4) for a, b in v.items()})
                        for k, v in info.items()},
           "shapes": len(fields), "checks": checks(face.model.neutral, fields)}
    if write:
        size = S.save(S.path_for(name), fields, face.record, info)
        S.path_for(name).chmod(0o644)
        out["file"] = {"name": S.path_for(name).name, "bytes": size}
    return out


def sheet(name: str, out_png: str) -> str:
    """Both shape sets side by side (rows: :data:`SHEET`), the left camera's view of the face."""
    import cv2

    from ez3d.capture.performer.rig import SHAPE_SOURCES
    from ez3d.capture.performer.stage import Performer

    cols = []
    for shapes in SHAPE_SOURCES:
        perf = Performer(photo=name, script="still", shapes=shapes, tracker_factory=_no_tracker)
        tiles = []
        for label, w in SHEET:
            s = perf.script.sample(0.0)
            s.weights = dict(w)
            f = perf.frame_of(s, 0)
            px = np.asarray(f.truth["landmarks2d"]["left"])
            c, half = px.mean(axis=0), 0.75 * float(np.ptp(px[:, 1]))
            x0, y0 = int(max(0, c[0] - half)), int(max(0, c[1] - half * 0.9))
            crop = np.ascontiguousarray(f.left[y0:y0 + int(2 * half), x0:x0 + int(2 * half)])
            tile = cv2.resize(crop, (220, 220))
            cv2.putText(tile, f"{shapes}: {label}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1)
            tiles.append(tile)
        perf.close()
        cols.append(tiles)
    rows = [np.concatenate([col[i] for col in cols], axis=1) for i in range(len(SHEET))]
    half_rows = (len(rows) + 1) // 2
    left, right = rows[:half_rows], rows[half_rows:] + [np.zeros_like(rows[0])] * (2 * half_rows - len(rows))
    img = np.concatenate([np.concatenate(left, axis=0), np.concatenate(right, axis=0)], axis=1)
    p = Path(out_png)
    path = p.with_name(f"{p.stem}-{name}{p.suffix or '.png'}")
    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return str(path)


def run(args) -> int:
    from ez3d.capture.performer import ict_shapes as S

    folder = Path(args.ict) if args.ict else S.ICT_DIR
    if not S.available(folder):
        print(json.dumps({"error": f"no ICT FaceKit at {folder}"}))
        return 2
    res = {}
    for name in args.photo or PHOTOS:
        res[name] = one(name, folder, args.write)
        if args.sheet:
            res[name]["sheet"] = sheet(name, args.sheet)
    print(json.dumps(res, indent=1))
    return 0
