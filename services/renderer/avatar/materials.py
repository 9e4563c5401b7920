"""A VRM's materials as the desktop draws them: per material the base colour (``baseColorFactor``
and ``baseColorTexture`` with its ``KHR_texture_transform``), the alpha mode, and MToon's shade
(``VRMC_materials_mtoon``: ``shadeColorFactor``, ``shadingShiftFactor``, ``shadingToonyFactor``;
``shadeMultiplyTexture`` is taken as the base texture); and the expressions' material binds.

Binds follow three-vrm's rule: a bound value is ``initial + Σ weight · (target − initial)``, for
``materialColorBinds`` of ``type`` ``color`` (the base colour factor) and ``shadeColor``, and for
``textureTransformBinds`` (the base texture's ``offset`` and ``scale``). VRM 0.x
``materialValues`` bind ``_Color``, ``_ShadeColor`` and ``_MainTex_ST`` (scale x, y, offset x, y)
the same way. Other colour types (emission, rim, matcap, outline) are not drawn.

Images are decoded from the file (PNG or JPEG) into RGBA, at most :data:`MAX_TEXTURE` a side.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

MAX_TEXTURE = 2048
COLOR_TYPES = {"color": "factor", "shadeColor": "shade"}
_V0_PROPS = {"_Color": "factor", "_ShadeColor": "shade", "_MainTex_ST": "st"}


def _transform(tex: dict) -> dict:
    t = ((tex.get("extensions") or {}).get("KHR_texture_transform")) or {}
    return {"offset": [float(v) for v in t.get("offset", (0.0, 0.0))], "rotation": float(t.get("rotation", 0.0)),
            "scale": [float(v) for v in t.get("scale", (1.0, 1.0))],
            "texcoord": int(t.get("texCoord", tex.get("texCoord", 0)))}


def read_material(doc: dict, i: int | None) -> dict:
    """The desktop's view of material ``i`` (``None``: glTF's default material)."""
    m = (doc.get("materials") or [])[i] if i is not None else {}
    pbr = m.get("pbrMetallicRoughness") or {}
    tex = pbr.get("baseColorTexture")
    out = {"name": m.get("name", ""), "factor": [float(v) for v in pbr.get("baseColorFactor", (1, 1, 1, 1))],
           "texture": None, "alpha": m.get("alphaMode", "OPAQUE"), "cutoff": float(m.get("alphaCutoff", 0.5)),
           "double": bool(m.get("doubleSided")), "mtoon": None, **_transform(tex or {})}
    if tex is not None:
        t = (doc.get("textures") or [])[int(tex["index"])]
        src = t.get("source")
        if src is None:
            ext = t.get("extensions") or {}
            src = next((e.get("source") for e in ext.values() if isinstance(e, dict) and "source" in e), None)
        if src is not None:
            sampler = (doc.get("samplers") or [])[t["sampler"]] if "sampler" in t else {}
            out["texture"] = {"image": int(src), "wrap": [sampler.get("wrapS", 10497), sampler.get("wrapT", 10497)],
                              "nearest": sampler.get("magFilter") == 9728}
    mt = (m.get("extensions") or {}).get("VRMC_materials_mtoon")
    if isinstance(mt, dict):
        out["mtoon"] = {"shade": [float(v) for v in mt.get("shadeColorFactor", (1.0, 1.0, 1.0))][:3],
                        "shift": float(mt.get("shadingShiftFactor", 0.0)),
                        "toony": float(mt.get("shadingToonyFactor", 0.9)),
                        "shade_texture": "shadeMultiplyTexture" in mt}
    return out


def uv_matrix(offset, rotation: float, scale) -> np.ndarray:
    """KHR_texture_transform's ``translation · rotation · scale`` (3×3, for ``(u, v, 1)``)."""
    c, s = math.cos(rotation), math.sin(rotation)
    T = np.array([[1, 0, offset[0]], [0, 1, offset[1]], [0, 0, 1]], float)
    R = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]], float)
    S = np.diag([scale[0], scale[1], 1.0])
    return T @ R @ S


