"""The poses of the expression calibration and what a pose's frames make of the table's rows:
neutral and peak entries from robust percentiles (shared by the wizard and the offline pass)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ez3d.shared.messages import finite_or_none

from ez3d.solver.core import rules as X
from ez3d.solver.expression.table import SCORE_ROWS, Entry, ExpressionCalibration


# -- poses --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ExpressionPose:
    """A wizard step: what to ask the performer, which rules' and scores' peaks it sets."""

    name: str
    prompt: str
    rules: tuple[str, ...] = ()
    shapes: tuple[str, ...] = ()


POSES: dict[str, ExpressionPose] = {p.name: p for p in (
    ExpressionPose("neutral", "Relax: a neutral face, eyes open, lips closed, looking into the cameras"),
    ExpressionPose("smile", "Smile broadly", ("smile", "smile_left", "smile_right"), ("mouthSmileLeft", "mouthSmileRight")),
    ExpressionPose("open_mouth", "Open the mouth wide", ("open_mouth", "jaw_drop"), ("jawOpen",)),
    ExpressionPose("raise_brows", "Raise both eyebrows", ("left_brow", "right_brow", "brow_inner_up"),
         ("browOuterUpLeft", "browOuterUpRight", "browInnerUp")),
    ExpressionPose("close_eyes", "Close both eyes", ("left_eye", "right_eye"), ("eyeBlinkLeft", "eyeBlinkRight")),
    ExpressionPose("angry", "Frown: pull the brows down and together", ("brow_down_left", "brow_down_right"),
         ("browDownLeft", "browDownRight")),
    ExpressionPose("wide_eyes", "Open the eyes wide", ("left_eye_wide", "right_eye_wide"), ("eyeWideLeft", "eyeWideRight")),
    ExpressionPose("squint", "Squint: narrow the eyes from below", ("squint_left", "squint_right"),
         ("eyeSquintLeft", "eyeSquintRight", "cheekSquintLeft", "cheekSquintRight")),
    ExpressionPose("pucker", "Pucker the lips as for a kiss", ("pucker", "funnel"), ("mouthPucker", "mouthFunnel")),
    ExpressionPose("press_lips", "Press the lips together", ("press_left", "press_right"), ("mouthPressLeft", "mouthPressRight")),
    ExpressionPose("cheek_puff", "Puff both cheeks out", ("cheek_puff",), ("cheekPuff",)),
    ExpressionPose("sneer", "Sneer: wrinkle the nose and raise the upper lip",
         ("sneer_left", "sneer_right", "upper_lip_up_left", "upper_lip_up_right"),
         ("noseSneerLeft", "noseSneerRight", "mouthUpperUpLeft", "mouthUpperUpRight")),
    ExpressionPose("frown", "Turn the mouth corners down", ("frown_left", "frown_right"), ("mouthFrownLeft", "mouthFrownRight")),
    ExpressionPose("jaw_left", "Move the jaw to your left", ("jaw_left",), ("jawLeft",)),
    ExpressionPose("jaw_right", "Move the jaw to your right", ("jaw_right",), ("jawRight",)),
    ExpressionPose("jaw_forward", "Push the jaw forwards", ("jaw_forward",), ("jawForward",)),
    ExpressionPose("mouth_left", "Pull the closed mouth to your left", ("mouth_left",), ("mouthLeft",)),
    ExpressionPose("mouth_right", "Pull the closed mouth to your right", ("mouth_right",), ("mouthRight",)),
    ExpressionPose("look_left", "Look to your left without turning the head", ("look_out_left", "look_in_right"),
         ("eyeLookOutLeft", "eyeLookInRight")),
    ExpressionPose("look_right", "Look to your right without turning the head", ("look_in_left", "look_out_right"),
         ("eyeLookInLeft", "eyeLookOutRight")),
    ExpressionPose("look_up", "Look up without turning the head", ("look_up_left", "look_up_right"),
         ("eyeLookUpLeft", "eyeLookUpRight")),
    ExpressionPose("look_down", "Look down without turning the head", ("look_down_left", "look_down_right"),
         ("eyeLookDownLeft", "eyeLookDownRight")),
    ExpressionPose("tongue_out", "Stick the tongue out, down over the chin", (), ("tongueOut",)),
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
    for s in SCORE_ROWS:
        x = _column(scores, s)
        if len(x) == 0:
            continue
        e = cal.learned[s]
        n = float(np.median(x))
        peak = e.peak if e.source != "default" else 1.0
        cal.learned[s] = Entry(n, max(peak, n + MIN_SCORE_SPAN), source, len(x), e.n_peak, _mad(x))
    return cal, notes


def peak_entries(cal: ExpressionCalibration, pose: ExpressionPose, feats: list[dict[str, float]],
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
        report.append({"row": name, "kind": "ratio", "ok": ok, "travel": finite_or_none(travel), "min": finite_or_none(need),
                       "message": "" if ok else f"{pose.name} moved {r.feature} by {finite_or_none(travel)} {X.FEATURES[r.feature].unit}, "
                                                f"less than {finite_or_none(need)}: kept {finite_or_none(e.neutral)} → {finite_or_none(e.peak)}"})
    for s in pose.shapes:
        e = cal.learned[s]
        x = _column(scores, s)
        travel = float(np.percentile(x - e.neutral, PEAK_PERCENTILE)) if len(x) else float("nan")
        need = max(MIN_SCORE_SPAN, 3 * (e.noise or 0.0))
        ok = bool(len(x) and travel >= need)
        if ok:
            cal.learned[s] = Entry(e.neutral, e.neutral + travel, source, e.n_neutral, len(x), e.noise)
        report.append({"row": s, "kind": "learned", "ok": ok, "travel": finite_or_none(travel), "min": finite_or_none(need),
                       "message": "" if ok else f"{pose.name} raised the {s} score by {finite_or_none(travel)}, less than {finite_or_none(need)}"})
    return report

