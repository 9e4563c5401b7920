"""The solver's per-frame pipeline, free of I/O: two images in, weights and head pose out.

Stages (each timed, in ms, in :attr:`FrameResult.timings`): ``track`` (both views at once, on two
threads: MediaPipe releases the GIL), ``map68``, ``triangulate``, ``pose``, ``solve``, ``filter``.

A frame's failure is a value: ``ok=False`` with a ``reason``; the weights then hold their last
value and ease to neutral once the face has been gone ``neutral_after_s``. When only one camera
sees the face the frame is solved from that view alone (``mono=True``): its 2D mesh is lifted to
metric 3D by a similarity fit to the last stereo shape.
"""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ez3d.shared.calibfile import StereoCalibration

from . import expressions, headpose, landmarks68, triangulation
from .filters import FilterBank
from .tracking import TrackResult


@dataclass
class FrameResult:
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
    scores: dict[str, float] = field(default_factory=dict)       # the tracker's own, fused
    timings: dict[str, float] = field(default_factory=dict)


def _similarity(src: np.ndarray, dst: np.ndarray):
    """Umeyama similarity (s, R, t) with dst ≈ s R src + t."""
    cs, cd = src.mean(0), dst.mean(0)
    a, b = src - cs, dst - cd
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / (a ** 2).sum(1).mean()
    return s, R, cd - s * R @ cs


class StereoPipeline:
    """Parameters
    ----------
    trackers : (left, right)
        Objects with ``predict(image, t) -> TrackResult`` (one per camera, own state).
    calib : StereoCalibration
    bank : FilterBank
    table : {pose: (neutral_cm, peak_cm)}
        Expression calibration (default: the thesis' Table 4.5).
    """

    def __init__(self, trackers, calib: StereoCalibration, bank: FilterBank | None = None,
                 table: dict[str, tuple[float, float]] | None = None,
                 max_reprojection_px: float = triangulation.DEFAULT_MAX_MEDIAN_PX,
                 neutral_after_s: float = 1.5, ease_s: float = 0.5,
                 triangulator: triangulation.Triangulator | None = None):
        self.trackers = trackers
        self.calib = calib
        # geometry (triangulation model, consistency limit: median reprojection px; head model)
        self.triangulator = triangulator or triangulation.Triangulator(max_median_px=max_reprojection_px)
        self.head: headpose.HeadModel | None = None
        self._calib_base = self._calib_scaled = None     # the calibration as given, and resized
        self.bank = bank or FilterBank()
        self.table = dict(table or expressions.TABLE_4_5)
        self.neutral_after_s = neutral_after_s
        self.ease_s = ease_s
        self._last_points68: np.ndarray | None = None
        self._last_weights: dict[str, float] = {}
        self._last_pose = headpose.IDENTITY
        self._last_ok_t: float | None = None
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="track-left")

    def close(self) -> None:
        self._pool.shutdown(wait=False)

    def set_calibration(self, calib: StereoCalibration) -> None:
        self.calib = calib
        self.head = None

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
    def track(self, left: np.ndarray | None, right: np.ndarray | None, t: float) -> tuple[TrackResult, TrackResult]:
        """Both views at once (left on the pool thread); a missing image is a lost view."""
        missing = TrackResult(False, reason="no image")
        fut = self._pool.submit(self.trackers[0].predict, left, t) if left is not None else None
        r = self.trackers[1].predict(right, t) if right is not None else missing
        return (fut.result() if fut else missing), r

    def process(self, left: np.ndarray | None, right: np.ndarray | None, t: float) -> FrameResult:
        tm: dict[str, float] = {}
        wrong_size = self.fit_calibration(left if left is not None else right)
        if wrong_size:
            return self._hold(FrameResult(False, t, reason=wrong_size, timings=tm), t)
        t0 = time.perf_counter()
        rl, rr = self.track(left, right, t)
        t1 = time.perf_counter()
        tm["track"] = (t1 - t0) * 1000
        return self.solve_tracked(rl, rr, t, tm)

    def solve_tracked(self, rl: TrackResult, rr: TrackResult, t: float, tm: dict[str, float] | None = None) -> FrameResult:
        """Everything after tracking, for two :class:`TrackResult` values of one moment."""
        tm = {} if tm is None else tm
        res = FrameResult(False, t, quality=(rl.quality, rr.quality), timings=tm)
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
                return self._hold(res, t)
            res.mesh3d, res.points68 = mesh3d, pts68
            self._last_points68 = pts68
        elif (rl.ok or rr.ok) and self._last_points68 is not None:
            inliers = None
            view = rl if rl.ok else rr
            v68 = landmarks68.to68(view.mesh).astype(float)       # the view's own 3D (px, relative z)
            stable = list(landmarks68.STABLE)
            s, R, tt = _similarity(v68[stable], self._last_points68[stable])
            res.points68 = (s * v68 @ R.T) + tt
            res.mesh3d = (s * view.mesh.astype(float) @ R.T) + tt
            res.mono = True
        else:
            res.reason = "no face" if not (rl.ok or rr.ok) else "one view only and no stereo shape yet"
            tm["triangulate"] = (time.perf_counter() - t2) * 1000
            return self._hold(res, t)
        tm["triangulate"] = (time.perf_counter() - t2) * 1000

        t3 = time.perf_counter()
        if self.head is None:
            self.set_neutral(res.points68, res.mesh3d)
        res.pose = self.head.solve(res.points68, res.mesh3d, self._pose_views(rl, rr), inliers)
        tm["pose"] = (time.perf_counter() - t3) * 1000

        t4 = time.perf_counter()
        head = res.pose.to_head(res.points68)
        res.distances = expressions.distances(head)
        res.raw_weights = expressions.weights_from_distances(res.distances, self.table)
        res.scores = _fuse_scores(rl, rr)
        tm["solve"] = (time.perf_counter() - t4) * 1000

        t5 = time.perf_counter()
        res.weights = self.bank(res.raw_weights, t)
        tm["filter"] = (time.perf_counter() - t5) * 1000
        res.ok = True
        self._last_weights, self._last_pose, self._last_ok_t = res.weights, res.pose, t
        return res

    def _pose_views(self, rl: TrackResult, rr: TrackResult):
        """The views that saw the face, as ``(project, mesh pixels)`` for the head pose's
        reprojection refinement (geometry)."""
        c = self.calib
        views = []
        if rl.ok:
            views.append((lambda X: triangulation.project(X, c.K1, c.D1), rl.xy))
        if rr.ok:
            views.append((lambda X: triangulation.project(X, c.K2, c.D2, c.R, c.T), rr.xy))
        return views

    def _hold(self, res: FrameResult, t: float) -> FrameResult:
        """Keep the last pose and weights; ease them to neutral once the face is gone long enough."""
        res.pose = self._last_pose
        gone = 0.0 if self._last_ok_t is None else t - self._last_ok_t
        k = 1.0 if gone <= self.neutral_after_s else max(0.0, 1.0 - (gone - self.neutral_after_s) / self.ease_s)
        res.weights = {n: w * k for n, w in self._last_weights.items()}
        if k == 0.0:
            self.bank.reset()
        return res


def _fuse_scores(rl: TrackResult, rr: TrackResult) -> dict[str, float]:
    """The tracker's blendshape scores of both views, weighted by each view's quality."""
    views = [(r.scores, r.quality) for r in (rl, rr) if r.ok and r.scores]
    if not views:
        return {}
    total = sum(q for _, q in views) or 1.0
    names = views[0][0].keys()
    return {n: sum(s.get(n, 0.0) * q for s, q in views) / total for n in names}
