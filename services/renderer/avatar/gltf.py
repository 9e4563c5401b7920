"""glTF 2.0 with morph targets: GLB written for the browser, GLB/glTF read for ``--avatar``.

Written (:func:`to_glb`): one mesh, one primitive: POSITION, NORMAL, COLOR_0 (when the avatar
has colours), indices, and one morph target per shape with POSITION and NORMAL deltas (sparse
accessors where a shape moves under 60 % of the vertices), named in
``mesh.extras.targetNames`` (the convention three.js' GLTFLoader reads into
``morphTargetDictionary``). ``asset.extras.ez3d`` tells how the mesh should be drawn
(``double_sided``: false when the winding is consistent and outward, so back faces can be culled).

Read (:func:`read_gltf`): the first mesh that has morph targets (else the first mesh), all its
triangle primitives merged into one vertex array; accessors with ``byteStride``, sparse
accessors, normalised integer colours, buffers inside the GLB, as ``data:`` URIs or as files
beside a ``.gltf``. Names from ``mesh.extras.targetNames`` (or ``primitive.extras``). NORMAL
targets are used when present. Colours: COLOR_0, else the material's ``baseColorFactor``.
Node transforms are not applied (an avatar is modelled at the origin).
"""
from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np

from .model import Avatar, cullable

GLB_MAGIC = 0x46546C67
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
MAX_GLB_BYTES = 512 * 1024 * 1024
MAX_ELEMENTS = 4_000_000      # elements of one accessor (vertices, indices, sparse entries)
MAX_TARGETS = 1024
MAX_DELTA_VALUES = 200_000_000   # targets × vertices × 3 of the whole avatar (800 MB of float32)
FLOAT, UINT32, UINT16, UINT8, INT16, INT8 = 5126, 5125, 5123, 5121, 5122, 5120
_DTYPE = {FLOAT: np.float32, UINT32: np.uint32, UINT16: np.uint16, UINT8: np.uint8, INT16: np.int16, INT8: np.int8}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
SPARSE_EPS_POS = 1e-5        # cm: a morph target's vertices that move less are stored as zero
SPARSE_EPS_NRM = 1e-4


def _pad(b: bytes, fill: bytes = b"\0") -> bytes:
    return b + fill * ((4 - len(b) % 4) % 4)


def to_glb(avatar: Avatar, double_sided: bool | None = None) -> bytes:
    """The avatar as GLB bytes (positions, normals, colours, POSITION+NORMAL morph targets)."""
    return pack_glb(*gltf_parts(avatar, double_sided))


