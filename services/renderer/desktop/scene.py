"""The desktop renderer's scene: one program, the avatar's buffers, a blend path and a camera.

Blending on the CPU: numpy blends only the shapes in use, recomputes normals, and uploads
positions and normals once per frame (on a software rasteriser such as llvmpipe this beats
blending in the vertex shader).
"""
from __future__ import annotations

import math

import numpy as np

from ..avatar.blend import Blender
from ..avatar.model import Avatar, vertex_normals

VERT_CPU = """
#version 330
uniform mat4 mvp; uniform mat4 model;
in vec3 in_pos; in vec3 in_normal; in vec3 in_color;
out vec3 v_normal; out vec3 v_color;
void main() {
    gl_Position = mvp * vec4(in_pos, 1.0);
    v_normal = mat3(model) * in_normal; v_color = in_color;
}
"""
FRAG = """
#version 330
in vec3 v_normal; in vec3 v_color; out vec4 f_color;
uniform vec3 light;
void main() {
    vec3 n = normalize(v_normal);
    float d = max(dot(n, normalize(light)), 0.0);
    float rim = pow(1.0 - max(n.z, 0.0), 2.0) * 0.15;
    vec3 c = v_color * (0.35 + 0.75 * d) + rim;
    f_color = vec4(pow(c, vec3(1.0 / 1.1)), 1.0);
}
"""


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


class Scene:
    """Owns the GL program and buffers for one avatar. ``draw(weights, R, t)`` renders a frame
    into the currently bound framebuffer."""

    def __init__(self, ctx, avatar: Avatar, size: tuple[int, int], blend: str = "cpu"):
        import moderngl

        self.ctx, self.avatar, self.size, self.mode = ctx, avatar, size, blend
        self.binding = avatar.binding()
        self.blender = Blender(avatar)
        self.prog = ctx.program(vertex_shader=VERT_CPU, fragment_shader=FRAG)
        V = avatar.n_vertices
        self.faces = avatar.faces.astype(np.int32)
        self.vbo_pos = ctx.buffer(reserve=V * 12, dynamic=True)
        self.vbo_nrm = ctx.buffer(reserve=V * 12, dynamic=True)
        col = avatar.colors if avatar.colors is not None else np.full((V, 3), 0.8, np.float32)
        self.vbo_col = ctx.buffer(col.astype(np.float32).tobytes())
        self.ibo = ctx.buffer(self.faces.tobytes())
        self.vao = ctx.vertex_array(self.prog, [(self.vbo_pos, "3f", "in_pos"), (self.vbo_nrm, "3f", "in_normal"),
                                                (self.vbo_col, "3f", "in_color")], self.ibo)
        self._pos = np.empty((V, 3), np.float32)
        # frame the head: centre and distance from its bounding box
        lo, hi = avatar.vertices.min(0), avatar.vertices.max(0)
        self.centre = (lo + hi) / 2
        radius = float(np.linalg.norm(hi - lo)) / 2
        aspect = size[0] / size[1]
        self.proj = perspective(30.0, aspect, radius * 0.5, radius * 8)
        self.view = look_at(self.centre + np.array([0, 0, radius * 3.2]), self.centre)
        ctx.enable(moderngl.DEPTH_TEST)
        self.prog["light"].value = (0.3, 0.5, 1.0)

    def update_mesh(self, w: np.ndarray) -> None:
        """Blend on the CPU and upload positions and normals."""
        pos = self.blender(w, self._pos)
        self.vbo_pos.write(pos.tobytes())
        self.vbo_nrm.write(vertex_normals(pos, self.faces).tobytes())

    def draw(self, weights: dict[str, float], R: np.ndarray | None = None, t: np.ndarray | None = None,
             background=(0.09, 0.10, 0.13)) -> None:
        from ..avatar.model import weight_vector

        self.update_mesh(weight_vector(self.avatar, weights, self.binding))
        model = np.eye(4, dtype=np.float32)
        if R is not None:
            # rotate about the head's centre, then translate
            model[:3, :3] = R
            model[:3, 3] = self.centre - R @ self.centre + (np.zeros(3) if t is None else t)
        mvp = self.proj @ self.view @ model
        self.prog["mvp"].write(mvp.T.astype(np.float32).tobytes())
        self.prog["model"].write(model.T.astype(np.float32).tobytes())
        self.ctx.clear(*background, 1.0)
        self.vao.render()
