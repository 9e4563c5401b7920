"""The ``learned`` solver: the tracker's own 52 blendshape scores, fused over both cameras and
normalised per performer.

Fusion: each view's score counts with weight ``quality/10 × frontal`` (a view that sees the face
turned away or poorly knows less; the pipeline gives :func:`frontality` of the face's yaw in each
view from the stereo head pose, sharp enough that the more frontal view leads), and a sided shape
(``…Left``/``…Right``) also with how well that view sees *that* half of the face: the half turned
away from a camera is foreshortened and partly hidden by the nose. MediaPipe's names are the
performer's sides (checked: its ``mouthSmileLeft`` follows the performer's left mouth corner), as
ARKit's are.

Normalisation: the performer's calibrated score at neutral maps to 0 and at the pose's peak to 1
(clipped). The tracker's raw scores are often far from that: a resting face may score 0.5 on
``eyeSquint*`` and a full blink 0.6 on ``eyeBlink*``.

Plain Python: no I/O.
"""
from __future__ import annotations

import functools
import math

from ez3d.shared.names import ARKIT_52

# Shapes MediaPipe's FaceLandmarker scores (all of ARKit's but tongueOut).
SCORED: tuple[str, ...] = tuple(n for n in ARKIT_52 if n != "tongueOut")


# :func:`frontality`'s scale: measured best of 2, 5, 10, 20 and 1000 (no preference) on ez3d bench
# expressions (learned at yaw ±30°: 0.100 / 0.079 against 0.136 / 0.101 with the tracker's own frontality).
FRONTAL_TAU_DEG = 5.0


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
    return float(min(1.0, max(0.2, 1.0 - max(0.0, away - 10.0) / 50.0)))


def frontality(yaw_deg: float) -> float:
    """How frontally a view sees the face, from the face's yaw in it (the head pose's, not the
    tracker's own, which reads −22° for −30°): ``exp(−|yaw|/FRONTAL_TAU_DEG)``, so of two views
    17° apart (the thesis rig at 60 cm) the more frontal counts about 30 times as much."""
    return math.exp(-abs(yaw_deg) / FRONTAL_TAU_DEG) if math.isfinite(yaw_deg) else 0.0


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
    views = [(s, _view_weights(q, f, y)) for s, q, f, y in views if s and q > 0]
    if not views:
        return {}
    names = dict.fromkeys(n for s, _ in views for n in s)
    out = {}
    for n in names:
        side = _side_of(n)
        num = den = 0.0
        for s, w in views:
            if n not in s:
                continue
            num += w[side] * s[n]
            den += w[side]
        if den > 0:
            out[n] = num / den
    return out


def _view_weights(quality: float, frontal: float, yaw_deg: float) -> dict[str | None, float]:
    """A view's weight in :func:`fuse` for an unsided shape (``None``) and for each side's."""
    w = (quality / 10.0) * max(frontal, 1e-6)
    return {None: w, "left": w * side_visibility(yaw_deg, "left"), "right": w * side_visibility(yaw_deg, "right")}


_side_of = functools.lru_cache(maxsize=256)(side_of)      # side_of, remembered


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