def gltf_parts(avatar: Avatar, double_sided: bool | None = None) -> tuple[dict, bytes]:
    """The glTF document (one node, one mesh) and its binary buffer, for :func:`pack_glb`
    (:mod:`.vrm` adds its nodes and extensions to the document first)."""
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
            acc["min"] = [float(v) for v in arr.min(0)] if len(arr) else [0.0] * 3
            acc["max"] = [float(v) for v in arr.max(0)] if len(arr) else [0.0] * 3
        accessors.append(acc)
        return len(accessors) - 1

    V = avatar.vertices.astype(np.float32)
    attrs = {"POSITION": add(V, 34962, FLOAT, "VEC3", True),
             "NORMAL": add(avatar.normals.astype(np.float32), 34962, FLOAT, "VEC3")}
    if avatar.colors is not None:
        attrs["COLOR_0"] = add(avatar.colors.astype(np.float32), 34962, FLOAT, "VEC3")
    idx = avatar.faces.astype(np.uint32).reshape(-1)
    indices = add(idx, 34963, UINT32, "SCALAR")
    nd = avatar.normal_deltas
    nV = len(V)

    def add_sparse(rows: np.ndarray, arr: np.ndarray, minmax: bool) -> int:
        """A sparse accessor: zeros except ``arr[rows]`` (what most morph targets are)."""
        acc = {"componentType": FLOAT, "count": nV, "type": "VEC3"}
        if minmax:
            sub = arr[rows] if len(rows) else np.zeros((1, 3), np.float32)
            acc["min"] = [float(min(0.0, v)) for v in sub.min(0)]
            acc["max"] = [float(max(0.0, v)) for v in sub.max(0)]
        if len(rows):
            iv = add(rows.astype(np.uint32), None, UINT32, "SCALAR")
            vv = add(np.ascontiguousarray(arr[rows], np.float32), None, FLOAT, "VEC3")
            acc["sparse"] = {"count": int(len(rows)),
                             "indices": {"bufferView": accessors[iv]["bufferView"], "componentType": UINT32},
                             "values": {"bufferView": accessors[vv]["bufferView"]}}
            del accessors[vv], accessors[iv]               # only their bufferViews are needed
        accessors.append(acc)
        return len(accessors) - 1

    targets = []
    for d, n in zip(avatar.deltas, nd):
        rows = np.flatnonzero((np.abs(d).max(1) > SPARSE_EPS_POS) | (np.abs(n).max(1) > SPARSE_EPS_NRM))
        if len(rows) < 0.6 * nV:
            targets.append({"POSITION": add_sparse(rows, d, True), "NORMAL": add_sparse(rows, n, False)})
        else:
            targets.append({"POSITION": add(d.astype(np.float32), 34962, FLOAT, "VEC3", True),
                            "NORMAL": add(n.astype(np.float32), 34962, FLOAT, "VEC3")})
    ds = (not cullable(avatar)) if double_sided is None else bool(double_sided)
    prim = {"attributes": attrs, "indices": indices, "mode": 4, "material": 0}
    if targets:
        prim["targets"] = targets
    doc = {
        "asset": {"version": "2.0", "generator": "ez3d", "extras": {"ez3d": {"double_sided": ds}}},
        "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": avatar.name}],
        "meshes": [{"name": avatar.name, "primitives": [prim],
                    "weights": [0.0] * len(targets), "extras": {"targetNames": list(avatar.shape_names)}}],
        "materials": [{"name": "skin", "doubleSided": ds,
                       "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0,
                                                "roughnessFactor": 0.7}}],
        "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": offset}],
    }
    return doc, b"".join(bin_parts)


def pack_glb(doc: dict, binary: bytes) -> bytes:
    """GLB bytes: the JSON chunk and the BIN chunk."""
    binary = _pad(binary)
    js = _pad(json.dumps(doc, separators=(",", ":")).encode(), b" ")
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (struct.pack("<III", GLB_MAGIC, 2, total) + struct.pack("<II", len(js), CHUNK_JSON) + js
            + struct.pack("<II", len(binary), CHUNK_BIN) + binary)


class _Doc:
    """A parsed glTF document and its buffers; :meth:`accessor` decodes one accessor."""

    def __init__(self, doc: dict, buffers: list[memoryview], where: str):
        self.doc, self.buffers, self.where = doc, buffers, where

    def _view(self, i: int) -> tuple[memoryview, int]:
        v = self.doc["bufferViews"][i]
        buf = self.buffers[v.get("buffer", 0)]
        start, length = v.get("byteOffset", 0), v["byteLength"]
        if start + length > len(buf):
            raise ValueError(f"bufferView {i} runs past the end of its buffer")
        return buf[start:start + length], v.get("byteStride", 0)

    def _read(self, view: int, offset: int, comp: int, count: int, n: int) -> np.ndarray:
        data, stride = self._view(view)
        dt = np.dtype(_DTYPE[comp])
        elem = dt.itemsize * n
        if stride and stride != elem:
            if offset + stride * (count - 1) + elem > len(data):
                raise ValueError("accessor runs past the end of its bufferView")
            raw = np.frombuffer(data, np.uint8, len(data) - offset, offset)
            rows = np.lib.stride_tricks.as_strided(raw, (count, elem), (stride, 1))
            return np.ascontiguousarray(rows).view(dt).reshape(count, n)
        return np.frombuffer(data, dt, count * n, offset).reshape(count, n)

    def accessor(self, i: int) -> np.ndarray:
        """Accessor ``i`` as ``(count, components)``: floats as float32 (normalised integers
        mapped to 0..1 or -1..1), indices as their integer type."""
        a = self.doc["accessors"][i]
        comp, n, count = a["componentType"], _NCOMP[a["type"]], a["count"]
        if not isinstance(count, int) or not 0 <= count <= MAX_ELEMENTS:
            raise ValueError(f"accessor {i} has {count!r} elements (at most {MAX_ELEMENTS})")
        if "bufferView" in a:
            arr = self._read(a["bufferView"], a.get("byteOffset", 0), comp, count, n)
        else:
            arr = np.zeros((count, n), _DTYPE[comp])
        sp = a.get("sparse")
        if sp:
            arr = arr.copy()
            k = sp["count"]
            if not isinstance(k, int) or not 0 <= k <= count:
                raise ValueError(f"sparse accessor {i} has {k!r} entries for {count} elements")
            ix = sp["indices"]
            where = self._read(ix["bufferView"], ix.get("byteOffset", 0), ix["componentType"], k, 1)[:, 0]
            vals = self._read(sp["values"]["bufferView"], sp["values"].get("byteOffset", 0), comp, k, n)
            if k and int(where.max()) >= count:
                raise ValueError(f"sparse accessor {i} points past its {count} elements")
            arr[where.astype(np.int64)] = vals
        if a.get("normalized") and comp != FLOAT:
            info = np.iinfo(_DTYPE[comp])
            arr = np.maximum(arr.astype(np.float32) / info.max, -1.0)
        return arr


