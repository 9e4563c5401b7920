"""OBJ pose sets, as the thesis used them: a folder with a neutral mesh and one OBJ per pose.

- The neutral is the OBJ whose name contains "neutral" (any case), unless ``neutral=`` names
  the file. Every other ``*.obj`` in the folder is a pose, named by its file name
  (``mouthSmile_L.obj`` → ``mouthSmile_L``; :func:`ez3d.shared.names.canonical` maps it to ARKit).
- Triangles come from the neutral only; the poses give vertex positions, in the neutral's
  order (the thesis' fix for exporters that reorder a triangle's vertices). Polygons are split
  into fans.
- Units: the model is in cm. A neutral smaller than 1 unit across is taken as metres, one larger
  than 100 units as millimetres, and scaled (``meta["scale_to_cm"]``).
- Colours: from the materials (``usemtl``): skin, teeth, eyes, lashes get a palette colour
  by name, others their ``Kd`` from the ``.mtl``; helper layers that are meant to be drawn
  see-through (eye occlusion, eye blend, lacrimal fluid) lose their triangles but keep their
  vertices, so vertex order and counts stay the file's.

Every problem raises :class:`~ez3d.renderer.avatar.loader.AvatarError` naming the file (and the
line where it helps): vertex counts that differ, NaN or infinite coordinates, faces that point
at missing vertices, a neutral without faces, absurd sizes.

Parsing uses numpy on whole files (≈ 10 ms for a 27k-vertex pose); a converted ``.npz`` is kept
in ``cache_dir`` (keyed by the files' names, sizes and times) so the next load is a file read.
"""
from __future__ import annotations

import hashlib
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .model import Avatar

log = logging.getLogger("ez3d.avatar")

MAX_OBJ_BYTES = 256 * 1024 * 1024
MAX_VERTICES = 2_000_000
MAX_COORD = 1e6
CACHE_VERSION = 4

# material name keyword → colour (RGB 0..1); the first keyword found in the name wins
PALETTE = (
    ("iris", (0.30, 0.36, 0.42)), ("pupil", (0.03, 0.03, 0.04)), ("sclera", (0.93, 0.92, 0.90)),
    ("eyeball", (0.93, 0.92, 0.90)), ("teeth", (0.92, 0.90, 0.84)), ("tooth", (0.92, 0.90, 0.84)),
    ("gum", (0.62, 0.25, 0.28)), ("tongue", (0.62, 0.25, 0.28)), ("lash", (0.08, 0.06, 0.05)),
    ("brow", (0.22, 0.15, 0.10)), ("hair", (0.22, 0.15, 0.10)), ("lip", (0.72, 0.38, 0.38)),
    ("face", (0.88, 0.70, 0.60)), ("skin", (0.88, 0.70, 0.60)), ("head", (0.88, 0.70, 0.60)),
    ("body", (0.88, 0.70, 0.60)),
)
IRIS_DEG = 30.0             # the iris' angular radius on an eyeball, when the rig does not tell
HIDDEN = ("occlusion", "eyeblend", "lacrimal", "tearline", "shadow")
DEFAULT_COLOR = (0.80, 0.78, 0.76)


@dataclass
class ObjMesh:
    """What one OBJ file holds that a blendshape head needs."""

    path: Path
    vertices: np.ndarray                         # (V, 3) float32
    faces: np.ndarray | None = None              # (F, 3) int64, fan-triangulated, 0-based
    face_material: np.ndarray | None = None      # (F,) int: index into materials (-1: none)
    materials: list[str] = field(default_factory=list)
    mtllib: list[str] = field(default_factory=list)


def _error(msg: str):
    from .loader import AvatarError
    return AvatarError(msg)


def _read_bytes(p: Path) -> bytes:
    from .loader import read_bounded
    return read_bounded(p, MAX_OBJ_BYTES, " for one OBJ")


