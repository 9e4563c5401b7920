"""The fast tracker's pure parts against synthetic truth: SSD anchors, box/keypoint decoding,
weighted non-max suppression, the ROI rules, the crop and its inverse, the one-euro smoothing,
the Procrustes solver and the face transform, the blendshape input, the ``.task`` reader."""
import math

import cv2
import numpy as np
import pytest

from ez3d.solver.core.fasttrack import blendshapes as B
from ez3d.solver.core.fasttrack import detector as D
from ez3d.solver.core.fasttrack import geometry as G
from ez3d.solver.core.fasttrack import roi as R
from ez3d.solver.core.fasttrack import smoothing as S
from ez3d.solver.core.tracking import turn_of

from ....conftest import needs_model


# -- detector ----------------------------------------------------------------------------------
def test_896_anchors_with_the_right_centres():
    a = D.ssd_anchors()
    assert a.shape == (896, 2)
    # layer 0: a 16×16 grid (stride 8), 2 anchors per cell, row-major (y, then x)
    fine = a[:512].reshape(16, 16, 2, 2)
    assert np.allclose(fine[..., 0, :], fine[..., 1, :])
    assert np.allclose(fine[3, 5, 0], [(5 + 0.5) / 16, (3 + 0.5) / 16])
    # layers 1-3 (stride 16) share an 8×8 grid: 6 anchors per cell
    coarse = a[512:].reshape(8, 8, 6, 2)
    assert np.allclose(coarse, coarse[:, :, :1, :])
    assert np.allclose(coarse[7, 2, 0], [(2 + 0.5) / 8, (7 + 0.5) / 8])
    assert np.allclose(a[0], [1 / 32, 1 / 32]) and np.allclose(a[-1], [15 / 16, 15 / 16])


def test_a_box_and_its_keypoints_encoded_then_decoded():
    anchors = D.ssd_anchors()
    box = np.array([0.30, 0.25, 0.62, 0.60])
    kps = np.array([[0.40, 0.38], [0.53, 0.37], [0.46, 0.46], [0.46, 0.53], [0.33, 0.40], [0.60, 0.41]])
    raw = np.zeros((1, 896, 16), np.float32)
    scores = np.full((1, 896, 1), -50.0, np.float32)
    k = 600
    raw[0, k] = D.encode(box, kps, anchors[k])
    scores[0, k] = 3.0
    boxes, kp, sc = D.decode(raw, scores, anchors, min_score=0.5)
    assert len(boxes) == 1
    assert np.allclose(boxes[0], box, atol=1e-5) and np.allclose(kp[0], kps, atol=1e-5)
    assert sc[0] == pytest.approx(1 / (1 + math.exp(-3.0)))


def test_scores_are_clipped_sigmoids_and_thresholded():
    anchors = D.ssd_anchors()
    raw = np.zeros((1, 896, 16), np.float32)
    scores = np.full((1, 896, 1), -1e4, np.float32)
    scores[0, 10], scores[0, 11], scores[0, 12] = 1e4, 0.0, -0.1
    _, _, sc = D.decode(raw, scores, anchors, min_score=0.5)
    assert sorted(sc) == [0.5, 1.0]          # sigmoid(0) = 0.5 is kept (score ≥ threshold)
    _, _, sc = D.decode(raw, scores, anchors, min_score=0.0)
    assert np.min(sc) == pytest.approx(1 / (1 + math.exp(100.0)))   # clipped at -100, not -1e4


def test_weighted_nms_merges_overlapping_boxes_and_keeps_separate_ones():
    boxes = np.array([[0.10, 0.10, 0.50, 0.50], [0.12, 0.11, 0.52, 0.49], [0.60, 0.60, 0.90, 0.90]])
    kps = np.stack([np.full((6, 2), v) for v in (0.3, 0.32, 0.75)])
    scores = np.array([0.9, 0.6, 0.7])
    out = D.weighted_nms(boxes, kps, scores)
    assert len(out) == 2
    first, second = out
    assert first.score == pytest.approx(0.9) and second.score == pytest.approx(0.7)
    w = np.array([0.9, 0.6])[:, None]
    assert np.allclose(first.box, (boxes[:2] * w).sum(0) / w.sum())
    assert np.allclose(first.keypoints, 0.3 * 0.6 + 0.32 * 0.4)
    assert np.allclose(second.box, boxes[2])
    assert len(D.weighted_nms(boxes, kps, scores, max_out=1)) == 1
    assert D.weighted_nms(np.zeros((0, 4)), np.zeros((0, 6, 2)), np.zeros(0)) == []


