"""VRM materials on the desktop: base colour factors and textures through their
KHR_texture_transform, MToon's shade, and the expressions' texture-transform and colour binds,
drawn by the real renderer. The shared isBinary samples judge themselves: their validation
window shows green check marks when the rules hold and a red cross when they do not, and their
meters are bars as long as the weights three-vrm would apply."""
import numpy as np
import pytest

from ez3d.renderer.avatar.loader import load_avatar
from ez3d.renderer.avatar.materials import bound, uv_matrix
from ez3d.renderer.avatar.procedural import build
from ez3d.renderer.avatar.vrm import to_vrm

from .test_vrm import SAMPLES, _edit

OVERRIDDEN = next((s for s in SAMPLES if s.name.endswith("Overridden.vrm")), None)
OVERRIDES = next((s for s in SAMPLES if s.name.endswith("Overrides.vrm")), None)
MTOON = next((s for s in SAMPLES if "mtoon" in s.name), None)
SIZE = (320, 320)


def need(sample):
    if sample is None:
        pytest.skip("the shared VRM samples (../shared/reference/vrm/samples) are not here")
    return sample


@pytest.fixture
def big(offscreen_at):
    return offscreen_at(SIZE)


def draw(big, av, weights, expressions=None):
    """The frame for ``weights``; with ``expressions`` the materials get those instead of the
    rules' output (to see what a wrong implementation would show)."""
    from ez3d.renderer.desktop.app import read_pixels
    from ez3d.renderer.desktop.scene import Scene
    ctx, fbo = big
    scene = Scene(ctx, av, SIZE, "cpu")
    scene.draw(weights)
    if expressions is not None:
        ctx.clear(*scene.background, 1.0)
        scene.surfaces.render(scene.vao, expressions)
    ctx.finish()
    return read_pixels(fbo, SIZE).astype(int)


def colours(img):
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return {"green": (g > 120) & (g > r + 50) & (g > b + 50), "red": (r > 150) & (r > g + 60) & (r > b + 60),
            "yellow": (r > 180) & (g > 160) & (b < 90)}


def yellow_rows(img):
    return np.flatnonzero(colours(img)["yellow"].sum(1) > 3)


def meter(img, rows):
    """The length (pixels) of the yellow bar in ``rows``."""
    return int(colours(img)["yellow"][rows].sum(1).max()) if len(rows) else 0


def test_texture_transforms_follow_khr_texture_transform():
    M = uv_matrix([0.5, 0.25], np.pi / 2, [2.0, 3.0])
    assert M @ [1, 0, 1] == pytest.approx([0.5, 0.25 - 2.0, 1])     # scale, then turn, then offset
    assert M @ [0, 1, 1] == pytest.approx([0.5 + 3.0, 0.25, 1])
    mats = [{"factor": [1, 1, 1, 1], "offset": [0, 0], "scale": [1, 1], "mtoon": None}]
    binds = {"a": [{"material": 0, "offset": [1, 0], "scale": [1, 1]}],
             "b": [{"material": 0, "factor": [0, 0, 1, 1]}, {"material": 5, "factor": [0, 0, 0, 0]}]}
    now = bound(mats, binds, {"a": 0.5, "b": 0.25})
    assert now[0]["offset"] == [0.5, 0] and now[0]["factor"] == [0.75, 0.75, 1.0, 1.0]


@pytest.mark.parametrize("weights", [{}, {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0},
                                     {"eyeBlinkLeft": 1.0, "eyeBlinkRight": 1.0},
                                     {"mouthSmileLeft": 0.6, "mouthSmileRight": 0.6, "eyeBlinkLeft": 1.0,
                                      "eyeBlinkRight": 1.0},
                                     {"mouthSmileLeft": 0.3, "mouthSmileRight": 0.3, "eyeBlinkLeft": 1.0,
                                      "eyeBlinkRight": 1.0}], ids=["neutral", "happy", "blink", "both", "blink+some"])