def decode_image(data: bytes) -> np.ndarray:
    """``(H, W, 4) uint8`` RGBA, first row the image's top, from PNG or JPEG bytes."""
    import cv2
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError("an image that is neither PNG nor JPEG (or is damaged)")
    if img.dtype != np.uint8:
        img = (img / 257).astype(np.uint8)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGRA)
    elif img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2BGRA)
    img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    big = max(img.shape[:2])
    if big > MAX_TEXTURE:
        k = MAX_TEXTURE / big
        img = cv2.resize(img, (max(1, round(img.shape[1] * k)), max(1, round(img.shape[0] * k))),
                         interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img)


def material_binds(ext: dict, version: int, doc: dict) -> dict[str, list[dict]]:
    """``{expression: [{"material": i, "factor"|"shade": [4 or 3 values]} | {"material": i,
    "offset": [2], "scale": [2]}]}`` from either version's expressions."""
    out: dict[str, list[dict]] = {}
    if version == 1:
        ex = ext.get("expressions") or {}
        for group in ("preset", "custom"):
            for name, e in (ex.get(group) or {}).items():
                if group == "custom" and name in out:
                    continue
                binds = [{"material": int(b["material"]), COLOR_TYPES[b["type"]]: [float(v) for v in b["targetValue"]]}
                         for b in e.get("materialColorBinds") or [] if b.get("type") in COLOR_TYPES]
                binds += [{"material": int(b["material"]), "offset": [float(v) for v in b.get("offset", (0, 0))],
                           "scale": [float(v) for v in b.get("scale", (1, 1))]}
                          for b in e.get("textureTransformBinds") or []]
                if binds:
                    out[name] = binds
        return out
    from .vrm_presets import FROM_VRM0
    index = {m.get("name"): i for i, m in enumerate(doc.get("materials") or [])}
    for g in (ext.get("blendShapeMaster") or {}).get("blendShapeGroups") or []:
        preset = str(g.get("presetName", "unknown")).lower()
        name = FROM_VRM0.get(preset) or str(g.get("name") or preset)
        binds = []
        for b in g.get("materialValues") or []:
            prop, i = _V0_PROPS.get(b.get("propertyName")), index.get(b.get("materialName"))
            if prop is None or i is None:
                continue
            v = [float(x) for x in b.get("targetValue", ())]
            binds.append({"material": i, "scale": v[:2], "offset": v[2:4]} if prop == "st" else {"material": i, prop: v})
        if binds and name not in out:
            out[name] = binds
    return out


def bound(materials: list[dict], binds: Mapping[str, list[dict]], weights: Mapping[str, float]) -> dict[int, dict]:
    """``{material: {"factor", "shade", "offset", "scale"}}``: the bound materials' values for
    the expressions' ``weights`` (three-vrm's rule, see the module)."""
    out: dict[int, dict] = {}
    for name, bs in binds.items():
        w = float(weights.get(name, 0.0))
        for b in bs:
            i = b["material"]
            if not 0 <= i < len(materials):
                continue
            m = materials[i]
            cur = out.setdefault(i, {"factor": list(m["factor"]), "offset": list(m["offset"]), "scale": list(m["scale"]),
                                     "shade": list((m["mtoon"] or {}).get("shade", (1.0, 1.0, 1.0)))})
            if w == 0.0:
                continue
            init = {"factor": m["factor"], "offset": m["offset"], "scale": m["scale"],
                    "shade": (m["mtoon"] or {}).get("shade", (1.0, 1.0, 1.0))}
            for key in ("factor", "shade", "offset", "scale"):
                if key in b:
                    cur[key] = [c + w * (t - s) for c, t, s in zip(cur[key], b[key], init[key])]
    return out
