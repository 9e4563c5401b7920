"""The running robust expression calibration for a performer nobody calibrated
(:class:`AutoCalibrator`)."""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from ez3d.solver.core import rules as X
from ez3d.solver.expression.poses import _direction, _percentiles
from ez3d.solver.expression.table import SCORE_ROWS, Entry, ExpressionCalibration, MEASURED, _now


# -- auto-calibration -----------------------------------------------------------------------------
class AutoCalibrator:
    """Running robust calibration for a performer nobody calibrated.

    Keeps the last ``window_s`` of features and scores; every ``every_s`` it sets each rule's
    neutral to a robust percentile of its feature where the resting face sits (``low`` rest: the
    5th, ``high``: the 95th, ``mid``: the median; see :class:`~ez3d.solver.core.rules.Rule`) and
    its peak to the 99th percentile travel in the rule's direction, but never below what the
    peak was, decaying by ``decay_per_s`` (a fraction of the travel per second), nor below half
    the default span (so a still face does not turn noise into expressions). Learned scores: the
    neutral is their 5th percentile, the peak as for rules with a floor of 0.3.

    Until ``warmup_s`` of frames have come in, :meth:`calibration` returns ``base``; after, rows
    the base measured (wizard, offline, by hand) keep their values and the rest run.
    """

    def __init__(self, base: ExpressionCalibration | None = None, window_s: float = 30.0, every_s: float = 0.5,
                 decay_per_s: float = 0.01, warmup_s: float = 2.0, max_rate: float = 60.0):
        self.base = base or ExpressionCalibration()
        self.window_s, self.every_s, self.decay_per_s, self.warmup_s = window_s, every_s, decay_per_s, warmup_s
        self._feat_names = sorted({r.feature for r in X.RULES})
        self._t: deque[float] = deque(maxlen=int(window_s * max_rate))
        self._f: deque[np.ndarray] = deque(maxlen=int(window_s * max_rate))
        self._s: deque[np.ndarray] = deque(maxlen=int(window_s * max_rate))
        self._travel: dict[str, float] = {}
        self._last_update: float | None = None
        self._cal: ExpressionCalibration | None = None
        self._merged: tuple[ExpressionCalibration, ExpressionCalibration] | None = None

    def reset(self) -> None:
        self._t.clear(); self._f.clear(); self._s.clear()
        self._travel.clear()
        self._last_update, self._cal, self._merged = None, None, None

    @property
    def warm(self) -> bool:
        return len(self._t) >= 2 and self._t[-1] - self._t[0] >= self.warmup_s

    def update(self, t: float, feats: dict[str, float], scores: dict[str, float]) -> None:
        self._t.append(t)
        self._f.append(np.array([feats.get(n, np.nan) for n in self._feat_names], float))
        self._s.append(np.array([scores.get(n, np.nan) for n in SCORE_ROWS], float))
        while self._t and t - self._t[0] > self.window_s:
            self._t.popleft(); self._f.popleft(); self._s.popleft()
        if self.warm and (self._last_update is None or t - self._last_update >= self.every_s):
            dt = 0.0 if self._last_update is None else t - self._last_update
            self._last_update = t
            self._recompute(dt)

    def _recompute(self, dt: float) -> None:
        F = np.array(self._f)
        S = np.array(self._s)
        if len(F) < 3:
            return
        qs = (1, 5, 50, 95, 99)
        pf = dict(zip(qs, _percentiles(F, qs)))
        col = {n: i for i, n in enumerate(self._feat_names)}
        cal = ExpressionCalibration(source="auto", created=_now())
        keep = 1.0 - min(1.0, self.decay_per_s * dt)
        for r in X.RULES:
            i = col[r.feature]
            n = float(pf[{"low": 5, "high": 95}.get(r.rest, 50)][i])
            if not math.isfinite(n):
                cal.ratio[r.name] = self.base.ratio.get(r.name, Entry(r.neutral, r.peak))
                continue
            sign = _direction(r)
            now_travel = float(pf[99][i] - n) if sign > 0 else float(n - pf[1][i])
            floor = 0.5 * abs(r.peak - r.neutral)
            travel = max(now_travel, self._travel.get(r.name, 0.0) * keep, floor)
            self._travel[r.name] = travel
            cal.ratio[r.name] = Entry(n, n + sign * travel, "auto", len(F), len(F))
        if len(S) >= 3:
            p5, p99 = _percentiles(S, (5, 99))
            for j, s in enumerate(SCORE_ROWS):
                n = float(p5[j])
                if not math.isfinite(n):
                    continue
                key = "learned:" + s
                travel = max(float(p99[j] - n), self._travel.get(key, 0.0) * keep, 0.3)
                self._travel[key] = travel
                cal.learned[s] = Entry(n, n + travel, "auto", len(S), len(S))
        self._cal = cal

    def calibration(self) -> ExpressionCalibration:
        """The running calibration; rows the base has measured (wizard, offline, by hand) keep
        the base's values: the auto-calibration fills in the rest."""
        if self._cal is None or not self.warm:
            return self.base
        if self._merged is None or self._merged[0] is not self._cal:
            cal = self._cal.copy()
            for part in ("ratio", "learned"):
                for k, e in getattr(self.base, part).items():
                    if e.source in MEASURED:
                        getattr(cal, part)[k] = e
            self._merged = (self._cal, cal)
        return self._merged[1]