def test_iou():
    a = np.array([0.0, 0.0, 1.0, 1.0])
    assert D.iou(a, np.array([[0.5, 0.0, 1.5, 1.0], [2, 2, 3, 3], [0, 0, 1, 1]])) == pytest.approx([1 / 3, 0, 1])


def test_the_letterbox_is_put_in_and_taken_out():
    w, h = 640, 360
    roi = D.letterbox_roi(w, h)
    assert (roi.width, roi.height) == (1.0, 640 / 360)
    m = R.crop_matrix(roi, w, h, 128, 128)
    # the image's corners land on the square input's padded band
    pts = cv2.perspectiveTransform(np.array([[[0, 0], [640, 360]]], np.float32), m)[0]
    assert np.allclose(pts, [[0, 128 * (1 - 360 / 640) / 2], [128, 128 * (1 + 360 / 640) / 2]], atol=1e-3)
    det = D.Detection(np.array([0.25, 0.5 - 0.5 * 360 / 640, 0.75, 0.5 + 0.5 * 360 / 640]),
                      np.full((6, 2), 0.5), 0.9)
    back = D.remove_letterbox(det, w, h)
    assert np.allclose(back.box, [0.25, 0.0, 0.75, 1.0]) and np.allclose(back.keypoints, 0.5)


# -- regions of interest -----------------------------------------------------------------------
@pytest.mark.parametrize("rotation", [0.0, 0.4, -2.5])
def test_crop_and_inverse_mapping_round_trip(rotation):
    w, h = 640, 480
    roi = R.Roi(0.45, 0.55, 0.35, 0.35 * w / h, rotation)
    m = R.crop_matrix(roi, w, h, 256, 256)
    rng = np.random.default_rng(1)
    tensor_px = np.c_[rng.uniform(0, 256, (50, 2)), rng.normal(0, 20, 50)]
    norm = R.project_landmarks(tensor_px, roi, 256)
    image_px = norm[:, :2] * (w, h)
    again = cv2.perspectiveTransform(image_px[None].astype(np.float64), m)[0]
    assert np.abs(again - tensor_px[:, :2]).max() < 1e-3          # the warp and its inverse agree
    assert np.abs(R.unproject_landmarks(norm, roi, 256) - tensor_px).max() < 1e-6
    assert np.allclose(norm[:, 2], tensor_px[:, 2] / 256 * roi.width)   # z scaled by the ROI width


def test_the_crop_samples_where_the_mapping_says():
    w, h = 400, 300
    y, x = np.mgrid[0:h, 0:w]
    cx, cy = 231.3, 142.7
    blob = np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * 4.0 ** 2))
    img = np.repeat((blob * 255).astype(np.uint8)[..., None], 3, axis=2)
    roi = R.Roi(0.55, 0.5, 0.4, 0.4 * w / h, 0.3)
    patch = R.crop(img, R.crop_matrix(roi, w, h, 256, 256), 256, 256).astype(float)[..., 0]
    py, px = np.mgrid[0:256, 0:256]
    c = np.array([(patch * px).sum(), (patch * py).sum(), 0.0]) / patch.sum()
    back = R.project_landmarks(c[None], roi, 256)[0, :2] * (w, h)
    assert np.abs(back - (cx, cy)).max() < 0.1


def test_rois_follow_the_stock_rules():
    w, h = 640, 480
    # from a detection: eyes level → no rotation; box scaled 1.5 about its centre, not squared
    box = np.array([0.4, 0.3, 0.5, 0.45])
    kps = np.array([[0.43, 0.35], [0.47, 0.35]] + [[0.45, 0.4]] * 4)
    r = R.roi_from_detection(box, kps, w, h)
    assert (r.x_center, r.y_center) == pytest.approx((0.45, 0.375))
    assert (r.width, r.height, r.rotation) == pytest.approx((0.15, 0.225, 0.0))
    # from landmarks: rotated by 33 → 263, square on the long side in pixels, 1.5×
    lm = np.zeros((478, 2))
    lm[:, 0] = np.linspace(0.3, 0.5, 478)       # 128 px wide
    lm[:, 1] = np.linspace(0.2, 0.6, 478)       # 192 px high
    lm[33], lm[263] = (0.35, 0.40), (0.45, 0.40 + 0.1 * w / h)    # 45° in pixels
    r = R.roi_from_landmarks(lm, w, h)
    assert r.rotation == pytest.approx(math.pi / 4)           # eye line going down to the right
    assert (r.width * w, r.height * h) == pytest.approx((192 * 1.5, 192 * 1.5))
    assert (r.x_center, r.y_center) == pytest.approx((0.4, 0.4))
    assert R.normalize_radians(3 * math.pi) == pytest.approx(-math.pi)


