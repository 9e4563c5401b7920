"""``ez3d bench expressions``: does stereo give better weights than one webcam? Four solvers on the
same tracked frames of scripted performer takes, against the performer's truth (issue 13, steps 2–3).

    ez3d bench expressions [--photos astronaut,grace_hopper,video] [--calibration exact|user|both]
                           [--shapes builtin|ict|both] [--quick] [--json OUT] [--mono-tracker default|mediapipe]

Takes (:mod:`.expression_take`): per photo one take, the performer's webcam effects on (noise,
blur, exposure wander, vignetting; no dropped frames): a frontal calibration sequence (neutral and
each pose at its peak) used *only* to calibrate the performer and the mono peer, then at each
condition (yaw −45…+45° in 15° steps, pitch ±25°, roll ±20°, distance 40/80/120 cm) a
calibration-free sequence of held expressions (neutral, jawOpen, smile, blink, brows up, pucker).
``video`` is one frame of the first video in ``../shared/data/videos``: a face the benchmark was not
tuned on, reported on its own. Real stereo (:func:`twente`): the Twente rig's two pairs' weights
at the same moment against the Left and Middle cameras' own scores.

Rigs: the exact rig the performer renders with, and the calibration a user gets for it (15
chessboard pairs rendered through the same cameras, fitted by ``ez3d calibrate``'s code); each
take is tracked once (the default tracker, both views) and solved through each.

Solvers, per shape, all through the same fresh default filter bank (One Euro):

- ``mono_raw`` / ``mono_calibrated``: the mono peer, the left view's own 52 blendshape scores (the
  FaceLandmarker's blendshape network as the default tracker runs it: within 0.0023 MAE of the
  stock graph, docs in :mod:`ez3d.solver.core.fasttrack.runtime`; ``--mono-tracker mediapipe``
  runs the stock FaceLandmarker on the left images for them instead), as they are and mapped
  linearly per performer (the calibration sequence's neutral → 0, the pose's peak → 1, clipped);
- ``learned``: every shape from the scores fused over both views and the performer's calibration;
- ``ratio``: every shape that has a rule from metric 3D (the rules on the triangulated face);
- ``default``: :class:`~ez3d.solver.core.modes.SolverModes` as shipped.

Truth: the performer's rendered weights, each run with each of its shape sets (``--shapes``,
:data:`SHAPES`): ``builtin`` (jawOpen and blinks learned from MediaPipe) and ``ict`` (the ICT
FaceKit's shapes, independent of MediaPipe), every figure per set (``results_by_shapes``,
``must_show``: issue 13's figures); and the truth's 68 landmarks (``truth.py``, the
MediaPipe-refined head: "MediaPipe-refined truth"); where the truth also carries the independent
landmarks (``landmarks3d_independent``: dlib's points anchored to the skin; the built-in photos
ship theirs, any other photo gets dlib's at run time when ``dlib-bin`` is installed)
the 3D error against them too (``<rig>/independent``), and how far the two truths' points are
apart with no solve in it (``refined/independent``). Each 3D figure also per region of the 68
points and over the inner 51 (``landmarks3d_regions_cm``), and over the frontal frames split into
each point's fixed offset and its spread (``landmarks3d_frontal_offset_cm``). Figures:
:mod:`.expression_metrics`.
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ez3d.bench import expression_metrics as M
from ez3d.bench import expression_take as X
from ez3d.bench.expression_twente import twente, twente_table  # noqa: F401  (twente: E.twente)
from ez3d.capture.performer.rig import SHAPE_SOURCES as SHAPES

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
TUNED = ("astronaut", "grace_hopper")
TRUTH_NAME = "mediapipe_refined"
TRUTH_LABEL = "MediaPipe-refined truth"
RIGS = {"exact": "exact rig", "user": "user calibration (15 rendered chessboard pairs, ez3d calibrate's fit)"}


def add_arguments(p) -> None:
    p.add_argument("--photos", default="astronaut,grace_hopper,video",
                   help="comma-separated: astronaut, grace_hopper, video (one frame of ../shared/data/videos, "
                        "when present), or image files (default astronaut,grace_hopper,video)")
    p.add_argument("--calibration", choices=("exact", "user", "both"), default="both",
                   help="solve through the exact rig, a user's calibration of it, or both (default)")
    p.add_argument("--quick", action="store_true", help="one photo (the first), yaw 0 and ±30° only")
    p.add_argument("--json", metavar="OUT", help="write every figure as JSON here")
    p.add_argument("--board-pairs", type=int, default=15, help="chessboard pairs of the user calibration (≥ 12)")
    p.add_argument("--effects", default=X.EFFECTS, help=f"webcam effects (default {X.EFFECTS})")
    p.add_argument("--no-twente", action="store_true",
                   help="leave out the real Twente stereo frames (default: measured when ../shared/data has them; "
                        "never with --quick)")
    p.add_argument("--shapes", choices=("builtin", "ict", "both"), default="both",
                   help="the performer's expression shapes, each a weight truth of its own: builtin (jawOpen and "
                        "blinks learned from MediaPipe), ict (the ICT FaceKit's, independent of MediaPipe), or "
                        "both (default; twice the time)")
    p.add_argument("--mono-tracker", choices=("default", "mediapipe"), default="default",
                   help="the mono peer's scores: the default tracker's left view (default), or the stock "
                        "MediaPipe FaceLandmarker run on the left images as well")


def _log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


def video_frame(folder: Path = DATA / "videos", index: int = 30) -> str | None:
    """One frame of the first video in ``folder`` as a PNG in the temporary folder (None: none)."""
    import cv2
    vids = sorted(p for p in folder.glob("*.mp4")) if folder.is_dir() else []
    for v in vids:
        cap = cv2.VideoCapture(str(v))
        cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, img = cap.read()
        cap.release()
        if ok:
            out = Path(tempfile.gettempdir()) / "ez3d-bench-expressions" / f"{v.stem}-{index}.png"
            out.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(out), img)
            return str(out)
    return None


def photo_specs(spec: str, quick: bool) -> list[tuple[str, str | None, bool]]:
    """``(name, photo for the Performer, tuned)`` per requested photo (a missing video is left out)."""
    out = []
    for name in [s.strip() for s in spec.split(",") if s.strip()]:
        if name == "video":
            path = video_frame()
            if path is None:
                _log("(no video in ../shared/data/videos: the unseen photo is left out)")
                continue
            out.append((f"video:{Path(path).name}", path, False))
        else:
            out.append((name, name, name in TUNED))
    return out[:1] if quick else out


# -- one take -------------------------------------------------------------------------------
class Take:
    """What one take gives: per frame its label, the truth, the left view's scores, and per rig
    the solver's features and fused scores (``None`` where not solved), whether both views solved
    it and the 3D landmark error."""

    def __init__(self):
        self.labels: list[str] = []
        self.t: list[float] = []
        self.truth: dict[str, dict[str, list[float]]] = {TRUTH_NAME: {s: [] for s in M.SCORED}}
        self.left_scores: list[dict | None] = []
        self.records: dict[str, list] = {}
        self.stereo: dict[str, list[bool]] = {}
        self.err3d: dict[str, list] = {}          # rig, or "rig/independent" against the independent truth
        self.resid3d: dict[str, list] = {}        # the same keys: per frame (68, 3) solved − truth, cm

    def truth_arrays(self, name: str) -> dict[str, np.ndarray]:
        return {s: np.asarray(v, float) for s, v in self.truth[name].items()}


def run_take(photo, scr, rigs: dict, effects: str, fps: float = 30.0, frames: int | None = None,
             tracker_kind: str | None = None, mono_kind: str = "default", shapes: str = "builtin") -> Take:
    """Render ``scr`` through the first rig, track both views once, solve through every rig.
    ``mono_kind`` ``mediapipe``: the mono peer's scores from a stock tracker on the left images;
    ``shapes``: the performer's shape set (RuntimeError: none for this photo here)."""
    from ez3d.capture.performer.stage import Performer
    from ez3d.solver.core import trackers
    from ez3d.solver.core.filters import FilterBank
    from ez3d.solver.core.pipeline import StereoPipeline

    first = next(iter(rigs.values()))
    cache = Path(tempfile.gettempdir()) / "ez3d-bench-expressions"
    perf = Performer(photo=photo, script=scr, rig=first, effects=effects, fps=fps, cache_dir=cache, shapes=shapes)
    if perf.anchors is None:              # a photo without shipped anchors: dlib's, when it is here
        from ez3d.capture.faces import load_photo
        from ez3d.capture.performer.ict_shapes import detected
        try:
            perf.anchors = detected(load_photo(photo), perf.face.model)
        except ValueError as e:
            _log(f"no independent landmarks for {photo}: {e}")
    kind = tracker_kind or trackers.DEFAULT
    tl, tr = trackers.make(kind, name="left"), trackers.make(kind, name="right")
    mono = trackers.make("mediapipe", name="mono-left") if mono_kind == "mediapipe" else None
    pipes = {n: StereoPipeline((tl, tr), c, FilterBank(default="none")) for n, c in rigs.items()}
    lead = next(iter(pipes.values()))
    take = Take()
    for n in rigs:
        take.records[n], take.stereo[n], take.err3d[n], take.resid3d[n] = [], [], [], []
    n_frames = frames if frames is not None else int(round(scr.duration * fps))
    try:
        for i in range(n_frames):
            t = i / fps
            s = scr.sample(t)
            f = perf.frame_of(s, i)
            rl, rr = lead.track(f.left, f.right, t)
            take.labels.append(s.segment)
            take.t.append(t)
            for sh in M.SCORED:
                take.truth[TRUTH_NAME][sh].append(float(f.truth["weights"].get(sh, 0.0)))
            rm = rl if mono is None else mono.predict(f.left, t)
            take.left_scores.append(dict(rm.scores) if rm.ok else None)
            truth68 = np.asarray(f.truth["landmarks3d"], float)
            ind = f.truth.get("landmarks3d_independent")
            ind68 = None if ind is None else np.asarray(ind, float)
            if ind68 is not None:         # how far apart the two truths' points are, no solve in it
                d = (truth68 - ind68).astype(np.float32)
                take.resid3d.setdefault(M.TRUTH_GAP, []).append(d)
                take.err3d.setdefault(M.TRUTH_GAP, []).append(_median_error(d))
            for n, pipe in pipes.items():
                res = pipe.solve_tracked(rl, rr, t)
                both = bool(res.ok and not res.mono)
                take.records[n].append((dict(res.distances), dict(res.scores)) if res.ok else None)
                take.stereo[n].append(both)
                for key, t68 in ((n, truth68), (f"{n}/independent", ind68)):
                    if t68 is not None:
                        d = (np.asarray(res.points68, float) - t68).astype(np.float32) if both else None
                        take.resid3d.setdefault(key, []).append(d)
                        take.err3d.setdefault(key, []).append(None if d is None else _median_error(d))
    finally:
        for p in pipes.values():
            p.close()
        for trk in (tl, tr, mono):
            if trk is not None:
                trk.close()
        perf.close()
    return take