def _parse_vertices(p: Path, lines: list[bytes]) -> np.ndarray:
    vl = [l[2:] for l in lines if l[:2] == b"v " or l[:2] == b"v\t"]
    if not vl:
        raise _error(f"{p}: no vertices (no 'v x y z' lines)")
    if len(vl) > MAX_VERTICES:
        raise _error(f"{p}: {len(vl)} vertices is more than the {MAX_VERTICES} limit")
    try:
        flat = np.array(b" ".join(vl).split(), dtype=np.float32)
    except ValueError:
        flat = None
    if flat is not None and flat.size % len(vl) == 0 and flat.size // len(vl) >= 3:
        arr = flat.reshape(len(vl), -1)[:, :3]
    else:                                        # ragged (e.g. some lines with colours): line by line
        rows = []
        for k, l in enumerate(vl):
            t = l.split()
            try:
                rows.append([float(t[0]), float(t[1]), float(t[2])])
            except (ValueError, IndexError):
                raise _error(f"{p}: vertex {k + 1} is not 'v x y z': {l[:60]!r}") from None
        arr = np.array(rows, np.float32)
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0])
        raise _error(f"{p}: vertex {bad + 1} has a NaN or infinite coordinate")
    if np.abs(arr).max() > MAX_COORD:
        raise _error(f"{p}: coordinates up to {np.abs(arr).max():.3g}: an absurd size for a head")
    return np.ascontiguousarray(arr)


_SLASH = re.compile(rb"/[^\s]*")


def _parse_faces(p: Path, lines: list[bytes], n_vertices: int):
    faces: list[tuple[int, int, int]] = []
    mats: list[int] = []
    names: list[str] = []
    mtllib: list[str] = []
    current = -1
    for lineno, l in enumerate(lines, 1):
        if l[:7] == b"usemtl ":
            name = l[7:].strip().decode("utf-8", "replace")
            if name not in names:
                names.append(name)
            current = names.index(name)
        elif l[:7] == b"mtllib ":
            mtllib.append(l[7:].strip().decode("utf-8", "replace"))
        elif l[:2] == b"f " or l[:2] == b"f\t":
            try:
                idx = [int(t) for t in _SLASH.sub(b"", l[2:]).split()]
            except ValueError:
                raise _error(f"{p}:{lineno}: face is not 'f a b c ...': {l[:60]!r}") from None
            if len(idx) < 3:
                raise _error(f"{p}:{lineno}: a face needs at least 3 vertices")
            idx = [i - 1 if i > 0 else n_vertices + i for i in idx]      # 1-based; negative: relative
            if min(idx) < 0 or max(idx) >= n_vertices:
                raise _error(f"{p}:{lineno}: face refers to a vertex that does not exist "
                             f"(the file has {n_vertices})")
            for k in range(1, len(idx) - 1):
                faces.append((idx[0], idx[k], idx[k + 1]))
                mats.append(current)
    if not faces:
        raise _error(f"{p}: the neutral mesh has no faces ('f' lines): triangles come from it")
    return np.array(faces, np.int64), np.array(mats, np.int64), names, mtllib


def read_obj(path: str | Path, faces: bool = True) -> ObjMesh:
    """One OBJ: vertices always, faces and materials when ``faces`` (the neutral)."""
    p = Path(path)
    lines = _read_bytes(p).replace(b"\r", b"").split(b"\n")
    V = _parse_vertices(p, lines)
    mesh = ObjMesh(p, V)
    if faces:
        mesh.faces, mesh.face_material, mesh.materials, mesh.mtllib = _parse_faces(p, lines, len(V))
    return mesh


def _mtl_colors(folder: Path, libs: list[str]) -> dict[str, tuple[float, float, float]]:
    out: dict[str, tuple[float, float, float]] = {}
    for lib in libs:
        f = (folder / lib)
        if not f.is_file() or f.stat().st_size > 1 << 20:
            continue
        name = None
        for line in f.read_text("utf-8", "replace").splitlines():
            t = line.split()
            if len(t) >= 2 and t[0] == "newmtl":
                name = t[1]
            elif len(t) >= 4 and t[0] == "Kd" and name:
                try:
                    out[name] = tuple(min(1.0, max(0.0, float(x))) for x in t[1:4])
                except ValueError:
                    pass
    return out


