"""Which half of the face both views see (from the head pose), and ratio weights that lean on it:
symmetric shapes from the near half, sided shapes mirrored only where their own half is unseen."""
import math

import numpy as np
import pytest

from ez3d.solver.core import landmarks68, rules as X, score_fusion, visibility as V
from ez3d.solver.core.filters import FilterBank
from ez3d.solver.core.modes import SolverModes
from ez3d.solver.core.pipeline import StereoPipeline

from ._synthface import ScriptedTracker, face_mesh, pose_matrix, rig

FACE = face_mesh()
IMG = np.zeros((480, 640, 3), np.uint8)
CENTRES = (np.zeros(3), np.array([18.0, 0.0, 0.0]))          # the thesis rig: 18 cm apart, parallel


def turned(yaw_deg: float) -> np.ndarray:
    """Head frame → camera frame rotation of a face turned ``yaw_deg`` (> 0: towards the
    performer's left, the convention of :func:`V.view_yaws`)."""
    return pose_matrix(-yaw_deg)


def test_view_yaws_read_the_turn_of_the_head_in_each_camera():
    t = np.array([9.0, 0.0, 60.0])                             # between the cameras, 60 cm away
    half_base = math.degrees(math.atan2(9.0, 60.0))            # each camera sees a frontal face 8.5° off
    for yaw in (-45.0, -30.0, 0.0, 30.0, 45.0):
        left, right = V.view_yaws(turned(yaw), t, CENTRES)
        # the camera on the performer's left (+x) sees a face turned to its left less turned
        assert left == pytest.approx(yaw + half_base, abs=1e-9) and right == pytest.approx(yaw - half_base, abs=1e-9)


def test_a_half_turned_away_from_either_view_loses_its_weight():
    assert V.half_visibility([]) == {}
    assert V.half_visibility([-8.5, 8.5]) == {"visible_left": 1.0, "visible_right": 1.0}
    vis = V.half_visibility([53.5, 36.5])                      # turned 45° to its left: left half away
    assert vis["visible_right"] == 1.0 and vis["visible_left"] == V.FLOOR
    # the worse view decides (a point is triangulated from both)
    assert V.half_visibility([15.0, 30.0])["visible_left"] == pytest.approx(V.away_visibility(30.0, "left"))
    assert V.away_visibility(V.AWAY_START_DEG, "left") == 1.0 and V.away_visibility(-90.0, "left") == 1.0
    assert V.away_visibility(float("nan"), "right") == V.FLOOR


def test_mirror_pairs():
    assert V.mirror_of("eyeBlinkLeft") == "eyeBlinkRight" and V.mirror_of("browOuterUpRight") == "browOuterUpLeft"
    assert V.mirror_of("eyeLookOutLeft") == "eyeLookInRight" and V.mirror_of("eyeLookInRight") == "eyeLookOutLeft"
    assert V.mirror_of("eyeLookUpLeft") == "eyeLookUpRight"
    assert V.mirror_of("jawLeft") is None and V.mirror_of("mouthRight") is None and V.mirror_of("jawOpen") is None


# -- a face with its brows raised, turned so its left half is hidden ---------------------------
_BROWS = {i: np.flatnonzero(landmarks68.MAPPING[i]) for i in range(17, 27)}


def face68(raise_cm: float = 0.0, far_drop_cm: float = 0.0) -> np.ndarray:
    """The 68 head-frame points with both brows raised ``raise_cm``; the left half's brow
    (iBUG 22–26) also dropped ``far_drop_cm``: what a tracker guesses for a brow it cannot see."""
    m = FACE.copy()
    for i, vs in _BROWS.items():
        m[vs, 1] -= raise_cm
        if i >= 22:
            m[vs, 1] += far_drop_cm
    return landmarks68.MAPPING @ m


def brow_table() -> dict:
    """Every rule calibrated on the frontal neutral and a frontal 1 cm brow raise."""
    f0, f1 = X.features(face68()), X.features(face68(1.0))
    return {r.name: (f0[r.feature], f1[r.feature] if abs(f1[r.feature] - f0[r.feature]) > 1e-6
                     else f0[r.feature] + (r.peak - r.neutral)) for r in X.RULES}


