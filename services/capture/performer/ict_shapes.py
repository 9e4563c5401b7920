"""The ICT-transferred expression shapes of one performer head (:mod:`.ict_transfer`): read the
ICT FaceKit folder, ship the result per built-in face, load it back.

The ICT FaceKit (``../shared/data/avatars/ict-facekit``, MIT licence, USC Institute for Creative
Technologies) is not in a user's clone; what ships is the *derived* per-face fields
(``faces/<name>.ict_shapes.npz``: float16 displacements of the 478 face points per ARKit shape,
compressed, with the ICT licence notice), remade by::

    ez3d bench ict-shapes --write [--photo astronaut] [--ict FOLDER]

For any other photo (the bench's unseen video frame) the fields are derived at run time when the
ICT folder is here, the head's 68 anchors coming from dlib on the photo (:mod:`.anchors`).
"""
from __future__ import annotations

import io
import json
import logging
from functools import lru_cache
from pathlib import Path

import numpy as np

from . import anchors as A, ict_transfer as X, topology as T

log = logging.getLogger(__name__)

FORMAT = 1
ICT_DIR = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "avatars" / "ict-facekit"
FACE_AREA = 9409                    # ICT's "full face area": vertices 0..9408
SOURCE = ("ICT FaceKit (USC Institute for Creative Technologies, MIT licence): generic_neutral_mesh.obj "
          "and the expression OBJs, face area (vertices 0..9408), Multi-PIE 68 landmark vertices from "
          "vertex_indices.json; transferred by ez3d.capture.performer.ict_transfer")
NOTICE = ("Derived from the ICT FaceKit, Copyright (c) 2020 USC Institute for Creative Technologies, "
          "MIT licence: permission is hereby granted, free of charge, to any person obtaining a copy of "
          "this software and associated documentation files, to deal in the software without restriction; "
          "the above copyright notice and this permission notice shall be included in all copies or "
          "substantial portions. THE SOFTWARE IS PROVIDED \"AS IS\", WITHOUT WARRANTY OF ANY KIND.")


def path_for(name: str) -> Path:
    return A.FACES_DIR / f"{name}.ict_shapes.npz"


def available(folder: Path = ICT_DIR) -> bool:
    return (Path(folder) / "generic_neutral_mesh.obj").is_file() and (Path(folder) / "vertex_indices.json").is_file()


def _read_obj(path: Path, faces: bool = False):
    verts, polys = [], []
    with open(path) as f:
        for line in f:
            if line.startswith("v "):
                verts.append(line.split()[1:4])
            elif faces and line.startswith("f "):
                polys.append([int(t.split("/")[0]) - 1 for t in line.split()[1:]])
    return np.asarray(verts, float), polys


@lru_cache(maxsize=2)
def read_ict(folder: str = str(ICT_DIR)):
    """``(neutral (9409, 3), tris (T, 3), landmarks (68,), {ICT name: delta (9409, 3)})`` of the
    ICT face area (ICT frame, cm)."""
    folder = Path(folder)
    V, polys = _read_obj(folder / "generic_neutral_mesh.obj", faces=True)
    tris = X.triangulate([p for p in polys if max(p) < FACE_AREA])
    meta = json.loads((folder / "vertex_indices.json").read_text())
    deltas = {}
    for name in meta["expressions"]:
        E, _ = _read_obj(folder / f"{name}.obj")
        deltas[name] = (E - V)[:FACE_AREA]
    return V[:FACE_AREA], tris, np.asarray(meta["idx_to_landmark_verts"], np.int64), deltas


def head_anchor_points(model, anchors: A.Anchors) -> np.ndarray:
    """The 68 anchors on the head at rest ``(68, 3)`` (head frame)."""
    return anchors.on(np.concatenate([model.neutral, model.shell]))


def derive(model, anchors: A.Anchors, folder: Path = ICT_DIR) -> tuple[dict[str, np.ndarray], dict]:
    """The ICT shapes on ``model``'s head (``anchors``: its 68 points): ``(fields, info)``."""
    V, tris, lm, deltas = read_ict(str(folder))
    return X.transfer(V, tris, lm, deltas, model.neutral, model.tris, head_anchor_points(model, anchors))


def save(path: Path, fields: dict[str, np.ndarray], record: dict, info: dict) -> int:
    """Write the fields (float16, compressed) and their provenance; the file's size in bytes."""
    names = sorted(fields)
    meta = {"format": FORMAT, "head": A.head_key(record), "shapes": names, "units": "cm per unit weight, head frame",
            "source": SOURCE, "notice": NOTICE, "transfer": info}
    buf = io.BytesIO()
    np.savez_compressed(buf, fields=np.stack([fields[n][: T.N_SURFACE] for n in names]).astype(np.float16),
                        meta=np.frombuffer(json.dumps(meta).encode(), np.uint8))
    Path(path).write_bytes(buf.getvalue())
    return len(buf.getvalue())


def read(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    with np.load(path) as z:
        meta = json.loads(bytes(z["meta"]).decode())
        F = z["fields"].astype(np.float64)
    out = {}
    for n, f in zip(meta["shapes"], F):
        full = np.zeros((T.N_MESH, 3))
        full[: T.N_SURFACE] = f
        out[n] = full
    return out, meta


def load(name: str, record: dict) -> dict[str, np.ndarray] | None:
    """The shipped fields of built-in face ``name`` for this head, or None."""
    p = path_for(name) if name else None
    if p is None or not p.is_file():
        return None
    fields, meta = read(p)
    if meta.get("format") != FORMAT or meta.get("head") != A.head_key(record):
        log.info("%s is for another head or format: not used", p)
        return None
    return fields


def detected(photo: np.ndarray, model) -> A.Anchors | None:
    """dlib's 68 points on a photo without shipped anchors, lifted onto its head (None without
    dlib; ValueError when it finds no face)."""
    if not A.have_detector():
        return None
    px = A.detect68(photo)
    ids, bary, _ = A.lift_points(model, px)
    return A.Anchors(ids, bary, px, source="detected at run time")


def fields_for(name: str, photo: np.ndarray, model, record: dict, folder: Path = ICT_DIR) -> dict[str, np.ndarray]:
    """The ICT shapes for a performer head: shipped (built-in faces) or derived now (needs the
    ICT folder, and for a photo without shipped anchors dlib). RuntimeError when neither."""
    got = load(name, record)
    if got is not None:
        return got
    if not available(folder):
        raise RuntimeError(f"no shipped ICT shapes for {name or 'this photo'} and no ICT FaceKit at {folder}")
    anchors = A.load(name, photo, model, record) or detected(photo, model)
    if anchors is None:
        raise RuntimeError("ICT shapes for a new photo need its 68 anchors: dlib-bin and face-recognition-models")
    log.info("transferring the ICT FaceKit's expressions onto this head")
    return derive(model, anchors, folder)[0]
