"""VRM ``lookAt`` from the ARKit eye weights, as ``../shared/reference/vrm/spec/lookAt.md``
(VRMC_vrm 1.0) defines it and three-vrm reads it (VRM 0.x ``firstPerson.lookAt*`` too).

1. The gaze: yaw and pitch in degrees from the look presets' weights (:mod:`.vrm_presets`:
   ``lookLeft`` is the mean of ``eyeLookOutLeft`` and ``eyeLookInRight``, ...), ``yaw =
   LOOK_DEG["yaw"]·(lookLeft − lookRight)`` (> 0: to the model's left), ``pitch =
   LOOK_DEG["pitch"]·(lookDown − lookUp)`` (> 0: down). The browser page turns
   ``vrm.lookAt`` by the same numbers (served in ``/contract.js``).
2. The range maps: ``outputScale · min(|angle|, inputMaxValue) / inputMaxValue``
   (``inputMaxValue`` at least 0.01, three-vrm's floor). Missing maps default to
   ``inputMaxValue`` 90 and ``outputScale`` 1 (``expression``) or 10 (``bone``), as in three-vrm;
   a 0.x degree map's ``xRange``/``yRange`` are the same two numbers (its ``curve`` is ignored,
   as three-vrm ignores it).
3. ``type: expression`` (0.x ``BlendShape``): the weights of ``lookLeft``/``lookRight``
   (``rangeMapHorizontalOuter``), ``lookDown`` and ``lookUp``; ``type: bone`` (0.x ``Bone``): the
   local rotations of the ``leftEye`` and ``rightEye`` bones, ``R_y(yaw′)·R_x(pitch′)`` with the
   outer map for the eye on the side looked to and the inner map for the other.

A model without ``lookAt`` (1.0) or ``firstPerson`` (0.x) has none (three-vrm's rule).
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

# the gaze angles, in degrees, at full eyeLook* weights (ARKit's eyes turn about this far)
LOOK_DEG = {"yaw": 30.0, "pitch": 25.0}
LOOKS = ("lookUp", "lookDown", "lookLeft", "lookRight")
MAPS = ("horizontalInner", "horizontalOuter", "verticalDown", "verticalUp")
_V0 = {"horizontalInner": "lookAtHorizontalInner", "horizontalOuter": "lookAtHorizontalOuter",
       "verticalDown": "lookAtVerticalDown", "verticalUp": "lookAtVerticalUp"}
INPUT_MIN = 0.01


def look_spec(ext: dict, version: int) -> dict | None:
    """``{"type": "bone"|"expression", "maps": {name: [inputMaxValue, outputScale]}}`` of a VRM
    1.0 ``VRMC_vrm`` or 0.x ``VRM`` object, or ``None`` when the model has no lookAt."""
    if version == 1:
        la = ext.get("lookAt")
        if not isinstance(la, dict):
            return None
        kind = "expression" if la.get("type") == "expression" else "bone"
        raw = {m: la.get("rangeMap" + m[0].upper() + m[1:]) or {} for m in MAPS}
        keys = ("inputMaxValue", "outputScale")
    else:
        fp = ext.get("firstPerson")
        if not isinstance(fp, dict):
            return None
        kind = "expression" if fp.get("lookAtTypeName") == "BlendShape" else "bone"
        raw = {m: fp.get(_V0[m]) or {} for m in MAPS}
        keys = ("xRange", "yRange")
    scale = 1.0 if kind == "expression" else 10.0
    maps = {m: [max(INPUT_MIN, float(r.get(keys[0], 90.0))), float(r.get(keys[1], scale))] for m, r in raw.items()}
    return {"type": kind, "maps": maps}


def gaze(presets: Mapping[str, float]) -> tuple[float, float]:
    """``(yaw, pitch)`` in degrees from the look presets' weights (see the module)."""
    def p(n):
        return float(presets.get(n, 0.0))
    return LOOK_DEG["yaw"] * (p("lookLeft") - p("lookRight")), LOOK_DEG["pitch"] * (p("lookDown") - p("lookUp"))


def range_map(angle: float, m) -> float:
    """A range map ``[inputMaxValue, outputScale]`` applied to ``|angle|``."""
    return float(m[1]) * min(abs(angle), m[0]) / m[0]


def expression_weights(yaw: float, pitch: float, spec: dict) -> dict[str, float]:
    """The four look expressions' weights for a gaze (``type: expression``)."""
    mp = spec["maps"]
    side = range_map(yaw, mp["horizontalOuter"])
    return {"lookLeft": side if yaw > 0 else 0.0, "lookRight": side if yaw < 0 else 0.0,
            "lookDown": range_map(pitch, mp["verticalDown"]) if pitch > 0 else 0.0,
            "lookUp": range_map(pitch, mp["verticalUp"]) if pitch < 0 else 0.0}


def _turn(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    a, b = math.radians(yaw_deg), math.radians(pitch_deg)
    Ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    Rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    return Ry @ Rx


def eye_rotations(yaw: float, pitch: float, spec: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(left, right)`` 3×3 eye-bone rotations in the model's axes (+z forward, +x its left)."""
    mp = spec["maps"]
    down = range_map(pitch, mp["verticalDown"]) if pitch > 0 else -range_map(pitch, mp["verticalUp"])

    def side(outer_when_left: bool) -> float:
        if yaw > 0:
            return range_map(yaw, mp["horizontalOuter" if outer_when_left else "horizontalInner"])
        return -range_map(yaw, mp["horizontalInner" if outer_when_left else "horizontalOuter"])
    return _turn(side(True), down), _turn(side(False), down)