def _median_error(residual68: np.ndarray) -> float:
    return float(np.median(np.linalg.norm(residual68, axis=1)))


# -- the solvers ----------------------------------------------------------------------------
def _modes():
    from ez3d.solver.core.modes import SolverModes
    from ez3d.solver.core.rules import RATIO_SHAPES
    from ez3d.solver.core.score_fusion import SCORED
    return {"learned": SolverModes({s: "learned" for s in SCORED}),
            "ratio": SolverModes({s: "ratio" for s in RATIO_SHAPES}),
            "default": SolverModes()}


def _filtered(weights_per_frame, times) -> dict[str, np.ndarray]:
    """Each frame's weights (None: hold the last) through a fresh default filter bank."""
    from ez3d.solver.core.filters import FilterBank
    bank = FilterBank()
    out = {s: np.zeros(len(times)) for s in M.SCORED}
    last = {s: 0.0 for s in M.SCORED}
    for i, (w, t) in enumerate(zip(weights_per_frame, times)):
        if w is not None:
            last = {s: float(w.get(s, 0.0)) for s in M.SCORED}
        f = bank(last, t)
        for s in M.SCORED:
            out[s][i] = f[s]
    return out


def solve_take(take: Take) -> tuple[dict, dict]:
    """``({rig: {solver: {shape: (N,)}}}, calibrations)``: every solver's filtered weights."""
    from ez3d.solver.core.pipeline import solve_weights
    from ez3d.solver.core.score_fusion import SCORED

    table = M.mono_table(take.left_scores, take.labels, X.pose_shapes(), SCORED)
    mono = {"mono_raw": _filtered(take.left_scores, take.t),
            "mono_calibrated": _filtered([None if s is None else M.calibrate_scores(s, table) for s in take.left_scores],
                                         take.t)}
    out, cals = {}, {"mono_peer": {s: [round(a, 4), round(b, 4)] for s, (a, b) in table.items() if s in M.SCORED}}
    for rig, recs in take.records.items():
        cal, notes = X.performer_calibration([r if ok else None for r, ok in zip(recs, take.stereo[rig])], take.labels)
        cals[rig] = {"notes": notes, "learned": {s: [round(e.neutral, 4), round(e.peak, 4)]
                                                 for s, e in cal.learned.items() if s in M.SCORED},
                     "ratio": {k: [round(e.neutral, 4), round(e.peak, 4)] for k, e in cal.ratio.items()}}
        out[rig] = dict(mono)
        for name, modes in _modes().items():
            out[rig][name] = _filtered([None if r is None else solve_weights(r[0], r[1], cal, modes) for r in recs],
                                       take.t)
    return out, cals


