"""The performer's ICT shapes (issue 13, step 1b): the transfer's geometry on known inputs, what the
shipped shapes do to the built-in heads (direction and size, lips and lids kept apart), the
shipped file against a fresh transfer from ../shared, and a render with ``shapes="ict"``.

The figures the bounds come from (``ez3d bench ict-shapes``, 2026-12-16): landmark residual of the
warp median 0.070 / 0.052 cm, max 0.252 / 0.156 cm (astronaut / grace_hopper); jawOpen lowers
the chin 2.85 / 2.58 cm and parts the inner lips 3.30 / 2.86 cm (ICT's own: 3.3 cm on a face
1/0.9 the size); the smiles move their corner out 0.64–0.77 cm and up 0.87–1.01 cm; the blinks
close the lid opening by 106–108 % (the upper lid just past the lower one).
"""
import numpy as np
import pytest

from ez3d.capture.performer import ict_shapes as S, ict_transfer as X, topology as T
from tests.conftest import shared_data

PHOTOS = ("astronaut", "grace_hopper")


def _no_tracker(*a, **k):
    raise RuntimeError("the built-in photo's prepared head should have been used")


@pytest.fixture(scope="module", params=PHOTOS)
def face(request):
    from ez3d.capture.faces import builtin_photo
    from ez3d.capture.performer.face import build

    photo = builtin_photo(request.param)
    return request.param, photo, build(photo, request.param, None, _no_tracker, shapes="ict")


def test_arkit_names_sides_and_sums():
    assert X.arkit_name("mouthSmile_L") == "mouthSmileLeft" and X.arkit_name("eyeBlink_R") == "eyeBlinkRight"
    assert X.arkit_name("jawOpen") == "jawOpen"
    assert X.arkit_name("eyeLookUp_L") == "" and X.arkit_name("PupilDilate_R") == "" and X.arkit_name("browInnerUp_L") == ""
    d = {"browInnerUp_L": np.ones((2, 3)), "browInnerUp_R": 2 * np.ones((2, 3)), "cheekRaiser_L": np.ones((2, 3))}
    got = X.arkit_deltas(d)
    assert set(got) == {"browInnerUp"} and np.allclose(got["browInnerUp"], 3.0)


def test_closest_points_on_triangles_match_a_dense_sampling():
    rng = np.random.default_rng(1)
    A, B, C = (rng.normal(size=(200, 3)) for _ in range(3))
    Q = rng.normal(size=(200, 3)) * 2
    lam, dist = X.closest_on_triangles(Q, A, B, C)
    assert np.all(lam >= -1e-9) and np.allclose(lam.sum(1), 1.0)
    P = lam[:, :1] * A + lam[:, 1:2] * B + lam[:, 2:] * C
    assert np.allclose(np.linalg.norm(Q - P, axis=1), dist)
    u, v = np.meshgrid(np.linspace(0, 1, 81), np.linspace(0, 1, 81))
    keep = (u + v) <= 1
    u, v = u[keep], v[keep]
    for i in range(0, 200, 20):            # no sampled point of the triangle is nearer than the answer
        S_ = A[i] + u[:, None] * (B[i] - A[i]) + v[:, None] * (C[i] - A[i])
        assert dist[i] <= np.min(np.linalg.norm(S_ - Q[i], axis=1)) + 1e-9


def test_warp_takes_its_landmarks_to_the_targets():
    rng = np.random.default_rng(2)
    src = rng.normal(size=(30, 3)) * 5
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    dst = 0.9 * src @ R.T + np.array([1.0, -2.0, 0.5]) + rng.normal(size=(30, 3)) * 0.2
    w = X.Warp(src, dst, smooth=0.0)
    assert np.allclose(w(src), dst, atol=1e-6)
    assert w.s == pytest.approx(0.9, abs=0.03)
    lin = X.Warp(src, 0.9 * src @ R.T, smooth=0.5)          # a pure similarity: no bend, Jacobian 0.9 R
    assert np.allclose(lin.jacobian(src[:3]), 0.9 * R, atol=1e-6)


