"""The stereo pipeline on a synthetic face seen by the ideal rig: exact truth for geometry,
features, mono fallback, losing the face, filters reset, re-solving offline."""
import numpy as np
import pytest

from ez3d.shared.names import ARKIT_52
from ez3d.solver.core import landmarks68, rules as X
from ez3d.solver.core.filters import FilterBank
from ez3d.solver.core.modes import SolverModes
from ez3d.solver.core.pipeline import StereoPipeline
from ez3d.solver.expression.table import ExpressionCalibration

from ._synthface import ScriptedTracker, face_mesh, pose_matrix, rig

FACE = face_mesh()
IMG = np.zeros((480, 640, 3), np.uint8)        # the size of the rig's calibration (trackers are scripted)
# the lower lip and chin: every vertex the 478→68 mapping uses for iBUG 5–11, 55–59, 65–67
_LOWER = [5, 6, 7, 8, 9, 10, 11, 55, 56, 57, 58, 59, 65, 66, 67]
JAW = sorted({v for i in _LOWER for v in np.flatnonzero(landmarks68.MAPPING[i])}
             | {14, 17, 87, 178, 88, 95, 317, 402, 318, 324, 15, 16, 85, 315, 86, 316, 84, 314, 181, 405, 152, 148, 377})


def world(t, jaw=lambda t: 0.0, yaw=lambda t: 0.0, dist=60.0):
    f = FACE.copy()
    f[JAW, 1] += jaw(t)                       # the lower lip and chin drop
    return f @ pose_matrix(yaw(t), 5.0).T + np.array([9.0, 0.0, dist])


def make(lost_left=lambda t: False, lost_right=lambda t: False, **kw):
    c = rig()
    w = kw.pop("w", world)
    trackers = (ScriptedTracker(c, "left", w, lost_left), ScriptedTracker(c, "right", w, lost_right))
    modes = SolverModes({"jawOpen": "ratio"})
    return StereoPipeline(trackers, c, FilterBank(default="none"), modes=modes, **kw)


def test_stereo_geometry_is_exact_and_features_do_not_move_with_the_head():
    p = make(w=lambda t: world(t, yaw=lambda t: 20.0 * np.sin(t)))
    feats = []
    for i in range(20):
        r = p.process(IMG, IMG, i / 10)
        assert r.ok and not r.mono and r.reprojection_px < 1e-6
        np.testing.assert_allclose(r.mesh3d, world(i / 10, yaw=lambda t: 20.0 * np.sin(t)), atol=1e-4)
        feats.append(r.distances)
        assert set(r.raw_weights) == set(ARKIT_52) and all(0.0 <= v <= 1.0 for v in r.raw_weights.values())
    # within 20 µm: the 68 points are the mesh's pixels averaged, then triangulated, and where a
    # point's vertices lie apart perspective moves that average by a few µm as the head turns
    for k in X.FEATURES:
        vals = [f[k] for f in feats]
        assert np.ptp(vals) < 2e-3, f"{k} moves with the head: {np.ptp(vals)}"
    assert {"track", "track_left", "track_right", "triangulate", "pose", "solve", "filter"} <= set(r.timings)


def gap(t):
    p68 = landmarks68.MAPPING @ world(t, jaw=lambda t: t)
    return float(np.linalg.norm(p68[62] - p68[66]))


def test_jaw_rule_follows_the_lip_gap_in_cm():
    p = make(w=lambda t: world(t, jaw=lambda t: t))          # the jaw opens t cm at time t
    cal = ExpressionCalibration()
    r0 = p.process(IMG, IMG, 0.0)
    gap0 = r0.distances["lip_gap"]
    cal.ratio["open_mouth"].neutral, cal.ratio["open_mouth"].peak = gap0, gap0 + 2.0
    p.set_expression_calibration(cal)
    for t in (0.5, 1.0, 2.0, 3.0):
        r = p.process(IMG, IMG, t)
        assert r.distances["lip_gap"] == pytest.approx(gap(t), abs=5e-3)   # 68 points: averaged in pixels
        assert r.raw_weights["jawOpen"] == pytest.approx(min(1.0, (gap(t) - gap0) / 2.0), abs=3e-3)
        assert r.raw_weights["mouthClose"] == pytest.approx(0.0, abs=0.05)


def test_one_camera_lost_solves_from_the_other_view_and_both_lost_eases_to_neutral():
    lost_r = lambda t: 1.0 <= t < 2.0
    lost_both = lambda t: t >= 3.0
    p = make(lost_left=lost_both, lost_right=lambda t: lost_r(t) or lost_both(t),
             w=lambda t: world(t, jaw=lambda t: 1.5, yaw=lambda t: 15.0 if t >= 1 else 0.0),
             neutral_after_s=0.5, ease_s=0.5)
    img = IMG
    truth = world(0, jaw=lambda t: 1.5, yaw=lambda t: 15.0)
    for i in range(10):
        r = p.process(img, img, i / 10)
    held = dict(r.weights)
    assert held["jawOpen"] > 0.2
    r = p.process(img, img, 1.2)
    assert r.ok and r.mono
    np.testing.assert_allclose(r.mesh3d, truth, atol=1e-3)      # the head turned since: PnP + rays
    assert r.distances["lip_gap"] == pytest.approx(p.process(img, img, 2.5).distances["lip_gap"], rel=0.01)
    assert p.process(img, img, 2.9).ok
    # both lost: hold for neutral_after_s, then ease to neutral over ease_s
    r = p.process(img, img, 3.2)
    assert not r.ok and r.reason == "no face" and r.weights["jawOpen"] == pytest.approx(held["jawOpen"], abs=0.02)
    r = p.process(img, img, 3.6)
    assert r.weights["jawOpen"] == pytest.approx(0.6 * held["jawOpen"], abs=0.02)
    assert 0 < r.pose.q[1] < p._last_pose.q[1]                  # the head turns back, part of the way
    r = p.process(img, img, 5.0)
    assert max(r.weights.values()) == 0.0
    np.testing.assert_allclose(r.pose.R, np.eye(3), atol=1e-9)   # facing the cameras
    np.testing.assert_allclose(r.pose.t, p._last_pose.t)