def material_colour(name: str, kd: dict) -> tuple[tuple[float, float, float], bool]:
    """(colour, hidden) of a material from its name (palette) or its ``Kd``."""
    low = name.lower().replace("_", "")
    if any(h in low for h in HIDDEN):
        return DEFAULT_COLOR, True
    for key, col in PALETTE:
        if key in low:
            return col, False
    return kd.get(name, DEFAULT_COLOR), False


def _colours(mesh: ObjMesh) -> tuple[np.ndarray | None, np.ndarray]:
    """Per-vertex colours and the triangles that stay visible."""
    if not mesh.materials:
        return None, mesh.faces
    kd = _mtl_colors(mesh.path.parent, mesh.mtllib)
    looks = [material_colour(m, kd) for m in mesh.materials]
    col = np.tile(np.array(DEFAULT_COLOR, np.float32), (len(mesh.vertices), 1))
    keep = np.ones(len(mesh.faces), bool)
    for i, (c, hidden) in enumerate(looks):
        sel = mesh.face_material == i
        if hidden:
            keep &= ~sel
        else:
            col[mesh.faces[sel].reshape(-1)] = c
    _paint_corneas(mesh, col)
    return col, mesh.faces[keep]


def _paint_corneas(mesh: ObjMesh, col: np.ndarray) -> None:
    """Rigs often model the eyeball (sclera) as a closed sphere over a separate iris that shows
    through a see-through cornea. Drawn opaque, the eye would be all white: paint the eyeball's
    front with the iris' colour (and a pupil) where it covers the iris."""
    verts_of = {i: np.unique(mesh.faces[mesh.face_material == i]) for i in range(len(mesh.materials))}
    low = [m.lower() for m in mesh.materials]
    scleras = [i for i, m in enumerate(low) if "sclera" in m or "eyeball" in m]
    for i, m in enumerate(low):
        if "iris" not in m or not len(verts_of[i]) or not scleras:
            continue
        vi = mesh.vertices[verts_of[i]]
        ci = vi.mean(0)
        s = min(scleras, key=lambda k: np.linalg.norm(mesh.vertices[verts_of[k]].mean(0) - ci) if len(verts_of[k]) else 1e9)
        vs = mesh.vertices[verts_of[s]]
        cs = vs.mean(0)
        R = float(np.median(np.linalg.norm(vs - cs, axis=1)))
        g = ci - cs
        if np.linalg.norm(g) > 0.1 * R:                        # an iris disc in front of the centre
            g /= np.linalg.norm(g)
            d = vi - cs
            r_iris = float(np.max(np.linalg.norm(d - np.outer(d @ g, g), axis=1)))
            theta = math.asin(min(1.0, r_iris / max(R, 1e-9)))
        else:                                                  # a textured inner ball: looks forward,
            g = np.array([0.0, 0.0, 1.0])                      # iris of anatomical size
            theta = math.radians(IRIS_DEG)
        ang = ((vs - cs) @ g) / np.maximum(np.linalg.norm(vs - cs, axis=1), 1e-12)
        col[verts_of[s][ang > math.cos(theta)]] = dict(PALETTE)["iris"]
        col[verts_of[s][ang > math.cos(0.42 * theta)]] = dict(PALETTE)["pupil"]


def find_neutral(folder: Path, neutral: str | None = None) -> Path:
    """The neutral OBJ of ``folder`` (see the module's rules)."""
    if neutral:
        n = Path(neutral)
        n = n if n.is_absolute() or n.exists() else folder / n
        if not n.is_file():
            raise _error(f"{n}: the neutral mesh given does not exist")
        return n
    objs = sorted(q for q in folder.iterdir() if q.suffix.lower() == ".obj")
    cands = [q for q in objs if "neutral" in q.stem.lower()]
    if not objs:
        raise _error(f"{folder}: no .obj files (a pose set is a folder of OBJs)")
    if not cands:
        raise _error(f"{folder}: no OBJ with 'neutral' in its name; name one with --neutral FILE")
    if len(cands) > 1:
        raise _error(f"{folder}: several OBJs look neutral ({', '.join(q.name for q in cands)}); "
                     "choose one with --neutral FILE")
    return cands[0]


