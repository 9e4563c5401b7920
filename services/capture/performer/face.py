"""From a photo to a ready performer head: track the photo, take its own expression out, make its
depth agree with the tracker (:mod:`.refine`), lift it (:mod:`.lift`) and build the head.

The slow part (the depth rounds, ≈ 10 s) is done once per photo and tracker model and kept as a
small JSON file: the built-in photos ship theirs (``faces/<name>.json``), a user's photo gets one
in the cache folder (``EZ3D_DATA_DIR/performer/``). A file whose photo or model hash does not
match is ignored and made again.
"""
from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ez3d.shared import atomic

from . import eyes
from .head import Head
from .lift import FaceModel, lift

log = logging.getLogger(__name__)

VERSION = 4                     # bump when the lift, rig or refinement change what is stored
BUILTIN_DIR = Path(__file__).with_name("faces")
# Expressions a photo shows that its rest pose should not: the tracker's score × this factor
# is taken back out (a smiling photo needs more than its score to read as neutral).
REST_GAIN = {"mouthSmileLeft": 1.5, "mouthSmileRight": 1.5}
REST_MIN = 0.3


@dataclass
class PerformerFace:
    """A lifted photo, its head (geometry + rig + materials) and its closed-eyes texture."""

    name: str
    model: FaceModel
    head: Head
    closed: np.ndarray
    record: dict


def photo_key(photo: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(photo).tobytes()).hexdigest()[:16]


def _model_key() -> str:
    from ez3d.solver.core import tracker_model as model_file
    return model_file.MODEL_SHA256[:16]


def rest_weights(scores: dict[str, float]) -> dict[str, float]:
    """The expression to take out of a photo from the tracker's scores on it."""
    return {k: round(float(scores.get(k, 0.0)) * g, 4) for k, g in REST_GAIN.items()
            if scores.get(k, 0.0) >= REST_MIN}


def prepare(photo: np.ndarray, ctx, tracker_factory, iterations: int = 6) -> dict:
    """Track ``photo`` and refine its depth: the record :func:`build` needs (slow)."""
    from .refine import consistent_head

    with tracker_factory() as tr:
        r = tr.predict(photo, 0.0)
    if not r.ok:
        raise ValueError("no face found in the photo")
    rest = rest_weights(r.scores)
    mesh, uv_px, history = consistent_head(photo, r.mesh, ctx, tracker_factory, iterations=iterations, rest=rest)
    return {"version": VERSION, "photo": photo_key(photo), "model": _model_key(), "rest": rest, "rest_gain": REST_GAIN,
            "mesh": np.round(mesh, 3).tolist(), "uv_px": np.round(uv_px, 3).tolist(),
            "residual_cm": [round(h, 4) for h in history]}


def _valid(rec, photo) -> bool:
    return (isinstance(rec, dict) and rec.get("version") == VERSION and rec.get("photo") == photo_key(photo)
            and rec.get("model") == _model_key() and rec.get("rest_gain") == REST_GAIN
            and np.shape(rec.get("mesh")) == (478, 3)
            and np.shape(rec.get("uv_px")) == (478, 2))


def load_record(name: str, photo: np.ndarray, cache_dir: Path | None) -> dict | None:
    for p in ([BUILTIN_DIR / f"{name}.json"] if name else []) + \
             ([Path(cache_dir) / f"{photo_key(photo)}.json"] if cache_dir else []):
        try:
            rec = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if _valid(rec, photo):
            return rec
        log.info("%s is for another photo, tracker model or version: made again", p)
    return None


def build(photo: np.ndarray, name: str, ctx, tracker_factory, cache_dir: Path | None = None,
          shapes: str = "builtin") -> PerformerFace:
    """The performer head for ``photo`` (``name``: a built-in's name, or '' for a user photo);
    ``shapes``: the rig's expression shapes (:data:`.rig.SHAPE_SOURCES`)."""
    rec = load_record(name, photo, cache_dir)
    if rec is None:
        log.info("preparing the performer from the photo (once; about 10 s)")
        rec = prepare(photo, ctx, tracker_factory)
        if cache_dir is not None:
            try:
                atomic.write_json(Path(cache_dir) / f"{photo_key(photo)}.json", rec)
            except OSError as e:
                log.warning("cannot cache the prepared performer in %s: %s", cache_dir, e)
    model = lift(photo, np.asarray(rec["mesh"], float), uv_px=np.asarray(rec["uv_px"], float))
    fields = None
    if shapes == "ict":
        from .ict_shapes import fields_for
        fields = fields_for(name, photo, model, rec)
    head = Head(model, fields)
    return PerformerFace(name or "photo", model, head, eyes.closed_texture(model, head.closed_face), rec)
