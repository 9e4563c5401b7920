"""The figures of ``ez3d bench expressions`` (:mod:`.expressions`): per shape MAE, jitter on a held
expression and lag after an onset, per condition the mean error over the scored shapes, and the
mono peer's per-performer linear calibration. Pure numpy: no I/O, no tracker.

A take's frames are labelled by their script segment (:mod:`.expression_take`):
``test|<condition>|<expression>|<phase>`` with the phases ``rise`` (the ease in), ``hold``,
``fall`` (the ease out) and ``rest`` (neutral until the next expression), ``cal|<pose>|<phase>``
for the frontal calibration sequence, ``move|…``/``settle|…`` between conditions (never scored).

- **MAE**: mean ``|solved − truth|`` over every test frame of a condition (holds, eases and rests:
  a shape that moves when another expression is held counts too);
- **jitter**: the std of the solved weight over a held expression's frames, the first
  :data:`HOLD_SKIP` frames left out (the weight is still arriving there), per shape the mean over
  its holds;
- **lag**: frames from the truth reaching 90 % of its step (0 → the held value) until the solved
  weight does. A solver whose held value never reaches 90 % of the truth step (or that rests above
  it) is timed to 90 % of its *own* step instead and counted ``short``; one whose held value moves
  less than a tenth of the truth step has no lag (``none``). Per shape the median over its onsets.
"""
from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

