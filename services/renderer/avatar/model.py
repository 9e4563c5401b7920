"""The one avatar model in memory, whatever file it came from: a neutral mesh, per-shape
vertex deltas (and normal deltas) and the shapes' names (ARKit where the rig uses them).

Coordinates: glTF's, in cm: +y up, +z out of the face (towards the viewer), +x to the avatar's
own left. Blending is eq. 2.51: J = M₁ + Σ wᵢ (Mᵢ − M₁), matched by name (see :meth:`Avatar.binding`).

Normals follow the same rule as glTF morph targets: each shape carries the difference between
its own vertex normals and the neutral's (:attr:`Avatar.normal_deltas`); the blended normal is
N₁ + Σ wᵢ (Nᵢ − N₁), renormalised. It is exact at every pose and at the neutral, and close in
between (see ``tests/unit/renderer/test_avatar.py``), for one matrix product instead of a per-frame
recomputation over every triangle.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ez3d.shared.names import canonical

from .vrm_look import LOOKS, expression_weights, eye_rotations, gaze
from .vrm_presets import preset_weights
from .vrm_rules import TARGET_GROUP, active, ruled_with_factors


@dataclass
class Avatar:
    """A blendshape head.

    Attributes
    ----------
    vertices : (V, 3) float32, the neutral mesh in cm
    faces : (F, 3) uint32, counter-clockwise seen from outside
    shape_names : the rig's own names, one per delta
    deltas : (S, V, 3) float32, pose minus neutral
    colors : (V, 3) float32 0..1, or None
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    shape_names: list[str]
    deltas: np.ndarray
    colors: np.ndarray | None = None
    uvs: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    _normal_deltas: np.ndarray | None = field(default=None, repr=False)
    _normals: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self):
        V = len(self.vertices)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"{self.name}: vertices must be (V, 3), not {self.vertices.shape}")
        if self.deltas.shape != (len(self.shape_names), V, 3):
            raise ValueError(f"{self.name}: deltas {self.deltas.shape} do not match "
                             f"{len(self.shape_names)} shapes × {V} vertices")
        if self.faces.size and (int(self.faces.max()) >= V or int(self.faces.min()) < 0):
            raise ValueError(f"{self.name}: a face refers to a vertex that does not exist")
        if self.colors is not None and self.colors.shape != (V, 3):
            raise ValueError(f"{self.name}: colours {self.colors.shape} do not match {V} vertices")

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def normals(self) -> np.ndarray:
        """``(V, 3) float32`` unit normals of the neutral."""
        if self._normals is None:
            self._normals = vertex_normals(self.vertices, self.faces)
        return self._normals

    @property
    def normal_deltas(self) -> np.ndarray:
        """``(S, V, 3) float32``: each pose's vertex normals minus the neutral's (computed once)."""
        if self._normal_deltas is None:
            n0 = self.normals
            nd = np.empty_like(self.deltas)
            normal = NormalSolver(self.faces, self.n_vertices)
            for i, d in enumerate(self.deltas):
                nd[i] = normal(self.vertices + d) - n0 if np.any(d) else 0.0
            self._normal_deltas = nd
        return self._normal_deltas

    def set_normal_deltas(self, nd: np.ndarray) -> None:
        """Use normal deltas that came with the file (a GLB's NORMAL targets, a cache)."""
        if nd.shape != self.deltas.shape:
            raise ValueError(f"{self.name}: normal deltas {nd.shape} do not match {self.deltas.shape}")
        self._normal_deltas = nd.astype(np.float32, copy=False)

    def binding(self) -> dict[str, list[int]]:
        """``{ARKit name: [shape indices]}``: which of this rig's shapes each ARKit weight drives
        (a rig that splits a shape into halves has two)."""
        out: dict[str, list[int]] = {}
        for i, n in enumerate(self.shape_names):
            c = canonical(n)
            if c is not None:
                out.setdefault(c, []).append(i)
        return out

    def extent(self) -> float:
        """The neutral's bounding-box diagonal (cm)."""
        return float(np.linalg.norm(self.vertices.max(0) - self.vertices.min(0))) if len(self.vertices) else 0.0