# -- the benchmark --------------------------------------------------------------------------
def independent_note(photos: dict) -> str:
    """What the run says about the independent truth (issue 13, step 1): the truth's
    ``landmarks3d_independent`` where the performer has it (the 3D error against it is the
    ``<rig>/independent`` column); the weights' truth is the rendered weights either way."""
    have = [n for n, p in photos.items() if p.get("independent_landmarks")]
    if have:
        return (f"independent landmark truth (truth.py's landmarks3d_independent) for {', '.join(have)}: "
                "the '<rig>/independent' 3D columns; weights are the rendered weights")
    return "not available in this run: the truth records carry no landmarks3d_independent (only the MediaPipe-refined truth)"


def measure(photos: list[tuple[str, str | None, bool]], rig_names=("exact", "user"), quick: bool = False,
            effects: str = X.EFFECTS, board_pairs: int = 15, conds=None, expressions=tuple(X.EXPRESSIONS),
            timing: X.Timing = X.Timing(), frames: int | None = None, mono_kind: str = "default",
            with_twente: bool = False, shapes=("builtin",)) -> dict:
    """Every figure of the run; ``shapes``: the performer's shape sets, each a truth of its own
    (:data:`SHAPES`): ``results_by_shapes[set]``, ``results`` being the first set's."""
    from ez3d.capture.performer import cameras

    t0 = time.perf_counter()
    exact = cameras.parse_rig("thesis")
    rigs, out = {}, {"target": "expressions", "truth": TRUTH_LABEL, "effects": effects,
                     "filters": "every solver through a fresh default filter bank (One Euro)",
                     "mono_tracker": mono_kind, "shapes": list(shapes),
                     "shape_sources": {k: SHAPES[k] for k in shapes}}
    if "exact" in rig_names:
        rigs["exact"] = exact
    if "user" in rig_names:
        t1 = time.perf_counter()
        rigs["user"], out["user_calibration"] = X.user_calibration(exact, board_pairs)
        out["user_calibration"]["seconds"] = round(time.perf_counter() - t1, 1)
        _log(f"user calibration: {json.dumps(out['user_calibration'])}")
    conds = conds or X.conditions(quick)
    out["conditions"] = {c.name: c.label for c in conds}
    scr = X.script(conds, expressions, timing)
    weights = {e: X.EXPRESSIONS[e][0] for e in expressions}
    for key in ("results", "photos", "calibrations"):
        out[f"{key}_by_shapes"] = {}
    for shp in shapes:
        acc: dict = {}
        photos_out, cals_out = {}, {}
        for name, photo, tuned in photos:
            t1 = time.perf_counter()
            try:
                take = run_take(photo, scr, {"render": exact, **rigs} if "exact" not in rigs else rigs, effects,
                                frames=frames, mono_kind=mono_kind, shapes=shp)
            except RuntimeError as e:             # no ICT shapes for this photo here
                _log(f"{name} ({shp} shapes): left out: {e}")
                continue
            take.records.pop("render", None)
            solved, cals_out[name] = solve_take(take)
            scopes = [name, "tuned" if tuned else "unseen", "all"]
            for rig in rigs:
                for scope in scopes:
                    a = acc.setdefault((scope, rig), M.Accumulator())
                    a.add_take(take.labels, take.truth_arrays(TRUTH_NAME), solved[rig], weights)
                    for r2 in [k for k in take.err3d if k.split("/")[0] in rigs or k == M.TRUTH_GAP]:
                        for seg, e, d in zip(take.labels, take.err3d[r2], take.resid3d[r2]):
                            kind, cond, _, _ = M.parse_label(seg)
                            if kind == "test":
                                a.add_geometry(r2, cond, e, d)
            photos_out[name] = {"tuned": tuned, "frames": len(take.labels), "seconds": round(time.perf_counter() - t1, 1),
                                "independent_landmarks": any(k.endswith("/independent") for k in take.err3d)}
            _log(f"{name} ({shp} shapes): {len(take.labels)} frames in {time.perf_counter() - t1:.0f} s")
        out["results_by_shapes"][shp] = {f"{scope}|{rig}": a.summary() for (scope, rig), a in acc.items()}
        out["photos_by_shapes"][shp], out["calibrations_by_shapes"][shp] = photos_out, cals_out
    first = shapes[0]
    out["results"], out["photos"] = out["results_by_shapes"][first], out["photos_by_shapes"][first]
    out["calibrations"] = out["calibrations_by_shapes"][first]
    out["must_show"] = {shp: M.must_show(res) for shp, res in out["results_by_shapes"].items()}
    out["independent_truth"] = independent_note(out["photos"])
    if with_twente:
        t1 = time.perf_counter()
        out["twente"] = twente()
        _log(f"twente: {time.perf_counter() - t1:.0f} s" if out["twente"] else "(no Twente set in ../shared/data)")
    from ez3d.bench.performer import machine
    out["machine"] = machine()
    out["seconds"] = round(time.perf_counter() - t0, 1)
    return out


