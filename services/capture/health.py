"""The health of each camera as the capture service sees it, pair by pair, whatever the source.

For each side of every pair the source delivers:

- ``missing``: the source gave no image (a camera unplugged or stalled, a dropped frame, a file
  that ended);
- ``late``: the very image it gave last time (a camera that stalls often hands its last buffer
  out again) while the other side delivered a new one. A stale view must not be triangulated against a fresh
  one (the depth would be wrong), so it is left out of the pair, exactly like a missing one;
- ``stalled``: no fresh image for :data:`STALLED_S` or longer (a state, entered and left with a
  log line: the operator sees it in the capture's status and the console).

Fresh images are told from repeats by a CRC of their pixels (about 0.3 ms for 640×480 RGB): a
real camera's sensor noise makes every fresh frame differ. A side that repeats while the other
repeats too, or has no image, is not called late (the whole scene may be still, or a video
holds a frame).
"""
from __future__ import annotations

import logging
import zlib
from dataclasses import dataclass, field

import numpy as np

from .pairing import STALE_S

log = logging.getLogger("ez3d.capture")
SIDES = ("left", "right")
STALLED_S = STALE_S


def fingerprint(img: np.ndarray) -> int:
    """CRC-32 of an image's pixels (no copy for a C-contiguous array)."""
    a = img if img.flags.c_contiguous else np.ascontiguousarray(img)
    return zlib.crc32(memoryview(a).cast("B"))


@dataclass
class SideHealth:
    """One camera's counters and state."""

    side: str
    fresh: int = 0
    missing: int = 0
    late: int = 0
    stalls: int = 0                    # times it entered the stalled state
    state: str = "ok"                  # ok | missing | late | stalled
    last_fresh: float | None = None    # monotonic time of its last fresh image
    bad_since: float | None = None     # when the current run of missing/late images began
    _crc: int | None = field(default=None, repr=False)      # of its image in the previous pair (None: none)

    def describe(self, now: float) -> dict:
        return {"state": self.state, "fresh": self.fresh, "missing": self.missing, "late": self.late,
                "stalls": self.stalls,
                "last_fresh_age_s": None if self.last_fresh is None else round(now - self.last_fresh, 3)}


class CameraHealth:
    """Checks each pair before it is published; see the module docstring."""

    def __init__(self, stalled_s: float = STALLED_S):
        self.stalled_s = stalled_s
        self.sides = {s: SideHealth(s) for s in SIDES}

    def check(self, left: np.ndarray | None, right: np.ndarray | None, now: float):
        """The pair to publish and what was wrong: ``(left, right, faults)`` where a late side is
        replaced by None and ``faults`` maps each side left out to ``missing``, ``late`` or
        ``stalled``."""
        imgs = {"left": left, "right": right}
        crcs = {s: (fingerprint(im) if im is not None else None) for s, im in imgs.items()}
        repeat = {s: crcs[s] is not None and crcs[s] == self.sides[s]._crc for s in SIDES}
        # a side "moved" when its image differs from the one it had in the very previous pair
        moved = {s: crcs[s] is not None and self.sides[s]._crc is not None and not repeat[s] for s in SIDES}
        faults: dict[str, str] = {}
        for s, other in (("left", "right"), ("right", "left")):
            h = self.sides[s]
            if imgs[s] is None:
                h.missing += 1
                kind = "missing"
            elif repeat[s] and moved[other]:
                h.late += 1
                kind = "late"
                imgs[s] = None
            else:
                h.fresh += 1
                h.last_fresh = now
                h._crc = crcs[s]
                if h.state == "stalled":
                    log.info("%s camera is back after %.1f s", s, now - (h.bad_since or now))
                h.state, h.bad_since = "ok", None
                continue
            h._crc = crcs[s]
            if h.bad_since is None:
                h.bad_since = now
            if now - h.bad_since >= self.stalled_s:
                if h.state != "stalled":
                    h.stalls += 1
                    log.warning("%s camera stalled: no fresh image for %.1f s; publishing the other view alone",
                                s, now - h.bad_since)
                h.state = "stalled"
            else:
                h.state = kind
            faults[s] = h.state
        return imgs["left"], imgs["right"], faults

    def describe(self, now: float) -> dict:
        return {s: h.describe(now) for s, h in self.sides.items()}

    def degraded(self) -> list[str]:
        return [s for s, h in self.sides.items() if h.state != "ok"]
