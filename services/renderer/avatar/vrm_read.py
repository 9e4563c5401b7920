"""Reading VRM files (VRM 1.0 ``VRMC_vrm`` and VRM 0.x ``VRM``) into one :class:`~.model.Avatar`.

A VRM model is usually several meshes (face, eyes, teeth, hair, body) with morph targets on
some of them, placed by a node hierarchy. Here every triangle primitive of every mesh node in
the scene is merged into one vertex array, placed by its node's world transform, or a skinned
mesh's by its skin in the rest pose (:func:`~.vrm_pose.skin_rest`), each vertex keeping its
weights on the head, neck and eye bones (:func:`~.vrm_pose.group_weights`). Metres become cm, and a 0.x model (which faces −z) is turned 180° about y so
that it faces +z as every EZ3D avatar does.

The avatar's shapes are the model's **expressions**: each preset (by its VRM 1.0 name:
``happy``, ``aa``, ``blinkLeft``, ...; 0.x names are translated) and each custom expression
becomes one shape, the sum of its morph-target binds at their weights, over all the meshes it
binds. Morph targets that no expression covers are kept as shapes too when their name is an
ARKit one (a perfect-sync model whose meshes carry ``jawOpen`` ... without expressions).

Weights then reach them by name (:class:`~.model.WeightMap`): when the model has ARKit-named
expressions or morphs ("perfect sync") the 52 drive them one to one; otherwise the presets are
driven from the 52 through :mod:`.vrm_presets` (``meta["weights_via"] = "vrm_presets"``, also
when the presets bind no morph). Kept beside them:

- ``meta["vrm"]["expressions"]``: ``isBinary`` and the override rules (the
  :class:`~.model.WeightMap` applies them, :mod:`.vrm_rules`);
- ``meta["vrm"]["material_binds"]``: the expressions' material-colour and texture-transform
  binds (:mod:`.materials`);
- ``meta["surfaces"]``: ``materials`` (base colour factor and texture with its texture
  transform, alpha mode, MToon's shade), ``draws`` (each primitive's run of faces and its
  material) and ``images`` (decoded); and ``uvs`` (the UV set the base texture names); the vertex
  colours are COLOR_0 alone (white without it), the factor is applied when drawn;
- ``meta["vrm"]["head"]``: how much each vertex hangs on the head, neck and eye bones
  (:mod:`.vrm_pose`), and ``meta["vrm"]["lookAt"]``: its type and range maps (:mod:`.vrm_look`);
- ``meta["vrm"]["meta"]``: the file's own meta object (:func:`~.loader.load_avatar` refuses
  what :mod:`.vrm_meta` refuses).

Not drawn on the desktop: any bone but the neck, head and eyes moving (the body stays in its
rest pose), spring bones, outlines, MToon's rim, matcap, emission and UV animation, normal maps,
textures other than the base colour's.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ez3d.shared.names import canonical

from .gltf import MAX_DELTA_VALUES, MAX_GLB_BYTES, MAX_TARGETS, _Doc, parse
from .materials import decode_image, material_binds, read_material
from .model import Avatar
from .vrm_look import look_spec
from .vrm_pose import GROUPS, bone_group, group_weights, head_parts, human_bones, skin_rest
from .vrm_presets import FROM_VRM0, PRESETS

M_TO_CM = 100.0
_RULES = ("isBinary", "overrideBlink", "overrideLookAt", "overrideMouth")


def _local(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], float).reshape(4, 4).T
    m = np.eye(4)
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, :3] *= np.asarray(node.get("scale", (1.0, 1.0, 1.0)), float)[None, :]
    m[:3, 3] = node.get("translation", (0.0, 0.0, 0.0))
    return m


def world_matrices(doc: dict) -> dict[int, np.ndarray]:
    """``{node: 4×4 world matrix}`` for the nodes of the default scene (all roots without one)."""
    nodes = doc.get("nodes") or []
    scenes = doc.get("scenes") or []
    if scenes:
        roots = scenes[doc.get("scene", 0)].get("nodes", [])
    else:
        children = {c for n in nodes for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    out: dict[int, np.ndarray] = {}
    stack = [(int(r), np.eye(4)) for r in roots]
    while stack:
        i, parent = stack.pop()
        if i in out or len(out) > len(nodes):
            raise ValueError(f"node {i} is reached twice (a cycle in the node tree)")
        out[i] = parent @ _local(nodes[i])
        stack.extend((int(c), out[i]) for c in nodes[i].get("children", []))
    return out


class _Parts:
    """The merged vertex arrays and, per (node, morph target), where its deltas go."""

    def __init__(self):
        self.V, self.F, self.C, self.UV, self.G = [], [], [], [], []
        self.n = 0
        self.materials: dict[int | None, int] = {}      # file's material -> index in :attr:`mats`
        self.mats: list[dict] = []
        self.draws: list[list[int]] = []                # [material, first face, faces]
        self.faces = 0
        self.targets: dict[tuple[int, int], list[tuple[int, np.ndarray]]] = {}
        self.target_names: dict[tuple[int, int], str] = {}
        self.double_sided = False

    def add_node(self, d: _Doc, node: int, mesh: dict, M: np.ndarray, group: int, skin: tuple | None = None) -> None:
        """Adds ``mesh``'s triangle primitives placed by ``M``, hanging wholly on ``group``, or
        (``skin``: ``(rest matrices per joint, group per joint)``) skinned to its joints."""
        lin, off = M[:3, :3], M[:3, 3]
        names = (mesh.get("extras") or {}).get("targetNames")
        for pr in mesh.get("primitives", []):
            a = pr.get("attributes", {})
            if pr.get("mode", 4) != 4 or "POSITION" not in a:
                continue
            V = d.accessor(a["POSITION"]).astype(np.float64)[:, :3]
            F = (d.accessor(pr["indices"]).reshape(-1) if "indices" in pr else np.arange(len(V))).astype(np.int64)
            if len(F) % 3 or (len(F) and (F.max() >= len(V) or F.min() < 0)):
                raise ValueError(f"mesh {mesh.get('name')!r}: bad triangle indices")
            key = int(pr["material"]) if "material" in pr else None
            if key not in self.materials:
                self.materials[key] = len(self.mats)
                self.mats.append(read_material(d.doc, key))
            mat = self.mats[self.materials[key]]
            self.double_sided |= mat["double"]
            if "COLOR_0" in a:
                C = d.accessor(a["COLOR_0"]).astype(np.float32)[:, :3]
            else:                                       # the material's factor is applied when drawn
                C = np.ones((len(V), 3), np.float32)
            uv = a.get(f"TEXCOORD_{mat['texcoord']}")
            UV = d.accessor(uv).astype(np.float32)[:, :2] if uv is not None else np.zeros((len(V), 2), np.float32)
            if len(UV) != len(V) or len(C) != len(V):
                raise ValueError(f"mesh {mesh.get('name')!r}: attributes of different lengths")
            if skin is not None and "JOINTS_0" in a and "WEIGHTS_0" in a:
                J = d.accessor(a["JOINTS_0"]).astype(np.int64)[:, :4]
                Wj = d.accessor(a["WEIGHTS_0"]).astype(np.float64)[:, :4]
                if J.shape != Wj.shape or len(J) != len(V) or (J.size and (J.min() < 0 or J.max() >= len(skin[0]))):
                    raise ValueError(f"mesh {mesh.get('name')!r}: bad joints or weights")
                Mv = skin_rest(J, Wj, skin[0])
                V = np.einsum("nij,nj->ni", Mv[:, :3, :3], V) + Mv[:, :3, 3]
                self.G.append(group_weights(J, Wj, skin[1]))
            else:
                Mv = None
                self.G.append(np.eye(len(GROUPS), dtype=np.float32)[np.full(len(V), group if skin is None else 0)])
            if np.linalg.det(lin) < 0:                  # a mirroring node turns the winding over
                F = F.reshape(-1, 3)[:, ::-1].reshape(-1)
            self.V.append(V @ lin.T + off)
            self.F.append(F.reshape(-1, 3) + self.n)
            self.C.append(C)
            self.UV.append(UV)
            m = self.materials[key]
            if self.draws and self.draws[-1][0] == m:
                self.draws[-1][2] += len(F) // 3
            else:
                self.draws.append([m, self.faces, len(F) // 3])
            self.faces += len(F) // 3
            tnames = names or (pr.get("extras") or {}).get("targetNames") or []
            for k, t in enumerate(pr.get("targets", [])):
                if k >= MAX_TARGETS:
                    raise ValueError(f"more than {MAX_TARGETS} morph targets")
                if "POSITION" not in t:
                    continue
                D = d.accessor(t["POSITION"]).astype(np.float64)[:, :3]
                if D.shape != V.shape:
                    raise ValueError(f"morph target {k} has {len(D)} values for {len(V)} vertices")
                if Mv is not None:
                    D = np.einsum("nij,nj->ni", Mv[:, :3, :3], D)
                self.targets.setdefault((node, k), []).append((self.n, D @ lin.T))
                self.target_names.setdefault((node, k), str(tnames[k]) if k < len(tnames)
                                             else f"{mesh.get('name', 'mesh')}.{k}")
            self.n += len(V)


def _expressions(ext: dict, version: int, doc: dict) -> dict[str, dict]:
    """``{name: {"binds": [(node, index, weight 0..1)], rules...}}`` from either version."""
    out: dict[str, dict] = {}
    if version == 1:
        ex = ext.get("expressions") or {}
        for group in ("preset", "custom"):
            for name, e in (ex.get(group) or {}).items():
                if group == "custom" and name in out:
                    continue                                    # a custom may not shadow a preset
                out[name] = {"binds": [(int(b["node"]), int(b["index"]), float(b.get("weight", 1.0)))
                                       for b in e.get("morphTargetBinds") or []],
                             **{r: e[r] for r in _RULES if r in e}, "preset": group == "preset"}
        return out
    mesh_nodes: dict[int, list[int]] = {}
    for i, n in enumerate(doc.get("nodes") or []):
        if "mesh" in n:
            mesh_nodes.setdefault(int(n["mesh"]), []).append(i)
    for g in (ext.get("blendShapeMaster") or {}).get("blendShapeGroups") or []:
        preset = str(g.get("presetName", "unknown")).lower()
        name = FROM_VRM0.get(preset) or str(g.get("name") or preset)
        if name in out:
            continue
        binds = [(node, int(b["index"]), float(b.get("weight", 100.0)) / 100.0)
                 for b in g.get("binds") or [] for node in mesh_nodes.get(int(b["mesh"]), [])]
        out[name] = {"binds": binds, "isBinary": bool(g.get("isBinary", False)), "preset": name in PRESETS}
    return out


def _meta(ext: dict, version: int) -> dict:
    m = ext.get("meta") or {}
    if version == 1:
        return {"title": m.get("name", ""), "authors": list(m.get("authors") or []),
                "licenseUrl": m.get("licenseUrl", ""), "avatarPermission": m.get("avatarPermission", "onlyAuthor"),
                "commercialUsage": m.get("commercialUsage", "personalNonProfit")}
    return {"title": m.get("title", ""), "authors": [m["author"]] if m.get("author") else [],
            "licenseUrl": m.get("otherLicenseUrl", "") or m.get("licenseName", ""),
            "avatarPermission": m.get("allowedUserName", "OnlyAuthor"),
            "commercialUsage": m.get("commercialUssageName", "Disallow")}


def avatar_from_vrm(d: _Doc, name: str, source: str) -> Avatar:
    """The :class:`Avatar` of a parsed VRM document (see the module)."""
    from .loader import AvatarError
    where = d.where
    exts = d.doc.get("extensions") or {}
    if "VRMC_vrm" in exts:
        version, ext = 1, exts["VRMC_vrm"]
    elif "VRM" in exts:
        version, ext = 0, exts["VRM"]
    else:
        raise AvatarError(f"{where}: a glTF file without the VRMC_vrm (1.0) or VRM (0.x) extension")
    try:
        parts = _Parts()
        world = world_matrices(d.doc)
        bones = human_bones(ext, version)
        group = bone_group(d.doc, bones)
        for i in sorted(world):
            node = d.doc["nodes"][i]
            if "mesh" in node:
                skin = _skin(d, d.doc["skins"][node["skin"]], world, group) if "skin" in node else None
                M = np.eye(4) if skin is not None else world[i]      # skinned: its joints place it
                parts.add_node(d, i, d.doc["meshes"][node["mesh"]], M, group(i), skin)
        if not parts.V:
            raise AvatarError(f"{where}: holds no mesh with triangles")
        exprs = _expressions(ext, version, d.doc)
        look = look_spec(ext, version)
        binds = material_binds(ext, version, d.doc)
        images = {}
        for m in parts.mats:
            if m["texture"] is not None and m["texture"]["image"] not in images:
                images[m["texture"]["image"]] = decode_image(_image_bytes(d, m["texture"]["image"]))
    except AvatarError:
        raise
    except (KeyError, IndexError, ValueError, TypeError, AttributeError) as e:
        raise AvatarError(f"{where}: damaged VRM ({type(e).__name__}: {e})") from None
    n = parts.n
    turn = np.array([-1.0, 1.0, -1.0] if version == 0 else [1.0, 1.0, 1.0]) * M_TO_CM
    shapes: list[tuple[str, list[tuple[int, np.ndarray, float]]]] = []
    covered = set()
    for ename, e in exprs.items():
        terms = [(off, D, w) for node, k, w in e["binds"] for off, D in parts.targets.get((node, k), [])]
        if terms:
            shapes.append((ename, terms))
            covered.add(canonical(ename) or ename)
    by_name: dict[str, list] = {}
    for key, tname in parts.target_names.items():
        c = canonical(tname)
        if c is not None and c not in covered:
            by_name.setdefault(tname, []).extend((off, D, 1.0) for off, D in parts.targets[key])
    shapes += list(by_name.items())
    if len(shapes) * n * 3 > MAX_DELTA_VALUES:
        raise AvatarError(f"{where}: {len(shapes)} shapes of {n} vertices is too large")
    deltas = np.zeros((len(shapes), n, 3), np.float32)
    for s, (_, terms) in enumerate(shapes):
        for off, D, w in terms:
            deltas[s, off:off + len(D)] += (w * D * turn).astype(np.float32)
    V = (np.concatenate(parts.V) * turn).astype(np.float32)
    F = np.concatenate(parts.F)
    if not (np.all(np.isfinite(V)) and np.all(np.isfinite(deltas))):
        raise AvatarError(f"{where}: holds NaN or infinite coordinates")
    if len(F) == 0:
        raise AvatarError(f"{where}: the meshes have no triangles")
    names = [s for s, _ in shapes]
    meta = {"source": source, "vrm": {"version": "1.0" if version else "0.x", **_meta(ext, version),
                                      "meta": ext.get("meta"),
                                      "expressions": {k: {r: v[r] for r in _RULES if r in v}
                                                      for k, v in exprs.items()}}}
    if look is not None:
        meta["vrm"]["lookAt"] = look
    if binds:
        meta["vrm"]["material_binds"] = binds
    meta["surfaces"] = {"materials": parts.mats, "draws": parts.draws, "images": images}
    head = head_parts(np.concatenate(parts.G), world, bones, turn)
    if head is not None:
        meta["vrm"]["head"] = head
    if parts.double_sided:
        meta["double_sided"] = True
    if not any(canonical(s) for s in names) and any(s in PRESETS for s in exprs):
        meta["weights_via"] = "vrm_presets"
    try:
        return Avatar(name, V, F.astype(np.uint32), names, deltas, np.concatenate(parts.C),
                      np.concatenate(parts.UV), meta=meta)
    except ValueError as e:
        raise AvatarError(f"{where}: {e}") from None


def _skin(d: _Doc, skin: dict, world: dict, group) -> tuple[np.ndarray, np.ndarray]:
    """``(rest, groups)``: per joint ``world · inverseBindMatrix`` and its :data:`GROUPS` index."""
    joints = [int(j) for j in skin["joints"]]
    if "inverseBindMatrices" in skin:
        ibm = d.accessor(skin["inverseBindMatrices"]).astype(np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)
        if len(ibm) < len(joints):
            raise ValueError(f"a skin with {len(joints)} joints has {len(ibm)} inverse bind matrices")
    else:
        ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    rest = np.stack([world.get(j, np.eye(4)) @ ibm[k] for k, j in enumerate(joints)])
    return rest, np.array([group(j) for j in joints], np.int64)


def _image_bytes(d: _Doc, i: int) -> bytes:
    img = d.doc["images"][i]
    if "bufferView" in img:
        data, _ = d._view(int(img["bufferView"]))
        return bytes(data)
    uri = img.get("uri", "")
    if uri.startswith("data:"):
        import base64
        return base64.b64decode(uri.split(",", 1)[1])
    raise ValueError(f"image {i} is an external file ({uri[:60]}), which a .vrm may not hold")


def read_vrm(path: str | Path) -> Avatar:
    """An :class:`Avatar` from a ``.vrm`` file (VRM 1.0 or 0.x)."""
    from .loader import read_bounded
    p = Path(path)
    return avatar_from_vrm(parse(read_bounded(p, MAX_GLB_BYTES), str(p), p.parent), p.stem, str(p))