def test_a_roi_from_a_hint_ignores_missing_points():
    w, h = 640, 480
    lm = np.c_[np.linspace(0.3, 0.5, 478), np.linspace(0.2, 0.6, 478)]
    px = lm * (w, h) - 0.5
    full = R.roi_from_points(px, w, h)
    assert full == pytest.approx(R.roi_from_landmarks(lm, w, h))
    px[100:200] = np.nan
    assert R.roi_from_points(px, w, h).valid()
    assert R.roi_from_points(np.full((478, 2), np.nan), w, h) is None


def test_pixels_are_in_opencv_convention():
    out = R.to_pixels(np.array([[0.5, 0.25, -0.01]]), 640, 480, 0.5)
    assert out.dtype == np.float32 and np.allclose(out, [[319.5, 119.5, -6.4]])


# -- smoothing ---------------------------------------------------------------------------------
def test_one_euro_as_mediapipe():
    f = S.OneEuro()
    x = np.array([10.0, 20.0])
    assert np.array_equal(f.apply(0, 0.1, x), x)                 # first frame (t = 0 too): as is
    assert np.allclose(f.apply(33_000_000, 0.1, x), x)           # constant stays constant
    step = f.apply(66_000_000, 0.1, x + 5)
    assert np.all((step > x) & (step < x + 5))                   # a move is followed, with lag
    assert np.array_equal(f.apply(66_000_000, 0.1, x + 100), x + 100)   # same time: unfiltered
    assert np.allclose(f.apply(99_000_000, 0.1, x + 5), f.x) and f.last_ns == 99_000_000
    f.reset()
    assert np.array_equal(f.apply(200_000_000, 0.1, x - 3), x - 3)


def test_fast_moves_are_followed_closely_slow_jitter_is_damped():
    sm = S.LandmarkSmoother()
    base = np.c_[np.linspace(0.3, 0.5, 478), np.linspace(0.3, 0.6, 478), np.zeros(478)]
    sm.apply(base, 1_000_000, 640, 480)
    jitter = sm.apply(base + [0.0005, 0, 0], 1_033_000, 640, 480)        # 0.3 px
    assert abs(jitter[0, 0] - base[0, 0]) < 0.0005 * 0.5
    sm.reset()
    sm.apply(base, 2_000_000, 640, 480)
    jump = sm.apply(base + [0.05, 0, 0], 2_033_000, 640, 480)            # 32 px in one frame
    assert jump[0, 0] - base[0, 0] > 0.05 * 0.8


# -- geometry ----------------------------------------------------------------------------------
def test_weighted_procrustes_recovers_a_similarity():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(40, 3))
    ang = 0.7
    rot = np.array([[math.cos(ang), 0, math.sin(ang)], [0, 1, 0], [-math.sin(ang), 0, math.cos(ang)]])
    dst = 2.5 * src @ rot.T + [1.0, -2.0, 3.0]
    m = G.weighted_procrustes(src, dst, rng.uniform(0.1, 1.0, 40))
    assert np.allclose(m[:3, :3], 2.5 * rot) and np.allclose(m[:3, 3], [1, -2, 3])


def _screen_landmarks(face: G.CanonicalFace, yaw_deg: float, pitch_deg: float, w: int, h: int):
    """The canonical face turned and placed 50 cm in front of MediaPipe's default camera,
    projected to normalised landmarks (z relative, scaled as x)."""
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    ry = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    pts = face.vertices @ (rx @ ry).T + [0, 0, -50.0]
    f = 1 / math.tan(math.radians(G.VERTICAL_FOV_DEG) / 2)
    x = pts[:, 0] / -pts[:, 2] * f * h / w
    yy = pts[:, 1] / -pts[:, 2] * f
    z = (-pts[:, 2] - 50.0) / 50.0 * f * h / w / 2
    return np.c_[(x + 1) / 2, (1 - yy) / 2, z]


