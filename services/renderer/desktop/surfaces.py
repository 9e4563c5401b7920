"""An avatar's materials on the GL side (:mod:`~ez3d.renderer.avatar.materials`): one texture
per image, and one draw per run of faces sharing a material, with that material's uniforms.

Opaque and alpha-masked materials are drawn first, blended ones last (no sorting among them).
An avatar without ``meta["surfaces"]`` (OBJ pose sets, plain GLB) is one draw of a white
material, the vertex colours alone.
"""
from __future__ import annotations

import numpy as np

from ..avatar.materials import bound, uv_matrix

TEX_UNIT = 2                        # 0 and 1 hold the shader path's deltas
_PLAIN = {"factor": [1.0, 1.0, 1.0, 1.0], "texture": None, "alpha": "OPAQUE", "cutoff": 0.5, "double": False,
          "mtoon": None, "offset": [0.0, 0.0], "rotation": 0.0, "scale": [1.0, 1.0], "texcoord": 0}


def needs(avatar) -> tuple[bool, bool]:
    """``(textured, toon)``: whether any material has a base texture, or is MToon."""
    mats = (avatar.meta.get("surfaces") or {}).get("materials") or []
    return any(m["texture"] is not None for m in mats), any(m["mtoon"] for m in mats)


class Surfaces:
    """Textures and draws of ``avatar`` for ``prog`` (see the module)."""

    def __init__(self, ctx, prog, avatar, textured: bool):
        import moderngl

        self.ctx, self.prog = ctx, prog
        surfaces = avatar.meta.get("surfaces") or {}
        self.materials = surfaces.get("materials") or [_PLAIN]
        draws = surfaces.get("draws") or [[0, 0, len(avatar.faces)]]
        last = [d for d in draws if self.materials[d[0]]["alpha"] == "BLEND"]
        self.draws = [d for d in draws if d not in last] + last
        self.binds = (avatar.meta.get("vrm") or {}).get("material_binds") or {}
        self.textures = {}
        if textured:
            self.white = ctx.texture((1, 1), 4, bytes([255, 255, 255, 255]))
            for k, img in (surfaces.get("images") or {}).items():
                tex = ctx.texture((img.shape[1], img.shape[0]), 4, np.ascontiguousarray(img).tobytes())
                tex.build_mipmaps()
                tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
                self.textures[k] = tex
        self.textured = textured

    def _set(self, name: str, value) -> None:
        if name in self.prog:                       # the compiler drops what a variant does not use
            self.prog[name].value = value

    def render(self, vao, weights: dict[str, float]) -> None:
        """Draws every material's faces; ``weights``: the expressions' (for material binds)."""
        import moderngl

        now = bound(self.materials, self.binds, weights) if self.binds else {}
        blending = False
        for m, first, count in self.draws:
            mat = self.materials[m]
            v = now.get(m) or mat
            mt = mat["mtoon"] or {}
            self._set("factor", tuple(float(x) for x in v["factor"][:4]))
            self._set("cutoff", mat["cutoff"] if mat["alpha"] == "MASK" else (0.004 if mat["alpha"] == "BLEND" else -1.0))
            self._set("toon", 1.0 if mt else 0.0)
            self._set("shade_color", tuple(float(x) for x in (v.get("shade") or mt.get("shade") or (1, 1, 1))[:3]))
            self._set("shade_tex", 1.0 if mt.get("shade_texture") else 0.0)
            self._set("shift", float(mt.get("shift", 0.0)))
            self._set("toony", float(mt.get("toony", 0.9)))
            if self.textured:
                tex = mat["texture"]
                t = self.textures.get(tex["image"]) if tex else None
                if t is not None:
                    t.repeat_x, t.repeat_y = (tex["wrap"][0] != 33071), (tex["wrap"][1] != 33071)
                (t or self.white).use(TEX_UNIT)
                self._set("base_tex", TEX_UNIT)
                if "uv_m" in self.prog:
                    M = uv_matrix(v["offset"], mat["rotation"], v["scale"])
                    self.prog["uv_m"].write(M.T.astype(np.float32).tobytes())
            if (mat["alpha"] == "BLEND") != blending:
                blending = not blending
                if blending:
                    self.ctx.enable(moderngl.BLEND)
                    self.ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
                else:
                    self.ctx.disable(moderngl.BLEND)
            vao.render(first=3 * int(first), vertices=3 * int(count))
        if blending:
            self.ctx.disable(moderngl.BLEND)
