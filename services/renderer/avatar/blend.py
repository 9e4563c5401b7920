"""CPU blending (numpy): eq. 2.51 for the frame's weights, only over the shapes in use.

On a software rasteriser (llvmpipe) this plus one upload beats blending in the vertex shader;
on a real GPU the shader path of :mod:`ez3d.renderer.desktop.scene` wins.
"""
from __future__ import annotations

import numpy as np

from .model import Avatar


class Blender:
    """Blends ``avatar`` for per-shape weight vectors; keeps the deltas flat for one matmul."""

    def __init__(self, avatar: Avatar):
        self.avatar = avatar
        S, V = len(avatar.shape_names), avatar.n_vertices
        self._flat = avatar.deltas.reshape(S, V * 3)
        self._base = avatar.vertices.reshape(-1).astype(np.float32)

    def __call__(self, w: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``(V, 3) float32`` blended vertices for shape weights ``w`` ``(S,)``."""
        active = np.flatnonzero(np.abs(w) > 1e-4)
        res = self._base.copy() if out is None else np.copyto(out.reshape(-1), self._base) or out.reshape(-1)
        if active.size:
            res += w[active].astype(np.float32) @ self._flat[active]
        return res.reshape(-1, 3)
