"""Synthetic truth for the geometry: known 3D points through known cameras (with distortion and
pixel noise), known head poses, known calibration files."""
import json

import numpy as np
import pytest

from ez3d.bench import synthetic
from ez3d.shared import calibfile
from ez3d.shared.calibfile import CalibrationError, StereoCalibration, ideal_rig
from ez3d.solver.core import headpose, landmarks68, triangulation as tri

from ._synthface import face_mesh


def face_points(n=68, seed=0, z=60.0):
    return synthetic.face_cloud(n, z, seed, centre_x=9.0)


def views(calib, X, noise=0.0, seed=3):
    rng = np.random.default_rng(seed)
    pl = tri.project(X, calib.K1, calib.D1) + rng.normal(0, noise, (len(X), 2))
    pr = tri.project(X, calib.K2, calib.D2, calib.R, calib.T) + rng.normal(0, noise, (len(X), 2))
    return pl, pr


@pytest.mark.parametrize("method", tri.METHODS)
@pytest.mark.parametrize("dist", [(0, 0, 0, 0, 0), (-0.2, 0.08, 0.001, -0.002, 0.0)])
def test_triangulation_recovers_known_points(dist, method):
    calib = ideal_rig(distortion=dist, toe_in_deg=4.0)
    X = face_points()
    t = tri.triangulate(calib, *views(calib, X), method=method)
    assert np.abs(t.points - X).max() < 1e-5
    assert t.rms_px < 1e-5 and t.error_left.max() < 1e-5 and t.error_right.max() < 1e-5


def test_triangulation_on_an_imperfect_rig_with_strong_distortion():
    calib = synthetic.rig(f=850.0, baseline=18.0, toe_in_deg=5.0, D1=(-0.35, 0.15, 0.001, -0.001, -0.03))
    X = synthetic.face_cloud(200, 55.0, seed=4, centre_x=9.0)
    t = tri.triangulate(calib, *views(calib, X))
    assert np.abs(t.points - X).max() < 1e-5


@pytest.mark.parametrize("z", [40.0, 60.0, 80.0])
def test_depth_error_with_pixel_noise_is_as_predicted(z):
    calib = ideal_rig()
    X = face_points(2000, z=z)
    t = tri.triangulate(calib, *views(calib, X, noise=0.5))
    dz = t.points[:, 2] - X[:, 2]
    predicted = synthetic.predicted_depth_sigma(z, 850.0, 18.0, 0.5)
    assert np.std(dz) == pytest.approx(predicted, rel=0.1)
    assert abs(np.mean(dz)) < 0.1 * predicted
    assert 0.25 < t.rms_px < 0.45               # ≈ σ·√(π/2)/√2: half the noise is epipolar


def test_optimal_correction_is_no_worse_than_dlt_under_noise():
    calib = synthetic.rig(f=850.0, baseline=18.0, toe_in_deg=4.0)
    X = synthetic.face_cloud(1000, 60.0, seed=5, centre_x=9.0)
    pl, pr = views(calib, X, noise=0.7)
    e = {m: np.sqrt(np.mean(np.sum((tri.triangulate(calib, pl, pr, m).points - X) ** 2, axis=1)))
         for m in tri.METHODS}
    assert e["optimal"] <= e["dlt"] * 1.02


def test_parallel_model_matches_full_model_on_an_ideal_rig_and_is_biased_on_a_real_one():
    calib = ideal_rig()
    X = face_points()
    pl, pr = views(calib, X)
    c = calib.K1[:2, 2]
    np.testing.assert_allclose(tri.triangulate_parallel(pl, pr, 850.0, 850.0, 18.0, c, c), X, atol=1e-6)
    np.testing.assert_allclose(tri.Triangulator("parallel")(calib, pl, pr).points, X, atol=1e-6)
    toed = ideal_rig(toe_in_deg=3.0)
    pl, pr = views(toed, X)
    par = tri.Triangulator("parallel")(toed, pl, pr)
    full = tri.Triangulator("full")(toed, pl, pr)
    assert np.abs(full.points - X).max() < 1e-6
    assert np.abs(par.points[:, 2] - X[:, 2]).mean() > 3.0     # cm: the thesis' model ignores the toe-in


