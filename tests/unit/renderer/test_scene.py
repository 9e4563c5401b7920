"""The desktop scene on a real headless GL context (EGL; llvmpipe here): both blend paths draw
the same picture, the picture follows the weights, and the auto choice reads the renderer."""
import numpy as np
import pytest

from ez3d.renderer.avatar.procedural import build
from ez3d.renderer.desktop.app import read_pixels
from ez3d.renderer.desktop.scene import Scene, choose_blend, is_software

SIZE = (256, 256)


@pytest.fixture(scope="module")
def gl(offscreen_at):
    return offscreen_at(SIZE)


def render(gl, av, mode, weights):
    ctx, fbo = gl
    fbo.use()
    scene = Scene(ctx, av, SIZE, mode)
    scene.draw(weights)
    ctx.finish()
    return read_pixels(fbo, SIZE).astype(int), scene


def test_cpu_and_gpu_paths_draw_the_same_face_and_it_follows_the_weights(gl):
    av = build()
    w = {"jawOpen": 1.0, "eyeBlinkLeft": 1.0, "mouthSmileRight": 0.5}
    cpu, s1 = render(gl, av, "cpu", w)
    gpu, s2 = render(gl, av, "gpu", w)
    assert (s1.mode, s2.mode) == ("cpu", "gpu")
    assert np.abs(cpu - gpu).max(axis=2).mean() < 1.0 and np.mean(np.abs(cpu - gpu).max(axis=2) > 40) < 0.005
    neutral, _ = render(gl, av, "cpu", {})
    changed = np.abs(neutral - cpu).max(axis=2) > 40
    assert changed.mean() > 0.005                               # the mouth and an eye moved
    ys, xs = np.nonzero(changed)
    assert ys.mean() > SIZE[1] * 0.45                           # mostly the lower face (the mouth)
    assert neutral.max() - neutral.min() > 100                  # a picture, not a blank frame


def test_auto_blend_reads_the_renderer_string(gl):
    ctx, _ = gl
    assert is_software("llvmpipe (LLVM 15.0.6, 256 bits)") and is_software("Google SwiftShader")
    assert not is_software("NVIDIA GeForce RTX 4090/PCIe/SSE2")
    assert choose_blend(ctx, "auto") == ("cpu" if is_software(ctx.info["GL_RENDERER"]) else "gpu")
    assert choose_blend(ctx, "gpu") == "gpu"
    with pytest.raises(ValueError):
        choose_blend(ctx, "fast")