def _load_doc(p: Path) -> _Doc:
    from .loader import read_bounded
    return parse(read_bounded(p, MAX_GLB_BYTES), str(p), p.parent)


def parse(data: bytes, where: str = "glb", folder: Path | None = None) -> _Doc:
    """A glTF document from GLB bytes (or glTF JSON bytes with ``folder`` for external buffers)."""
    from .loader import AvatarError
    try:
        if len(data) >= 12 and struct.unpack_from("<I", data, 0)[0] == GLB_MAGIC:
            jlen, jtype = struct.unpack_from("<II", data, 12)
            if jtype != CHUNK_JSON:
                raise ValueError("first chunk is not JSON")
            doc = json.loads(data[20:20 + jlen])
            binary = memoryview(b"")
            if 20 + jlen + 8 <= len(data):
                blen, btype = struct.unpack_from("<II", data, 20 + jlen)
                binary = memoryview(data)[28 + jlen: 28 + jlen + blen]
        elif data[:1] in (b"{", b" ", b"\n", b"\t", b"\r"):
            doc, binary = json.loads(data), memoryview(b"")
        else:
            raise AvatarError(f"{where}: not a GLB or glTF file")
        buffers = []
        for i, b in enumerate(doc.get("buffers", [])):
            uri = b.get("uri")
            if uri is None:
                buffers.append(binary)
            elif uri.startswith("data:"):
                buffers.append(memoryview(base64.b64decode(uri.split(",", 1)[1])))
            else:
                if folder is None:
                    raise ValueError(f"buffer {i} is an external file ({uri}) and there is no folder")
                f = (folder / uri).resolve()
                if folder.resolve() not in f.parents:
                    raise ValueError(f"buffer {i} points outside its folder ({uri})")
                buffers.append(memoryview(f.read_bytes()))
        return _Doc(doc, buffers, where)
    except AvatarError:
        raise
    except (KeyError, IndexError, ValueError, struct.error, TypeError, AttributeError, OSError,
            RecursionError) as e:
        raise AvatarError(f"{where}: damaged glTF ({type(e).__name__}: {e})") from None


def read_gltf(path: str | Path) -> Avatar:
    """An :class:`Avatar` from a GLB or glTF file with morph targets."""
    p = Path(path)
    return avatar_from_doc(_load_doc(p), p.stem, str(p))


read_glb = read_gltf


def _target(d: _Doc, target: dict, attr: str, n_vertices: int, where: str, k: int) -> np.ndarray:
    """One morph target's ``attr`` deltas, ``(n_vertices, 3)``; AvatarError when its count differs."""
    from .loader import AvatarError
    a = d.accessor(target[attr]).astype(np.float32)[:, :3]
    if a.shape != (n_vertices, 3):
        raise AvatarError(f"{where}: morph target {k} has {len(a)} {attr} values for {n_vertices} vertices")
    return a