def test_a_vertically_offset_pair_is_inconsistent_and_a_few_bad_points_are_masked():
    calib = ideal_rig()
    X = face_points(478, seed=1)
    pl, pr = views(calib, X, noise=0.3)
    good = tri.triangulate(calib, pl, pr)
    q = good.assess()
    assert q.consistent and q.inlier_fraction > 0.95 and q.reason == ""
    bad_pts = pr.copy()
    bad_pts[:20] += [0.0, 15.0]                                  # 20 points tracked badly in one view
    t = tri.triangulate(calib, pl, bad_pts)
    q = t.assess()
    assert q.consistent, q.reason                               # the median is not fooled
    assert not q.inliers[:20].any() and q.inliers[20:].mean() > 0.95
    shifted = tri.triangulate(calib, pl, pr + [0.0, 12.0])      # the whole right view off: out of sync
    q = shifted.assess()
    assert not q.consistent and "inconsistent pair" in q.reason
    behind = tri.triangulate(calib, pl, pr)
    behind.points[:, 2] *= -1
    assert "behind" in behind.assess().reason


# -- head pose -------------------------------------------------------------------------------
def rotation(deg_xyz):
    import cv2
    return cv2.Rodrigues(np.radians(np.asarray(deg_xyz, float)))[0]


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


def test_robust_kabsch_ignores_outliers_that_break_plain_kabsch():
    rng = np.random.default_rng(7)
    src = rng.normal(size=(40, 3)) * 4
    R, t = rotation([10, -25, 5]), np.array([3.0, 2.0, 55.0])
    dst = src @ R.T + t + rng.normal(0, 0.02, src.shape)
    dst[:8] += rng.normal(0, 3.0, (8, 3))                        # 20 % gross errors
    assert headpose.angle_deg(headpose.kabsch(src, dst).R, R) > 1.0
    p = headpose.robust_kabsch(src, dst)
    assert headpose.angle_deg(p.R, R) < 0.3
    assert np.linalg.norm(p.t - t) < 0.1
    assert 0.7 < p.inlier_fraction < 0.85


def test_head_frame_of_a_frontal_face_is_the_identity_and_poses_come_back():
    neutral = synthetic.face_cloud(68, 60.0, seed=3)
    neutral[36], neutral[45] = [1.0, 0.0, 60.0], [11.0, 0.0, 60.0]      # eye corners level
    neutral[27], neutral[8] = [6.0, 0.0, 60.0], [6.0, 12.0, 60.0]       # nose bridge above the chin
    model = headpose.HeadModel.from_neutral(neutral)
    p0 = model.solve(neutral)
    assert headpose.angle_deg(p0.R, np.eye(3)) < 1e-6
    R = rotation([5, 30, -10])
    moved = p0.to_camera(model.points68 @ R.T)                   # the head turned about its own origin
    p = model.solve(moved)
    assert headpose.angle_deg(p.R, R) < 1e-6
    np.testing.assert_allclose(p.t, p0.t, atol=1e-9)
    np.testing.assert_allclose(p.to_head(moved), model.points68, atol=1e-9)     # expression frame


