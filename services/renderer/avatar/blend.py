"""CPU blending (numpy): eq. 2.51 for the frame's weights, only over the shapes in use, for
positions and normals together.

On a software rasteriser (llvmpipe) this plus one upload beats blending in the vertex shader:
the shader path makes the rasteriser's few threads loop over every shape for every vertex of
every frame, numpy does one BLAS product on the shapes that are not zero. On a real GPU the
shader path of :mod:`ez3d.renderer.desktop.scene` wins.
"""
from __future__ import annotations

import numpy as np

from .model import Avatar

ACTIVE_EPS = 1e-4           # weights smaller than this are treated as 0
_BLAS_LIMITED = False


def single_thread_blas() -> None:
    """Let BLAS use one thread in this process. The per-frame product is memory-bound, so a
    second thread gains nothing, and on a busy machine its spin-waiting costs dearly (ICT head,
    2 busy cores: p90 8 ms with one thread, 32 ms with two)."""
    global _BLAS_LIMITED
    if _BLAS_LIMITED:
        return
    _BLAS_LIMITED = True
    try:
        from threadpoolctl import threadpool_limits
        threadpool_limits(1, user_api="blas")
    except Exception:          # no threadpoolctl, or no BLAS it knows: the default threads stay
        pass


class Blender:
    """Blends ``avatar`` for per-shape weight vectors ``(S,)``.

    Positions and normals are packed side by side (``(S, V·6)``) so a frame is one matrix
    product over the active shapes; normals follow the glTF rule (see :mod:`.model`).
    """

    def __init__(self, avatar: Avatar, normals: bool = True):
        single_thread_blas()
        self.avatar = avatar
        S, V = len(avatar.shape_names), avatar.n_vertices
        self.V, self.normals = V, normals
        parts = [avatar.deltas.reshape(S, V * 3)]
        base = [avatar.vertices.reshape(-1)]
        if normals:
            parts.append(avatar.normal_deltas.reshape(S, V * 3))
            base.append(avatar.normals.reshape(-1))
        self._flat = np.ascontiguousarray(np.concatenate(parts, axis=1), np.float32)
        self._base = np.concatenate(base).astype(np.float32)
        self._out = np.empty_like(self._base)

    def __call__(self, w: np.ndarray, normalize: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Blended ``(V, 3) float32`` positions and normals (None without normals) for shape
        weights ``w`` ``(S,)``; ``normalize=False`` leaves the normals' length to the shader.
        The arrays are reused by the next call."""
        w = np.asarray(w, np.float32)
        active = np.flatnonzero(np.abs(w) > ACTIVE_EPS)
        out = self._out
        if active.size == 0:
            np.copyto(out, self._base)
        elif active.size == len(w):
            np.matmul(w, self._flat, out=out)
            out += self._base
        else:
            np.matmul(w[active], self._flat[active], out=out)
            out += self._base
        V3 = self.V * 3
        pos = out[:V3].reshape(-1, 3)
        if not self.normals:
            return pos, None
        nrm = out[V3:].reshape(-1, 3)
        if normalize:
            nrm /= np.maximum(np.sqrt(np.einsum("ij,ij->i", nrm, nrm))[:, None], 1e-12)
        return pos, nrm
