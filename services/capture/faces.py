"""Real face photos that ship inside dependencies (no download): the default performers."""
from __future__ import annotations

import numpy as np


def builtin_photo(name: str = "astronaut") -> np.ndarray:
    """RGB ``(H, W, 3) uint8``: ``astronaut`` (scikit-image) or ``grace_hopper`` (matplotlib)."""
    if name == "astronaut":
        from skimage import data
        return np.ascontiguousarray(data.astronaut()[..., :3])
    if name == "grace_hopper":
        import matplotlib.cbook
        import matplotlib.image
        with matplotlib.cbook.get_sample_data("grace_hopper.jpg") as f:
            return np.ascontiguousarray(matplotlib.image.imread(f, format="jpg")[..., :3])
    raise ValueError(f"unknown built-in photo {name!r} (astronaut, grace_hopper)")


def load_photo(path_or_name: str | None) -> np.ndarray:
    """A built-in photo by name, or an image file; ValueError with the reason otherwise."""
    if not path_or_name:
        return builtin_photo()
    if path_or_name in ("astronaut", "grace_hopper"):
        return builtin_photo(path_or_name)
    import cv2
    img = cv2.imread(path_or_name, cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path_or_name}: not a readable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