def _cache_key(files: list[Path]) -> str:
    h = hashlib.sha1(str(CACHE_VERSION).encode())
    for f in files:
        st = f.stat()
        h.update(f"{f.resolve()}|{st.st_size}|{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:20]


def _scale_for(extent: float) -> float:
    if extent < 1.0:
        return 100.0           # metres
    if extent > 100.0:
        return 0.1             # millimetres
    return 1.0


def load_pose_set(folder: str | Path, neutral: str | None = None, cache_dir: str | Path | None = None) -> Avatar:
    """An :class:`Avatar` from a pose-set folder (see the module's rules)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise _error(f"{folder}: not a folder")
    npath = find_neutral(folder, neutral)
    poses = sorted(q for q in folder.iterdir() if q.suffix.lower() == ".obj" and q.resolve() != npath.resolve())
    files = [npath, *poses]
    cache = None
    if cache_dir:
        cache = Path(cache_dir) / f"{folder.name}-{_cache_key(files)}.npz"
        if cache.is_file():
            try:
                return _from_npz(cache, folder)
            except Exception as e:        # a damaged cache is rebuilt, never trusted
                log.warning("avatar cache %s unusable (%s): rebuilding", cache, e)
    av = _build(folder, npath, poses)
    if cache is not None:
        try:
            _to_npz(av, cache)
        except OSError as e:
            log.warning("cannot write avatar cache %s: %s", cache, e)
    return av


def _build(folder: Path, npath: Path, poses: list[Path]) -> Avatar:
    base = read_obj(npath, faces=True)
    V0 = base.vertices
    extent = float(np.linalg.norm(V0.max(0) - V0.min(0)))
    if extent <= 0:
        raise _error(f"{npath}: every vertex is at the same place")
    names, deltas = [], np.empty((len(poses), len(V0), 3), np.float32)
    for i, q in enumerate(poses):
        m = read_obj(q, faces=False)
        if len(m.vertices) != len(V0):
            raise _error(f"{q}: {len(m.vertices)} vertices, the neutral {npath.name} has {len(V0)}: "
                         "a pose must have the neutral's vertices, in its order")
        d = m.vertices - V0
        worst = float(np.abs(d).max())
        if worst > extent:
            raise _error(f"{q}: moves a vertex by {worst:.3g}, more than the whole head's size ({extent:.3g}): "
                         "another mesh, other units or another vertex order?")
        deltas[i] = d
        names.append(q.stem)
    colours, faces = _colours(base)
    scale = _scale_for(extent)
    av = Avatar(folder.name, V0 * scale, faces.astype(np.uint32), names, deltas * scale, colours,
                meta={"source": str(folder), "neutral": npath.name, "scale_to_cm": scale,
                      "faces_in_file": int(len(base.faces)), "materials": base.materials})
    return av


def _to_npz(av: Avatar, path: Path) -> None:
    from ez3d.shared import atomic
    import io
    buf = io.BytesIO()
    np.savez(buf, vertices=av.vertices, faces=av.faces, deltas=av.deltas, normal_deltas=av.normal_deltas,
             colors=av.colors if av.colors is not None else np.zeros((0, 3), np.float32),
             names=np.array(av.shape_names), meta=np.array(repr(av.meta)))
    atomic.write_bytes(path, buf.getvalue())


def _from_npz(path: Path, folder: Path) -> Avatar:
    import ast
    with np.load(path, allow_pickle=False) as z:
        col = z["colors"]
        av = Avatar(folder.name, z["vertices"], z["faces"], [str(n) for n in z["names"]], z["deltas"],
                    col if len(col) else None, meta=ast.literal_eval(str(z["meta"])))
        av.set_normal_deltas(z["normal_deltas"])
    av.meta["cache"] = str(path)
    return av
