"""Skinned VRM meshes on the desktop: the default VRM's face re-made as a mesh skinned to the
head and neck bones (as VRoid Studio writes faces) stands where the rigid one does, turns with
the head as the rigid one does, and a vertex shared between the neck and the head moves by the
blend of the two bones (linear blend skinning over the bone groups)."""
import numpy as np
import pytest

from ez3d.renderer.avatar.gltf import FLOAT, UINT16, pack_glb, parse
from ez3d.renderer.avatar.loader import load_avatar
from ez3d.renderer.avatar.procedural import build
from ez3d.renderer.avatar.vrm import to_vrm
from ez3d.renderer.avatar.vrm_pose import bone_matrices, vertex_weights
from ez3d.renderer.avatar.vrm_read import world_matrices
from ez3d.renderer.pose import matrix

TURN = matrix([0.0, 0.26, 0.1, 0.96])


def _append(doc, blob: bytearray, arr: np.ndarray, comp: int, kind: str) -> int:
    while len(blob) % 4:
        blob.append(0)
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": arr.nbytes})
    blob += arr.tobytes()
    doc["accessors"].append({"bufferView": len(doc["bufferViews"]) - 1, "componentType": comp,
                             "count": len(arr), "type": kind})
    return len(doc["accessors"]) - 1


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """``(rigid, skinned, shared)``: the default VRM, its face skinned to head (and neck: the
    vertices in ``shared``, half and half), at the scene's root."""
    data = to_vrm(build(), 1)
    d = parse(data)
    doc, blob = d.doc, bytearray(d.buffers[0])
    world = world_matrices(doc)
    names = {n["name"]: i for i, n in enumerate(doc["nodes"])}
    face, head, neck = names["ez3d-default"], names["head"], names["neck"]
    n = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]["count"]
    V = d.accessor(doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"])
    low = V[:, 1] < np.percentile(V[:, 1], 8)                       # the chin and jaw line: shared
    joints = np.zeros((n, 4), np.uint16)
    joints[:, 1] = 1
    weights = np.zeros((n, 4), np.float32)
    weights[:, 0] = np.where(low, 0.5, 1.0)
    weights[:, 1] = np.where(low, 0.5, 0.0)
    ibm = np.stack([np.linalg.inv(world[j]) @ world[face] for j in (head, neck)]).transpose(0, 2, 1)
    prim = doc["meshes"][0]["primitives"][0]
    prim["attributes"]["JOINTS_0"] = _append(doc, blob, joints, UINT16, "VEC4")
    prim["attributes"]["WEIGHTS_0"] = _append(doc, blob, weights, FLOAT, "VEC4")
    doc["skins"] = [{"joints": [head, neck], "inverseBindMatrices": _append(doc, blob, ibm.astype(np.float32).reshape(2, 16), FLOAT, "MAT4")}]
    doc["nodes"][head]["children"].remove(face)
    doc["nodes"][face] = {"name": "face", "mesh": 0, "skin": 0, "translation": [5.0, 0.0, 0.0]}   # ignored: skinned
    doc["scenes"][0]["nodes"].append(face)
    doc["buffers"][0]["byteLength"] = len(blob)
    d_ = tmp_path_factory.mktemp("skin")
    (d_ / "rigid.vrm").write_bytes(data)
    (d_ / "skinned.vrm").write_bytes(pack_glb(doc, bytes(blob)))
    return d_ / "rigid.vrm", d_ / "skinned.vrm", np.flatnonzero(low)


def _moved(av, R):
    parts = av.meta["vrm"]["head"]
    W = vertex_weights(parts, av.n_vertices).astype(np.float64)
    G = np.c_[1.0 - W.sum(1), W]
    M = np.einsum("ng,gij->nij", G, bone_matrices(R, np.zeros(3), parts))
    return np.einsum("nij,nj->ni", M, np.c_[av.vertices, np.ones(av.n_vertices)])[:, :3]


def test_a_skinned_face_stands_and_turns_as_the_rigid_one(files):
    rigid, skinned, shared = (load_avatar(files[0]), load_avatar(files[1]), files[2])
    face = rigid.meta["vrm"]["head"]["ranges"][0][1]
    assert np.allclose(skinned.vertices[:face], rigid.vertices[:face], atol=1e-3)      # placed by the skin
    assert np.allclose(skinned.deltas[:, :face], rigid.deltas[:, :face], atol=1e-4)
    W = vertex_weights(skinned.meta["vrm"]["head"], skinned.n_vertices)
    head_only = np.setdiff1d(np.arange(face), shared)
    assert np.allclose(W[head_only], [0, 1, 0, 0]) and np.allclose(W[shared], [0.5, 0.5, 0, 0])
    a, b = _moved(rigid, TURN), _moved(skinned, TURN)
    assert np.abs(a[head_only] - b[head_only]).max() < 1e-3
    assert np.linalg.norm(a[head_only] - rigid.vertices[head_only], axis=1).max() > 3.0    # it did turn (cm)
    parts = skinned.meta["vrm"]["head"]
    M = bone_matrices(TURN, np.zeros(3), parts)
    V = np.c_[skinned.vertices[shared], np.ones(len(shared))]
    halfway = 0.5 * (V @ M[1].T + V @ M[2].T)[:, :3]
    assert np.abs(b[shared] - halfway).max() < 1e-3


def test_the_desktop_draws_the_skinned_face_turned(files, offscreen):
    from ez3d.renderer.desktop.app import read_pixels
    from ez3d.renderer.desktop.scene import Scene
    ctx, fbo, size = offscreen
    shots = {}
    for name, path in (("rigid", files[0]), ("skinned", files[1])):
        scene = Scene(ctx, load_avatar(path), size, "cpu")
        for turned in (False, True):
            scene.draw({}, TURN if turned else np.eye(3), np.zeros(3))
            ctx.finish()
            shots[name, turned] = read_pixels(fbo, size).astype(int)
    moved = np.abs(shots["skinned", True] - shots["skinned", False]).max(2) > 40
    assert moved.mean() > 0.02
    same = np.abs(shots["skinned", True] - shots["rigid", True]).max(2) > 40
    assert same.mean() < 0.3 * moved.mean()                         # as the rigid face, but for the chin
