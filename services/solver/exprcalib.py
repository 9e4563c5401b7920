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
(:mod:`ez3d.solver.profiles`). Pure numpy: no I/O.
"""
from __future__ import annotations

import math
import time
import warnings
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np

from . import expressions as X
from .learned import SCORED

VERSION = 1
SOURCES = ("default", "wizard", "auto", "offline", "manual")
MEASURED = ("wizard", "offline", "manual")       # rows the auto-calibration leaves alone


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
    return {s: Entry(0.0, 1.0) for s in SCORED}


@dataclass
class ExpressionCalibration:
    """A performer's calibration for both solvers. ``ratio``: ``{rule: Entry}`` (feature units,
    cm for distances); ``learned``: ``{shape: Entry}`` (tracker score 0..1)."""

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
        for part, known in (("ratio", X.RULES_BY_NAME), ("learned", set(SCORED))):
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


# -- poses --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Pose:
    """A wizard step: what to ask the performer, which rules' and scores' peaks it sets."""

    name: str
    prompt: str
    rules: tuple[str, ...] = ()
    shapes: tuple[str, ...] = ()


POSES: dict[str, Pose] = {p.name: p for p in (
    Pose("neutral", "Relax: a neutral face, eyes open, lips closed, looking into the cameras"),
    Pose("smile", "Smile broadly", ("smile", "smile_left", "smile_right"), ("mouthSmileLeft", "mouthSmileRight")),
    Pose("open_mouth", "Open the mouth wide", ("open_mouth", "jaw_drop"), ("jawOpen",)),
    Pose("raise_brows", "Raise both eyebrows", ("left_brow", "right_brow", "brow_inner_up"),
         ("browOuterUpLeft", "browOuterUpRight", "browInnerUp")),
    Pose("close_eyes", "Close both eyes", ("left_eye", "right_eye"), ("eyeBlinkLeft", "eyeBlinkRight")),
    Pose("angry", "Frown: pull the brows down and together", ("brow_down_left", "brow_down_right"),
         ("browDownLeft", "browDownRight")),
    Pose("wide_eyes", "Open the eyes wide", ("left_eye_wide", "right_eye_wide"), ("eyeWideLeft", "eyeWideRight")),
    Pose("squint", "Squint: narrow the eyes from below", ("squint_left", "squint_right"),
         ("eyeSquintLeft", "eyeSquintRight", "cheekSquintLeft", "cheekSquintRight")),
    Pose("pucker", "Pucker the lips as for a kiss", ("pucker", "funnel"), ("mouthPucker", "mouthFunnel")),
    Pose("press_lips", "Press the lips together", ("press_left", "press_right"), ("mouthPressLeft", "mouthPressRight")),
    Pose("cheek_puff", "Puff both cheeks out", ("cheek_puff",), ("cheekPuff",)),
    Pose("sneer", "Sneer: wrinkle the nose and raise the upper lip",
         ("sneer_left", "sneer_right", "upper_lip_up_left", "upper_lip_up_right"),
         ("noseSneerLeft", "noseSneerRight", "mouthUpperUpLeft", "mouthUpperUpRight")),
    Pose("frown", "Turn the mouth corners down", ("frown_left", "frown_right"), ("mouthFrownLeft", "mouthFrownRight")),
    Pose("jaw_left", "Move the jaw to your left", ("jaw_left",), ("jawLeft",)),
    Pose("jaw_right", "Move the jaw to your right", ("jaw_right",), ("jawRight",)),
    Pose("jaw_forward", "Push the jaw forwards", ("jaw_forward",), ("jawForward",)),
    Pose("mouth_left", "Pull the closed mouth to your left", ("mouth_left",), ("mouthLeft",)),
    Pose("mouth_right", "Pull the closed mouth to your right", ("mouth_right",), ("mouthRight",)),
    Pose("look_left", "Look to your left without turning the head", ("look_out_left", "look_in_right"),
         ("eyeLookOutLeft", "eyeLookInRight")),
    Pose("look_right", "Look to your right without turning the head", ("look_in_left", "look_out_right"),
         ("eyeLookInLeft", "eyeLookOutRight")),
    Pose("look_up", "Look up without turning the head", ("look_up_left", "look_up_right"),
         ("eyeLookUpLeft", "eyeLookUpRight")),
    Pose("look_down", "Look down without turning the head", ("look_down_left", "look_down_right"),
         ("eyeLookDownLeft", "eyeLookDownRight")),
)}
# The thesis' poses, the wizard's default sequence.
DEFAULT_SEQUENCE = ("neutral", "smile", "open_mouth", "raise_brows", "close_eyes")
PEAK_PERCENTILE = 80.0
MIN_SCORE_SPAN = 0.08


def _percentiles(A: np.ndarray, qs) -> np.ndarray:
    """``(len(qs), columns)`` percentiles of each column's finite values (NaN where none):
    one vectorised pass where a column is all finite, which is the usual case."""
    out = np.full((len(qs), A.shape[1]), np.nan)
    fin = np.isfinite(A)
    full = fin.all(axis=0)
    if full.any():
        out[:, full] = np.percentile(A[:, full], qs, axis=0)
    for j in np.flatnonzero(~full):
        x = A[fin[:, j], j]
        if len(x):
            out[:, j] = np.percentile(x, qs)
    return out


def _direction(rule: X.Rule) -> float:
    return 1.0 if rule.peak >= rule.neutral else -1.0


def _mad(x: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if len(x) else float("nan")


def _column(samples: list[dict[str, float]], key: str) -> np.ndarray:
    a = np.array([s.get(key, np.nan) for s in samples], float)
    return a[np.isfinite(a)]


def neutral_entries(base: ExpressionCalibration, feats: list[dict[str, float]], scores: list[dict[str, float]],
                    source: str) -> tuple[ExpressionCalibration, list[str]]:
    """A copy of ``base`` whose neutrals are the medians of the neutral frames; each row keeps
    its span (peak − neutral), so rows no pose measures still work for this performer."""
    cal, notes = base.copy(), []
    for r in X.RULES:
        x = _column(feats, r.feature)
        if len(x) == 0:
            notes.append(f"{r.name}: feature {r.feature} not measured at neutral")
            continue
        e = cal.ratio[r.name]
        span = e.peak - e.neutral
        n = float(np.median(x))
        cal.ratio[r.name] = Entry(n, n + span, source, len(x), e.n_peak, _mad(x))
    for s in SCORED:
        x = _column(scores, s)
        if len(x) == 0:
            continue
        e = cal.learned[s]
        n = float(np.median(x))
        peak = e.peak if e.source != "default" else 1.0
        cal.learned[s] = Entry(n, max(peak, n + MIN_SCORE_SPAN), source, len(x), e.n_peak, _mad(x))
    return cal, notes


def peak_entries(cal: ExpressionCalibration, pose: Pose, feats: list[dict[str, float]],
                 scores: list[dict[str, float]], source: str) -> list[dict[str, Any]]:
    """Set the peaks of ``pose``'s rules and shapes in ``cal`` (in place) from the pose's frames.
    Returns one report per row: ``{row, kind, ok, travel, min, message}``."""
    report = []
    for name in pose.rules:
        r = X.RULES_BY_NAME[name]
        e = cal.ratio[name]
        x = _column(feats, r.feature)
        sign = _direction(r)
        need = max(r.min_span, 3 * (e.noise or 0.0))
        travel = float(np.percentile(sign * (x - e.neutral), PEAK_PERCENTILE)) if len(x) else float("nan")
        ok = bool(len(x) and travel >= need)
        if ok:
            cal.ratio[name] = Entry(e.neutral, e.neutral + sign * travel, source, e.n_neutral, len(x), e.noise)
        report.append({"row": name, "kind": "ratio", "ok": ok, "travel": _r(travel), "min": _r(need),
                       "message": "" if ok else f"{pose.name} moved {r.feature} by {_r(travel)} {X.FEATURES[r.feature].unit}, "
                                                f"less than {_r(need)}: kept {_r(e.neutral)} → {_r(e.peak)}"})
    for s in pose.shapes:
        e = cal.learned[s]
        x = _column(scores, s)
        travel = float(np.percentile(x - e.neutral, PEAK_PERCENTILE)) if len(x) else float("nan")
        need = max(MIN_SCORE_SPAN, 3 * (e.noise or 0.0))
        ok = bool(len(x) and travel >= need)
        if ok:
            cal.learned[s] = Entry(e.neutral, e.neutral + travel, source, e.n_neutral, len(x), e.noise)
        report.append({"row": s, "kind": "learned", "ok": ok, "travel": _r(travel), "min": _r(need),
                       "message": "" if ok else f"{pose.name} raised the {s} score by {_r(travel)}, less than {_r(need)}"})
    return report


def _r(x: float, nd: int = 4):
    return round(float(x), nd) if x is not None and math.isfinite(x) else None


# -- the wizard ---------------------------------------------------------------------------------
class WizardError(ValueError):
    """A wizard request that does not fit its state (the message says why)."""


class Wizard:
    """The guided calibration as a state machine fed with every solved frame (no clock of its
    own: times are the frames' capture times, so it runs the same offline).

    Steps: ``neutral`` first, then each pose of ``sequence``. A step is ``waiting`` (until
    :meth:`capture`, unless ``auto_advance``), then ``settling`` for ``settle_s`` (the performer
    gets into the pose), then ``collecting`` ``frames`` tracked frames. After the last step the
    calibration is ``done`` and :attr:`result` holds it.

    Parameters
    ----------
    base : ExpressionCalibration
        What rows keep when no pose measures them (usually the active calibration).
    sequence : poses after neutral (names of :data:`POSES`).
    """

    def __init__(self, base: ExpressionCalibration, sequence: Iterable[str] = DEFAULT_SEQUENCE[1:],
                 frames: int = 30, settle_s: float = 1.5, auto_advance: bool = True, profile: str = "performer"):
        seq = [p for p in sequence if p != "neutral"]
        unknown = [p for p in seq if p not in POSES]
        if unknown:
            raise WizardError(f"unknown poses {unknown}; known: {sorted(POSES)}")
        if len(set(seq)) != len(seq):
            raise WizardError("a pose is listed twice")
        if not 5 <= frames <= 600:
            raise WizardError("frames must be 5..600")
        if not 0 <= settle_s <= 30:
            raise WizardError("settle_s must be 0..30 seconds")
        self.base = base
        self.steps = ["neutral", *seq]
        self.frames, self.settle_s, self.auto_advance, self.profile = frames, settle_s, auto_advance, profile
        self.index = 0
        self.phase = "settling" if auto_advance else "waiting"
        self._phase_t: float | None = None
        self._feats: list[dict[str, float]] = []
        self._scores: list[dict[str, float]] = []
        self.cal: ExpressionCalibration | None = None
        self.report: list[dict[str, Any]] = []
        self.notes: list[str] = []
        self.result: ExpressionCalibration | None = None
        self.cancelled = False

    @property
    def done(self) -> bool:
        return self.result is not None

    @property
    def active(self) -> bool:
        return not (self.done or self.cancelled)

    @property
    def pose(self) -> Pose | None:
        return POSES[self.steps[self.index]] if self.active else None

    def capture(self) -> None:
        """Start the current step (when not auto-advancing), or restart its collection."""
        if not self.active:
            raise WizardError("no calibration in progress")
        self.phase, self._phase_t = "settling", None
        self._feats, self._scores = [], []

    def cancel(self) -> None:
        self.cancelled = True
        self.phase = "cancelled"

    def feed(self, t: float, feats: dict[str, float], scores: dict[str, float]) -> None:
        """One tracked frame at capture time ``t`` (seconds)."""
        if not self.active or self.phase == "waiting":
            return
        if self._phase_t is None:
            self._phase_t = t
        if self.phase == "settling":
            if t - self._phase_t < self.settle_s:
                return
            self.phase, self._phase_t = "collecting", t
        self._feats.append(dict(feats))
        self._scores.append(dict(scores))
        if len(self._feats) >= self.frames:
            self._finish_step()

    def _finish_step(self) -> None:
        name = self.steps[self.index]
        if name == "neutral":
            self.cal, self.notes = neutral_entries(self.base, self._feats, self._scores, "wizard")
        else:
            self.report += peak_entries(self.cal, POSES[name], self._feats, self._scores, "wizard")
        self._feats, self._scores = [], []
        self.index += 1
        if self.index >= len(self.steps):
            self.cal.source, self.cal.created = "wizard", _now()
            self.result = self.cal
            self.phase = "done"
        else:
            self.phase, self._phase_t = ("settling" if self.auto_advance else "waiting"), None

    def state(self, now: float | None = None) -> dict[str, Any]:
        pose = self.pose
        remaining = None
        if self.phase == "settling" and self._phase_t is not None and now is not None:
            remaining = round(max(0.0, self.settle_s - (now - self._phase_t)), 2)
        return {"active": self.active, "done": self.done, "cancelled": self.cancelled, "profile": self.profile,
                "steps": self.steps, "step": min(self.index, len(self.steps) - 1), "phase": self.phase,
                "pose": pose.name if pose else None, "prompt": pose.prompt if pose else None,
                "collected": len(self._feats), "frames": self.frames, "settle_s": self.settle_s,
                "settle_remaining_s": remaining, "auto_advance": self.auto_advance,
                "report": self.report, "notes": self.notes}


# -- auto-calibration -----------------------------------------------------------------------------
class AutoCalibrator:
    """Running robust calibration for a performer nobody calibrated.

    Keeps the last ``window_s`` of features and scores; every ``every_s`` it sets each rule's
    neutral to a robust percentile of its feature where the resting face sits (``low`` rest: the
    5th, ``high``: the 95th, ``mid``: the median; see :class:`~ez3d.solver.expressions.Rule`) and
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
        self._s.append(np.array([scores.get(n, np.nan) for n in SCORED], float))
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
            for j, s in enumerate(SCORED):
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


# -- offline, two passes --------------------------------------------------------------------------
def _get(res, name):
    return res.get(name) if isinstance(res, dict) else getattr(res, name, None)


def calibrate_offline(results, base: ExpressionCalibration | None = None, rest_share: float = 0.2,
                      top_share: float = 0.03, start_share: float = 0.05) -> ExpressionCalibration:
    """A calibration from a whole take's first-pass results (two-pass solving).

    Parameters
    ----------
    results : iterable of :class:`~ez3d.solver.pipeline.FrameResult` (or dicts) with ``ok``,
        ``distances`` (features) and ``scores`` (fused tracker scores). Frames not ok are skipped.
    base : rows no frame informs keep their span from here (default: the built-in defaults).
    rest_share : share of frames taken as the resting face (the least active ones).
    top_share : a rule's peak is the median of its largest travels over this share of frames
        (at least 3 frames): robust to a single glitch, yet it finds a pose held briefly.

    Resting frames: the ``rest_share`` frames nearest a reference face (the tracker's scores over
    their ranges, the thesis' six features over their spans): the take's first ``start_share``
    when they hold still (takes begin at rest), else each value's median over the take (and then
    a ``low``-rest rule's neutral is at most its 5th percentile: a mouth that talks from the first
    frame rests closed). They give every neutral (median). A rule
    whose top travel is below its minimum span (or four times its neutral noise) did not happen
    in the take and keeps ``base``'s span.
    """
    base = base or ExpressionCalibration()
    res = [r for r in results if _get(r, "ok")]
    if len(res) < 3:
        return base.copy()
    feats = [dict(_get(r, "distances") or {}) for r in res]
    scores = [dict(_get(r, "scores") or {}) for r in res]
    names = sorted({r.feature for r in X.RULES})
    F = np.array([[f.get(n, np.nan) for n in names] for f in feats], float)
    col = {n: i for i, n in enumerate(names)}
    # pass 1: the resting frames are the least active ones: the frames nearest a reference face,
    # in the tracker's scores (each over its own range) and the thesis' six features (each over
    # its default span), two-sided (one pose moves other shapes below their rest: raising the
    # brows opens the lids). The reference is the take's start when the start holds still (a take
    # begins with the performer at rest: the synthetic performer's calibration segment, a
    # rehearsal's first second), otherwise each value's median over the take (a take shows one
    # pose at a time, so each shape rests most of it).
    S = np.array([[sc.get(n, np.nan) for n in SCORED] for sc in scores], float)
    T6 = np.array([F[:, col[r.feature]] for r in X.THESIS_RULES]).T
    spans = np.array([abs(r.peak - r.neutral) for r in X.THESIS_RULES])
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)          # columns a tracker never scored
        srange = np.nanpercentile(S, 95, axis=0) - np.nanpercentile(S, 5, axis=0) + 0.05
        k0 = max(5, int(round(start_share * len(res))))
        start_still = float(np.nanmean(np.r_[np.nanstd(T6[:k0], axis=0) / spans,
                                             np.nanstd(S[:k0], axis=0) / srange])) < 0.05
        ref_s = np.nanmedian(S[:k0] if start_still else S, axis=0)
        ref_f = np.nanmedian(T6[:k0] if start_still else T6, axis=0)
        act = np.nan_to_num(np.nanmean(np.clip(np.abs(S - ref_s) / srange, 0, 1), axis=1)) * len(X.THESIS_RULES) \
            + np.nansum(np.clip(np.abs(T6 - ref_f) / spans, 0, 1), axis=1)
    k = max(3, int(round(rest_share * len(res))))
    rest_idx = np.argsort(act, kind="stable")[:k]
    cal, _ = neutral_entries(base, [feats[i] for i in rest_idx], [scores[i] for i in rest_idx], "offline")
    # a feature that only grows from rest (``low``: the lip gap, the cheeks) rests at its least:
    # where the take does not begin at rest (speech from the first frame) the medians above are
    # too high; where it does, the resting frames are right (and a pressed mouth goes below rest)
    low = [r for r in X.RULES if r.rest == "low"] if not start_still else []
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for r in low:
            e, p5 = cal.ratio[r.name], float(np.nanpercentile(F[:, col[r.feature]], 5))
            if math.isfinite(p5) and p5 < e.neutral:
                cal.ratio[r.name] = Entry(p5, p5 + (e.peak - e.neutral), "offline", e.n_neutral, e.n_peak, e.noise)
        for sh in {s for r in low for s in r.shapes if X.SHAPE_RULE.get(s) == r.name}:
            e, p5 = cal.learned[sh], float(np.nanpercentile(S[:, SCORED.index(sh)], 5))
            if math.isfinite(p5) and p5 < e.neutral:
                cal.learned[sh] = Entry(p5, e.peak, "offline", e.n_neutral, e.n_peak, e.noise)
    # pass 2: peaks from the whole take
    top = max(3, int(round(top_share * len(res))))
    for r in X.RULES:
        e = cal.ratio[r.name]
        x = F[:, col[r.feature]]
        x = x[np.isfinite(x)]
        if len(x) < 3:
            continue
        sign = _direction(r)
        travel = float(np.median(np.sort(sign * (x - e.neutral))[-top:]))
        if travel >= max(r.min_span, 4 * (e.noise or 0.0)):
            cal.ratio[r.name] = Entry(e.neutral, e.neutral + sign * travel, "offline", e.n_neutral, top, e.noise)
    for s in SCORED:
        e = cal.learned[s]
        x = np.array([sc.get(s, np.nan) for sc in scores], float)
        x = x[np.isfinite(x)]
        if len(x) < 3:
            continue
        travel = float(np.median(np.sort(x - e.neutral)[-top:]))
        if travel >= max(MIN_SCORE_SPAN, 4 * (e.noise or 0.0)):
            cal.learned[s] = Entry(e.neutral, e.neutral + travel, "offline", e.n_neutral, top, e.noise)
    cal.source, cal.created = "offline", _now()
    return cal