@pytest.mark.parametrize("which", ["Overridden", "Overrides"])
def test_the_isbinary_samples_show_their_check_marks_and_meters(big, which, weights):
    av = load_avatar(need(OVERRIDDEN if which == "Overridden" else OVERRIDES))
    img = draw(big, av, weights)
    c = colours(img)
    assert c["green"].mean() > 0.1 and c["red"].mean() < 0.002           # the window: checks, no cross
    smile, blinks = {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0}, {"eyeBlinkLeft": 1.0, "eyeBlinkRight": 1.0}
    happy_rows, blink_rows = yellow_rows(draw(big, av, smile)), yellow_rows(draw(big, av, blinks))
    assert len(happy_rows) and len(blink_rows) and not set(happy_rows) & set(blink_rows)
    width = meter(draw(big, av, smile), happy_rows)
    h, b = weights.get("mouthSmileLeft", 0.0), weights.get("eyeBlinkLeft", 0.0)
    if which == "Overrides":                                # happy isBinary, blends blink away
        h = 1.0 if h > 0.5 else 0.0
        b = b * (1.0 - h)
    else:                                                   # blink isBinary, suppressed by any happy
        b = 0.0 if h > 0 else (1.0 if b > 0.5 else 0.0)
    assert meter(img, happy_rows) == pytest.approx(h * width, abs=4)
    assert meter(img, blink_rows) == pytest.approx(b * width, abs=4)


def test_the_window_turns_red_when_the_rules_are_broken(big):
    av = load_avatar(need(OVERRIDDEN))
    img = draw(big, av, {}, expressions={"happy": 1.0, "blink": 1.0})   # blink not suppressed by happy
    assert colours(img)["red"].mean() > 0.05


def test_the_mtoon_sample_draws_its_textures(big):
    av = load_avatar(need(MTOON))
    mats = av.meta["surfaces"]["materials"]
    assert [m["texture"]["image"] for m in mats] == [0, 1, 2] and mats[0]["mtoon"]
    img = draw(big, av, {})
    grey = img.max(2)
    assert (grey > 230).mean() > 0.05 and (grey < 40).mean() > 0.02      # white cards, black arrows
    flat = draw(big, _untextured(load_avatar(MTOON)), {})
    assert (np.abs(img - flat).max(2) > 60).mean() > 0.02                # the arrows come from the textures


def _untextured(av):
    s = av.meta["surfaces"]
    s["materials"] = [{**m, "texture": None} for m in s["materials"]]
    return av


def test_base_colour_factor_and_a_colour_bind_tint_the_default(big, tmp_path):
    def tint(doc):
        doc["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"] = [1.0, 0.3, 0.3, 1.0]
        jaw = doc["extensions"]["VRMC_vrm"]["expressions"]["custom"]["jawOpen"]     # perfect sync: no presets
        jaw["materialColorBinds"] = [{"material": 0, "type": "color", "targetValue": [0.3, 0.3, 1.0, 1.0]}]
    data = to_vrm(build(), 1)
    p = tmp_path / "tinted.vrm"
    p.write_bytes(_edit(data, tint))
    plain = tmp_path / "plain.vrm"
    plain.write_bytes(data)
    base, red = draw(big, load_avatar(plain), {}), draw(big, load_avatar(p), {})
    face = np.abs(red - base).max(2) > 30
    assert face.mean() > 0.05
    def redder(img):
        return (img[face][:, 0] - img[face][:, 1]).mean()

    def bluer(img):
        return (img[face][:, 2] - img[face][:, 0]).mean()
    assert redder(red) > redder(base) + 30
    blue = draw(big, load_avatar(p), {"jawOpen": 1.0})
    assert bluer(blue) > bluer(base) + 30                                    # jawOpen binds the colour to blue
    av = load_avatar(p)
    vector = np.zeros(len(av.shape_names), np.float32)
    vector[av.shape_names.index("jawOpen")] = 1.0                            # the sheet's way: a shape vector
    assert np.abs(draw(big, av, vector) - blue).max() <= 2


@pytest.mark.parametrize("blend,shading", [("gpu", "vertex"), ("cpu", "pixel"), ("gpu", "pixel")])
def test_every_shader_variant_draws_the_textured_samples_alike(big, blend, shading):
    from ez3d.renderer.desktop.app import read_pixels
    from ez3d.renderer.desktop.scene import Scene
    ctx, fbo = big
    for sample in (need(OVERRIDES), need(MTOON)):
        av = load_avatar(sample)
        frames = []
        for b, s in (("cpu", "vertex"), (blend, shading)):
            Scene(ctx, av, SIZE, b, shading=s).draw({"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0})
            ctx.finish()
            frames.append(read_pixels(fbo, SIZE).astype(int))
        assert (np.abs(frames[0] - frames[1]).max(2) > 30).mean() < 0.002, sample.name


def test_other_avatars_keep_their_own_meta_materials(big):
    av = build()
    av.meta["materials"] = ["skin", "eyes"]                  # an OBJ pose set's MTL names (objset.py)
    img = draw(big, av, {"jawOpen": 1.0})
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50