def test_the_face_transform_gives_the_turn_of_a_turned_canonical_face(model_files):
    face = G.parse_metadata(model_files.geometry)
    assert face.vertices.shape == (468, 3) and len(face.basis) == 33
    for yaw, pitch in [(0, 0), (25, 0), (-30, 10), (10, -20)]:
        m = G.face_transform(_screen_landmarks(face, yaw, pitch, 640, 480), 640, 480, face)
        got_yaw, got_pitch, _ = turn_of(m)
        assert got_yaw == pytest.approx(yaw, abs=1.0) and got_pitch == pytest.approx(-pitch, abs=1.0)
        assert m[2, 3] == pytest.approx(-50.0, rel=0.1)          # the face is ~50 cm away
    assert G.face_transform(np.full((478, 3), 0.5), 640, 480, face) is None


# -- blendshapes and the .task ------------------------------------------------------------------
def test_blendshape_input_and_names():
    assert len(B.SUBSET) == 146 and len(set(B.SUBSET)) == 146 and B.SUBSET.max() == 477
    assert len(B.NAMES) == 52 and B.NAMES[0] == "_neutral" and B.NAMES[25] == "jawOpen"
    lm = np.c_[np.linspace(0, 1, 478), np.linspace(1, 0, 478), np.zeros(478)]
    x = B.network_input(lm, 640, 480)
    assert x.shape == (1, 146, 2) and x.dtype == np.float32
    assert np.allclose(x[0, 5], lm[B.SUBSET[5], :2] * (640, 480), atol=1e-4)
    s = B.scores_of(np.linspace(0, 1, 52))
    assert "_neutral" not in s and len(s) == 51 and s["noseSneerRight"] == 1.0
    assert B.scores_of(np.linspace(0, 1, 52), frozenset({"jawOpen"})) == {"jawOpen": pytest.approx(25 / 51)}


@pytest.fixture(scope="module")
def model_files():
    from ez3d.solver.core import tracker_model
    from ez3d.solver.core.fasttrack import runtime

    try:
        path = tracker_model.resolve()
    except tracker_model.ModelError as e:
        pytest.skip(str(e))
    return runtime.read_task(path)


@needs_model
def test_the_task_holds_the_three_networks(model_files):
    from ez3d.solver.core.fasttrack import runtime

    shapes = {n: runtime.open_network(getattr(model_files, n)).input_shape
              for n in ("detector", "landmarks", "blendshapes")}
    assert shapes == {"detector": (1, 128, 128, 3), "landmarks": (1, 256, 256, 3), "blendshapes": (1, 146, 2)}
    with pytest.raises(ValueError):
        runtime.open_network(model_files.detector, "nonsense")
    if not runtime.openvino_available():
        with pytest.raises(ValueError, match="openvino"):
            runtime.open_network(model_files.detector, "openvino")



def test_auto_takes_openvino_only_by_a_clear_margin():
    from ez3d.solver.core.fasttrack import runtime

    assert runtime.choose({"litert": 12.9, "openvino": 10.0}) == "openvino"      # the EPYC's figures
    assert runtime.choose({"litert": 5.0, "openvino": 4.6}) == "litert"         # 8 % is not enough
    assert runtime.choose({"litert": 5.0}) == "litert"
    assert runtime.choose({}) == "litert"


@needs_model
def test_auto_measures_once_per_process_and_openvino_gives_litert_s_mesh(model_files):
    from ez3d.solver.core.fasttrack import runtime

    chosen, cpu = runtime.fastest_backend(model_files.landmarks)
    assert runtime.fastest_backend(model_files.landmarks) == (chosen, cpu)       # cached, not re-timed
    if not runtime.openvino_available():
        assert (chosen, cpu) == ("litert", {})
        pytest.skip("openvino is not installed: auto is LiteRT (the measuring and agreement need it)")
    assert set(cpu) == {"litert", "openvino"} and all(v > 0 for v in cpu.values())
    assert chosen == runtime.choose(cpu)
    x = np.random.default_rng(3).random((1, 256, 256, 3), np.float32)
    lite, ov = (runtime.open_network(model_files.landmarks, b).run(x) for b in ("litert", "openvino"))
    assert len(lite) == len(ov)
    for a, b in zip(lite, ov):       # the mesh in crop pixels, presence flag: ≤ 0.00045 measured here
        assert a.shape == b.shape and float(np.abs(a - b).max()) < 5e-3
