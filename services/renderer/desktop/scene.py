"""The desktop renderer's scene: one program, the avatar's buffers, a blend path and a camera.

Two blend paths, the same picture:

- ``gpu``: the shape deltas (positions and normals) are uploaded once into two float textures
  (texel ``s·V + v`` holds shape s, vertex v); per frame only the active shapes' indices and
  weights go up as uniforms, and the vertex shader sums them (at most :data:`MAX_ACTIVE`
  shapes at once: the strongest).
- ``cpu``: :class:`~ez3d.renderer.avatar.blend.Blender` blends positions and normals in numpy
  and the two buffers are rewritten once per frame.

On a software rasteriser (Mesa llvmpipe, softpipe, SwiftShader) the CPU path is faster: the
rasteriser's threads would otherwise run the shape loop for every vertex; ``auto`` picks it
there by the GL renderer string and the shader path elsewhere. There too the lighting is
computed per vertex rather than per pixel (:func:`shaders`), a quarter less work for the same
picture on a dense head.

A VRM avatar whose meshes hang on its head and neck bones turns them, not the whole model, with
the head pose (:mod:`~ez3d.renderer.avatar.vrm_pose`), and meshes on its eye bones by its bone
lookAt (:mod:`~ez3d.renderer.avatar.vrm_look`); other avatars turn about
:func:`~ez3d.renderer.pose.pivot`.

A VRM's materials are drawn one run of faces each (:mod:`.surfaces`): base colour factor and
texture (with KHR_texture_transform), alpha mask and blend, MToon's shade colour and shift, and
the expressions' material-colour and texture-transform binds (:mod:`.shading`).

Faces are culled when the mesh's winding is consistently outward (most faces' normals point
away from the mesh's centre); otherwise every face is drawn and lit from both sides.
"""
from __future__ import annotations

import math

import numpy as np

from ..avatar.blend import ACTIVE_EPS, Blender
from ..avatar.model import Avatar, WeightMap, cullable
from ..avatar.vrm_pose import bone_matrices, vertex_weights
from ..pose import model_matrix, pivot
from .shading import MAX_ACTIVE, TEX_WIDTH, shaders
from .surfaces import Surfaces, needs

SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swiftshader", "software", "swrast", "lavapipe")


def perspective(fovy_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1.0 / math.tan(math.radians(fovy_deg) / 2)
    return np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)], [0, 0, -1, 0]], np.float32)


def look_at(eye, target, up=(0, 1, 0)) -> np.ndarray:
    eye, target, up = (np.asarray(v, np.float32) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4, dtype=np.float32)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def is_software(renderer: str) -> bool:
    """Whether a GL renderer string names a software rasteriser."""
    r = renderer.lower()
    return any(k in r for k in SOFTWARE_RENDERERS)


def choose_blend(ctx, blend: str = "auto") -> str:
    """``cpu`` or ``gpu``: ``auto`` takes the CPU path on a software rasteriser."""
    if blend in ("cpu", "gpu"):
        return blend
    if blend != "auto":
        raise ValueError(f"blend must be auto, cpu or gpu, not {blend!r}")
    return "cpu" if is_software(ctx.info.get("GL_RENDERER", "")) else "gpu"