def test_turned_face_takes_the_far_brow_from_the_half_both_views_see():
    table = brow_table()
    feats = X.features(face68(0.5, far_drop_cm=0.7))         # truth: every brow shape 0.5
    blind = X.weights_from_features(feats, table)
    assert blind["browOuterUpLeft"] == 0.0                    # the far brow's guess, as it is
    yaws = V.view_yaws(turned(45.0), np.array([9.0, 0.0, 60.0]), CENTRES)
    seen = X.weights_from_features({**feats, **V.half_visibility(yaws)}, table)
    near = blind["browOuterUpRight"]                          # 0.49: a distance is not linear in the raise
    assert near == pytest.approx(0.5, abs=0.02) and seen["browOuterUpRight"] == near    # the near half, as it is
    assert seen["browOuterUpLeft"] == pytest.approx(near, abs=0.03)                     # mirrored from it
    assert seen["browInnerUp"] == blind["browInnerUp"]        # symmetric: both halves' rule, as measured best
    # facing the cameras every half counts as measured: the same weights as without visibility
    front = X.features(face68(0.5))
    both = X.weights_from_features({**front, **V.half_visibility([8.5, -8.5])}, table)
    plain = X.weights_from_features(front, table)
    assert all(both[s] == pytest.approx(plain[s], abs=1e-9) for s in plain)


def test_smiles_lean_on_the_near_corner_at_a_turned_head():
    rule_w = {"smile": 0.1, "smile_left": 0.2, "smile_right": 0.8}      # the far (left) corner misread
    shape_w = {"mouthSmileLeft": 0.1, "mouthSmileRight": 0.1}           # both from the lip width
    front = V.lean(shape_w, rule_w, {"visible_left": 1.0, "visible_right": 1.0})
    assert front == shape_w                                             # both halves seen: the lip width
    turned_left = V.lean(shape_w, rule_w, {"visible_left": V.FLOOR, "visible_right": 1.0})
    assert turned_left["mouthSmileRight"] == pytest.approx(0.05 * 0.1 + 0.95 * 0.8)   # its own corner
    assert turned_left["mouthSmileLeft"] > 0.7                          # mirrored from the near corner


def test_a_wink_stays_a_wink_where_its_eye_is_seen():
    w = {"eyeBlinkLeft": 1.0, "eyeBlinkRight": 0.0}
    assert V.lean(w, {}, {"visible_left": 1.0, "visible_right": 1.0}) == w                 # frontal
    assert V.lean(w, {}, {"visible_left": 1.0, "visible_right": V.FLOOR})["eyeBlinkLeft"] == 1.0
    # the winking eye on the far half of a turned head: nothing measures it, the near eye decides
    far = V.lean(w, {}, {"visible_left": V.FLOOR, "visible_right": 1.0})
    assert far["eyeBlinkRight"] == 0.0 and far["eyeBlinkLeft"] < 0.06


def test_the_more_frontal_view_leads_the_fused_scores():
    assert score_fusion.frontality(0.0) == 1.0 and score_fusion.frontality(float("nan")) == 0.0
    assert score_fusion.frontality(-20.0) == score_fusion.frontality(20.0) < score_fusion.frontality(10.0)
    near, far = {"browInnerUp": 0.8}, {"browInnerUp": 0.2}
    f = score_fusion.fuse([(near, 10, score_fusion.frontality(21.5), 21.5),
                           (far, 10, score_fusion.frontality(38.5), 38.5)])
    assert f["browInnerUp"] > 0.75
    even = score_fusion.fuse([(near, 10, score_fusion.frontality(8.5), 8.5),
                              (far, 10, score_fusion.frontality(-8.5), -8.5)])
    assert even["browInnerUp"] == pytest.approx(0.5)


def test_pipeline_gives_each_half_its_visibility_from_the_pose():
    c = rig()

    def world(t):
        return FACE @ pose_matrix(-40.0 if t > 0 else 0.0).T + np.array([9.0, 0.0, 60.0])

    trackers = (ScriptedTracker(c, "left", world), ScriptedTracker(c, "right", world))
    p = StereoPipeline(trackers, c, FilterBank(default="none"), modes=SolverModes())
    try:
        r0 = p.process(IMG, IMG, 0.0)
        assert r0.distances["visible_left"] == r0.distances["visible_right"] == 1.0
        r1 = p.process(IMG, IMG, 0.1)                              # turned 40° to its left
        assert r1.ok and r1.distances["visible_right"] == 1.0 and r1.distances["visible_left"] == V.FLOOR
    finally:
        p.close()
