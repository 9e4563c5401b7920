"""VRM avatars (1.0 and 0.x) in the audience page, in real headless Chromium through
@pixiv/three-vrm, against a real `ez3d web --avatar F.vrm` fed over ZeroMQ by a BusSolver: the
default character exported both ways and the shared samples load; weights sent over the bus move
the right expressions and morphs; the head pose turns the head and neck bones; the isBinary
override rules hold as the samples' READMEs say. Screenshots go to artifacts/."""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import urllib.request

import pytest

from ez3d.bench.harness import BusSolver, stop_process as stop
from ez3d.bench.show import CHROMIUM

from ..conftest import ROOT, ez3d_cmd, free_port, port_open, wait_for
from .test_pages import TOKEN, watch

pytestmark = pytest.mark.browser
SAMPLES = ROOT.parent / "shared" / "reference" / "vrm" / "samples"
OVERRIDDEN = "VRMC_vrm_expressions_isBinary_Overridden"     # blink isBinary; happy overrideBlink blend
OVERRIDES = "VRMC_vrm_expressions_isBinary_Overrides"       # happy isBinary + overrideBlink blend
MTOON = "VRMC_materials_mtoon_UV_Animation_Test"

if not os.path.exists(CHROMIUM):
    pytest.skip(f"no {CHROMIUM} here (apt-get install chromium)", allow_module_level=True)
