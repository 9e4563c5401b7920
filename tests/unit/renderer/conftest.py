"""Shared fixtures for the renderer tests: offscreen GL framebuffers (skipped without EGL)."""
import pytest


@pytest.fixture(scope="session")
def offscreen_at():
    """A function ``size -> (ctx, fbo)``: a bound offscreen framebuffer; skips where EGL is missing."""
    from ez3d.shared.gl import headless_context

    def make(size):
        try:
            ctx = headless_context()
        except RuntimeError as e:
            pytest.skip(str(e))
        fbo = ctx.simple_framebuffer(size, samples=0)
        fbo.use()
        return ctx, fbo
    return make