class Scene:
    """Owns the GL program and buffers for one avatar. ``draw(weights, R, t)`` renders a frame
    into the currently bound framebuffer.

    Parameters
    ----------
    ctx : moderngl.Context
    avatar : the avatar to show
    size : (width, height) of the framebuffer
    blend : ``auto`` | ``cpu`` | ``gpu``
    """

    def __init__(self, ctx, avatar: Avatar, size: tuple[int, int], blend: str = "auto",
                 background=(0.09, 0.10, 0.13), shading: str = "auto"):
        import moderngl

        self.ctx, self.avatar, self.size = ctx, avatar, tuple(size)
        self.mode = choose_blend(ctx, blend)
        software = is_software(ctx.info.get("GL_RENDERER", ""))
        self.shading = shading if shading in ("pixel", "vertex") else ("vertex" if software else "pixel")
        self.background = background
        self.weights = WeightMap(avatar)
        self._w = np.zeros(len(avatar.shape_names), np.float32)
        V = avatar.n_vertices
        small = V < 65536                     # 16-bit indices: less for the rasteriser to read
        self.faces = avatar.faces.astype(np.uint16 if small else np.uint32)
        col = avatar.colors if avatar.colors is not None else np.full((V, 3), 0.8, np.float32)
        self.vbo_col = ctx.buffer(col.astype(np.float32).tobytes())
        self.head_parts = (avatar.meta.get("vrm") or {}).get("head")
        bones = self.head_parts is not None
        attrs = [(ctx.buffer(vertex_weights(self.head_parts, V).tobytes()), "4f", "in_bones")] if bones else []
        textured, toon = needs(avatar)
        textured = textured and avatar.uvs is not None
        if textured:
            attrs.append((ctx.buffer(avatar.uvs.astype(np.float32).tobytes()), "2f", "in_uv"))
        self.ibo = ctx.buffer(self.faces.tobytes())
        if self.mode == "cpu":
            self.blender = Blender(avatar)
            vs, fs = shaders("cpu", self.shading, bones, textured, toon)
            self.prog = ctx.program(vertex_shader=vs, fragment_shader=fs)
            self.vbo_pos = ctx.buffer(reserve=V * 12, dynamic=True)
            self.vbo_nrm = ctx.buffer(reserve=V * 12, dynamic=True)
        else:
            vs, fs = shaders("gpu", self.shading, bones, textured, toon)
            self.prog = ctx.program(vertex_shader=vs, fragment_shader=fs)
            self.vbo_pos = ctx.buffer(avatar.vertices.astype(np.float32).tobytes())
            self.vbo_nrm = ctx.buffer(avatar.normals.astype(np.float32).tobytes())
            self.tex_pos = self._delta_texture(avatar.deltas)
            self.tex_nrm = self._delta_texture(avatar.normal_deltas)
            self.tex_pos.use(0)
            self.tex_nrm.use(1)
            self.prog["pos_deltas"].value = 0
            self.prog["nrm_deltas"].value = 1
            self.prog["n_vertices"].value = V
            self.prog["n_active"].value = 0
        self.vao = ctx.vertex_array(self.prog, [(self.vbo_pos, "3f", "in_pos"), (self.vbo_nrm, "3f", "in_normal"),
                                                (self.vbo_col, "3f", "in_color"), *attrs], self.ibo,
                                      index_element_size=2 if small else 4)
        self.surfaces = Surfaces(ctx, self.prog, avatar, textured)
        self.cull = self._can_cull(avatar)
        self._frame_camera()
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.prog["key"].value = (0.35, 0.55, 1.0)
        self.prog["fill"].value = (-0.6, 0.1, 0.6)

    def _can_cull(self, avatar: Avatar) -> bool:
        """Cull back faces when the winding allows it (:func:`~ez3d.renderer.avatar.model.cullable`)."""
        return cullable(avatar)

    def _delta_texture(self, deltas: np.ndarray):
        S, V = deltas.shape[:2]
        n = max(1, S * V)
        rows = -(-n // TEX_WIDTH)
        if rows > self.ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384):
            raise RuntimeError(f"{S} shapes × {V} vertices do not fit a texture here: use --blend cpu")
        data = np.zeros((rows * TEX_WIDTH, 3), np.float32)
        data[:S * V] = deltas.reshape(-1, 3)
        tex = self.ctx.texture((TEX_WIDTH, rows), 3, data.tobytes(), dtype="f4")
        import moderngl
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        return tex

    def _frame_camera(self) -> None:
        lo, hi = self.avatar.vertices.min(0), self.avatar.vertices.max(0)
        self.centre = (lo + hi) / 2
        self.pivot = pivot(self.avatar.vertices)
        radius = max(float(np.linalg.norm(hi - lo)) / 2, 1e-3)
        aspect = self.size[0] / self.size[1]
        fov = 30.0
        # distance so the bounding sphere fits the shorter side
        fit = radius / math.sin(math.radians(fov / 2)) * (1.0 if aspect >= 1 else 1.0 / aspect)
        self.eye = self.centre + np.array([0.0, 0.0, fit * 0.92], np.float32)
        self.proj = perspective(fov, aspect, fit * 0.2, fit * 4)
        self.view = look_at(self.eye, self.centre)
        self.prog["viewproj"].write((self.proj @ self.view).T.astype(np.float32).tobytes())
        self.prog["eye"].value = tuple(float(v) for v in self.eye)

    def resize(self, size: tuple[int, int]) -> None:
        self.size = tuple(size)
        self._frame_camera()

    def set_weights(self, weights: dict[str, float] | np.ndarray) -> None:
        """Per-frame weights: ARKit- or rig-named ``{name: value}``, or the rig's ``(S,)`` vector."""
        w = weights if isinstance(weights, np.ndarray) else self.weights(weights, self._w)
        if w is weights and self.surfaces.binds:            # a vector: the material binds follow it
            self.weights.expressions = dict(zip(self.avatar.shape_names, w.tolist()))
        if self.mode == "cpu":
            pos, nrm = self.blender(w, normalize=False)      # the shaders normalise
            self.vbo_pos.write(pos)
            self.vbo_nrm.write(nrm)
            return
        active = np.flatnonzero(np.abs(w) > ACTIVE_EPS)
        if active.size > MAX_ACTIVE:
            active = active[np.argsort(-np.abs(w[active]))[:MAX_ACTIVE]]
        n = int(active.size)
        self.prog["n_active"].value = n
        if n:
            ids = np.zeros(MAX_ACTIVE, np.int32)
            ws = np.zeros(MAX_ACTIVE, np.float32)
            ids[:n], ws[:n] = active, w[active]
            self.prog["ids"].write(ids.tobytes())
            self.prog["ws"].write(ws.tobytes())

    def draw(self, weights, R: np.ndarray | None = None, t: np.ndarray | None = None) -> None:
        import moderngl

        self.set_weights(weights)
        R = np.eye(3) if R is None else R
        t = np.zeros(3) if t is None else t
        if self.head_parts is not None:
            models = bone_matrices(R, t, self.head_parts, eyes=self.weights.eyes).transpose(0, 2, 1)
            self.prog["models"].write(np.ascontiguousarray(models, np.float32).tobytes())
        else:
            self.prog["model"].write(model_matrix(R, t, self.pivot).T.astype(np.float32).tobytes())
        self.ctx.clear(*self.background, 1.0)
        if self.cull:
            self.ctx.enable(moderngl.CULL_FACE)
        else:
            self.ctx.disable(moderngl.CULL_FACE)
        self.surfaces.render(self.vao, self.weights.expressions)
