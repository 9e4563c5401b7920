"""Expression weights from metric distances: the thesis' distance-ratio rules (Table 3.1,
eq. 3.2–3.4), in the ARKit vocabulary.

For a pose with landmark pair (i, j): d = |p_i − p_j| (cm, 3D), and with the performer's
calibrated d_min (neutral) and d_max (peak) the weight is ``(d − d_min)/(d_max − d_min)`` clipped
to 0..1. Poses that shrink (closing an eye) have d_min > d_max and come out right by the same
formula, which replaces the thesis' separate eq. 3.3 and its absolute value (that made a
distance below neutral look like an expression). Pure numpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Rule:
    """A distance between two groups of iBUG points (each group averaged) driving shapes."""

    pose: str
    a: tuple[int, ...]
    b: tuple[int, ...]
    shapes: tuple[str, ...]

    def distance(self, pts68: np.ndarray) -> float:
        return float(np.linalg.norm(pts68[list(self.a)].mean(axis=0) - pts68[list(self.b)].mean(axis=0)))


# Table 3.1 in iBUG-68 indices (0-based). Eyes use the mean of both lid pairs (43–47, 44–46),
# which is steadier than one pair.
THESIS_RULES: tuple[Rule, ...] = (
    Rule("smile", (54,), (48,), ("mouthSmileLeft", "mouthSmileRight")),
    Rule("left_brow", (24,), (42,), ("browOuterUpLeft",)),
    Rule("right_brow", (19,), (39,), ("browOuterUpRight",)),
    Rule("left_eye", (43, 44), (47, 46), ("eyeBlinkLeft",)),
    Rule("right_eye", (37, 38), (41, 40), ("eyeBlinkRight",)),
    Rule("open_mouth", (62,), (66,), ("jawOpen",)),
)

# Table 4.5: the thesis' hand-calibrated (d_min, d_max) in cm, as (neutral, peak). For the eyes
# the neutral (open) distance is the larger one.
TABLE_4_5: dict[str, tuple[float, float]] = {
    "smile": (5.9, 7.9),
    "left_brow": (2.4, 3.7),
    "right_brow": (2.4, 3.6),
    "left_eye": (0.6, 0.3),
    "right_eye": (0.6, 0.3),
    "open_mouth": (0.3, 4.3),
}


def distances(pts68: np.ndarray, rules=THESIS_RULES) -> dict[str, float]:
    """``{pose: cm}`` for 68 points ``(68, 3)`` (head or camera frame: distances are the same)."""
    return {r.pose: r.distance(pts68) for r in rules}


def ratio(d: float, neutral: float, peak: float) -> float:
    """0 at the neutral distance, 1 at the peak, linear between, clipped."""
    span = peak - neutral
    if abs(span) < 1e-9 or not np.isfinite(d):
        return 0.0
    return float(np.clip((d - neutral) / span, 0.0, 1.0))


def weights_from_distances(dist: dict[str, float], table: dict[str, tuple[float, float]] = TABLE_4_5,
                           rules=THESIS_RULES) -> dict[str, float]:
    """``{ARKit name: weight}`` from pose distances and a ``{pose: (neutral, peak)}`` table."""
    out: dict[str, float] = {}
    for r in rules:
        if r.pose in dist and r.pose in table:
            w = ratio(dist[r.pose], *table[r.pose])
            for s in r.shapes:
                out[s] = w
    return out


def neutral_weight(weights: dict[str, float]) -> float:
    """Eq. 3.4: w_neutral = 1 − Σ w_k, floored at 0."""
    return max(0.0, 1.0 - float(sum(weights.values())))
