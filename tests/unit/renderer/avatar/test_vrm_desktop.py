"""The desktop renderer with VRM avatars: contact sheets of named poses (`--sheet-poses`)."""
import cv2
import numpy as np
import pytest

from ez3d.renderer.avatar.procedural import build
from ez3d.renderer.avatar.vrm import to_vrm
from ez3d.renderer.desktop.app import FACE_POSES, parse_poses


def test_poses_parse():
    assert parse_poses("neutral, jawOpen, smile=mouthSmileLeft+mouthSmileRight*0.5") == [
        ("neutral", {}), ("jawOpen", {"jawOpen": 1.0}), ("smile", {"mouthSmileLeft": 1.0, "mouthSmileRight": 0.5})]
    face = parse_poses("face")
    assert parse_poses(FACE_POSES) == face
    assert [label for label, _ in face] == ["neutral", "jawOpen", "smile", "blink", "brows up", "pucker"]
    assert face[4][1] == {"browInnerUp": 1.0, "browOuterUpLeft": 1.0, "browOuterUpRight": 1.0}
    with pytest.raises(ValueError):
        parse_poses(" , ")


@pytest.fixture(scope="module")
def default_vrm(tmp_path_factory):
    p = tmp_path_factory.mktemp("vrm") / "default.vrm"
    p.write_bytes(to_vrm(build(), 1))
    return p


def test_ez3d_desktop_sheet_of_the_face_poses(default_vrm, tmp_path, capsys):
    from ez3d.cli import main
    from ez3d.shared.gl import headless_context
    try:
        headless_context()
    except RuntimeError as e:
        pytest.skip(str(e))
    out = tmp_path / "sheet.png"
    assert main(["desktop", "--sheet", str(out), "--sheet-poses", "face", "--avatar", str(default_vrm)]) == 0
    assert '"unknown": []' in capsys.readouterr().out
    img = cv2.imread(str(out))
    assert img.shape == (480, 720, 3)                               # 2 rows × 3 tiles of 240×240
    tiles = [img[r * 240:(r + 1) * 240 - 30, c * 240:(c + 1) * 240].astype(int) for r in range(2) for c in range(3)]
    for k, t in enumerate(tiles[1:], 1):                            # every pose differs from the neutral
        assert np.abs(t - tiles[0]).max() > 40, k


def test_the_default_vrm_hangs_its_face_on_the_head_bone_and_skinned_samples_do_not(default_vrm):
    from ez3d.renderer.avatar.loader import load_avatar
    from ez3d.renderer.avatar.vrm import SKELETON
    av = load_avatar(default_vrm)
    head = av.meta["vrm"]["head"]
    face = build().meta["bone_ranges"]["chest"][0][0]              # the bust (from here on) is on the chest
    assert head["ranges"] == [[0, face, 2]] and 0 < face < av.n_vertices
    pos = {b: p for b, _, p in SKELETON}
    assert head["head"] == pytest.approx([100 * v for v in pos["head"]])
    assert head["neck"] == pytest.approx([100 * v for v in pos["neck"]])
    from .test_vrm import SAMPLES
    for s in SAMPLES:
        h = load_avatar(s).meta["vrm"].get("head")
        if "mtoon" in s.name:
            assert h is None                                       # skinned: the whole model turns
        else:
            assert h is not None and all(g == 2 for _, _, g in h["ranges"])   # its meshes are children of Head


def test_bone_matrices_split_the_turn_between_neck_and_head():
    from ez3d.renderer.avatar.vrm_pose import NECK_SHARE, bone_matrices, fraction
    from ez3d.renderer.pose import matrix
    R = matrix([0.1, 0.3, -0.2, 0.9])
    t = np.array([1.0, 2.0, 3.0])
    parts = {"neck": [0.0, 142.0, 0.0], "head": [0.0, 150.0, 0.0]}
    body, neck, head, left_eye, right_eye = bone_matrices(R, t, parts)
    assert np.allclose(left_eye, head) and np.allclose(right_eye, head)   # no lookAt: the eyes turn with the head
    assert np.allclose(body[:3, :3], np.eye(3)) and np.allclose(body[:3, 3], t)
    assert np.allclose(neck[:3, :3], fraction(R, NECK_SHARE))
    assert np.allclose(neck @ [0, 142, 0, 1], [1, 144, 3, 1])      # the neck turns about itself
    assert np.allclose(head[:3, :3], R)                            # the head turns by all of it
    h = neck @ [0, 150, 0, 1]
    assert np.allclose(head @ [0, 150, 0, 1], h)                   # about the turned head bone
    assert np.allclose(fraction(R, 0.5) @ fraction(R, 0.5), R)
    turn = matrix([0.0, 1.0, 0.0, 0.0])                            # 180°
    assert np.allclose(fraction(turn, 0.5) @ fraction(turn, 0.5), turn)
    no_neck = bone_matrices(R, t, {"neck": None, "head": [0.0, 150.0, 0.0]})
    assert np.allclose(no_neck[2] @ [0, 150, 0, 1], [1, 152, 3, 1]) and np.allclose(no_neck[2][:3, :3], R)


