"""``ez3d bench expressions``' real stereo (:mod:`.expressions`): the Twente rig's two real pairs'
weights at the same moment against the Left and Middle cameras' own scores, and its table."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ez3d.bench import expression_metrics as M


def twente(folder: Path | None = None) -> dict | None:
    """How much the default's weights from the Twente rig's two real pairs (Left–Middle,
    Middle–Right, each calibrated by ``ez3d calibrate``'s fit on the rig's chessboard images)
    disagree at each moment, beside the Left and Middle cameras' own scores (20° apart, as far as
    the two pairs' centres). Both calibrated on the neutral moment only (the set has no peak
    moments: scores neutral → 0, 1 → 1; rules neutral + the default span, the rig's unit being
    squares, scaled by a 14 cm face). None when the set is not here (``folder``: default
    ``../shared/data/stereo-faces-twente``)."""
    import cv2

    from ez3d.bench.solvers import TWENTE_MOMENTS
    from ez3d.solver.core import rules as R, trackers
    from ez3d.solver.core.filters import FilterBank
    from ez3d.solver.core.pipeline import StereoPipeline, solve_weights
    from ez3d.solver.expression.table import Entry, ExpressionCalibration
    from ez3d.solver.rig import board as B, fit as C

    if folder is None:
        from ez3d.bench.expressions import DATA
        folder = DATA / "stereo-faces-twente"
    subj, cdir = folder / "subject1", folder / "calibration"
    if not subj.is_dir() or not cdir.is_dir():
        return None
    board, col = B.parse_board("9x6", 1.0), {"L": 0, "M": 1, "R": 2}
    det = {c: B.detect_all(board, [cv2.imread(p, 0) for p in sorted(map(str, cdir.glob(f"calib[12]_{c}_*.jpg")),
                                                                     key=C.natural_key)]) for c in "LMR"}
    img = lambda c, f: cv2.cvtColor(cv2.imread(str(subj / f"subject1_{dict(L='Left', M='Middle', R='Right')[c]}_{f}.jpg")),
                                    cv2.COLOR_BGR2RGB)
    order = ["neutral_b"] + [m for m in TWENTE_MOMENTS if m != "neutral_b"]      # the head frame from the neutral
    res, views = {}, {}
    for pair in ("LM", "MR"):
        calib = C.calibrate_stereo(board, det[pair[0]], det[pair[1]], image_size=(1024, 1024)).calibration
        tl, tr = trackers.make(trackers.DEFAULT, name="l"), trackers.make(trackers.DEFAULT, name="r")
        p = StereoPipeline((tl, tr), calib, FilterBank(default="none"))
        for k, m in enumerate(order):
            tl.reset()
            tr.reset()                                   # stills: each tracked afresh
            f = TWENTE_MOMENTS[m]
            views[(pair, m)] = p.track(img(pair[0], f[col[pair[0]]]), img(pair[1], f[col[pair[1]]]), float(k))
            res[(pair, m)] = p.solve_tracked(*views[(pair, m)], float(k))
        p.close()
        tl.close()
        tr.close()
    from ez3d.bench.expressions import _modes

    modes = _modes()
    stereo = {n: {} for n in modes}
    for pair in ("LM", "MR"):
        r0 = res[(pair, "neutral_b")]
        if not r0.ok:
            return {"error": f"{pair}: no face at the neutral moment"}
        scale = 14.0 / float(np.linalg.norm(r0.mesh3d[454] - r0.mesh3d[234]))
        cal = ExpressionCalibration()
        for rule in R.RULES:
            n = r0.distances.get(rule.feature)
            if n is not None:
                span = (rule.peak - rule.neutral) / (scale if R.FEATURES[rule.feature].unit == "cm" else 1.0)
                cal.ratio[rule.name] = Entry(n, n + span)
        for sh in cal.learned:
            n = r0.scores.get(sh, 0.0)
            cal.learned[sh] = Entry(n, max(1.0, n + M.MIN_SPAN))
        for name, md in modes.items():
            for m in order[1:]:
                r = res[(pair, m)]
                stereo[name][(pair, m)] = solve_weights(r.distances, r.scores, cal, md) if r.ok else None
    mono = {}
    for cam, i in (("Left", 0), ("Middle", 1)):
        s0 = views[("LM", "neutral_b")][i].scores
        table = {n: (v, max(1.0, v + M.MIN_SPAN)) for n, v in s0.items()}
        for m in order[1:]:
            v = views[("LM", m)][i]
            mono[(cam, m)] = M.calibrate_scores(v.scores, table) if v.ok else None

    def disagree(get):
        per = {s: [abs(a[s] - b[s]) for a, b in (get(m) for m in order[1:]) if a is not None and b is not None]
               for s in M.SCORED}
        by = {s: round(float(np.mean(v)), 4) for s, v in per.items() if v}
        return {"mean": round(float(np.mean(list(by.values()))), 4) if by else None, "shapes": by}

    out = {"moments": order[1:], "calibrated_on": "neutral_b",
           "mono_left_vs_middle": disagree(lambda m: (mono[("Left", m)], mono[("Middle", m)]))}
    for name in modes:
        out[f"{name}_lm_vs_mr"] = disagree(lambda m: (stereo[name][("LM", m)], stereo[name][("MR", m)]))
    return out


def twente_table(tw: dict | None) -> list[str]:
    """The markdown lines of a :func:`twente` result (none when it was not measured)."""
    lines: list[str] = []
    if tw and "error" not in tw:
        rows = [("mono: Left vs Middle camera", tw["mono_left_vs_middle"])] + \
            [(f"{n}: L–M vs M–R pair", tw[f"{n}_lm_vs_mr"]) for n in ("learned", "ratio", "default")]
        lines += ["## Twente, real stereo: disagreement at the same moment (" + ", ".join(tw["moments"])
                  + f"; calibrated on {tw['calibrated_on']})", "",
                  "| weights | mean | " + " | ".join(M.SCORED) + " |", "|" + "---|" * (len(M.SCORED) + 2)]
        lines += [f"| {name} | {M._f(d['mean'])} | " + " | ".join(M._f(d["shapes"].get(s)) for s in M.SCORED) + " |"
                  for name, d in rows] + [""]
    elif tw:
        lines += [f"Twente: {tw['error']}", ""]
    return lines
