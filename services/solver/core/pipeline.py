"""The solver's per-frame pipeline, free of I/O: two images in, weights and head pose out.

Stages (each timed, in ms, in :attr:`FrameResult.timings`): ``track`` (both views at once, on two
threads: MediaPipe releases the GIL; ``track_left``/``track_right`` each tracker's own time),
``map68``, ``triangulate``, ``pose``, ``solve`` (features, both solvers), ``filter``; ``tongue``
(both views' tongueOut detector, :mod:`.tongue`, run beside each view's tracker, only while
tongueOut's mode is ``detector``: its score joins that view's tracker scores).

Per frame, after the head pose: the features of the rules (:mod:`.rules`) on the
head-frame face with each half's visibility (:mod:`.visibility`, from the face's yaw in each view,
which the pose gives), the tracker scores of both views fused by that yaw (:mod:`.score_fusion`), then every ARKit shape
from the solver its mode names (:mod:`.modes`), calibrated with the active expression
calibration (a performer profile's, or the running auto-calibration's), then the filter bank.

A frame's failure is a value: ``ok=False`` with a ``reason``; the weights then hold their last
value and ease to neutral once the face has been gone ``neutral_after_s``. When only one camera
sees the face the frame is solved from that view alone (``mono=True``): :func:`mono_lift` poses
the last stereo shape on the view's rigid points (PnP) and puts every point on its pixel's ray.
A tracker's re-initialisation (``TrackResult.reinit``) resets the filters. While one view holds
the face and the other has lost it, the face's 3D shape from the held view, projected into the
lost one (:func:`reacquire_hint`), is handed to that view's tracker as ``roi_hint`` for the next
frame (trackers whose ``takes_roi_hint`` is true): it finds the face again from the stereo
geometry, without its detector.

Offline (two passes): :meth:`StereoPipeline.resolve` re-solves stored results with another
calibration, e.g. one from :func:`ez3d.solver.expression.offline.calibrate_offline`.
"""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ez3d.shared.calibfile import StereoCalibration
from ez3d.shared.names import ARKIT_52

from ez3d.solver.expression.auto import AutoCalibrator
from ez3d.solver.expression.table import ExpressionCalibration

from . import headpose, landmarks68, rules, score_fusion, tongue, triangulation, visibility
from .filters import FilterBank
from .modes import SolverModes
from .tracking import TrackResult


@dataclass
class FrameResult:
    """One solved frame. ``distances``: the rules' features (cm, or unitless for gaze) and each
    half's visibility (``visible_left``/``visible_right``, 0..1: :mod:`.visibility`);
    ``scores``: the tracker's scores fused over both views (raw, before normalisation);
    ``raw_weights``: every ARKit shape before filtering; ``weights``: after."""

    ok: bool
    t_capture: float
    reason: str = ""
    mono: bool = False
    quality: tuple[float, float] = (0.0, 0.0)
    landmarks2d: tuple[np.ndarray | None, np.ndarray | None] = (None, None)   # (68, 2) px per view
    points68: np.ndarray | None = None        # (68, 3) cm, left camera frame
    mesh3d: np.ndarray | None = None          # (478, 3) cm, left camera frame
    reprojection_px: float = float("nan")
    errors68_px: np.ndarray | None = None     # (68,) reprojection error of each point (stereo frames)
    inliers68: np.ndarray | None = None       # (68,) bool: points whose error is not an outlier
    pose: headpose.Pose = field(default_factory=lambda: headpose.IDENTITY)
    distances: dict[str, float] = field(default_factory=dict)
    raw_weights: dict[str, float] = field(default_factory=dict)
    weights: dict[str, float] = field(default_factory=dict)
    scores: dict[str, float] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    reinit: bool = False                       # a tracker re-initialised: filters were reset
    views: tuple[dict, dict] = ({}, {})        # per view: yaw_deg, frontal, parts of the quality