def test_reprojection_refinement_beats_kabsch_on_noisy_stereo_points():
    """Depth noise of triangulated points is many times the lateral noise; fitting the pixels of
    both views weighs them right."""
    calib = synthetic.rig(f=850.0, baseline=14.0, toe_in_deg=3.0)
    rng = np.random.default_rng(11)
    model_pts = rng.normal(size=(27, 3)) * [4.0, 4.0, 2.0]
    errs = {"kabsch": [], "refined": []}
    for k in range(12):
        R, t = rotation(rng.uniform(-20, 20, 3)), np.array([7.0, 0.0, 60.0]) + rng.normal(0, 2, 3)
        X = model_pts @ R.T + t
        pl, pr = views(calib, X, noise=0.8, seed=100 + k)
        tr = tri.triangulate(calib, pl, pr).points
        p = headpose.robust_kabsch(model_pts, tr)
        r = headpose.refine_stereo(p, model_pts, [(lambda Y: tri.project(Y, calib.K1, calib.D1), pl),
                                                  (lambda Y: tri.project(Y, calib.K2, calib.D2, calib.R, calib.T), pr)])
        errs["kabsch"].append(headpose.angle_deg(p.R, R))
        errs["refined"].append(headpose.angle_deg(r.R, R))
        assert np.isfinite(r.rms_px) and r.rms_px < 1.5
    assert np.mean(errs["refined"]) < 0.7 * np.mean(errs["kabsch"]), errs


def test_head_model_uses_the_mesh_and_its_pixels():
    calib = synthetic.rig(f=850.0, baseline=14.0)
    # a face-like mesh: each iBUG point's vertices lie together, as on a face (averaging pixels
    # is then averaging points; on scattered vertices perspective parts the two)
    mesh = face_mesh(seed=5) + [7.0, 0.0, 60.0]
    pts68 = landmarks68.to68(mesh)
    model = headpose.HeadModel.from_neutral(pts68, mesh)
    p0 = model.solve(pts68, mesh)
    R = rotation([0, 15, 0])
    new_mesh = p0.to_camera(model.mesh @ R.T)
    pl, pr = views(calib, new_mesh)
    vs = [(lambda Y: tri.project(Y, calib.K1, calib.D1), pl),
          (lambda Y: tri.project(Y, calib.K2, calib.D2, calib.R, calib.T), pr)]
    p = model.solve(landmarks68.to68(new_mesh), new_mesh, vs)
    assert headpose.angle_deg(p.R, p0.R @ R) < 1e-4
    p68 = model.solve(landmarks68.to68(new_mesh), None, vs)     # no mesh: the 68 points' pixels
    # the 68 points' pixels are their vertices' pixels averaged, not quite the averaged point's
    # projection where the vertices lie apart (perspective): a few hundredths of a degree here
    assert headpose.angle_deg(p68.R, p0.R @ R) < 0.1


# -- the 68-point mapping -----------------------------------------------------------------
def test_mapping_is_a_fixed_affine_combination_of_mesh_vertices():
    M = landmarks68.MAPPING
    assert M.shape == (68, 478) and (M >= 0).all()
    np.testing.assert_allclose(M.sum(axis=1), 1.0, atol=1e-6)
    # affine: it commutes with rigid motion, so pixels and 3D map alike
    mesh = synthetic.face_cloud(478, 60.0, seed=2)
    R, t = rotation([10, 20, 30]), np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(landmarks68.to68(mesh @ R.T + t), landmarks68.to68(mesh) @ R.T + t, atol=1e-4)


