"""The ``learned`` solver: the tracker's own 52 blendshape scores, fused over both cameras and
normalised per performer.

Fusion: each view's score counts with weight ``quality/10 × frontal`` (a view that sees the face
turned away or poorly knows less), and a sided shape (``…Left``/``…Right``) also with how well that
view sees *that* half of the face: the half turned away from a camera is foreshortened and partly
hidden by the nose. MediaPipe's names are the performer's sides (checked: its ``mouthSmileLeft``
follows the performer's left mouth corner), as ARKit's are.

Normalisation: the performer's calibrated score at neutral maps to 0 and at the pose's peak to 1
(clipped). The tracker's raw scores are often far from that: a resting face may score 0.5 on
``eyeSquint*`` and a full blink 0.6 on ``eyeBlink*``.

Pure numpy: no I/O.
"""
from __future__ import annotations

import math

import numpy as np

from ez3d.shared.names import ARKIT_52

# Shapes MediaPipe's FaceLandmarker scores (all of ARKit's but tongueOut).
SCORED: tuple[str, ...] = tuple(n for n in ARKIT_52 if n != "tongueOut")


def side_of(shape: str) -> str | None:
    """``left``/``right`` for a sided ARKit shape, else None."""
    if shape.endswith("Left"):
        return "left"
    if shape.endswith("Right"):
        return "right"
    return None


def side_visibility(yaw_deg: float, side: str) -> float:
    """How well a view sees one half of the face, 0.2..1, from the face's yaw in that view.

    ``yaw_deg`` > 0: the face turns towards the performer's left, i.e. shows the camera more of
    its right half. The half turning away loses weight from 10° on, down to 0.2 at 60°.
    """
    away = yaw_deg if side == "left" else -yaw_deg
    return float(np.clip(1.0 - max(0.0, away - 10.0) / 50.0, 0.2, 1.0))


def fuse(views) -> dict[str, float]:
    """Fuse per-view scores.

    Parameters
    ----------
    views : iterable of ``(scores, quality, frontal, yaw_deg)``
        ``scores`` ``{name: 0..1}``, ``quality`` 0..10, ``frontal`` 0..1, ``yaw_deg`` as in
        :func:`side_visibility`. Views with no scores or zero weight are ignored.

    Returns
    -------
    ``{name: score}`` over the names of the views; ``{}`` when no view counts.
    """
    views = [(s, q, f, y) for s, q, f, y in views if s and q > 0]
    if not views:
        return {}
    names = set().union(*(s.keys() for s, *_ in views))
    out = {}
    for n in names:
        side = side_of(n)
        num = den = 0.0
        for s, q, f, y in views:
            if n not in s:
                continue
            w = (q / 10.0) * max(f, 0.05) * (side_visibility(y, side) if side else 1.0)
            num += w * s[n]
            den += w
        if den > 0:
            out[n] = num / den
    return out


def normalise(scores: dict[str, float], table: dict[str, tuple[float, float]] | None) -> dict[str, float]:
    """``(s − neutral)/(peak − neutral)`` clipped to 0..1 with the performer's ``{shape: (neutral,
    peak)}``; shapes without an entry pass through unchanged (neutral 0, peak 1)."""
    table = table or {}
    out = {}
    for n, s in scores.items():
        lo, hi = table.get(n, (0.0, 1.0))
        span = hi - lo
        if not math.isfinite(s):
            out[n] = 0.0
        elif abs(span) < 1e-6:
            out[n] = 0.0
        else:
            out[n] = float(min(1.0, max(0.0, (s - lo) / span)))
    return out