class WeightMap:
    """Turns ARKit-named weights (or the rig's own names) into the rig's per-shape vector.

    Names are matched through :func:`ez3d.shared.names.canonical` (``eyeBlink_L``,
    ``EyeBlinkLeft`` and ``eyeBlinkLeft`` are one shape), never by position; a rig that splits a
    shape in halves gets the weight on both; unknown names are skipped. A VRM model without
    ARKit-named shapes (``meta["weights_via"] == "vrm_presets"``) gets its preset expressions'
    weights from the ARKit ones through :func:`~.vrm_presets.preset_weights`. A VRM model's
    weights are clamped to [0, 1] and follow its expressions' ``isBinary`` and override rules
    (:func:`~.vrm_rules.apply_rules`). A VRM model with a ``lookAt`` (and no ARKit-named
    eyeLook* shapes moving its eyes already) looks where the eyeLook* weights say
    (:mod:`.vrm_look`): its look expressions get the range maps' weights, or :attr:`eyes` holds
    its eye bones' rotations for the frame (``None`` otherwise). Where rules or material binds
    need them, :attr:`expressions` holds every expression's weight after the rules, by name
    (an expression without morph binds included).
    """

    def __init__(self, avatar: Avatar):
        self.n = len(avatar.shape_names)
        self._index: dict[str, tuple[int, ...]] = {}
        for arkit, idx in avatar.binding().items():
            self._index[arkit] = tuple(idx)
        for i, n in enumerate(avatar.shape_names):
            self._index.setdefault(n, (i,))
        self._presets = avatar.meta.get("weights_via") == "vrm_presets"
        vrm = avatar.meta.get("vrm") or {}
        self._vrm = bool(vrm)
        rules = vrm.get("expressions") or {}
        self._rules = rules if active(rules) else None
        shape_at = {n: i for i, n in enumerate(avatar.shape_names)}
        # every expression (and look preset shape): its shape, or the weight's name when it has none
        self._named = [(n, shape_at.get(n), canonical(n) or n) for n in {**rules, **dict.fromkeys(
            n for n in avatar.shape_names if n in TARGET_GROUP)}]
        self._all = bool(vrm.get("material_binds"))         # every expression's weight is wanted
        look = vrm.get("lookAt")
        synced = any((canonical(n) or "").startswith("eyeLook") for n in avatar.shape_names)
        self._look = look if look and not synced else None
        self.eyes: tuple[np.ndarray, np.ndarray] | None = None
        self.expressions: dict[str, float] = {}

    def __call__(self, weights: dict[str, float], out: np.ndarray | None = None) -> np.ndarray:
        w = np.zeros(self.n, np.float32) if out is None else out
        if out is not None:
            w[:] = 0.0
        look = self._look
        if self._presets or look:
            presets = preset_weights(weights)
            if look:
                yaw, pitch = gaze(presets)
                presets.update(expression_weights(yaw, pitch, look) if look["type"] == "expression"
                               else dict.fromkeys(LOOKS, 0.0))
            weights = {**weights, **presets} if self._presets else {**weights, **{n: presets[n] for n in LOOKS}}
        for name, value in weights.items():
            for i in self._index.get(name, ()):
                w[i] = value
        f = 1.0
        if self._vrm:
            np.clip(w, 0.0, 1.0, out=w)
            if self._rules is not None or self._all:
                raw = {n: float(w[i]) if i is not None else float(weights.get(key, 0.0)) for n, i, key in self._named}
                ruled, fs = ruled_with_factors(raw, self._rules or {})
                for n, i, _ in self._named:
                    if i is not None:
                        w[i] = ruled[n]
                self.expressions = ruled
                f = fs["overrideLookAt"]
        if look and look["type"] == "bone":
            self.eyes = eye_rotations(f * yaw, f * pitch, look)
        return w

    def knows(self, name: str) -> bool:
        return name in self._index


def weight_vector(avatar: Avatar, weights: dict[str, float], binding=None) -> np.ndarray:
    """Per-shape weights ``(S,) float32`` of ``avatar`` from ARKit-named ``weights`` (see
    :class:`WeightMap`; build one of those to do this every frame)."""
    return WeightMap(avatar)(weights)


class NormalSolver:
    """Area-weighted vertex normals of one topology, fast: face normals, then one
    ``np.bincount`` per axis scatters them to the vertices (no ``np.add.at``).

    Parameters
    ----------
    faces : (F, 3) integer array
    n_vertices : V
    """

    def __init__(self, faces: np.ndarray, n_vertices: int):
        f = np.asarray(faces, np.int64).reshape(-1, 3)
        self.f0, self.f1, self.f2 = f[:, 0], f[:, 1], f[:, 2]
        self.flat = f.reshape(-1)
        self.n = int(n_vertices)

    def __call__(self, vertices: np.ndarray) -> np.ndarray:
        """``(V, 3) float32`` unit normals (zero-area vertices get +z)."""
        v = np.asarray(vertices, np.float32)
        a = v[self.f0]
        fn = np.cross(v[self.f1] - a, v[self.f2] - a)
        out = np.empty((self.n, 3), np.float32)
        for k in range(3):
            out[:, k] = np.bincount(self.flat, np.repeat(fn[:, k], 3), minlength=self.n)
        norm = np.linalg.norm(out, axis=1, keepdims=True)
        lonely = norm[:, 0] < 1e-20
        out /= np.where(norm < 1e-20, 1.0, norm)
        out[lonely] = (0.0, 0.0, 1.0)
        return out


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals ``(V, 3) float32``."""
    return NormalSolver(faces, len(vertices))(vertices)


def consistent_winding(faces: np.ndarray) -> float:
    """Fraction of the edges shared by two triangles that the two run in opposite directions
    (1.0: the mesh's winding is consistent, ≈ 0.5: the exporter mixed it up)."""
    f = np.asarray(faces, np.int64)
    if not len(f):
        return 0.0
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    n = int(f.max()) + 1
    key = np.minimum(a, b) * n + np.maximum(a, b)
    forward = a < b
    order = np.argsort(key, kind="stable")
    k, fw = key[order], forward[order]
    pair = k[1:] == k[:-1]
    if not pair.any():
        return 0.0
    return float(np.mean(fw[1:][pair] != fw[:-1][pair]))


def outward_winding(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Fraction of the face area whose normal points away from the mesh's centre."""
    if not len(faces):
        return 0.0
    v = vertices.astype(np.float64)
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    fn = np.cross(b - a, c - a)
    centre = (v.min(0) + v.max(0)) / 2
    out = np.einsum("ij,ij->i", fn, (a + b + c) / 3 - centre)
    area = np.linalg.norm(fn, axis=1)
    return float(area[out > 0].sum() / max(area.sum(), 1e-20))


def cullable(avatar: Avatar) -> bool:
    """Whether back faces can be culled (hidden faces then cost nothing): the winding is
    consistent and mostly outward, and the file did not ask for both sides."""
    if avatar.meta.get("double_sided") is True:
        return False
    return consistent_winding(avatar.faces) > 0.97 and outward_winding(avatar.vertices, avatar.faces) > 0.55