# -- int8 networks derived from the shipped ones -----------------------------------------------
# The derived networks' bytes depend on the flatbuffers and schema versions installed (not pinned
# exactly), so no stored digest is compared: the derivation is checked to be deterministic, its
# structure and its agreement with the stock graph (below and in test_fasttrack_tracker.py).


def test_symmetric_per_channel_int8():
    from ez3d.solver.core.fasttrack import quantize as Q

    w = np.random.default_rng(2).normal(0, 0.3, (6, 3, 3, 4)).astype(np.float32)
    w[4] = 0.0
    q, scale = Q.quantize_per_channel(w, 0)
    assert q.dtype == np.int8 and scale.shape == (6,) and scale.dtype == np.float32
    assert scale[4] == 1.0 and not q[4].any()                           # a channel of zeros
    assert all(np.abs(q[c]).max() == 127 for c in (0, 1, 2, 3, 5))     # the range is used fully
    assert np.abs(q * scale[:, None, None, None] - w).max() <= scale.max() / 2 + 1e-7


def _ops(content: bytes) -> list[str]:
    from ai_edge_litert.interpreter import Interpreter

    it = Interpreter(model_content=content)
    return [d["op_name"] for d in it._get_ops_details()]


def _int8_weights(content: bytes) -> int:
    from ai_edge_litert import schema_py_generated as S

    g = S.ModelT.InitFromPackedBuf(bytearray(content), 0).subgraphs[0]
    return sum(t.type == S.TensorType.INT8 for t in g.tensors)


@needs_model
def test_int8_networks_are_derived_deterministically_from_the_shipped_ones(model_files):
    from ez3d.solver.core.fasttrack import runtime

    assert runtime.network(model_files, "blendshapes", "float") is model_files.blendshapes
    assert runtime.network(model_files, "landmarks", "int8-blendshapes") is model_files.landmarks
    for name, convs, kept in (("blendshapes", 19, 2), ("landmarks", 72, 3)):
        a = runtime.network(model_files, name, "int8")
        assert a == runtime.network(model_files, name, "int8"), name          # the same bytes again
        shipped, derived = runtime.open_network(getattr(model_files, name)), runtime.open_network(a)
        assert derived.input_shape == shipped.input_shape
        ops = _ops(a)
        assert "DEQUANTIZE" not in ops and ops.count("CONV_2D") == convs      # float16 folded away
        assert _int8_weights(a) == convs - kept, name                         # the kept ones are float
    with pytest.raises(ValueError, match="precision"):
        runtime.network(model_files, "landmarks", "int4")


@needs_model
def test_folding_float16_weights_changes_no_output(model_files):
    from ez3d.solver.core.fasttrack import quantize as Q
    from ez3d.solver.core.fasttrack import runtime

    x = np.random.default_rng(4).uniform(100, 500, (1, 146, 2)).astype(np.float32)
    shipped = runtime.open_network(model_files.blendshapes).run(x)
    folded = runtime.open_network(Q.derive(model_files.blendshapes, "float")).run(x)
    assert all(np.array_equal(a, b) for a, b in zip(shipped, folded))


@needs_model
def test_the_int8_blendshapes_stay_close_and_nothing_is_fetched(model_files, monkeypatch):
    """The derivation is local: with every socket refused it still works. On landmark sets of the
    videos the int8 network's scores were within 0.0021 (MAE) of the float one's, at most 0.058
    off; here, on a jittered canonical face (measured: MAE 0.0031, at most 0.024), the limits are
    MAE 0.01 and 0.1."""
    import socket

    from ez3d.solver.core.fasttrack import runtime

    def refuse(*a, **k):
        raise OSError("no network in this test")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    q = runtime.open_network(runtime.network(model_files, "blendshapes", "int8-blendshapes"))
    f = runtime.open_network(model_files.blendshapes)
    face = G.parse_metadata(model_files.geometry)
    lm = np.r_[_screen_landmarks(face, 10, -5, 640, 480), np.full((10, 3), 0.5)]
    rng = np.random.default_rng(5)
    err = []
    for _ in range(8):
        x = B.network_input(lm + rng.normal(0, 0.002, lm.shape), 640, 480)
        err.append(np.abs(q.run(x)[0] - f.run(x)[0]).ravel()[1:])
    assert np.mean(err) <= 0.01 and np.max(err) <= 0.1, (np.mean(err), np.max(err))
