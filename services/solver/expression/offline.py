"""The two-pass expression calibration of a recorded take (:func:`calibrate_offline`)."""
from __future__ import annotations

import math
import warnings

import numpy as np

from ez3d.solver.core import rules as X
from ez3d.solver.expression.poses import MIN_SCORE_SPAN, _direction, neutral_entries
from ez3d.solver.expression.table import SCORE_ROWS, Entry, ExpressionCalibration, _now


# -- offline, two passes --------------------------------------------------------------------------
def _get(res, name):
    return res.get(name) if isinstance(res, dict) else getattr(res, name, None)


def calibrate_offline(results, base: ExpressionCalibration | None = None, rest_share: float = 0.2,
                      top_share: float = 0.03, start_share: float = 0.05) -> ExpressionCalibration:
    """A calibration from a whole take's first-pass results (two-pass solving).

    Parameters
    ----------
    results : iterable of :class:`~ez3d.solver.core.pipeline.FrameResult` (or dicts) with ``ok``,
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
    S = np.array([[sc.get(n, np.nan) for n in SCORE_ROWS] for sc in scores], float)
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
            e, p5 = cal.learned[sh], float(np.nanpercentile(S[:, SCORE_ROWS.index(sh)], 5))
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
    for s in SCORE_ROWS:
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
