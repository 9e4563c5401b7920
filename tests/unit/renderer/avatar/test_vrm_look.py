"""VRM lookAt on the desktop: the eyeLook* weights turn the gaze (the browser's numbers), which
moves the look expressions (``type: expression``) or the eye bones (``type: bone``) through the
file's range maps, under the overrideLookAt rule; the default VRM's perfect-sync eyes move with
the same weights over the bus."""
import time

import numpy as np
import pytest

from ez3d.renderer.avatar.loader import load_avatar
from ez3d.renderer.avatar.model import WeightMap
from ez3d.renderer.avatar.procedural import build
from ez3d.renderer.avatar.vrm import to_vrm
from ez3d.renderer.avatar.vrm_look import LOOK_DEG, eye_rotations, gaze, look_spec
from ez3d.renderer.avatar.vrm_pose import bone_matrices, vertex_groups
from ez3d.renderer.web import contract

from .test_vrm import SAMPLES, _edit

LEFT = {"eyeLookOutLeft": 1.0, "eyeLookInRight": 1.0}           # the character looks to its left
MTOON = next((s for s in SAMPLES if "mtoon" in s.name), None)


@pytest.fixture(scope="module")
def default_bytes():
    return {v: to_vrm(build(), v) for v in (1, 0)}


def presets_only(data: bytes, look: dict | None = None, rules: dict | None = None) -> bytes:
    """The default VRM 1.0 without perfect sync (only the presets bind its morphs), its lookAt
    replaced by ``look`` and ``rules`` added to the presets."""
    def change(doc):
        doc["meshes"][0]["extras"]["targetNames"] = [f"Fcl_{k}" for k in range(52)]
        ext = doc["extensions"]["VRMC_vrm"]
        del ext["expressions"]["custom"]
        if look is not None:
            ext["lookAt"] = look
        for name, r in (rules or {}).items():
            ext["expressions"]["preset"][name].update(r)
    return _edit(data, change)


def test_the_gaze_and_the_contract_share_one_number():
    assert contract.vrm_values()["look"] == LOOK_DEG
    assert gaze({"lookLeft": 1.0}) == (LOOK_DEG["yaw"], 0.0)
    assert gaze({"lookRight": 0.5, "lookUp": 1.0}) == (-0.5 * LOOK_DEG["yaw"], -LOOK_DEG["pitch"])


def test_the_range_maps_are_read_with_three_vrms_defaults(default_bytes):
    from ez3d.renderer.avatar.gltf import parse
    one = parse(default_bytes[1]).doc["extensions"]["VRMC_vrm"]
    assert look_spec(one, 1) == {"type": "expression", "maps": dict.fromkeys(
        ("horizontalInner", "horizontalOuter", "verticalDown", "verticalUp"), [90.0, 1.0])}
    zero = parse(default_bytes[0]).doc["extensions"]["VRM"]
    assert look_spec(zero, 0)["type"] == "expression" and look_spec(zero, 0)["maps"]["verticalUp"] == [90.0, 1.0]
    assert look_spec({"lookAt": {"type": "bone"}}, 1)["maps"]["horizontalOuter"] == [90.0, 10.0]
    assert look_spec({"firstPerson": {"lookAtTypeName": "Bone", "lookAtVerticalDown": {"xRange": 0, "yRange": 12}}},
                     0)["maps"]["verticalDown"] == [0.01, 12.0]
    assert look_spec({}, 1) is None and look_spec({}, 0) is None