def solve_weights(feats: dict[str, float], scores: dict[str, float], calibration: ExpressionCalibration,
                  modes: SolverModes) -> dict[str, float]:
    """Every ARKit shape's weight (0..1) from features and fused scores, each shape by its mode."""
    ratio = rules.weights_from_features(feats, calibration.ratio_table()) if feats else {}
    norm = score_fusion.normalise(scores, calibration.learned_table()) if scores else {}
    out = {}
    for name in ARKIT_52:
        m = modes.mode[name]
        if m == "ratio":
            out[name] = ratio.get(name, 0.0)
        elif m in ("learned", "detector"):           # a detector's score is fused and calibrated as the tracker's
            out[name] = norm.get(name, 0.0)
        else:
            out[name] = 0.0
    return out


class StereoPipeline:
    """Parameters
    ----------
    trackers : (left, right)
        Objects with ``predict(image, t) -> TrackResult`` (one per camera, own state).
    calib : StereoCalibration
    bank : FilterBank
    calibration : ExpressionCalibration
        The performer's expression calibration (default: the built-in table, Table 4.5 for the
        thesis' six rules).
    modes : SolverModes
    auto : bool
        Run the auto-calibration and use it instead of ``calibration``.
    """

    def __init__(self, trackers, calib: StereoCalibration, bank: FilterBank | None = None,
                 calibration: ExpressionCalibration | None = None, modes: SolverModes | None = None,
                 auto: bool = False, max_reprojection_px: float = triangulation.DEFAULT_MAX_MEDIAN_PX,
                 neutral_after_s: float = 1.5, ease_s: float = 0.5,
                 triangulator: triangulation.Triangulator | None = None):
        self.trackers = trackers
        self.calib = calib
        # geometry (triangulation model, consistency limit: median reprojection px; head model)
        self.triangulator = triangulator or triangulation.Triangulator(max_median_px=max_reprojection_px)
        self.head: headpose.HeadModel | None = None
        self._calib_base = self._calib_scaled = None     # the calibration as given, and resized
        self.bank = bank or FilterBank()
        self.calibration = calibration or ExpressionCalibration()
        self.modes = modes or SolverModes()
        self.auto = AutoCalibrator(self.calibration) if auto else None
        self.neutral_after_s = neutral_after_s
        self.ease_s = ease_s
        self._last_points68: np.ndarray | None = None
        self._model_mesh: np.ndarray | None = None      # last stereo mesh, head frame (mono lift)
        self._last_weights: dict[str, float] = {}
        self._last_pose = headpose.IDENTITY
        self._last_ok_t: float | None = None
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="track-left")
        self._hints: list[np.ndarray | None] = [None, None]   # per view: where the held view puts the face
        self._cameras: tuple = (None, ())               # (calibration, its two cameras) for the head pose

    def close(self) -> None:
        self._pool.shutdown(wait=False)

    def set_calibration(self, calib: StereoCalibration) -> None:
        self.calib = calib
        self.head = None

    def set_expression_calibration(self, cal: ExpressionCalibration, auto: bool = False) -> None:
        """Use ``cal`` from the next frame on; ``auto`` starts a fresh auto-calibration from it."""
        self.calibration = cal
        self.auto = AutoCalibrator(cal) if auto else None

    def active_calibration(self) -> ExpressionCalibration:
        return self.auto.calibration() if self.auto is not None else self.calibration

    def fit_calibration(self, image) -> str:
        """Use the calibration for this image's size, an image or ``(w, h)`` (geometry): scaled
        when the frames are the calibrated ones resized; returns a reason (and keeps the
        calibration) when the aspect ratio differs, "" when all is well."""
        if image is None:
            return ""
        size = tuple(int(v) for v in image) if isinstance(image, tuple) else (int(image.shape[1]), int(image.shape[0]))
        if size == tuple(self.calib.image_size):
            return ""
        base = self._calib_base if self.calib is self._calib_scaled else self.calib
        w0, h0 = base.image_size
        if abs(size[0] / w0 - size[1] / h0) > 0.01 * size[0] / w0:
            return f"frames are {size[0]}x{size[1]}, the calibration is for {w0}x{h0}: calibrate at this size"
        self._calib_base = base
        self.calib = self._calib_scaled = base if size == tuple(base.image_size) else base.scaled_to(size)
        return ""

    def set_neutral(self, points68: np.ndarray, mesh: np.ndarray | None = None) -> None:
        """Use ``points68`` (and the ``mesh``, camera frame) as the performer's neutral shape for
        head pose."""
        self.head = headpose.HeadModel.from_neutral(points68, mesh)

    @property
    def reference68(self) -> np.ndarray | None:
        """The neutral 68 points in the head frame (None until set)."""
        return None if self.head is None else self.head.points68

    # -- stages --------------------------------------------------------------------------
    @staticmethod
    def _timed(tracker, image, t, hint=None, tongue_out=False):
        """One view tracked: ``(result, tracker ms, tongue ms)``; ``tongue_out``: add the
        tongueOut detector's score to the result's scores."""
        t0 = time.perf_counter()
        if hint is not None and getattr(tracker, "takes_roi_hint", False):
            r = tracker.predict(image, t, roi_hint=hint)
        else:
            r = tracker.predict(image, t)
        t1 = time.perf_counter()
        if tongue_out and r.ok and image.ndim == 3:
            r.scores = {**r.scores, tongue.SHAPE: tongue.score(image, r.xy)}
        t2 = time.perf_counter()
        return r, (t1 - t0) * 1000, (t2 - t1) * 1000

    def track(self, left: np.ndarray | None, right: np.ndarray | None, t: float,
              tm: dict[str, float] | None = None) -> tuple[TrackResult, TrackResult]:
        """Both views at once (left on the pool thread); a missing image is a lost view."""
        missing = (TrackResult(False, reason="no image"), 0.0, 0.0)
        hl, hr = self._hints
        self._hints = [None, None]
        detect = self.modes.mode.get(tongue.SHAPE) == "detector"
        fut = self._pool.submit(self._timed, self.trackers[0], left, t, hl, detect) if left is not None else None
        rr = self._timed(self.trackers[1], right, t, hr, detect) if right is not None else missing
        rl = fut.result() if fut else missing
        if tm is not None:
            tm["track_left"], tm["track_right"] = rl[1], rr[1]
            if detect:
                tm["tongue"] = rl[2] + rr[2]
        return rl[0], rr[0]

    def process(self, left: np.ndarray | None, right: np.ndarray | None, t: float) -> FrameResult:
        tm: dict[str, float] = {}
        wrong_size = self.fit_calibration(left if left is not None else right)
        if wrong_size:
            return self._hold(FrameResult(False, t, reason=wrong_size, timings=tm), t)
        t0 = time.perf_counter()
        rl, rr = self.track(left, right, t, tm)
        tm["track"] = (time.perf_counter() - t0) * 1000
        return self.solve_tracked(rl, rr, t, tm)

    def solve_tracked(self, rl: TrackResult, rr: TrackResult, t: float, tm: dict[str, float] | None = None) -> FrameResult:
        """Everything after tracking, for two :class:`TrackResult` values of one moment."""
        tm = {} if tm is None else tm
        res = FrameResult(False, t, quality=(rl.quality, rr.quality), timings=tm,
                          views=tuple(_view(r) for r in (rl, rr)))
        if rl.reinit or rr.reinit:
            self.bank.reset()
            res.reinit = True
        t1 = time.perf_counter()
        l68 = landmarks68.to68(rl.xy) if rl.ok else None
        r68 = landmarks68.to68(rr.xy) if rr.ok else None
        res.landmarks2d = (l68, r68)
        tm["map68"] = (time.perf_counter() - t1) * 1000

        t2 = time.perf_counter()
        if rl.ok and rr.ok:
            # geometry: triangulate mesh + 68, judge the pair on the mesh's robust statistics
            n = len(rl.xy)
            tri = self.triangulator(self.calib, np.vstack([rl.xy, l68]), np.vstack([rr.xy, r68]))
            mesh3d, pts68 = tri.points[:n], tri.points[n:]
            res.reprojection_px = float(np.sqrt(np.mean(tri.error_px[n:] ** 2)))
            verdict = self.triangulator.assess(triangulation.Triangulation(mesh3d, tri.error_px[:n]))
            res.errors68_px = tri.error_px[n:]
            res.inliers68 = triangulation.Triangulation(pts68, tri.error_px[n:]).inliers()
            inliers = verdict.inliers.astype(float)
            if not verdict.consistent:
                res.reason = verdict.reason
                tm["triangulate"] = (time.perf_counter() - t2) * 1000
                return self._hold(res, t)
            res.mesh3d, res.points68 = mesh3d, pts68
            self._last_points68 = pts68
        elif (rl.ok or rr.ok) and self._model_mesh is not None:
            inliers = None
            view, side = (rl, "left") if rl.ok else (rr, "right")
            mesh3d = mono_lift(view.xy, self.calib, side, self._model_mesh)
            if mesh3d is None:
                res.reason = "one view only and it does not fit the last stereo shape"
                tm["triangulate"] = (time.perf_counter() - t2) * 1000
                return self._hold(res, t)
            res.mesh3d = mesh3d
            res.points68 = landmarks68.MAPPING.astype(float) @ mesh3d
            res.mono = True
            lost = 1 if side == "left" else 0
            self._hints[lost] = reacquire_hint(mesh3d, self.calib, ("left", "right")[lost])
        else:
            res.reason = "no face" if not (rl.ok or rr.ok) else "one view only and no stereo shape yet"
            tm["triangulate"] = (time.perf_counter() - t2) * 1000
            return self._hold(res, t)
        tm["triangulate"] = (time.perf_counter() - t2) * 1000

        t3 = time.perf_counter()
        if self.head is None:
            self.set_neutral(res.points68, res.mesh3d)
        res.pose = self.head.solve(res.points68, res.mesh3d, self._pose_views(rl, rr), inliers)
        head_mesh = res.pose.to_head(res.mesh3d)
        if not res.mono:
            self._model_mesh = head_mesh                            # the face's last stereo shape
        tm["pose"] = (time.perf_counter() - t3) * 1000

        t4 = time.perf_counter()
        head = res.pose.to_head(res.points68)
        seen = [(c, r) for c, r in zip(self._centres(), (rl, rr)) if r.ok]
        yaws = visibility.view_yaws(res.pose.R, res.pose.t, [c for c, _ in seen])   # per view, from the pose
        res.distances = rules.features(head, head_mesh)
        res.distances.update(visibility.half_visibility(yaws))
        res.scores = score_fusion.fuse((r.scores, r.quality, score_fusion.frontality(y), y) for (_, r), y in zip(seen, yaws))
        if self.auto is not None and not res.mono:
            self.auto.update(t, res.distances, res.scores)
        res.raw_weights = solve_weights(res.distances, res.scores, self.active_calibration(), self.modes)
        tm["solve"] = (time.perf_counter() - t4) * 1000

        t5 = time.perf_counter()
        res.weights = self.bank(res.raw_weights, t)
        tm["filter"] = (time.perf_counter() - t5) * 1000
        res.ok = True
        self._last_weights, self._last_pose, self._last_ok_t = res.weights, res.pose, t
        return res

    def _centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Both cameras' centres in the left camera's frame (cm)."""
        c = self.calib
        return np.zeros(3), -np.asarray(c.R, float).T @ np.asarray(c.T, float).ravel()

    def _pose_views(self, rl: TrackResult, rr: TrackResult):
        """The views that saw the face, as ``(project, mesh pixels)`` for the head pose's
        reprojection refinement (geometry)."""
        if self._cameras[0] is not self.calib:
            c = self.calib
            self._cameras = (c, (triangulation.Camera(c.K1, c.D1), triangulation.Camera(c.K2, c.D2, c.R, c.T)))
        left, right = self._cameras[1]
        return [(cam, r.xy) for cam, r in ((left, rl), (right, rr)) if r.ok]

    def _hold(self, res: FrameResult, t: float) -> FrameResult:
        """Keep the last pose and weights; ease them to neutral once the face is gone long enough
        (weights to 0, the head's rotation to facing the cameras; its position stays)."""
        gone = 0.0 if self._last_ok_t is None else t - self._last_ok_t
        k = 1.0 if gone <= self.neutral_after_s else max(0.0, 1.0 - (gone - self.neutral_after_s) / max(self.ease_s, 1e-6))
        res.pose = self._last_pose if k == 1.0 else _ease_pose(self._last_pose, k)
        res.weights = {n: w * k for n, w in self._last_weights.items()}
        res.raw_weights = dict(res.weights)
        if k == 0.0:
            self.bank.reset()
        return res

    # -- offline -------------------------------------------------------------------------
    def resolve(self, results, calibration: ExpressionCalibration | None = None, filtered: bool = False) -> list[FrameResult]:
        """Solve the weights of stored ``results`` again (in place; returned) from their features
        and scores, with ``calibration`` (default: the active one) and this pipeline's modes.
        ``filtered``: run them through a fresh copy of the filter bank in time order (otherwise
        ``weights`` = ``raw_weights``). Frames that were not ok keep their held weights."""
        cal = calibration or self.active_calibration()
        bank = self.bank.fresh() if filtered else None
        for r in results:
            if not r.ok:
                continue
            r.raw_weights = solve_weights(r.distances, r.scores, cal, self.modes)
            r.weights = bank(r.raw_weights, r.t_capture) if bank is not None else dict(r.raw_weights)
        return results


# Mesh vertices of the rigid iBUG points: what a single view is posed by.
_RIGID_MESH = sorted({v for i in landmarks68.STABLE for v in landmarks68.IBUG_FROM_MESH[i]})


def mono_lift(xy: np.ndarray, calib: StereoCalibration, side: str, model_mesh: np.ndarray) -> np.ndarray | None:
    """Metric 3D from one view: ``xy`` ``(478, 2)`` pixels of camera ``side``, and the face's last
    stereo mesh ``model_mesh`` ``(478, 3)`` cm in the head frame.

    The rigid points give the view's head pose (PnP, perspective); every point then lies on its
    pixel's ray at the depth the posed model has there. Lateral motion (a smile, an open mouth)
    is exact; only depth changes of the expression are lost. Returns ``(478, 3)`` cm in the left
    camera frame, or None when the pose cannot be found.
    """
    import cv2

    K, D = (calib.K1, calib.D1) if side == "left" else (calib.K2, calib.D2)
    idx = _RIGID_MESH
    ok, rvec, tvec = cv2.solvePnP(model_mesh[idx].astype(np.float64), xy[idx].astype(np.float64), K, D,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    R = cv2.Rodrigues(rvec)[0]
    posed = model_mesh @ R.T + tvec.ravel()                 # in this camera's frame
    z = posed[:, 2]
    if np.median(z) <= 0:
        return None
    rays = triangulation.undistort(xy, K, D)
    pts = np.c_[rays * z[:, None], z]
    if side == "right":                                     # x_r = R x_l + T  →  x_l = Rᵀ (x_r − T)
        pts = (pts - calib.T.ravel()) @ calib.R
    return pts


def reacquire_hint(mesh3d: np.ndarray, calib: StereoCalibration, side: str) -> np.ndarray:
    """``(478, 2)`` pixels where camera ``side`` sees the face whose mesh is ``mesh3d`` ``(478, 3)``
    cm in the left camera frame: the ROI a lost view's tracker starts from."""
    if side == "left":
        return triangulation.project(mesh3d, calib.K1, calib.D1)
    return triangulation.project(mesh3d, calib.K2, calib.D2, calib.R, calib.T)


def _ease_pose(pose: headpose.Pose, k: float) -> headpose.Pose:
    """``pose`` with its rotation a share ``k`` of the way from facing the cameras (identity)."""
    q = pose.q * k + np.array([0.0, 0.0, 0.0, 1.0]) * (1.0 - k)      # nlerp: q has w ≥ 0
    return headpose.Pose(headpose.matrix_from_quaternion(q / np.linalg.norm(q)), pose.t.copy(), pose.rms_cm)


def _view(r: TrackResult) -> dict:
    if not r.ok:
        return {"ok": False, "reason": r.reason, "quality": r.quality}
    return {"ok": True, "quality": r.quality, "yaw_deg": round(r.yaw_deg, 1), "frontal": round(r.frontal, 3),
            "parts": r.parts}
