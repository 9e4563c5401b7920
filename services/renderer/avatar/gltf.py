"""glTF 2.0 binary (GLB) with morph targets: written for the browser, read for ``--avatar``.

Written: one mesh, one primitive: POSITION, NORMAL, COLOR_0 (when the avatar has colours),
indices, and one morph target per shape (POSITION deltas), named in ``mesh.extras.targetNames``
(the convention three.js' GLTFLoader reads into ``morphTargetDictionary``).
"""
from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from .model import Avatar, vertex_normals

GLB_MAGIC = 0x46546C67
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
MAX_GLB_BYTES = 512 * 1024 * 1024
FLOAT, UINT32, UINT16 = 5126, 5125, 5123


def _pad(b: bytes, fill: bytes = b"\0") -> bytes:
    return b + fill * ((4 - len(b) % 4) % 4)


def to_glb(avatar: Avatar) -> bytes:
    """The avatar as GLB bytes."""
    bin_parts: list[bytes] = []
    views, accessors = [], []
    offset = 0

    def add(arr: np.ndarray, target: int | None, comp: int, typ: str, minmax: bool = False) -> int:
        nonlocal offset
        data = np.ascontiguousarray(arr).tobytes()
        view = {"buffer": 0, "byteOffset": offset, "byteLength": len(data)}
        if target:
            view["target"] = target
        views.append(view)
        bin_parts.append(_pad(data))
        offset += len(_pad(data))
        acc = {"bufferView": len(views) - 1, "componentType": comp, "count": int(arr.shape[0]), "type": typ}
        if minmax:
            acc["min"] = [float(v) for v in arr.min(0)]
            acc["max"] = [float(v) for v in arr.max(0)]
        accessors.append(acc)
        return len(accessors) - 1

    V = avatar.vertices.astype(np.float32)
    attrs = {"POSITION": add(V, 34962, FLOAT, "VEC3", True),
             "NORMAL": add(vertex_normals(V, avatar.faces), 34962, FLOAT, "VEC3")}
    if avatar.colors is not None:
        attrs["COLOR_0"] = add(avatar.colors.astype(np.float32), 34962, FLOAT, "VEC3")
    idx = avatar.faces.astype(np.uint32).reshape(-1)
    indices = add(idx, 34963, UINT32, "SCALAR")
    targets = [{"POSITION": add(d.astype(np.float32), 34962, FLOAT, "VEC3", True)} for d in avatar.deltas]
    doc = {
        "asset": {"version": "2.0", "generator": "ez3d"},
        "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": avatar.name}],
        "meshes": [{"name": avatar.name, "primitives": [{"attributes": attrs, "indices": indices, "mode": 4,
                                                         "targets": targets, "material": 0}],
                    "weights": [0.0] * len(targets), "extras": {"targetNames": list(avatar.shape_names)}}],
        "materials": [{"name": "skin", "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0,
                                                                "roughnessFactor": 0.7}}],
        "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": offset}],
    }
    js = _pad(json.dumps(doc, separators=(",", ":")).encode(), b" ")
    binary = b"".join(bin_parts)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (struct.pack("<III", GLB_MAGIC, 2, total) + struct.pack("<II", len(js), CHUNK_JSON) + js
            + struct.pack("<II", len(binary), CHUNK_BIN) + binary)


def read_glb(path: str | Path) -> Avatar:
    """An :class:`Avatar` from a GLB with morph targets (first mesh, first primitive)."""
    from .loader import AvatarError
    p = Path(path)
    data = p.read_bytes()
    if len(data) > MAX_GLB_BYTES:
        raise AvatarError(f"{p}: {len(data)} bytes is larger than the {MAX_GLB_BYTES} limit")
    if len(data) < 20 or struct.unpack_from("<I", data, 0)[0] != GLB_MAGIC:
        raise AvatarError(f"{p}: not a GLB file")
    try:
        jlen, jtype = struct.unpack_from("<II", data, 12)
        doc = json.loads(data[20:20 + jlen])
        blen, btype = struct.unpack_from("<II", data, 20 + jlen)
        binary = memoryview(data)[28 + jlen: 28 + jlen + blen]
        mesh = doc["meshes"][0]
        prim = mesh["primitives"][0]

        def acc(i):
            a = doc["accessors"][i]
            v = doc["bufferViews"][a["bufferView"]]
            dtype = {FLOAT: np.float32, UINT32: np.uint32, UINT16: np.uint16, 5121: np.uint8}[a["componentType"]]
            n = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[a["type"]]
            start = v.get("byteOffset", 0) + a.get("byteOffset", 0)
            arr = np.frombuffer(binary, dtype, a["count"] * n, start).reshape(a["count"], n)
            return arr
        V = acc(prim["attributes"]["POSITION"]).astype(np.float32)
        F = acc(prim["indices"]).reshape(-1, 3).astype(np.uint32)
        names = (mesh.get("extras") or {}).get("targetNames") or [f"target{i}" for i in range(len(prim.get("targets", [])))]
        deltas = np.stack([acc(t["POSITION"]).astype(np.float32) for t in prim.get("targets", [])]) \
            if prim.get("targets") else np.zeros((0, len(V), 3), np.float32)
        colors = acc(prim["attributes"]["COLOR_0"])[:, :3].astype(np.float32) if "COLOR_0" in prim["attributes"] else None
    except (KeyError, IndexError, ValueError, struct.error, TypeError) as e:
        raise AvatarError(f"{p}: damaged GLB ({type(e).__name__}: {e})") from None
    if not (np.all(np.isfinite(V)) and np.all(np.isfinite(deltas))):
        raise AvatarError(f"{p}: holds NaN or infinite coordinates")
    return Avatar(p.stem, V, F, list(names), deltas, colors, meta={"source": str(p)})
