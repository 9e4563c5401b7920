"""Synthetic truth for the geometry: known 3D points through known cameras."""
import numpy as np
import pytest

from ez3d.shared.calibfile import ideal_rig
from ez3d.solver import headpose, triangulation as tri


def face_points(n=68, seed=0, z=60.0):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-6, 6, n) + 9, rng.uniform(-8, 8, n), rng.uniform(-3, 3, n) + z])


@pytest.mark.parametrize("dist", [(0, 0, 0, 0, 0), (-0.2, 0.08, 0.001, -0.002, 0.0)])
def test_triangulation_recovers_known_points(dist):
    calib = ideal_rig(distortion=dist, toe_in_deg=4.0)
    X = face_points()
    pl = tri.project(X, calib.K1, calib.D1)
    pr = tri.project(X, calib.K2, calib.D2, calib.R, calib.T)
    t = tri.triangulate(calib, pl, pr)
    assert np.abs(t.points - X).max() < 1e-6
    assert t.rms_px < 1e-6


def test_triangulation_error_with_pixel_noise_is_as_predicted():
    calib = ideal_rig()
    X = face_points(500)
    rng = np.random.default_rng(3)
    pl = tri.project(X, calib.K1, calib.D1) + rng.normal(0, 0.5, (500, 2))
    pr = tri.project(X, calib.K2, calib.D2, calib.R, calib.T) + rng.normal(0, 0.5, (500, 2))
    t = tri.triangulate(calib, pl, pr)
    dz = np.abs(t.points[:, 2] - X[:, 2])
    # depth error ≈ Z² / (f b) · σ_disparity  (σ_d = 0.5·√2 px)
    predicted = 60 ** 2 / (850 * 18) * 0.5 * np.sqrt(2)
    assert np.median(dz) == pytest.approx(0.674 * predicted, rel=0.25)
    assert 0.2 < t.rms_px < 0.6


def test_inconsistent_pair_shows_in_reprojection_error():
    calib = ideal_rig()
    X = face_points()
    pl = tri.project(X, calib.K1, calib.D1)
    pr = tri.project(X, calib.K2, calib.D2, calib.R, calib.T) + np.array([0.0, 12.0])   # vertical offset
    assert tri.triangulate(calib, pl, pr).rms_px > 4


def test_parallel_model_matches_full_model_on_an_ideal_rig():
    calib = ideal_rig()
    X = face_points()
    pl = tri.project(X, calib.K1, calib.D1)
    pr = tri.project(X, calib.K2, calib.D2, calib.R, calib.T)
    c = calib.K1[:2, 2]
    P = tri.triangulate_parallel(pl, pr, 850.0, 850.0, 18.0, c, c)
    assert np.abs(P - X).max() < 1e-6


def test_kabsch_recovers_a_known_pose():
    rng = np.random.default_rng(2)
    src = rng.normal(size=(20, 3)) * 5
    R = headpose.matrix_from_quaternion([0.1, -0.2, 0.05, 0.97])
    t = np.array([9.0, -1.0, 60.0])
    p = headpose.kabsch(src, src @ R.T + t)
    assert headpose.angle_deg(p.R, R) < 1e-6
    np.testing.assert_allclose(p.t, t, atol=1e-9)
    q = headpose.quaternion_from_matrix(R)
    np.testing.assert_allclose(headpose.matrix_from_quaternion(q), R, atol=1e-12)
    assert q[3] >= 0
