"""The one place an OpenGL context is made: headless through EGL (no display needed), or the
context of a window that exists already."""
from __future__ import annotations


def headless_context(require: int = 330):
    """A standalone moderngl context on EGL (Mesa llvmpipe on a machine with no GPU)."""
    import moderngl
    try:
        return moderngl.create_standalone_context(require=require, backend="egl")
    except Exception as e:
        raise RuntimeError(
            f"cannot create a headless OpenGL context through EGL ({e}); install the Debian packages "
            "libegl1 libgl1 libgl1-mesa-dri libegl-mesa0 (scripts/bootstrap.sh does)") from None