def test_shipped_shapes_move_the_head_the_right_way(face):
    name, _, pf = face
    rig = pf.head.rig
    P, f = rig.neutral, rig.fields
    assert rig.source == "ict" and len(rig.shapes) >= 40
    jaw = f["jawOpen"]
    assert 2.0 <= jaw[T.CHIN, 1] <= 4.0                           # the chin goes down (y down)
    upper = np.mean(jaw[list(T.UPPER_INNER_LIP[2:-2]), 1])
    lower = np.mean(jaw[list(T.LOWER_INNER_LIP[2:-2]), 1])
    assert lower - upper >= 2.0 and lower >= 5 * abs(upper)      # the lips part: upper lip from ICT's upper lip
    for suffix, corner, other, sx in (("Left", 291, 61, 1.0), ("Right", 61, 291, -1.0)):
        sm = f["mouthSmile" + suffix]
        assert sx * sm[corner, 0] >= 0.4 and -sm[corner, 1] >= 0.5   # out and up on its own side
        assert np.linalg.norm(sm[other]) <= 0.25 * np.linalg.norm(sm[corner])
    for suffix, side in (("Left", "left"), ("Right", "right")):
        e, bl = T.EYES[side], f["eyeBlink" + suffix]
        up, lo = list(e["upper"][2:-2]), list(e["lower"][2:-2])
        before = np.mean(P[lo, 1] - P[up, 1])
        after = np.mean((P + bl)[lo, 1] - (P + bl)[up, 1])
        assert after <= 0.1 * before and after >= -0.15            # shut, not cut through
        far = T.EYES["right" if side == "left" else "left"]["upper"]
        assert np.abs(bl[list(far)]).max() < 0.02                   # the other eye stays open
    assert np.mean(f["browInnerUp"][[107, 336], 1]) < -0.15         # the inner brows go up
    assert np.mean(f["jawForward"][[T.CHIN, 14], 2]) < -0.3          # the chin comes forwards (−z)
    # the jaw bone that carries the teeth is fitted to this jawOpen, as to the learned one
    assert 5.0 <= rig.jaw_fit[0] <= 35.0


def test_shipped_file_equals_a_fresh_transfer(face):
    name, photo, pf = face
    folder = shared_data("avatars", "ict-facekit")
    from ez3d.capture.performer import anchors

    fresh, info = S.derive(pf.model, anchors.load(name, photo, pf.model, pf.record), folder)
    shipped = S.load(name, pf.record)
    assert shipped is not None and set(shipped) == set(fresh)
    for k in fresh:
        assert np.allclose(shipped[k], fresh[k], atol=2e-3, rtol=2e-3), k      # float16
    assert info["landmark_residual_cm"] <= 0.1 and info["landmark_residual_max_cm"] <= 0.35
    assert info["surface_distance_cm"]["p95"] <= 0.4
    assert S.path_for(name).stat().st_size < 300_000


def test_the_performer_renders_with_ict_shapes():
    from ez3d.capture.performer.stage import Performer

    perf = Performer(photo="astronaut", script="still", shapes="ict", tracker_factory=_no_tracker)
    try:
        assert "mouthFunnel" in perf.shapes and perf.shapes[: 3] == ("jawOpen", "jawLeft", "jawRight")
        s = perf.script.sample(0.0)
        rest = perf.frame_of(s, 0)
        s.weights = {"jawOpen": 1.0, "mouthFunnel": 0.5}
        opened = perf.frame_of(s, 1)
        assert opened.truth["weights"]["mouthFunnel"] == 0.5
        px = np.asarray(rest.truth["landmarks2d"]["left"])
        x0, y0 = px.min(axis=0).astype(int)
        x1, y1 = px.max(axis=0).astype(int)
        diff = np.abs(opened.left.astype(int) - rest.left.astype(int))[y0:y1, x0:x1].mean()
        assert diff > 2.0                                   # the open mouth shows in the face's box
    finally:
        perf.close()
