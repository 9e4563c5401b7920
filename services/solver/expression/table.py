"""Expression calibration: each performer's neutral and peak of every rule's feature (the
``ratio`` solver, cm) and of every tracker score (the ``learned`` solver).

The thesis did this by hand: it printed distances while the performer held each pose and pasted
the numbers into the code (Table 4.5). Here there are three ways, all robust (medians and
percentiles over many frames, never one frame):

- :class:`Wizard`, the guided calibration (driven over REST): "hold neutral" for N frames, then
  each pose in turn (smile, open mouth, raise brows, close eyes, ...). Neutral = the median over
  the neutral frames; a pose's peak = the 80th percentile of the feature's travel in the pose's
  direction over its frames (robust to the frames where the performer is still getting there and
  to single-frame glitches). A pose that moved a feature less than the rule's minimum span (or
  three times the neutral noise) is reported ``weak`` and leaves that row as it was.
- :class:`AutoCalibrator`, for a new performer without the wizard: a running robust range
  (percentiles over a sliding window) with a slowly decaying peak.
- :func:`calibrate_offline`, the two-pass variant for recorded takes: first pass distances and
  scores of every frame (the pipeline's results), then the resting frames (where no rule is
  active), then robust neutral and peak per rule from the whole take.

The result of each is an :class:`ExpressionCalibration`, saved in performer profiles
(:mod:`ez3d.solver.store.profiles`). Pure numpy: no I/O.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from ez3d.solver.core import rules as X
from ez3d.solver.core.score_fusion import SCORED
from ez3d.solver.core.tongue import SHAPES as DETECTED

VERSION = 1
SOURCES = ("default", "wizard", "auto", "offline", "manual")
MEASURED = ("wizard", "offline", "manual")       # rows the auto-calibration leaves alone
# The scores a calibration holds (its ``learned`` rows): the tracker's and the detectors' (tongueOut).
SCORE_ROWS: tuple[str, ...] = SCORED + DETECTED


@dataclass
class Entry:
    """One calibrated row: ``neutral`` and ``peak`` (the feature's value, or the tracker's
    score), where they came from, over how many frames, and the neutral's noise (robust std)."""

    neutral: float
    peak: float
    source: str = "default"
    n_neutral: int = 0
    n_peak: int = 0
    noise: float | None = None

    def to_dict(self) -> dict[str, Any]:
        d = {"neutral": round(float(self.neutral), 5), "peak": round(float(self.peak), 5), "source": self.source,
             "n_neutral": int(self.n_neutral), "n_peak": int(self.n_peak)}
        if self.noise is not None and math.isfinite(self.noise):
            d["noise"] = round(float(self.noise), 5)
        return d

    @classmethod
    def from_dict(cls, d: Any, where: str) -> "Entry":
        if not isinstance(d, dict):
            raise ValueError(f"{where}: must be an object with neutral and peak")
        try:
            n, p = float(d["neutral"]), float(d["peak"])
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"{where}: neutral and peak must be numbers") from None
        if not (math.isfinite(n) and math.isfinite(p)) or abs(n) > 1e3 or abs(p) > 1e3:
            raise ValueError(f"{where}: neutral and peak must be finite and within ±1000")
        src = d.get("source", "manual")
        if src not in SOURCES:
            src = "manual"
        noise = d.get("noise")
        return cls(n, p, src, int(d.get("n_neutral") or 0), int(d.get("n_peak") or 0),
                   float(noise) if isinstance(noise, (int, float)) and math.isfinite(noise) else None)


def default_ratio() -> dict[str, Entry]:
    return {r.name: Entry(r.neutral, r.peak) for r in X.RULES}


def default_learned() -> dict[str, Entry]:
    return {s: Entry(0.0, 1.0) for s in SCORE_ROWS}


@dataclass
class ExpressionCalibration:
    """A performer's calibration for both solvers. ``ratio``: ``{rule: Entry}`` (feature units,
    cm for distances); ``learned``: ``{shape: Entry}`` (tracker or detector score, 0..1)."""

    ratio: dict[str, Entry] = field(default_factory=default_ratio)
    learned: dict[str, Entry] = field(default_factory=default_learned)
    source: str = "default"
    created: str = ""

    def ratio_table(self) -> dict[str, tuple[float, float]]:
        return {k: (e.neutral, e.peak) for k, e in self.ratio.items()}

    def learned_table(self) -> dict[str, tuple[float, float]]:
        return {k: (e.neutral, e.peak) for k, e in self.learned.items()}

    def copy(self) -> "ExpressionCalibration":
        return ExpressionCalibration.from_dict(self.to_dict())

    def rows(self) -> list[dict[str, Any]]:
        """The table like the thesis' Table 4.5: one row per rule, with d_min/d_max (cm) and the
        direction (neutral → peak)."""
        out = []
        for r in X.RULES:
            e = self.ratio.get(r.name) or Entry(r.neutral, r.peak)
            f = X.FEATURES[r.feature]
            out.append({"pose": r.name, "feature": r.feature, "shapes": list(r.shapes), "unit": f.unit,
                        "d_min": round(min(e.neutral, e.peak), 4), "d_max": round(max(e.neutral, e.peak), 4),
                        "neutral": round(e.neutral, 4), "peak": round(e.peak, 4), "source": e.source,
                        "n_neutral": e.n_neutral, "n_peak": e.n_peak, "thesis": r.thesis,
                        "noise": None if e.noise is None else round(e.noise, 4)})
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"version": VERSION, "source": self.source, "created": self.created,
                "ratio": {k: e.to_dict() for k, e in self.ratio.items()},
                "learned": {k: e.to_dict() for k, e in self.learned.items()}}

    @classmethod
    def from_dict(cls, d: Any, where: str = "calibration") -> "ExpressionCalibration":
        """Validate and build; unknown rules/shapes are refused, missing ones get defaults."""
        if not isinstance(d, dict):
            raise ValueError(f"{where}: not an object")
        if d.get("version", VERSION) != VERSION:
            raise ValueError(f"{where}: version {d.get('version')!r}, this build reads version {VERSION}")
        cal = cls(source=d.get("source", "manual") if d.get("source") in SOURCES else "manual",
                  created=str(d.get("created", ""))[:40])
        for part, known in (("ratio", X.RULES_BY_NAME), ("learned", set(SCORE_ROWS))):
            rows = d.get(part, {})
            if not isinstance(rows, dict):
                raise ValueError(f"{where}: {part} must be an object {{name: {{neutral, peak}}}}")
            for k, v in rows.items():
                if k not in known:
                    raise ValueError(f"{where}: {part} has unknown entry {str(k)[:40]!r}")
                getattr(cal, part)[k] = Entry.from_dict(v, f"{where}: {part}.{k}")
        return cal


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")
