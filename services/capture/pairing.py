"""Pairing frames of two free-running cameras by capture time."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STALE_S = 0.5     # a camera whose newest frame is older than this is treated as stalled


@dataclass
class Pair:
    left: np.ndarray | None
    right: np.ndarray | None
    t: float
    problems: list[tuple[str, str]] = field(default_factory=list)   # (side, "stalled" | "skew")


def pick_pair(a, b, max_skew_s: float, now: float) -> Pair:
    """Two newest ``(image, t, n)`` tuples (or None) → a :class:`Pair` stamped with the older
    time. A side that is missing, stalled or too far apart in time is left out and reported."""
    problems = []
    sides = {"left": a, "right": b}
    for side, f in sides.items():
        if f is None or now - f[1] > STALE_S:
            problems.append((side, "stalled"))
            sides[side] = None
    a, b = sides["left"], sides["right"]
    if a is not None and b is not None and abs(a[1] - b[1]) > max_skew_s:
        late = "left" if a[1] < b[1] else "right"
        problems.append((late, "skew"))
        if late == "left":
            a = None
        else:
            b = None
    times = [f[1] for f in (a, b) if f is not None]
    return Pair(a[0] if a else None, b[0] if b else None, min(times) if times else now, problems)
