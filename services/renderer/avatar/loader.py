"""Loading an avatar from wherever it comes from: the built-in head, an OBJ pose-set folder, or
a GLB/glTF file with morph targets."""
from __future__ import annotations

from pathlib import Path

from .model import Avatar


class AvatarError(ValueError):
    """An avatar file or folder that cannot be used; the message names the file."""


def load_avatar(path: str | None = None, neutral: str | None = None) -> Avatar:
    if not path or path in ("default", "ez3d-default"):
        from .procedural import build
        return build()
    p = Path(path)
    if p.is_dir():
        from .objset import load_pose_set
        return load_pose_set(p, neutral)
    if p.suffix.lower() in (".glb", ".gltf"):
        from .gltf import read_glb
        return read_glb(p)
    raise AvatarError(f"{path}: not a pose-set folder or a .glb file")