def test_a_left_gaze_turns_the_left_eye_by_its_outer_map_and_the_right_by_its_inner():
    spec = {"type": "bone", "maps": {"horizontalInner": [30.0, 20.0], "horizontalOuter": [30.0, 40.0],
                                     "verticalDown": [25.0, 10.0], "verticalUp": [25.0, 5.0]}}
    left, right = eye_rotations(30.0, 0.0, spec)
    fwd = np.array([0.0, 0.0, 1.0])
    assert np.degrees(np.arctan2(*(left @ fwd)[[0, 2]])) == pytest.approx(40.0)    # towards +x: its left
    assert np.degrees(np.arctan2(*(right @ fwd)[[0, 2]])) == pytest.approx(20.0)
    left, right = eye_rotations(-60.0, 25.0, spec)                                 # right and down, clamped
    assert np.degrees(np.arctan2(*(left @ fwd)[[0, 2]])) == pytest.approx(-20.0)
    assert np.degrees(np.arctan2(*(right @ fwd)[[0, 2]])) == pytest.approx(-40.0)
    assert (left @ fwd)[1] == pytest.approx(-np.sin(np.radians(10.0)))            # 10° down
    assert (eye_rotations(0.0, -25.0, spec)[0] @ fwd)[1] == pytest.approx(np.sin(np.radians(5.0)))


def test_an_expression_lookat_drives_the_look_expressions_by_the_range_map(default_bytes, tmp_path):
    p = tmp_path / "presets.vrm"
    p.write_bytes(presets_only(default_bytes[1]))
    av = load_avatar(p)
    assert av.meta["vrm"]["lookAt"]["type"] == "expression"
    wm = WeightMap(av)
    at = av.shape_names.index
    w = wm(LEFT)
    assert w[at("lookLeft")] == pytest.approx(LOOK_DEG["yaw"] / 90.0) and w[at("lookRight")] == 0.0
    w = wm({"eyeLookDownLeft": 1.0, "eyeLookDownRight": 1.0})
    assert w[at("lookDown")] == pytest.approx(LOOK_DEG["pitch"] / 90.0) and w[at("lookUp")] == 0.0
    assert wm.eyes is None
    look = {"type": "expression", "rangeMapHorizontalOuter": {"inputMaxValue": 15, "outputScale": 0.8}}
    p.write_bytes(presets_only(default_bytes[1], look, {"blink": {"overrideLookAt": "block"}}))
    av = load_avatar(p)
    wm = WeightMap(av)
    assert wm({"eyeLookOutLeft": 0.25, "eyeLookInRight": 0.25})[at("lookLeft")] == pytest.approx(0.4)
    assert wm(LEFT)[at("lookLeft")] == pytest.approx(0.8)                          # saturated
    assert wm({**LEFT, "eyeBlinkLeft": 1.0, "eyeBlinkRight": 1.0})[at("lookLeft")] == 0.0   # blink blocks it


def _bone_sample(tmp_path, look, rules=None):
    """The shared MToon sample with its quads ScrollX and ScrollRot hung on the eye bones, a lookAt
    ``look`` and, for the override test, a ``blink`` preset with ``rules``."""
    if MTOON is None:
        pytest.skip("the shared VRM samples (../shared/reference/vrm/samples) are not here")

    def change(doc):
        nodes = doc["nodes"]
        hb = doc["extensions"]["VRMC_vrm"]["humanoid"]["humanBones"]
        names = {n.get("name"): i for i, n in enumerate(nodes)}
        for quad, eye in (("ScrollX", "leftEye"), ("ScrollRot", "rightEye")):
            q = names[quad]
            for n in nodes:
                if q in n.get("children", []):
                    n["children"].remove(q)
            nodes[hb[eye]["node"]].setdefault("children", []).append(q)
        doc["extensions"]["VRMC_vrm"]["lookAt"] = look
        if rules:
            doc["extensions"]["VRMC_vrm"]["expressions"] = {"preset": {"blink": rules}}
    p = tmp_path / "eyes.vrm"
    p.write_bytes(_edit(MTOON.read_bytes(), change))
    return load_avatar(p)


BONE = {"type": "bone", "rangeMapHorizontalOuter": {"inputMaxValue": 30, "outputScale": 40},
        "rangeMapHorizontalInner": {"inputMaxValue": 30, "outputScale": 20}}