def report(out: dict) -> list[str]:
    """The markdown tables of a :func:`measure` result."""
    lines = [f"# ez3d bench expressions ({out['truth']}; effects {out['effects']}; {out['filters']}; "
             f"mono peer's scores: the {out['mono_tracker']} tracker's left view)", ""]
    uc = out.get("user_calibration")
    if uc:
        lines += [f"User calibration ({uc['pairs_used']} of {uc['pairs']} pairs, RMS {uc['rms_px']} px): focal error "
                  f"≤ {uc['max_focal_error_percent']:.3f} %, rotation {uc['rotation_error_deg']:.3f}°, baseline "
                  f"{uc['baseline_error_percent']:+.3f} %, principal points {uc['principal_point_error_px']} px", ""]
    for shp, results in out.get("results_by_shapes", {"builtin": out["results"]}).items():
        truth = out.get("shape_sources", SHAPES).get(shp, shp)
        for key, s in results.items():
            scope, rig = key.split("|")
            if scope not in ("tuned", "unseen"):           # per photo and pooled: in the JSON
                continue
            lines += [f"## Truth: {truth}. {scope} photos, solved through the {RIGS[rig]}", "",
                      "Mean weight error over " + ", ".join(M.SCORED) + " per condition:", ""]
            lines += M.condition_table(s, out["conditions"]) + [""]
            lines += ["Per shape, MAE / jitter (std on held frames) / lag (frames, median):", ""]
            lines += M.shape_table(s) + [""]
            lines += ["3D landmark median: " + ", ".join(f"{r} {v} cm" for r, v in s["landmarks3d_median_cm"].items()), ""]
            if s.get("landmarks3d_regions_cm"):
                lines += ["3D landmark median per region of the 68 points (cm; '/independent': against the "
                          f"dlib-anchored landmarks; '{M.TRUTH_GAP}': the two truths' points, no solve in it):", ""]
                lines += M.region_table(s) + [""]
    if out.get("must_show"):
        lines += ["## Issue 13's must-show figures, per truth (solved through the user calibration)", ""]
        lines += M.must_show_table(out["must_show"], out.get("shape_sources", {})) + [""]
    lines += twente_table(out.get("twente"))
    lines += [f"Independent truth: {out['independent_truth']}.", "",
              f"{sum(p['frames'] for ph in out.get('photos_by_shapes', {'': out['photos']}).values() for p in ph.values())} "
              f"frames, {out['seconds']} s, {out['machine']}"]
    return lines


def run(args) -> int:
    if args.board_pairs < 12:
        _log("--board-pairs: at least 12")
        return 2
    rig_names = ("exact", "user") if args.calibration == "both" else (args.calibration,)
    photos = photo_specs(args.photos, args.quick)
    if not photos:
        _log("no photo to render")
        return 2
    shapes = tuple(SHAPES) if args.shapes == "both" else (args.shapes,)
    out = measure(photos, rig_names, args.quick, args.effects, args.board_pairs, mono_kind=args.mono_tracker,
                  with_twente=not (args.quick or args.no_twente), shapes=shapes)
    print("\n".join(report(out)), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
        _log(f"wrote {args.json}")
    return 0