def test_a_re_initialised_tracker_resets_the_filters():
    p = make(lost_right=lambda t: 1.0 <= t < 1.1, w=lambda t: world(t, jaw=lambda t: 3.0 if t > 1.05 else 0.0))
    p.bank = FilterBank(default="hamming-0.1pi")
    img = IMG
    for i in range(10):
        p.process(img, img, i / 10)
    p.process(img, img, 1.05)                          # right lost (mono)
    r = p.process(img, img, 1.2)                       # right back, re-initialised
    assert r.reinit
    # a reset FIR primes its buffer with the new value: no 8-frame lag behind the jump
    assert r.weights["jawOpen"] == pytest.approx(r.raw_weights["jawOpen"], abs=1e-9)


def test_resolve_re_solves_stored_results_with_another_calibration():
    p = make(w=lambda t: world(t, jaw=lambda t: t))
    img = IMG
    results = [p.process(img, img, t) for t in np.linspace(0, 2, 21)]
    gap0 = results[0].distances["lip_gap"]
    cal = ExpressionCalibration()
    cal.ratio["open_mouth"].neutral, cal.ratio["open_mouth"].peak = gap0, gap0 + 2.0
    p.resolve(results, cal)
    w = [r.weights["jawOpen"] for r in results]
    want = [min(1.0, (gap(t) - gap0) / 2.0) for t in np.linspace(0, 2, 21)]
    np.testing.assert_allclose(w, want, atol=3e-3)
    p.bank = FilterBank(default="hanning")
    p.resolve(results, cal, filtered=True)
    assert results[-1].weights["jawOpen"] == pytest.approx(want[-2], abs=1e-3)   # one frame of delay on a ramp


class HintedTracker(ScriptedTracker):
    """A scripted tracker that takes the pipeline's re-acquisition hint and records it."""

    takes_roi_hint = True

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.hints = []

    def predict(self, image, t, roi_hint=None):
        self.hints.append((t, roi_hint))
        return super().predict(image, t)


def test_a_lost_view_is_handed_where_the_held_view_puts_the_face():
    """While only the left view holds the face, the right tracker is told where the stereo
    geometry puts it (the mono mesh projected into the right camera): within a pixel of where the
    face really is; never while both views hold it, and trackers without the hint still work."""
    from ez3d.solver.core.triangulation import project

    c = rig()
    w = lambda t: world(t, yaw=lambda t: 10.0 * np.sin(t))              # noqa: E731
    lost = lambda t: 0.35 < t < 0.75                                     # noqa: E731
    left, right = ScriptedTracker(c, "left", w), HintedTracker(c, "right", w, lost)
    p = StereoPipeline((left, right), c, FilterBank(default="none"))
    results = [p.process(IMG, IMG, i / 10) for i in range(10)]
    assert [r.mono for r in results] == [t_ > 0.35 and t_ < 0.75 for t_ in (i / 10 for i in range(10))]
    given = {round(t, 2): h for t, h in right.hints if h is not None}
    assert sorted(given) == [0.5, 0.6, 0.7, 0.8]          # the frame after each mono frame
    for t, h in given.items():
        truth = project(w(t - 0.1), c.K2, c.D2, c.R, c.T)  # where the face was when the hint was made
        assert h.shape == (478, 2) and np.median(np.linalg.norm(h - truth, axis=1)) < 1.0
    assert all(h is None for t, h in right.hints if round(t, 2) not in given)


def test_a_solved_frame_goes_out_as_landmarks_and_weights_by_name_with_the_head_pose():
    from types import SimpleNamespace

    from ez3d.shared import topics as T
    from ez3d.solver.loop import FrameLoop

    p = make()
    try:
        r = p.process(IMG, IMG, 0.0)
    finally:
        p.close()
    assert r.ok
    r.weights = {n: w for n, w in r.weights.items() if n != "jawOpen"}        # a missing weight goes out as 0
    sent = []

    class Pub:
        def publish(self, topic, header, parts=()):
            sent.append((topic, header, parts))
            return len(sent) + 10

    me = SimpleNamespace(latest_seq=None)
    FrameLoop.publish(me, Pub(), SimpleNamespace(t_capture=1.0, frame=7, seq=3), r)
    assert [topic for topic, *_ in sent] == [T.LANDMARKS_3D, T.BLENDSHAPES] and me.latest_seq == 12
    _, lm, (p68, mesh) = sent[0]
    assert lm["frame"] == 7 and np.frombuffer(mesh[1], np.float32).reshape(-1, 3).shape == r.mesh3d.shape
    _, bs, (w, raw) = sent[1]
    assert bs["frame"] == 7 and bs["names"] == list(ARKIT_52) and bs["head"] == r.pose.to_dict()
    assert set(bs["head"]) == {"q", "t"} and bs["ok"]
    np.testing.assert_array_equal(np.frombuffer(w[1], np.float32), np.float32([r.weights.get(n, 0.0) for n in ARKIT_52]))
    np.testing.assert_array_equal(np.frombuffer(raw[1], np.float32), np.float32([r.raw_weights[n] for n in ARKIT_52]))
    assert np.frombuffer(w[1], np.float32)[ARKIT_52.index("jawOpen")] == 0.0
