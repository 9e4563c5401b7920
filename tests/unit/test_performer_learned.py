"""The rig's jawOpen and blinks come from real faces: the shipped per-vertex deltas are small,
say where they came from, are used by the rig (and the rig still works without them), move the
face as real faces move, and regenerate from ../shared/data to what ships (skipped without it)."""
import json

import numpy as np
import pytest

from ez3d.capture.performer import learn, topology as T
from ez3d.capture.performer.rig import JAW_PARTING_CM, Rig

from ..conftest import needs_model, shared_data


@pytest.fixture(scope="module")
def neutral():
    rec = json.loads((learn.FILE.parent / "astronaut.json").read_text())
    from ez3d.capture.faces import builtin_photo
    from ez3d.capture.performer.lift import lift

    return lift(builtin_photo(), np.asarray(rec["mesh"]), uv_px=np.asarray(rec["uv_px"])).neutral


def _dense(shape: learn.Learned) -> np.ndarray:
    D = np.zeros((T.N_MESH, 3))
    D[shape.vertices] = shape.delta
    return D


def test_shipped_file_is_small_derived_numbers_with_their_sources():
    rec = json.loads(learn.FILE.read_text())
    assert learn.FILE.stat().st_size < 60_000 and rec["version"] == learn.VERSION
    shapes = learn.shapes()
    assert set(shapes) == {"jawOpen", "eyeBlinkLeft", "eyeBlinkRight"}
    for name, s in shapes.items():
        assert 30 <= len(s.vertices) <= 400 and s.delta.shape == (len(s.vertices), 3), name
        assert len(rec["frames_used"][name]) >= 5, name
        assert {f["source"] for f in rec["frames_used"][name]} <= set(rec["sources"])
    for src in rec["sources"].values():
        assert src["licence"] and src["licence_file"]
    # left and right blinks are each other's mirror image
    L, R = _dense(shapes["eyeBlinkLeft"]), _dense(shapes["eyeBlinkRight"])
    assert np.allclose(L[263] * [-1, 1, 1], R[33], atol=1e-3) and np.allclose(L[386] * [-1, 1, 1], R[159], atol=1e-3)


def test_rig_opens_the_jaw_and_closes_the_eyes_as_real_faces_do(neutral):
    rig = Rig(neutral, T.triangles())
    P0 = rig.neutral
    J = rig.deform({"jawOpen": 1.0})
    parting = (J[14, 1] - J[13, 1]) - (P0[14, 1] - P0[13, 1])
    assert parting == pytest.approx(JAW_PARTING_CM, rel=0.15)
    lower_lip, chin, corner = J[14, 1] - P0[14, 1], J[152, 1] - P0[152, 1], J[61, 1] - P0[61, 1]
    assert 0.4 < chin / lower_lip < 0.85          # the chin's contour drops less than the lip
    assert 0.25 < corner / lower_lip < 0.7        # the corners go down with the jaw
    assert J[13, 1] - P0[13, 1] < 0.5             # the upper lip hangs from the skull
    # the jaw bone fitted to the field carries the teeth: turned down, between the lips' drop and none
    deg, glide = rig.jaw_fit
    assert 5 < deg < 35 and glide[1] > 0
    # a blink: the lids meet (no slit), the outer corner drops a little, the cheek under the eye rises
    B = rig.deform({"eyeBlinkLeft": 1.0})
    e = T.EYES["left"]
    assert np.mean(B[list(e["lower"][2:-2]), 1] - B[list(e["upper"][2:-2]), 1]) <= 0.0
    assert 0.05 < B[263, 1] - P0[263, 1] < 0.5
    below = [v for v in rig.learned["eyeBlinkLeft"].vertices if P0[v, 1] > P0[374, 1] + 0.4]
    assert below and np.median(B[below, 1] - P0[below, 1]) < 0
    assert np.allclose(B[: T.N_SURFACE][P0[: T.N_SURFACE, 0] < -0.5], P0[: T.N_SURFACE][P0[: T.N_SURFACE, 0] < -0.5])


def test_rig_without_learned_shapes_keeps_its_anatomical_ones(neutral):
    rig = Rig(neutral, T.triangles(), learned={})
    assert not rig.jaw_learned and rig.face_jaw_weight is rig.jaw_weight and rig.jaw_fit[0] > 0
    J = rig.deform({"jawOpen": 1.0})
    assert np.linalg.norm(J[13] - J[14]) > 3.0


def test_mouth_inside_follows_the_learned_jaw():
    """Rendered points: the cavity's rim is on the inner lips and the lower teeth drop with the
    jaw, staying behind the lower lip (no tooth in front of the face)."""
    from ez3d.capture.performer.head import Head, Pose
    from ez3d.capture.performer.face import load_record
    from ez3d.capture.faces import builtin_photo
    from ez3d.capture.performer.lift import lift

    photo = builtin_photo()
    rec = load_record("astronaut", photo, None)
    head = Head(lift(photo, np.asarray(rec["mesh"]), uv_px=np.asarray(rec["uv_px"])))
    pose = Pose(np.eye(3), np.zeros(3))
    X0, _ = head.pose_points({}, pose)
    X, face = head.pose_points({"jawOpen": 1.0}, pose)
    m0 = head.mouth_first
    rim = np.nonzero(head.mouth_rim)[0]
    assert np.allclose(X[m0 + rim], X0[m0 + rim] + (face - head.rig.neutral)[head.mouth_src[rim]], atol=1e-9)
    lower_teeth = m0 + np.nonzero((head.mouth_jaw == 1.0) & (head.mouth_src < 0))[0]
    drop = X[lower_teeth, 1] - X0[lower_teeth, 1]
    assert drop.min() > 1.0
    assert X[lower_teeth, 2].min() > face[14, 2]          # behind the lower lip's middle


@needs_model
def test_learning_from_the_real_faces_gives_the_shipped_shapes():
    from ez3d.solver.tracking import FaceTracker

    data = shared_data("videos")
    seqs = learn.read_sources(data.parent, lambda: FaceTracker(name="real"))
    rec = learn.learn(seqs)
    shipped = learn.shapes()
    for name, s in rec["shapes"].items():
        got = learn.Learned(np.asarray(s["vertices"]), np.asarray(s["delta"]), s["measure_max"])
        assert np.abs(_dense(got) - _dense(shipped[name])).max() < 0.01, name
        assert got.measure_max == pytest.approx(shipped[name].measure_max, abs=0.01)
