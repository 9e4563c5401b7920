"""Which half of the face both cameras see, from the stereo head pose, and ratio weights that lean
on the half they see (issue 13, step 4).

A point is triangulated well only where *both* views see it: for the half of the face turned away
from a camera the tracker guesses, and the guess's 3D is wrong (at yaw −30° the far brow's rule
was 0.46 off, the near one's 0.07). So a half's visibility is the worse of the two views'
(:func:`half_visibility`), each from the face's yaw in that view, which the metric head pose gives
(:func:`view_yaws`; the tracker's own per-view yaw reads −22° for a head turned −30°).

How the ratio weights use it (:func:`lean`):

- a **sided** shape (``…Left``/``…Right``) keeps its own half's weight while that half is seen,
  and takes the other half's (its mirror, :func:`mirror_of`) only as far as its own half is not
  seen by both views: a wink stays a wink at a frontal face and on the near half, and is lost only
  on the far half of a turned head, where nothing measures it;
- the **smiles** follow the lip width (both corners) while both halves are seen and their own
  corner's rule (mouth corner to the same side's outer eye corner, :data:`OWN_HALF`) as far as one
  half is not: at ±45° the lip width reads a far corner no view sees (smile error 0.28–0.36),
  the near corner's rule holds (0.10–0.14);
- **symmetric** shapes keep their rules on both halves at once (the lip width, both inner brows):
  measured, their near half alone was worse (mouthPucker 0.057 against 0.055, browInnerUp 0.071
  against 0.066 over ez3d bench expressions' conditions, builtin truth): the pose's small errors move one half's offsets more
  than they move a distance across the face.

Plain Python: no I/O.
"""
from __future__ import annotations

import math

import numpy as np

# Keys under which the pipeline puts the halves' visibility among a frame's features.
VISIBLE = {"left": "visible_left", "right": "visible_right"}
# Degrees a half may turn away from a view before it loses weight, and where it has lost it all
# but FLOOR (of 10–25, 10–35, 5–30, 15–45 and 10–60°, the best: docs/solver.md "The default per
# shape, measured").
AWAY_START_DEG, AWAY_END_DEG, FLOOR = 10.0, 25.0, 0.05

# Sided shapes whose own half has a rule of its own, better at a turned head than the rule they
# follow while both halves are seen (:data:`.rules.SHAPE_RULE`).
OWN_HALF: dict[str, str] = {"mouthSmileLeft": "smile_left", "mouthSmileRight": "smile_right"}
# Sided shapes that describe a direction, not a side of the face: no mirror.
_UNMIRRORED = ("jawLeft", "jawRight", "mouthLeft", "mouthRight")


def view_yaws(R: np.ndarray, t: np.ndarray, centres) -> list[float]:
    """The face's yaw in each view (degrees; > 0: turned towards the performer's left, showing that
    camera its right half, as :func:`ez3d.solver.core.score_fusion.side_visibility` takes it), from
    the head pose (``R``, ``t``: head frame → left camera frame) and each camera's centre in the
    left camera's frame."""
    out = []
    for c in centres:
        u = (np.asarray(c, float) - t) @ R            # head → camera, in the head frame
        out.append(math.degrees(math.atan2(-u[0], -u[2])))
    return out


def away_visibility(yaw_deg: float, side: str) -> float:
    """How well one view sees one half: 1 until the half turns :data:`AWAY_START_DEG` away,
    :data:`FLOOR` from :data:`AWAY_END_DEG` on, linear between."""
    away = yaw_deg if side == "left" else -yaw_deg
    if not math.isfinite(away):
        return FLOOR
    k = (away - AWAY_START_DEG) / (AWAY_END_DEG - AWAY_START_DEG)
    return float(min(1.0, max(FLOOR, 1.0 - k)))


def half_visibility(yaws) -> dict[str, float]:
    """``{visible_left, visible_right}``: each half's visibility in the worse of the views (a point
    is triangulated from both); ``{}`` without a view."""
    yaws = list(yaws)
    if not yaws:
        return {}
    return {key: min(away_visibility(y, side) for y in yaws) for side, key in VISIBLE.items()}


def mirror_of(shape: str) -> str | None:
    """The sided shape on the other half that moves with ``shape`` in a symmetric expression
    (``eyeBlinkLeft`` → ``eyeBlinkRight``; the gaze: ``eyeLookOutLeft`` → ``eyeLookInRight``),
    None for unsided and directional shapes."""
    if shape in _UNMIRRORED:
        return None
    for a, b in (("Left", "Right"), ("Right", "Left")):
        if shape.endswith(a):
            base = shape[: -len(a)]
            if base.startswith("eyeLookIn") or base.startswith("eyeLookOut"):
                base = base.replace("In", "Out") if "In" in base else base.replace("Out", "In")
            return base + b
    return None


def lean(shape_w: dict[str, float], rule_w: dict[str, float], vis: dict[str, float]) -> dict[str, float]:
    """``shape_w`` (``{shape: weight}`` from each shape's own rule) leaning on the visible half
    (see the module's docstring); ``rule_w``: every rule's weight; ``vis``: :func:`half_visibility`'s."""
    vl, vr = vis.get(VISIBLE["left"], 1.0), vis.get(VISIBLE["right"], 1.0)
    both = min(vl, vr)                                 # how well both halves are seen
    own = dict(shape_w)
    for s, r in OWN_HALF.items():
        if s in own and r in rule_w:
            own[s] = both * own[s] + (1.0 - both) * rule_w[r]
    out = dict(own)
    for s, w in own.items():
        m = mirror_of(s)
        if m is None or m not in own:
            continue
        v_own, v_m = (vl, vr) if s.endswith("Left") else (vr, vl)
        share = (1.0 - v_own) * v_m                    # the mirror counts as far as s's half is unseen
        out[s] = (v_own * w + share * own[m]) / (v_own + share)
    return out
