"""Shared fixtures for the avatar tests: a small offscreen framebuffer (``offscreen_at``: ../conftest.py)."""
import pytest


@pytest.fixture
def offscreen(offscreen_at):
    """``(ctx, fbo, size)``: a bound 96×96 offscreen framebuffer."""
    size = (96, 96)
    return (*offscreen_at(size), size)