pytest.importorskip("playwright.sync_api")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("vrm")
    avatars = tmp / "data" / "avatars"
    avatars.mkdir(parents=True)
    for v in ("1", "0"):
        subprocess.run(ez3d_cmd("avatar", "export", "--out", str(tmp / f"default-vrm{v}.vrm"), "--vrm-version", v),
                       check=True, capture_output=True, timeout=120)
    shutil.copy(tmp / "default-vrm0.vrm", avatars)
    from ez3d.renderer.avatar.gltf import to_glb
    from ez3d.renderer.avatar.procedural import build
    (avatars / "plain-glb.glb").write_bytes(to_glb(build()))       # a GLB without VRM (the default is a VRM)
    for s in (OVERRIDDEN, OVERRIDES, MTOON):
        if (SAMPLES / s / f"{s}.vrm").is_file():
            shutil.copy(SAMPLES / s / f"{s}.vrm", avatars)
    ports = {k: free_port() for k in ("solver_port", "snapshot_port", "clock_port", "rest_port", "web_port")}
    bus = BusSolver(ports["solver_port"], ports["snapshot_port"], rate=30).start()
    env = {**os.environ, **{f"EZ3D_{k.upper()}": str(v) for k, v in ports.items()},
           "EZ3D_TOKEN": TOKEN, "EZ3D_DATA_DIR": str(tmp / "data")}
    log = open(tmp / "web.log", "w")
    proc = subprocess.Popen(ez3d_cmd("web", "--avatar", str(tmp / "default-vrm1.vrm")), env=env, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_for(lambda: port_open(ports["web_port"]) or proc.poll() is not None, 60, 0.2, "ez3d web")
        assert proc.poll() is None, (tmp / "web.log").read_text()[-800:]
        yield {"url": f"http://127.0.0.1:{ports['web_port']}", "bus": bus}
    finally:
        stop(proc)
        bus.close()


def choose(site, name):
    req = urllib.request.Request(site["url"] + "/api/avatars/current", data=json.dumps({"name": name}).encode(),
                                 method="PUT", headers={"Authorization": f"Bearer {TOKEN}",
                                                        "Content-Type": "application/json"})
    assert urllib.request.urlopen(req, timeout=60).status == 200


def open_vrm(site, browser, name):
    """A fresh audience page showing the VRM avatar ``name`` (chosen first), and its error list."""
    choose(site, name)
    page = browser.new_page(viewport={"width": 640, "height": 480})
    errors = watch(page)
    page.goto(site["url"] + "/", wait_until="load")
    page.wait_for_function("window.ez3dAvatar && ez3dAvatar.kind === 'vrm' && ez3d.frames > 5", timeout=60000)
    return page, errors


def need_sample(name):
    if not (SAMPLES / name / f"{name}.vrm").is_file():
        pytest.skip(f"the VRM sample {name} is not here (it lives in ../shared/reference/vrm/samples)")


@pytest.mark.parametrize("name,version", [("default-vrm1", "1"), ("default-vrm0", "0")])
def test_default_vrm_follows_weights_by_arkit_name_and_turns_head_and_neck(site, browser, artifacts, name, version):
    from ez3d.renderer.avatar.vrm_pose import NECK_SHARE
    bus = site["bus"]
    bus.weights, bus.head = {}, {"q": [0.0, 0.0, 0.0, 1.0], "t": [0.0, 0.0, 50.0]}
    page, errors = open_vrm(site, browser, name)
    info = page.evaluate("({v: ez3dAvatar.version, mode: ez3dAvatar.mode, n: ez3dAvatar.names.length})")
    assert info == {"v": version, "mode": "perfect-sync", "n": 52}
    soft, cpu, materials = page.evaluate("[ez3d.software, ez3dAvatar.cpuMorphs, ez3dAvatar.materials()]")
    if soft:                           # software WebGL: morphs blended in JavaScript, Lambert materials
        assert cpu >= 1 and materials == ["MeshLambertMaterial"], (cpu, materials)
    # perfect sync: the 52 drive the ARKit-named expressions one to one (and so their morphs)
    a = math.radians(20)
    bus.weights = {"jawOpen": 1.0, "eyeBlinkLeft": 0.8}
    bus.head = {"q": [0.0, math.sin(a / 2), 0.0, math.cos(a / 2)], "t": [0.0, 0.0, 50.0]}
    page.wait_for_function("ez3dAvatar.applied().jawOpen > 0.95 && ez3dAvatar.applied().eyeBlinkLeft > 0.75",
                           timeout=10000)
    page.wait_for_function("ez3dAvatar.applied().jawOpen > 0.999", timeout=10000)
    applied, inf = page.evaluate("[ez3dAvatar.applied(), ez3dAvatar.influences()]")
    assert applied["mouthSmileLeft"] == 0 and applied["eyeBlinkRight"] == 0
    assert applied.get("happy", 0) == 0 and applied.get("blink", 0) == 0        # presets stay off
    assert inf["jawOpen"] == pytest.approx(1.0, abs=2e-3) and inf["mouthSmileLeft"] == 0   # the morph itself
    # the head pose: NECK_SHARE of the turn on the neck bone (the desktop's), the rest on the head, the whole turn
    # on the head in the world (about −y in the avatar's frame: the solver's y flipped)
    page.wait_for_timeout(300)
    b = page.evaluate("ez3dAvatar.bones()")

    def angle(q):
        return 2 * math.acos(min(1.0, abs(q[3])))
    assert angle(b["neck"]) == pytest.approx(NECK_SHARE * a, abs=0.01)
    assert angle(b["head"]) == pytest.approx((1 - NECK_SHARE) * a, abs=0.01)
    turn = b["headTurn"]
    assert angle(turn) == pytest.approx(a, abs=0.02)
    assert turn[1] * (1 if turn[3] > 0 else -1) == pytest.approx(-math.sin(a / 2), abs=0.02)
    page.screenshot(path=str(artifacts / f"audience-{name}.png"))
    assert not errors, errors
    bus.weights, bus.head = {}, {"q": [0.0, 0.0, 0.0, 1.0], "t": [0.0, 0.0, 50.0]}
    page.close()


@pytest.mark.parametrize("sample", [MTOON, OVERRIDDEN, OVERRIDES])
def test_the_shared_samples_load(site, browser, artifacts, sample):
    need_sample(sample)
    page, errors = open_vrm(site, browser, sample)
    assert page.evaluate("ez3dAvatar.version") == "1"
    page.screenshot(path=str(artifacts / f"audience-{sample}.png"))
    assert not errors, errors
    page.close()


def drive(page, bus, smile, blink=1.0):
    """Send happy = ``smile`` and blink = ``blink`` (by the one mapping) and wait for them."""
    bus.weights = {"mouthSmileLeft": smile, "mouthSmileRight": smile, "eyeBlinkLeft": blink, "eyeBlinkRight": blink}
    page.wait_for_function(f"Math.abs(ez3dAvatar.expressions().happy - {smile}) < 0.002 && "
                           f"Math.abs(ez3dAvatar.expressions().blink - {blink}) < 0.002", timeout=10000)
    page.wait_for_timeout(100)
    return page.evaluate("ez3dAvatar.applied()")


def test_isbinary_overridden_blink_is_suppressed_by_any_happy(site, browser):
    """Overridden: blink isBinary, happy overrideBlink blend: any happy > 0 suppresses blink."""
    need_sample(OVERRIDDEN)
    page, errors = open_vrm(site, browser, OVERRIDDEN)
    assert page.evaluate("ez3dAvatar.mode") == "presets"
    out = drive(page, site["bus"], 0.0)
    assert out["blink"] == pytest.approx(1, abs=0.01) and out["happy"] == 0
    out = drive(page, site["bus"], 0.7)                 # happy over 0.5
    assert out["blink"] == 0 and out["happy"] == pytest.approx(0.7, abs=0.01)
    out = drive(page, site["bus"], 0.3)                 # and under it: blink, binary, is still suppressed
    assert out["blink"] == 0
    assert not errors, errors
    site["bus"].weights = {}
    page.close()


def test_isbinary_overrides_happy_suppresses_blink_only_over_half(site, browser):
    """Overrides: happy isBinary with overrideBlink blend: its binary value overrides blink."""
    need_sample(OVERRIDES)
    page, errors = open_vrm(site, browser, OVERRIDES)
    out = drive(page, site["bus"], 0.7)                 # happy over 0.5: 1, blink suppressed
    assert out["happy"] == 1 and out["blink"] == 0
    out = drive(page, site["bus"], 0.3)                 # under: happy is 0, blink shows in full
    assert out["happy"] == 0 and out["blink"] == pytest.approx(1, abs=0.01)
    assert not errors, errors
    site["bus"].weights = {}
    page.close()


def test_page_draws_glb_avatars_as_before_after_a_vrm(site, browser):
    choose(site, "plain-glb")
    page = browser.new_page(viewport={"width": 480, "height": 360})
    errors = watch(page)
    page.goto(site["url"] + "/", wait_until="load")
    page.wait_for_function("window.ez3dAvatar && ez3dAvatar.kind === 'glb' && ez3d.avatar.names.length === 52",
                           timeout=30000)
    choose(site, "default-vrm0")                         # switched live: the page loads the VRM
    page.wait_for_function("ez3dAvatar.kind === 'vrm' && ez3dAvatar.version === '0'", timeout=60000)
    assert not errors, errors
    page.close()


def test_the_builtin_default_is_its_vrm_and_a_head_turn_leaves_the_shoulders_still(site, browser, artifacts):
    import cv2
    import numpy as np
    bus = site["bus"]
    rest = {"q": [0.0, 0.0, 0.0, 1.0], "t": [0.0, 0.0, 50.0]}
    bus.weights, bus.head = {}, rest
    page, errors = open_vrm(site, browser, "default")                 # the built-in one: served as its VRM
    info = page.evaluate("({v: ez3dAvatar.version, mode: ez3dAvatar.mode, n: ez3dAvatar.names.length})")
    assert info == {"v": "1", "mode": "perfect-sync", "n": 52}

    def shot(name):
        page.wait_for_timeout(400)
        png = page.screenshot(path=str(artifacts / f"audience-default-{name}.png"))
        return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).astype(int)
    before = shot("rest")
    a = math.radians(30)
    bus.head = {"q": [0.0, math.sin(a / 2), 0.0, math.cos(a / 2)], "t": [0.0, 0.0, 50.0]}
    page.wait_for_function(f"Math.abs(ez3dAvatar.bones().headTurn[1]) > {0.97 * math.sin(a / 2)}", timeout=10000)
    after = shot("turned")
    changed = np.abs(after - before).max(-1) > 30
    rows = changed.mean(1)
    h = len(rows)
    bust = np.abs(before - before[-1:, :1]).max(-1)[int(0.8 * h):] > 30     # the jumper, against the background
    assert bust.mean() > 0.1, "no shoulders in the bottom of the picture"
    assert rows[int(0.8 * h):].max() < 0.01, "the shoulders moved with the head"
    assert rows[int(0.25 * h):int(0.6 * h)].max() > 0.05, "the face did not turn"
    assert not errors, errors
    bus.weights, bus.head = {}, rest
    page.close()


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
