"""Loading an avatar from wherever it comes from: the built-in head, an OBJ pose-set folder, or
a GLB/glTF file with morph targets. One :class:`~.model.Avatar` comes out of each."""
from __future__ import annotations

from pathlib import Path

from .model import Avatar

DEFAULT = "default"


class AvatarError(ValueError):
    """An avatar file or folder that cannot be used; the message names the file."""


def load_avatar(path: str | Path | None = None, neutral: str | None = None,
                cache_dir: str | Path | None = None) -> Avatar:
    """The avatar at ``path``: ``None``/``"default"`` is EZ3D's own head, a folder a pose set
    (``neutral`` names its neutral OBJ when the name does not say it), a ``.glb``/``.gltf`` a glTF
    file. ``cache_dir`` keeps converted pose sets for a fast next load."""
    if not path or str(path) in (DEFAULT, "ez3d-default"):
        from .procedural import build
        return build()
    p = Path(path)
    if not p.exists():
        raise AvatarError(f"{p}: no such file or folder")
    if p.is_dir():
        from .objset import load_pose_set
        return load_pose_set(p, neutral, cache_dir)
    if p.suffix.lower() in (".glb", ".gltf"):
        from .gltf import read_gltf
        return read_gltf(p)
    if p.suffix.lower() == ".obj":
        raise AvatarError(f"{p}: one OBJ is a single pose; give the folder of the pose set")
    raise AvatarError(f"{p}: not a pose-set folder or a .glb/.gltf file")