def test_the_head_pose_turns_the_head_bone_on_the_desktop(default_vrm, offscreen):
    from ez3d.renderer.avatar.loader import load_avatar
    from ez3d.renderer.desktop.app import read_pixels
    from ez3d.renderer.desktop.scene import Scene
    from ez3d.renderer.pose import matrix
    ctx, fbo, size = offscreen
    scene = Scene(ctx, load_avatar(default_vrm), size, "cpu")
    frames = []
    for q in ([0, 0, 0, 1], [0, 0.26, 0, 0.966]):                 # rest, then turned 30° to its left
        scene.draw({}, matrix(q), np.zeros(3))
        ctx.finish()
        frames.append(read_pixels(fbo, size).astype(int))
    assert np.abs(frames[0] - frames[1]).max() > 40


def test_a_head_turn_turns_the_nose_and_leaves_the_shoulders_still(default_vrm):
    from ez3d.renderer.avatar.loader import load_avatar
    from ez3d.renderer.avatar.procedural import build_character
    from ez3d.renderer.avatar.vrm_pose import bone_matrices, vertex_groups
    from ez3d.renderer.pose import matrix
    ch = build_character()
    av = load_avatar(default_vrm)
    parts = av.meta["vrm"]["head"]
    g = vertex_groups(parts, av.n_vertices).astype(int)
    V = np.c_[av.vertices, np.ones(av.n_vertices)]
    skin, bust = ch.parts["skin"], ch.parts["bust"]                  # the writer keeps the vertex order
    nose = skin[np.argmax(ch.avatar.vertices[skin, 2])]
    shoulders = bust[np.abs(ch.avatar.vertices[bust, 0]) > 8]
    assert len(shoulders) > 50 and np.all(g[bust] == 0) and g[nose] == 2
    for q in ([0, 0.26, 0, 0.966], [0.26, 0, 0, 0.966], [0, 0, 0.26, 0.966]):     # 30° of yaw, pitch, roll
        M = bone_matrices(matrix(q), np.zeros(3), parts)
        moved = np.einsum("nij,nj->ni", M[g], V)[:, :3]
        assert np.abs(moved[bust] - av.vertices[bust]).max() < 1e-4           # the bust stays
        assert np.linalg.norm(moved[nose] - av.vertices[nose]) > 3.0           # the nose turns (cm)
        hair = ch.parts["hair"]                                                 # with the head, rigidly
        d0 = np.linalg.norm(av.vertices[hair] - av.vertices[nose], axis=1)
        assert np.allclose(np.linalg.norm(moved[hair] - moved[nose], axis=1), d0, atol=1e-3)


def test_the_default_avatar_is_its_vrm_cached_once_per_code_version(tmp_path):
    import time

    from ez3d.renderer.avatar.loader import code_hash, default_vrm, load_avatar
    t0 = time.perf_counter()
    av = load_avatar(None, cache_dir=tmp_path)
    built = time.perf_counter() - t0
    (p,) = tmp_path.glob("default-*.vrm")
    assert p.name == f"default-{code_hash()}.vrm" and p.read_bytes() == to_vrm(build(), 1)
    assert av.name == "ez3d-default" and av.meta["vrm"]["version"] == "1.0" and av.meta["vrm"]["head"]
    stamp = p.stat().st_mtime_ns
    t0 = time.perf_counter()
    again = load_avatar("default", cache_dir=tmp_path)
    cached = time.perf_counter() - t0
    assert p.stat().st_mtime_ns == stamp and default_vrm(tmp_path) == p
    assert np.array_equal(again.vertices, av.vertices) and again.shape_names == av.shape_names
    assert built < 6.0 and cached < 2.0, (built, cached)         # ~1 s and ~0.1 s on an idle 2-core machine
    mem = load_avatar(None)                                       # no cache dir: built in memory
    h, h0 = mem.meta["vrm"]["head"], av.meta["vrm"]["head"]
    assert np.array_equal(mem.vertices, av.vertices) and h["ranges"] == h0["ranges"] and h["head"] == h0["head"]
    assert np.array_equal(h["weights"], h0["weights"])