# -- the calibration file --------------------------------------------------------------------
def good_dict():
    return synthetic.rig().to_dict()


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(version=2), "version"),
    (lambda d: d.pop("T"), "lacks T"),
    (lambda d: d.update(K1=[[1, 0], [0, 1]]), "K1 has shape"),
    (lambda d: d.update(K2=[[0, 0, 1], [0, 500, 1], [0, 0, 1]]), "not a camera matrix"),
    (lambda d: d.update(D1=[0.1, 0.2, 0.3]), "coefficients"),
    (lambda d: d.update(R=[[1, 0, 0], [0, 1, 0], [0, 0, 2]]), "not a rotation"),
    (lambda d: d.update(T=[0, 0, 0]), "no baseline"),
    (lambda d: d.update(T=["a", 0, 0]), "not numeric"),
    (lambda d: d.update(image_size=[640]), "image_size"),
    (lambda d: d.update(image_size=[640.5, 480]), "image_size"),
    (lambda d: d.update(rms=-1), "rms"),
    (lambda d: d.update(views_used="many"), "views_used"),
    (lambda d: d.update(P1=[[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "P1 has shape"),
])
def test_bad_calibration_files_are_refused_with_the_reason(change, message):
    d = good_dict()
    change(d)
    with pytest.raises(CalibrationError, match=message):
        StereoCalibration.from_dict(d)


def test_calibration_file_round_trip_nan_and_size(tmp_path):
    c = synthetic.rig()
    c.extra.update(R1=np.eye(3), board={"kind": "chessboard"}, unit="cm")
    p = calibfile.save(tmp_path / "rig.json", c)
    back = calibfile.load(p)
    np.testing.assert_allclose(back.K2, c.K2)
    np.testing.assert_allclose(back.T, c.T)
    assert back.extra["board"] == {"kind": "chessboard"} and back.extra["R1"].shape == (3, 3)
    assert not list(tmp_path.glob(".*.tmp"))                       # the temp file was renamed
    with pytest.raises(CalibrationError, match="NaN"):
        calibfile.loads(p.read_text().replace(str(c.T[0]), "NaN", 1))
    with pytest.raises(CalibrationError, match="not JSON"):
        calibfile.loads(b"{")
    with pytest.raises(CalibrationError, match="too large"):
        calibfile.loads(b" " * (calibfile.MAX_FILE_BYTES + 1))
    with pytest.raises(CalibrationError, match="cannot read"):
        calibfile.load(tmp_path / "missing.json")
    json.loads(p.read_text())


def test_scaled_calibration_projects_resized_images():
    c = synthetic.rig(size=(1280, 960))
    X = synthetic.face_cloud(50, 60.0, seed=1)
    half = c.scaled_to((640, 480))
    full_px = tri.project(X, c.K1, c.D1)
    half_px = tri.project(X, half.K1, half.D1)
    np.testing.assert_allclose(half_px, (full_px + 0.5) / 2 - 0.5, atol=1e-9)
    np.testing.assert_allclose(tri.triangulate(half, half_px, tri.project(X, half.K2, half.D2, half.R, half.T)).points,
                               X, atol=1e-6)


class _NoFace:
    def predict(self, image, t):
        from ez3d.solver.core.tracking import TrackResult
        return TrackResult(False, reason="no face")

    def reset(self):
        pass


def test_pipeline_scales_the_calibration_to_resized_frames_and_refuses_another_aspect():
    from ez3d.solver.core.pipeline import StereoPipeline

    c = synthetic.rig(size=(1280, 960))
    p = StereoPipeline((_NoFace(), _NoFace()), c)
    try:
        img = np.zeros((480, 640, 3), np.uint8)
        r = p.process(img, img, 0.0)
        assert r.reason == "no face" and p.calib.image_size == (640, 480)
        np.testing.assert_allclose(p.calib.K1[0, 0], c.K1[0, 0] / 2)
        assert p.process(np.zeros((960, 1280, 3), np.uint8), None, 0.1).reason == "no face"
        assert p.calib is c                                             # back to the one given
        r = p.process(np.zeros((480, 480, 3), np.uint8), None, 0.2)
        assert not r.ok and "calibrate at this size" in r.reason and p.calib is c
    finally:
        p.close()


def test_camera_jacobian_matches_finite_differences():
    from ez3d.shared.calibfile import ideal_rig
    calib = ideal_rig(distortion=(-0.2, 0.05, 0.001, -0.001, 0.0), toe_in_deg=3.0)
    cam = tri.Camera(calib.K2, calib.D2, calib.R, calib.T)
    X = face_points(10)
    px, J = cam.project_jac(X)
    np.testing.assert_allclose(px, tri.project(X, calib.K2, calib.D2, calib.R, calib.T), atol=1e-9)
    for k in range(3):
        d = np.zeros(3)
        d[k] = 1e-5
        num = (cam(X + d) - cam(X - d)) / 2e-5
        np.testing.assert_allclose(J[:, :, k], num, rtol=1e-4, atol=1e-6)


def test_analytic_and_numeric_pose_refinement_agree():
    from ez3d.shared.calibfile import ideal_rig
    calib = ideal_rig(distortion=(-0.1, 0.02, 0, 0, 0))
    rng = np.random.default_rng(5)
    model = rng.normal(size=(60, 3)) * 4
    R = headpose.matrix_from_quaternion([0.05, 0.1, -0.03, 0.99])
    t = np.array([9.0, -1.0, 60.0])
    cams = [tri.Camera(calib.K1, calib.D1), tri.Camera(calib.K2, calib.D2, calib.R, calib.T)]
    uvs = [c(model @ R.T + t) + rng.normal(0, 0.5, (60, 2)) for c in cams]
    start = headpose.Pose(headpose.matrix_from_quaternion([0.07, 0.08, -0.02, 0.99]), t + [0.5, -0.3, 1.5])
    a = headpose.refine_stereo(start, model, list(zip(cams, uvs)))
    n = headpose.refine_stereo(start, model, [(lambda X, c=c: c(X), uv) for c, uv in zip(cams, uvs)])
    assert headpose.angle_deg(a.R, n.R) < 1e-4 and np.abs(a.t - n.t).max() < 1e-4
    assert headpose.angle_deg(a.R, R) < 0.5


@pytest.mark.parametrize("dist", [
    (-0.2, 0.05, 0.001, -0.002),
    (-0.3, 0.12, 0.001, -0.002, -0.03),
    (-0.3, 0.12, 0.001, -0.002, -0.03, 0.02, -0.01, 0.004),
    (-0.3, 0.12, 0.001, -0.002, -0.03, 0.02, -0.01, 0.004, 0.001, -0.002, 0.0005, 0.0003),
    (-0.3, 0.12, 0.001, -0.002, -0.03, 0.02, -0.01, 0.004, 0.001, -0.002, 0.0005, 0.0003, 0.0, 0.0),
    (-0.3, 0.12, 0.001, -0.002, -0.03, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, -0.02),   # tilted: OpenCV's
])
def test_closed_form_projection_is_opencvs(dist):
    import cv2
    calib = synthetic.rig(f=850.0, baseline=18.0, toe_in_deg=5.0)
    rng = np.random.default_rng(11)
    X = rng.normal(size=(300, 3)) * [12.0, 10.0, 8.0] + [9.0, 0.0, 55.0]      # to the image corners
    D = np.array(dist, float)
    for R, T in ((None, None), (calib.R, calib.T)):
        rvec = cv2.Rodrigues(np.eye(3) if R is None else R)[0]
        ref = cv2.projectPoints(X.reshape(-1, 1, 3), rvec, np.zeros(3) if T is None else T, calib.K2, D)[0]
        np.testing.assert_allclose(tri.project(X, calib.K2, D, R, T), ref.reshape(-1, 2), rtol=0, atol=1e-9)


def test_a_point_in_the_camera_plane_projects_as_opencv_does():
    import cv2
    calib = ideal_rig(distortion=(-0.1, 0.02, 0.0, 0.0, 0.0))
    X = np.array([[1.0, 2.0, 0.0], [1.0, 2.0, 60.0]])
    ref = cv2.projectPoints(X.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), calib.K1, calib.D1)[0].reshape(-1, 2)
    np.testing.assert_allclose(tri.project(X, calib.K1, calib.D1), ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("noise", [0.0, 0.5, 3.0, 20.0, 300.0])
def test_dlt_is_opencvs_triangulate_points(noise):
    import cv2
    calib = synthetic.rig(f=850.0, baseline=18.0, toe_in_deg=4.0, D1=(-0.1, 0.03, 0.001, -0.001, 0.0))
    X = synthetic.face_cloud(546, 60.0, seed=2, centre_x=9.0)
    pl, pr = views(calib, X, noise=noise, seed=4)
    pl[:2] = np.nan                                              # lost points stay lost
    nl, nr = tri.undistort(pl, calib.K1, calib.D1), tri.undistort(pr, calib.K2, calib.D2)
    P2 = np.hstack([calib.R, calib.T.reshape(3, 1)])
    H = cv2.triangulatePoints(np.eye(3, 4), P2, nl.T.copy(), nr.T.copy())
    with np.errstate(divide="ignore", invalid="ignore"):
        ref = (H[:3] / H[3]).T
    got = tri.dlt(nl, nr, calib.R, calib.T)
    assert (np.isnan(got) == np.isnan(ref)).all()
    ok = np.isfinite(ref).all(axis=1)
    size = 1.0 + np.linalg.norm(ref[ok], axis=1)
    assert (np.linalg.norm(got[ok] - ref[ok], axis=1) / size).max() < 1e-9      # what dlt promises
    if noise <= 3.0:                                             # a face: OpenCV's round-off
        assert np.abs(got[ok] - ref[ok]).max() < 1e-11


def test_median_of_finite_and_finite_rows_are_numpys():
    rng = np.random.default_rng(3)
    for n in range(1, 40):
        a = rng.normal(size=n)
        assert tri.median_of_finite(a) == np.median(a)
    assert np.isnan(tri.median_of_finite(np.zeros(0)))
    a = rng.normal(size=(50, 3))
    a[[3, 9, 20], [0, 2, 1]] = (np.nan, np.inf, -np.inf)
    np.testing.assert_array_equal(tri.finite_rows(a), np.all(np.isfinite(a), axis=1))


def _svd_kabsch(src, dst, w):
    """The weighted Kabsch fit by numpy's SVD (the reference)."""
    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    U, _, Vt = np.linalg.svd((src - cs).T @ ((dst - cd) * w[:, None]))
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cd - R @ cs


@pytest.mark.parametrize("mirror", [False, True])
def test_kabsch_is_the_svd_fit(mirror):
    rng = np.random.default_rng(8)
    src = rng.normal(size=(27, 3)) * 4
    dst = src @ rotation([20, -10, 35]).T + [3.0, -1.0, 60.0] + rng.normal(0, 0.3, src.shape)
    if mirror:                                          # the best orthogonal map is a reflection
        dst = dst * [-1.0, 1.0, 1.0]
    w = rng.uniform(0.2, 1.0, len(src))
    R, t = _svd_kabsch(src, dst, w)
    p = headpose.kabsch(src, dst, w)
    np.testing.assert_allclose(p.R, R, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p.t, t, rtol=0, atol=1e-11)
    assert np.linalg.det(p.R) == pytest.approx(1.0)
    res = dst - (src @ R.T + t)
    assert p.rms_cm == pytest.approx(np.sqrt((w / w.sum()) @ np.sum(res ** 2, axis=1)), rel=1e-12)


def test_gauss_newton_step_is_the_weighted_least_squares_one():
    rng = np.random.default_rng(9)
    J, r, w = rng.normal(size=(108, 6)) * [900, 900, 900, 14, 14, 14], rng.normal(size=108), rng.uniform(0, 1, 108)
    sw = np.sqrt(w)
    ref = np.linalg.lstsq(J * sw[:, None], -r * sw, rcond=None)[0]
    np.testing.assert_allclose(headpose._weighted_step(J, r, w), ref, rtol=1e-9, atol=1e-15)
    J[:, 5] = 0.0                                       # singular: least squares' minimum-norm step
    ref = np.linalg.lstsq(J * sw[:, None], -r * sw, rcond=None)[0]
    np.testing.assert_allclose(headpose._weighted_step(J, r, w), ref, rtol=1e-9, atol=1e-12)


def test_row_norms_are_numpys():
    a = np.random.default_rng(6).normal(size=(546, 3)) * 50
    for cols in (2, 3):
        np.testing.assert_allclose(tri.row_norms(a[:, :cols]), np.linalg.norm(a[:, :cols], axis=1), rtol=1e-15)