def test_a_bone_lookat_turns_what_hangs_on_the_eye_bones(tmp_path):
    av = _bone_sample(tmp_path, BONE)
    parts = av.meta["vrm"]["head"]
    g = vertex_groups(parts, av.n_vertices).astype(int)
    assert set(np.unique(g)) == {0, 3, 4}                      # ScrollY stays; the others on the eyes
    wm = WeightMap(av)
    wm(LEFT)
    M = bone_matrices(np.eye(3), np.zeros(3), parts, eyes=wm.eyes)
    V = np.c_[av.vertices, np.ones(av.n_vertices)]
    moved = np.einsum("nij,nj->ni", M[g], V)[:, :3]
    for k, eye, deg in ((3, "leftEye", 40.0), (4, "rightEye", 20.0)):
        c = np.array(parts[eye])
        a, b = av.vertices[g == k] - c, moved[g == k] - c
        turn = np.degrees(np.arctan2(a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2], a[:, 0] * b[:, 0] + a[:, 2] * b[:, 2]))
        assert np.allclose(turn, deg, atol=0.01) and np.allclose(a[:, 1], b[:, 1], atol=1e-4), eye
    assert np.allclose(moved[g == 0], av.vertices[g == 0], atol=1e-4)
    wm({})
    assert np.allclose(wm.eyes[0], np.eye(3))


def test_override_lookat_also_holds_a_bone_gaze(tmp_path):
    av = _bone_sample(tmp_path, BONE, {"overrideLookAt": "blend"})
    wm = WeightMap(av)
    wm({**LEFT, "eyeBlinkLeft": 0.5, "eyeBlinkRight": 0.5})         # blink 0.5: half the gaze
    fwd = np.array([0.0, 0.0, 1.0])
    assert np.degrees(np.arctan2(*(wm.eyes[0] @ fwd)[[0, 2]])) == pytest.approx(20.0)


def _draw(ctx, fbo, size, av, weights):
    from ez3d.renderer.desktop.app import read_pixels
    from ez3d.renderer.desktop.scene import Scene
    scene = Scene(ctx, av, size, "cpu")
    scene.draw(weights)
    ctx.finish()
    return read_pixels(fbo, size).astype(int)


def test_the_desktop_draws_the_eye_bones_turned(tmp_path, offscreen):
    ctx, fbo, size = offscreen
    av = _bone_sample(tmp_path, BONE)
    ahead, left = _draw(ctx, fbo, size, av, {}), _draw(ctx, fbo, size, av, LEFT)
    assert (np.abs(left - ahead).max(2) > 40).mean() > 0.01


def test_over_the_bus_the_eye_weights_move_the_default_vrms_eyes_and_a_presets_models_look(
        ports, default_bytes, tmp_path, offscreen):
    from ez3d.bench.harness import BusSolver
    from ez3d.renderer.desktop.app import LiveState, read_pixels
    from ez3d.renderer.desktop.scene import Scene
    ctx, fbo, size = offscreen
    files = {"default": tmp_path / "default.vrm", "presets": tmp_path / "presets.vrm"}
    files["default"].write_bytes(default_bytes[1])
    files["presets"].write_bytes(presets_only(default_bytes[1]))
    bus = BusSolver(ports["solver_port"], ports["snapshot_port"], rate=60)
    bus.start()
    live = LiveState(f"tcp://127.0.0.1:{ports['solver_port']}", f"tcp://127.0.0.1:{ports['snapshot_port']}")
    try:
        for kind, path in files.items():
            scene = Scene(ctx, load_avatar(path), size, "cpu")
            shots = []
            for weights in ({}, LEFT):
                bus.weights = weights
                end = time.monotonic() + 1.0
                while time.monotonic() < end:
                    live.poll(20)
                    w, R, t = live.step()
                    scene.draw(w, R, t)
                ctx.finish()
                shots.append(read_pixels(fbo, size).astype(int))
            moved = np.abs(shots[1] - shots[0]).max(2) > 40
            assert moved.mean() > 0.002, kind                                 # the irises moved
            rows = np.nonzero(moved)[0]
            assert rows.mean() < size[1] * 0.6, kind                          # in the face's upper part
            if kind == "presets":
                v = scene.weights(w)
                assert v[scene.avatar.shape_names.index("lookLeft")] == pytest.approx(LOOK_DEG["yaw"] / 90, abs=0.02)
    finally:
        live.close()
        bus.close()
