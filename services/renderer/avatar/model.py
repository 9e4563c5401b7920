"""The one avatar model in memory, whatever file it came from: a neutral mesh, per-shape
vertex deltas and the shapes' names (ARKit where the rig uses them).

Coordinates: glTF's, in cm: +y up, +z out of the face (towards the viewer), +x to the avatar's
own left. Blending is eq. 2.51: J = M₁ + Σ wᵢ (Mᵢ − M₁), matched by name (see :func:`bind`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ez3d.shared.names import canonical


@dataclass
class Avatar:
    name: str
    vertices: np.ndarray                      # (V, 3) float32, neutral
    faces: np.ndarray                         # (F, 3) uint32, counter-clockwise seen from outside
    shape_names: list[str]                    # the rig's own names
    deltas: np.ndarray                        # (S, V, 3) float32
    colors: np.ndarray | None = None          # (V, 3) float32 0..1
    uvs: np.ndarray | None = None             # (V, 2) float32
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        V = len(self.vertices)
        if self.deltas.shape != (len(self.shape_names), V, 3):
            raise ValueError(f"{self.name}: deltas {self.deltas.shape} do not match "
                             f"{len(self.shape_names)} shapes × {V} vertices")
        if self.faces.size and (self.faces.max() >= V or self.faces.min() < 0):
            raise ValueError(f"{self.name}: a face refers to a vertex that does not exist")

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    def binding(self) -> dict[str, list[int]]:
        """``{ARKit name: [shape indices]}``: which of this rig's shapes each ARKit weight drives
        (a rig that splits a shape into halves has two)."""
        out: dict[str, list[int]] = {}
        for i, n in enumerate(self.shape_names):
            c = canonical(n)
            if c is not None:
                out.setdefault(c, []).append(i)
        return out


def weight_vector(avatar: Avatar, weights: dict[str, float], binding: dict[str, list[int]] | None = None) -> np.ndarray:
    """Per-shape weights ``(S,) float32`` of ``avatar`` from ARKit-named ``weights``. A rig's own
    shape names (not ARKit) are matched exactly; unknown names are skipped."""
    binding = avatar.binding() if binding is None else binding
    w = np.zeros(len(avatar.shape_names), np.float32)
    own = {n: i for i, n in enumerate(avatar.shape_names)}
    for name, value in weights.items():
        for i in binding.get(name, ()) or ([own[name]] if name in own else ()):
            w[i] = value
    return w


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals ``(V, 3) float32``."""
    v = vertices.astype(np.float32, copy=False)
    f = faces.astype(np.int64, copy=False)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    return n