def avatar_from_doc(d: _Doc, name: str, source: str) -> Avatar:
    from .loader import AvatarError
    where = d.where
    try:
        meshes = d.doc.get("meshes") or []
        if not meshes:
            raise AvatarError(f"{where}: holds no mesh")
        mesh = next((m for m in meshes if any(pr.get("targets") for pr in m.get("primitives", []))), meshes[0])
        prims = [pr for pr in mesh.get("primitives", []) if pr.get("mode", 4) == 4 and "POSITION" in pr.get("attributes", {})]
        if not prims:
            raise AvatarError(f"{where}: the mesh has no triangle primitive with positions")
        n_targets = len(prims[0].get("targets", []))
        if n_targets > MAX_TARGETS:
            raise AvatarError(f"{where}: {n_targets} morph targets, more than {MAX_TARGETS}")
        if any(len(pr.get("targets", [])) != n_targets for pr in prims):
            raise AvatarError(f"{where}: the mesh's primitives have different numbers of morph targets")
        names = ((mesh.get("extras") or {}).get("targetNames")
                 or (prims[0].get("extras") or {}).get("targetNames")
                 or [f"target{i}" for i in range(n_targets)])
        if len(names) != n_targets:
            raise AvatarError(f"{where}: {len(names)} target names for {n_targets} morph targets")
        Vs, Fs, Cs, Ds, NDs, base = [], [], [], [], [], 0
        have_nd = all("NORMAL" in t for pr in prims for t in pr.get("targets", [])) and n_targets > 0
        for pr in prims:
            a = pr["attributes"]
            V = d.accessor(a["POSITION"]).astype(np.float32)[:, :3]
            F = (d.accessor(pr["indices"]).reshape(-1) if "indices" in pr else np.arange(len(V))).astype(np.int64)
            if len(F) % 3:
                raise AvatarError(f"{where}: a triangle list whose length is not a multiple of 3")
            if len(F) and (F.max() >= len(V) or F.min() < 0):
                raise AvatarError(f"{where}: an index points past the {len(V)} vertices")
            if "COLOR_0" in a:
                C = d.accessor(a["COLOR_0"]).astype(np.float32)[:, :3]
            else:
                mat = (d.doc.get("materials") or [{}])[pr["material"]] if "material" in pr else {}
                bc = (mat.get("pbrMetallicRoughness") or {}).get("baseColorFactor", [0.8, 0.8, 0.8, 1])
                C = np.tile(np.array(bc[:3], np.float32), (len(V), 1))
            if (base + len(V)) * max(n_targets, 1) * 3 > MAX_DELTA_VALUES:
                raise AvatarError(f"{where}: {n_targets} morph targets of {base + len(V)} vertices is too large")
            if len(C) != len(V):
                raise AvatarError(f"{where}: {len(C)} colours for {len(V)} vertices")
            Vs.append(V)
            Fs.append(F.reshape(-1, 3) + base)
            Cs.append(C)
            Ds.append(np.stack([_target(d, t, "POSITION", len(V), where, k) if "POSITION" in t
                                else np.zeros_like(V) for k, t in enumerate(pr.get("targets", []))]) if n_targets
                      else np.zeros((0, len(V), 3), np.float32))
            if have_nd:
                NDs.append(np.stack([_target(d, t, "NORMAL", len(V), where, k) for k, t in enumerate(pr["targets"])]))
            base += len(V)
        V, F, C = np.concatenate(Vs), np.concatenate(Fs), np.concatenate(Cs)
        D = np.concatenate(Ds, axis=1)
        extras = ((d.doc.get("asset") or {}).get("extras") or {}).get("ez3d") or {}
    except AvatarError:
        raise
    except (KeyError, IndexError, ValueError, TypeError, AttributeError) as e:
        raise AvatarError(f"{where}: damaged glTF ({type(e).__name__}: {e})") from None
    if not (np.all(np.isfinite(V)) and np.all(np.isfinite(D))):
        raise AvatarError(f"{where}: holds NaN or infinite coordinates")
    if len(F) == 0:
        raise AvatarError(f"{where}: the mesh has no triangles")
    meta = {"source": source}
    if "double_sided" in extras:
        meta["double_sided"] = bool(extras["double_sided"])
    try:
        av = Avatar(name, V, F.astype(np.uint32), [str(n) for n in names], D, C, meta=meta)
    except ValueError as e:
        raise AvatarError(f"{where}: {e}") from None
    if have_nd:
        nd = np.concatenate(NDs, axis=1)
        if np.all(np.isfinite(nd)):
            av.set_normal_deltas(nd)
    return av
