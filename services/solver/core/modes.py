"""Which solver drives each ARKit shape: ``ratio`` (metric rules, :mod:`.expressions`),
``learned`` (the tracker's fused, per-performer normalised scores, :mod:`.learned`) or ``off``
(held at 0). Selectable per shape at run time.

The defaults are the solver that measured best per shape on the data at hand (see
docs/solver.md): ``learned`` wherever it is at least as good, which is most shapes, and ``ratio``
where the metric rule wins. A shape the ratio solver has no rule for can only be ``learned`` or
``off``.
"""
from __future__ import annotations

from ez3d.shared.names import ARKIT_52, canonical

from .rules import RATIO_SHAPES
from .score_fusion import SCORED
from .tongue import SHAPES as DETECTED

# ``detector``: a detector of our own on the views' images (tongueOut: :mod:`.tongue`).
MODES = ("ratio", "learned", "detector", "off")

# Shapes where the ratio rule measured better than the learned score: ez3d bench expressions, the
# ICT shapes' truth (independent of MediaPipe), all 14 head conditions, three photos, a user's
# calibration (docs/solver.md "The default per shape"). Mean error, ratio against learned: smiles
# 0.043 / 0.041 against 0.064 / 0.056, browInnerUp 0.063 / 0.092, browOuterUp 0.071 / 0.070
# against 0.113 / 0.145, mouthPucker 0.071 / 0.092. jawOpen (0.029 / 0.022) and the blinks
# (0.108 / 0.055) stay learned, as does every shape the bench does not measure.
RATIO_WINS: tuple[str, ...] = ("mouthSmileLeft", "mouthSmileRight", "browInnerUp", "browOuterUpLeft",
                               "browOuterUpRight", "mouthPucker")


def default_mode(shape: str) -> str:
    if shape in RATIO_WINS and shape in RATIO_SHAPES:
        return "ratio"
    if shape in DETECTED:
        return "detector"
    if shape in SCORED:
        return "learned"
    return "ratio" if shape in RATIO_SHAPES else "off"


def allowed(shape: str) -> tuple[str, ...]:
    out = ["detector"] if shape in DETECTED else []
    if shape in RATIO_SHAPES:
        out.append("ratio")
    if shape in SCORED:
        out.append("learned")
    return (*out, "off")


class SolverModes:
    """The mode of every ARKit shape; :meth:`set` validates (``KeyError`` for an unknown shape,
    ``ValueError`` for a mode the shape cannot take)."""

    def __init__(self, overrides: dict[str, str] | None = None):
        self.mode: dict[str, str] = {s: default_mode(s) for s in ARKIT_52}
        for s, m in (overrides or {}).items():
            self.set(s, m)

    @staticmethod
    def shape_name(shape: str) -> str:
        name = canonical(shape) if isinstance(shape, str) else None
        if name is None:
            raise KeyError(shape)
        return name

    def set(self, shape: str, mode: str) -> str:
        name = self.shape_name(shape)
        if mode not in allowed(name):
            raise ValueError(f"{name} can be {', '.join(allowed(name))}, not {mode!r}")
        self.mode[name] = mode
        return name

    def reset(self) -> None:
        self.mode = {s: default_mode(s) for s in ARKIT_52}

    def describe(self) -> dict:
        return {s: {"mode": m, "default": default_mode(s), "allowed": list(allowed(s))} for s, m in self.mode.items()}

    def overrides(self) -> dict[str, str]:
        return {s: m for s, m in self.mode.items() if m != default_mode(s)}