# The shapes every figure is over: jaw, smiles, blinks, brows, pucker (nine).
SCORED = ("jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft", "eyeBlinkRight",
          "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "mouthPucker")
HOLD_SKIP = 5              # frames at a hold's start left out of its jitter
PRE_FRAMES = 3             # rest frames before an onset that give the level it starts from
MIN_SPAN = 0.08            # the mono peer's smallest neutral → peak span (as the wizard's scores)
SOLVERS = ("mono_raw", "mono_calibrated", "learned", "ratio", "default")
# The 68-point scheme's regions (dlib/iBUG order); "inner51" is all but the jaw contour, which is a
# silhouette in the photo that a 2D detector and a fixed mesh vertex place differently.
# The 3D key of the MediaPipe-refined truth's points against the independent ones (no solve).
TRUTH_GAP = "refined/independent"
REGIONS = {"contour": range(0, 17), "brows": range(17, 27), "nose": range(27, 36), "eyes": range(36, 48),
           "mouth": range(48, 68), "inner51": range(17, 68)}


def parse_label(segment: str) -> tuple[str, str, str, str]:
    """``(kind, condition, expression, phase)`` of a segment label; kind ``''`` for others."""
    parts = str(segment).split("|")
    if parts[0] == "test" and len(parts) == 4:
        return "test", parts[1], parts[2], parts[3]
    if parts[0] == "cal" and len(parts) == 3:
        return "cal", "", parts[1], parts[2]
    return parts[0] if parts[0] in ("move", "settle") else "", parts[1] if len(parts) > 1 else "", "", ""


# -- one onset ------------------------------------------------------------------------------
def lag_frames(truth: np.ndarray, solved: np.ndarray, pre: list[int], window: list[int], hold: list[int],
               skip: int = HOLD_SKIP) -> tuple[float | None, bool]:
    """``(lag in frames or None, short)`` of one onset: ``pre`` the rest frames before it,
    ``window`` the frames of its rise, hold and fall in order, ``hold`` the held frames."""
    if not pre or not window or not hold:
        return None, False
    t_pre = float(np.mean(truth[pre]))
    step = float(np.median(truth[hold])) - t_pre
    if step <= 1e-6:
        return None, False
    thr_t = t_pre + 0.9 * step
    t90 = next((i for i in window if truth[i] >= thr_t - 1e-9), None)
    if t90 is None:
        return None, False
    h = hold[min(skip, len(hold) // 3):]
    s_pre, held = float(np.mean(solved[pre])), float(np.median(solved[h]))
    short = not (s_pre < thr_t <= held)
    if short:
        if held - s_pre < 0.1 * step:
            return None, True
        thr = s_pre + 0.9 * (held - s_pre)
    else:
        thr = thr_t
    s90 = next((i for i in window if solved[i] >= thr - 1e-9), None)
    return (None if s90 is None else float(s90 - t90)), short


def jitter(solved: np.ndarray, hold: list[int], skip: int = HOLD_SKIP) -> float | None:
    h = hold[min(skip, len(hold) // 3):]
    return float(np.std(solved[h])) if len(h) >= 2 else None


# -- a take ---------------------------------------------------------------------------------
def events(labels) -> dict[tuple[str, str], dict[str, list[int]]]:
    """``{(condition, expression): {phase: [frame indices]}}`` of the test frames, in order."""
    out: dict = defaultdict(lambda: defaultdict(list))
    for i, seg in enumerate(labels):
        kind, cond, expr, phase = parse_label(seg)
        if kind == "test":
            out[(cond, expr)][phase].append(i)
    return out


class Accumulator:
    """Errors, jitters and lags of any number of takes, per solver, condition and shape; the
    figures of :meth:`summary` pool them (a condition's MAE over all its frames of all takes)."""

    def __init__(self, shapes=SCORED):
        self.shapes = tuple(shapes)
        self.abs_err = defaultdict(list)          # (solver, cond, shape) -> |e| per frame
        self.jit = defaultdict(list)              # (solver, shape) -> per hold
        self.lag = defaultdict(list)              # (solver, shape) -> per onset (None: no response)
        self.short = defaultdict(int)             # (solver, shape) -> onsets timed to their own step
        self.err3d = defaultdict(list)            # (rig, cond) -> per frame median cm
        self.resid3d = defaultdict(list)          # (rig, cond) -> per frame (68, 3) solved − truth, cm
        self.found = defaultdict(lambda: [0, 0])  # (rig, cond) -> [stereo frames, frames]
        self.conditions: list[str] = []
        self.geometry: list[str] = []             # the 3D error's keys (rig, rig against another truth)

    def add_take(self, labels, truth: dict[str, np.ndarray], solved: dict[str, dict[str, np.ndarray]],
                 expressions: dict[str, dict[str, float]]) -> None:
        """``truth``: ``{shape: (N,)}``; ``solved``: ``{solver: {shape: (N,)}}``;
        ``expressions``: ``{expression: {shape: held weight}}`` (which shapes an onset times)."""
        ev = events(labels)
        by_cond: dict[str, list[int]] = defaultdict(list)
        for (cond, _), ph in ev.items():
            for idx in ph.values():
                by_cond[cond].extend(idx)
        for c in by_cond:
            if c not in self.conditions:
                self.conditions.append(c)
        for solver, series in solved.items():
            for cond, idx in by_cond.items():
                idx = sorted(idx)
                for s in self.shapes:
                    self.abs_err[(solver, cond, s)].extend(np.abs(series[s][idx] - truth[s][idx]).tolist())
            for (cond, expr), ph in ev.items():
                moved = [s for s, v in expressions.get(expr, {}).items() if v > 0 and s in self.shapes]
                if not moved or not ph.get("hold"):
                    continue
                first = ph["rise"][0] if ph.get("rise") else ph["hold"][0]
                pre = [i for i in range(first - PRE_FRAMES, first) if i >= 0 and parse_label(labels[i])[0] == "test"]
                window = ph.get("rise", []) + ph["hold"] + ph.get("fall", [])
                for s in moved:
                    j = jitter(series[s], ph["hold"])
                    if j is not None:
                        self.jit[(solver, s)].append(j)
                    lag, short = lag_frames(truth[s], series[s], pre, window, ph["hold"])
                    self.lag[(solver, s)].append(lag)
                    self.short[(solver, s)] += int(short)

    def add_geometry(self, rig: str, cond: str, err_cm: float | None, residual=None) -> None:
        """One frame's 3D median error; ``residual``: its (68, 3) solved − truth points, cm."""
        if rig not in self.geometry:
            self.geometry.append(rig)
        if cond not in self.conditions:
            self.conditions.append(cond)
        self.found[(rig, cond)][1] += 1
        if err_cm is not None and math.isfinite(err_cm):
            self.found[(rig, cond)][0] += 1
            self.err3d[(rig, cond)].append(float(err_cm))
            if residual is not None:
                self.resid3d[(rig, cond)].append(residual)

    # -- figures ----------------------------------------------------------------------------
    def condition_error(self, solver: str, cond: str) -> float | None:
        v = [np.mean(self.abs_err[(solver, cond, s)]) for s in self.shapes if self.abs_err.get((solver, cond, s))]
        return float(np.mean(v)) if v else None

    def summary(self, solvers=SOLVERS) -> dict:
        rigs = tuple(self.geometry)
        r = lambda v, n=4: None if v is None or not math.isfinite(v) else round(float(v), n)
        conds = {}
        for c in self.conditions:
            row = {s: r(self.condition_error(s, c)) for s in solvers}
            d, m = row.get("default"), row.get("mono_calibrated")
            row["default_over_mono_calibrated"] = r(d / m, 3) if d is not None and m else None
            for rig in rigs:
                e = self.err3d.get((rig, c))
                row[f"landmarks3d_median_cm_{rig}"] = r(float(np.median(e))) if e else None
                f = self.found.get((rig, c))
                row[f"found_{rig}"] = r(f[0] / f[1], 3) if f and f[1] else None
                res = self.resid3d.get((rig, c))
                if res:
                    row[f"landmarks3d_inner51_median_cm_{rig}"] = r(region_medians(np.stack(res))["inner51"])
            conds[c] = row
        shapes = {}
        for s in self.shapes:
            shapes[s] = {}
            for sv in solvers:
                errs = [e for c in self.conditions for e in self.abs_err.get((sv, c, s), [])]
                lags = [x for x in self.lag.get((sv, s), []) if x is not None]
                shapes[s][sv] = {"mae": r(float(np.mean(errs)) if errs else None),
                                 "jitter": r(float(np.mean(self.jit[(sv, s)])) if self.jit.get((sv, s)) else None),
                                 "lag_frames": r(float(np.median(lags)) if lags else None, 1),
                                 "onsets": len(self.lag.get((sv, s), [])),
                                 "short": self.short.get((sv, s), 0),
                                 "no_response": sum(x is None for x in self.lag.get((sv, s), []))}
        geo = {}
        for rig in rigs:
            e = [x for c in self.conditions for x in self.err3d.get((rig, c), [])]
            geo[rig] = r(float(np.median(e)) if e else None)
        regions, offsets = {}, {}
        for rig in rigs:
            res = [x for c in self.conditions for x in self.resid3d.get((rig, c), [])]
            if res:
                regions[rig] = {k: r(v) for k, v in region_medians(np.stack(res)).items()}
            front = [x for c in self.conditions if is_frontal(c) for x in self.resid3d.get((rig, c), [])]
            if front:
                offsets[rig] = {k: r(v) for k, v in offset_split(np.stack(front)).items()}
        return {"conditions": conds, "shapes": shapes, "landmarks3d_median_cm": geo,
                "landmarks3d_regions_cm": regions, "landmarks3d_frontal_offset_cm": offsets}


# -- where the 3D error sits ----------------------------------------------------------------
def is_frontal(cond: str) -> bool:
    """A condition whose head is frontal (yaw 0 and the distances)."""
    return cond == "yaw+0" or cond.startswith("dist")


def region_medians(residuals: np.ndarray) -> dict[str, float]:
    """Per region of :data:`REGIONS` the median over frames of each frame's median point error
    (the 68-point figure's way), ``residuals`` (frames, 68, 3); ``all68`` the 68-point figure."""
    d = np.linalg.norm(np.asarray(residuals, float), axis=2)
    out = {"all68": float(np.median(np.median(d, axis=1)))}
    for name, idx in REGIONS.items():
        out[name] = float(np.median(np.median(d[:, list(idx)], axis=1)))
    return out


def offset_split(residuals: np.ndarray) -> dict[str, float]:
    """How much of the 3D error is a fixed offset per point (a different definition of the point
    in the two truths, or a bias of the solve) and how much varies frame to frame, over frames
    of one head pose: per point the norm of its mean residual (``offset``) and the RMS of its
    residual about that mean (``spread``), each the median over points (all 68 and inner 51);
    and the 68-/51-point medians with each point's mean offset removed (``*_offset_removed``)."""
    e = np.asarray(residuals, float)
    mean = e.mean(axis=0)
    rest = e - mean
    off = np.linalg.norm(mean, axis=1)
    spread = np.sqrt((np.linalg.norm(rest, axis=2) ** 2).mean(axis=0))
    inner = list(REGIONS["inner51"])
    before, after = region_medians(e), region_medians(rest)
    return {"frames": float(len(e)), "offset_median_all68": float(np.median(off)),
            "spread_median_all68": float(np.median(spread)),
            "offset_median_inner51": float(np.median(off[inner])),
            "spread_median_inner51": float(np.median(spread[inner])),
            "median_all68": before["all68"], "median_inner51": before["inner51"],
            "median_all68_offset_removed": after["all68"], "median_inner51_offset_removed": after["inner51"]}


# -- issue 13's must-show figures ------------------------------------------------------------
MUST = {"turned_ratio": 0.8, "yaw0": 0.03, "landmarks3d_cm": 0.35, "unseen_factor": 1.5}


def must_show(results: dict, rig: str = "user") -> dict:
    """Issue 13's figures from one truth's ``results`` (``{"<scope>|<rig>": summary}``) through
    ``rig``: per scope (tuned, unseen) the default's error at yaw 0, the default ÷ calibrated mono
    peer at each yaw of 25–45° (each direction), the 3D landmark medians; and unseen ÷ tuned."""
    out: dict = {}
    for scope in ("tuned", "unseen"):
        s = results.get(f"{scope}|{rig}")
        if not s:
            continue
        conds = s["conditions"]
        turned = {c: row.get("default_over_mono_calibrated") for c, row in conds.items()
                  if c.startswith("yaw") and 25 <= abs(float(c[3:])) <= 45}
        vals = [v for v in turned.values() if v is not None]
        geo, regions = s["landmarks3d_median_cm"], s.get("landmarks3d_regions_cm", {})
        out[scope] = {"yaw0_default": conds.get("yaw+0", {}).get("default"),
                      "turned_default_over_mono_calibrated": turned,
                      "turned_worst_ratio": max(vals) if vals else None,
                      "landmarks3d_median_cm": geo.get(rig),
                      "landmarks3d_median_cm_independent": geo.get(f"{rig}/independent"),
                      "landmarks3d_inner51_median_cm": regions.get(rig, {}).get("inner51"),
                      "landmarks3d_inner51_median_cm_independent": regions.get(f"{rig}/independent", {}).get("inner51"),
                      "landmarks3d_truth_gap_median_cm": geo.get(TRUTH_GAP)}
    if "tuned" in out and "unseen" in out:
        t, u = out["tuned"], out["unseen"]
        out["unseen_over_tuned"] = {k: round(u[k] / t[k], 3) if u.get(k) is not None and t.get(k) else None
                                    for k in ("yaw0_default", "turned_worst_ratio", "landmarks3d_median_cm")}
    return out


def must_show_table(by_truth: dict, labels: dict) -> list[str]:
    """Markdown: one row per truth and scope of :func:`must_show` figures, with the issue's bounds."""
    head = ["truth", "photos", f"default at yaw 0 (≤ {MUST['yaw0']})",
            f"worst default ÷ mono cal., 25–45° (≤ {MUST['turned_ratio']})", "per yaw",
            f"3D median cm (≤ {MUST['landmarks3d_cm']})", "3D median cm, dlib landmarks",
            "inner 51 points, refined / dlib"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for truth, ms in by_truth.items():
        for scope in ("tuned", "unseen"):
            m = ms.get(scope)
            if not m:
                continue
            per = ", ".join(f"{c} {_f(v, '{:.2f}')}" for c, v in m["turned_default_over_mono_calibrated"].items())
            out.append(f"| {labels.get(truth, truth)} | {scope} | {_f(m['yaw0_default'])} | "
                       f"{_f(m['turned_worst_ratio'], '{:.2f}')} | {per} | {_f(m['landmarks3d_median_cm'])} | "
                       f"{_f(m['landmarks3d_median_cm_independent'])} | "
                       f"{_f(m.get('landmarks3d_inner51_median_cm'))} / "
                       f"{_f(m.get('landmarks3d_inner51_median_cm_independent'))} |")
        r = ms.get("unseen_over_tuned")
        if r:
            out.append(f"| {labels.get(truth, truth)} | unseen ÷ tuned (≤ {MUST['unseen_factor']}) | "
                       f"{_f(r['yaw0_default'], '{:.2f}')} | {_f(r['turned_worst_ratio'], '{:.2f}')} | | "
                       f"{_f(r['landmarks3d_median_cm'], '{:.2f}')} | | |")
    return out


# -- the mono peer --------------------------------------------------------------------------
def mono_table(scores: list[dict[str, float] | None], labels, poses: dict[str, tuple[str, ...]],
               names) -> dict[str, tuple[float, float]]:
    """The mono peer's per-performer calibration from the calibration sequence: per score its
    median over the neutral's held frames (→ 0) and over the held frames of the pose that drives
    it (→ 1); a score no pose drives keeps 1 as its peak. ``poses``: ``{pose: shapes}``;
    ``scores``: one view's scores per frame (None where that view lost the face)."""
    neutral, peak = defaultdict(list), defaultdict(list)
    for sc, seg in zip(scores, labels):
        kind, _, pose, phase = parse_label(seg)
        if kind != "cal" or phase != "hold" or not sc:
            continue
        for n in names:
            if n not in sc:
                continue
            if pose == "neutral":
                neutral[n].append(sc[n])
            elif n in poses.get(pose, ()):
                peak[n].append(sc[n])
    table = {}
    for n in names:
        lo = float(np.median(neutral[n])) if neutral[n] else 0.0
        hi = float(np.median(peak[n])) if peak[n] else 1.0
        table[n] = (lo, max(hi, lo + MIN_SPAN))
    return table


def calibrate_scores(scores: dict[str, float], table: dict[str, tuple[float, float]]) -> dict[str, float]:
    """``(s − neutral)/(peak − neutral)`` clipped to 0..1."""
    out = {}
    for n, s in scores.items():
        lo, hi = table.get(n, (0.0, 1.0))
        out[n] = float(min(1.0, max(0.0, (s - lo) / (hi - lo)))) if math.isfinite(s) and hi - lo > 1e-6 else 0.0
    return out


# -- tables ---------------------------------------------------------------------------------
def _f(v, fmt="{:.3f}"):
    return "–" if v is None else fmt.format(v)


def condition_table(summary: dict, conditions: dict[str, str]) -> list[str]:
    """Markdown: one row per condition (``{name: label}``), the mean error of each solver and the
    3D landmark median of each rig."""
    rigs = tuple(summary["landmarks3d_median_cm"])
    head = ["condition", "mono raw", "mono cal.", "learned", "ratio", "default", "default ÷ mono cal."]
    head += [f"3D median cm ({rig})" for rig in rigs]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c, row in summary["conditions"].items():
        cells = [conditions.get(c, c)] + [_f(row.get(s)) for s in SOLVERS]
        cells.append(_f(row.get("default_over_mono_calibrated"), "{:.2f}"))
        cells += [_f(row.get(f"landmarks3d_median_cm_{rig}")) for rig in rigs]
        out.append("| " + " | ".join(cells) + " |")
    return out


def region_table(summary: dict) -> list[str]:
    """Markdown: per 3D key (rig, rig against the independent truth) the median error per region
    (:data:`REGIONS`), and over the frontal frames the per-point fixed offset against the spread."""
    regions, offsets = summary.get("landmarks3d_regions_cm", {}), summary.get("landmarks3d_frontal_offset_cm", {})
    names = ["all68", *REGIONS]
    head = ["3D truth (rig)", *names, "frontal: offset / spread, 68 (inner 51)",
            "frontal: 68 (inner 51), each point's mean offset removed"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, reg in regions.items():
        o = offsets.get(key, {})
        cells = [key] + [_f(reg.get(n)) for n in names]
        cells.append(f"{_f(o.get('offset_median_all68'))} / {_f(o.get('spread_median_all68'))} "
                     f"({_f(o.get('offset_median_inner51'))} / {_f(o.get('spread_median_inner51'))})")
        cells.append(f"{_f(o.get('median_all68_offset_removed'))} ({_f(o.get('median_inner51_offset_removed'))})")
        out.append("| " + " | ".join(cells) + " |")
    return out


def shape_table(summary: dict, solvers=SOLVERS) -> list[str]:
    """Markdown: per shape and solver ``MAE / jitter / lag``."""
    out = ["| shape | " + " | ".join(solvers) + " |", "|" + "---|" * (len(solvers) + 1)]
    for s, by in summary["shapes"].items():
        cells = [f"{_f(by[v]['mae'])} / {_f(by[v]['jitter'])} / {_f(by[v]['lag_frames'], '{:.0f}')}" for v in solvers]
        out.append(f"| {s} | " + " | ".join(cells) + " |")
    return out
