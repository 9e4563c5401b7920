"""What real webcams do to the images, optionally: sensor noise, blur, exposure changes,
vignetting, and one camera dropping or delivering late frames.

Spec (``--effects``, setting ``performer_effects``): comma-separated ``key=value``:
``noise`` (std in 8-bit levels), ``blur`` (Gaussian sigma, px), ``exposure`` (auto-exposure
wander: the gain drifts and now and then steps within ±this), ``vignette`` (0..1 corner
darkening), ``drop`` and ``late`` (probability per frame that the ``side`` camera delivers
nothing, or its previous frame again), ``side`` (``right`` default, or ``left``), ``seed``.
Example: ``noise=2,blur=0.6,exposure=0.15,drop=0.02,late=0.02``. Everything is deterministic
for a seed, so a take can be rendered again exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .render import Effects

KEYS = {"noise", "blur", "exposure", "vignette", "drop", "late", "side", "seed"}


@dataclass
class FrameFaults:
    """Effects of both views for one frame, and which side (if any) is dropped or late."""

    left: Effects
    right: Effects
    dropped: str | None = None
    late: str | None = None


class CameraEffects:
    def __init__(self, noise=0.0, blur=0.0, exposure=0.0, vignette=0.0, drop=0.0, late=0.0, side="right", seed=0):
        self.noise, self.blur, self.exposure, self.vignette = float(noise), float(blur), float(exposure), float(vignette)
        self.drop, self.late, self.side, self.seed = float(drop), float(late), side, int(seed)
        for name in ("noise", "blur", "exposure", "vignette", "drop", "late"):
            if getattr(self, name) < 0:
                raise ValueError(f"effect {name} must not be negative")
        if self.drop + self.late > 1 or self.vignette > 1:
            raise ValueError("drop + late and vignette must be at most 1")
        if side not in ("left", "right"):
            raise ValueError(f"effect side must be left or right, not {side!r}")
        self._gain = [1.0, 1.0]
        self._last = -1

    @classmethod
    def parse(cls, spec: str | None) -> "CameraEffects":
        kv = {}
        for item in filter(None, (x.strip() for x in (spec or "").split(","))):
            k, eq, v = item.partition("=")
            k = k.strip()
            if not eq or k not in KEYS:
                raise ValueError(f"effect {item!r}: expected key=value with key one of {', '.join(sorted(KEYS))}")
            kv[k] = v.strip()
        try:
            return cls(**{k: (v if k == "side" else float(v)) for k, v in kv.items()})
        except ValueError as e:
            raise ValueError(f"effects {spec!r}: {e}") from None

    @property
    def active(self) -> bool:
        return any((self.noise, self.blur, self.exposure, self.vignette, self.drop, self.late))

    def frame(self, i: int) -> FrameFaults:
        """The effects of frame ``i`` (call in order for the exposure to wander smoothly)."""
        rng = np.random.default_rng((self.seed, i))
        if self.exposure:
            for c in (0, 1):
                g = self._gain[c] + rng.normal(0, 0.08 * self.exposure)
                if rng.random() < 0.01:                   # auto exposure steps now and then
                    g = 1.0 + rng.uniform(-self.exposure, self.exposure)
                self._gain[c] = float(np.clip(g + 0.02 * (1.0 - g), 1 - self.exposure, 1 + self.exposure))
        views = [Effects(self._gain[c], self.noise, self.blur, self.vignette, float(i * 2 + c)) for c in (0, 1)]
        u = rng.random()
        dropped = self.side if u < self.drop else None
        late = self.side if self.drop <= u < self.drop + self.late else None
        return FrameFaults(views[0], views[1], dropped, late)
