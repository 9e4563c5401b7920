"""Make the lifted face agree with what the tracker sees in it (render → track → correct).

The tracker's depth for a photo is a guess, and its landmarks on smooth skin (the jaw line, the
cheeks) follow its own face model as much as the texture. A face rendered with the guessed
depth is therefore seen by the tracker a little differently from the side: its landmarks drift
off the vertices that carry them. This step renders the neutral face from several viewpoints,
tracks every view, triangulates each of the 478 points over all views and moves each vertex
along the photo's line of sight (which leaves the photo's own view unchanged) towards where the
tracker sees it, a few times over. The result is a head whose vertices *are* the points the
tracker reports, which is what ground truth must be.
"""
from __future__ import annotations

import logging

import cv2
import numpy as np

from ez3d.shared.calibfile import ideal_rig

from . import cameras, topology as T
from .head import Head, Pose
from .lift import lift
from .render import StereoRenderer

log = logging.getLogger(__name__)

VIEWS = ((0.0, 0.0), (-14.0, 0.0), (14.0, 0.0), (0.0, -9.0), (0.0, 9.0))   # (yaw, pitch) degrees
DISTANCE_CM = 55.0


def _rot(yaw: float, pitch: float) -> np.ndarray:
    a, b = np.radians(yaw), np.radians(pitch)
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return Ry @ Rx


def track_views(ctx, head: Head, calib, poses, tracker_factory):
    """Render ``head`` (neutral) at each pose through both cameras and track every view.

    Returns a list of ``(P (3×4, normalised), xy (478, 2) normalised or None)`` per view."""
    r = StereoRenderer(ctx, calib, head.model.texture, head.model.texture, head.uv, head.color,
                       head.aux, head.tris, head.tri_kind, head.model.backdrop)
    out = []
    try:
        for pose in poses:
            X, _ = head.pose_points({}, pose)
            imgs = [im.copy() for im in r.render(X)]
            for cam, img in enumerate(imgs):
                Rc, Tc = cameras.camera_pose(calib, cam)
                K, D = (calib.K1, calib.D1) if cam == 0 else (calib.K2, calib.D2)
                P = np.hstack([Rc @ pose.R, (Rc @ pose.t + Tc).reshape(3, 1)])      # head → camera
                with tracker_factory() as tr:
                    res = None
                    for k in range(2):
                        res = tr.predict(img, 0.04 * k)
                if not res.ok:
                    out.append((P, None))
                    continue
                px = res.mesh[:, :2].astype(np.float64) - 0.5          # MediaPipe: pixel centres at +0.5
                xy = cv2.undistortPoints(px.reshape(-1, 1, 2), K, D).reshape(-1, 2)
                out.append((P, xy))
    finally:
        r.release()
    return out


def triangulate_views(views) -> np.ndarray:
    """Least-squares (DLT) point per landmark over all tracked views: ``(478, 3)`` head frame."""
    rows = [(P, xy) for P, xy in views if xy is not None]
    if len(rows) < 2:
        raise RuntimeError("the tracker lost the rendered face in all but one view")
    X = np.zeros((T.N_MESH, 3))
    for i in range(T.N_MESH):
        A = []
        for P, xy in rows:
            x, y = xy[i]
            A.append(x * P[2] - P[0])
            A.append(y * P[2] - P[1])
        _, _, Vt = np.linalg.svd(np.asarray(A))
        h = Vt[-1]
        X[i] = h[:3] / h[3]
    return X


def consistent_depth(photo: np.ndarray, mesh_px: np.ndarray, ctx, tracker_factory, iterations: int = 4,
                     damping: float = 0.8, rest: dict[str, float] | None = None) -> tuple[np.ndarray, list[float]]:
    """The tracker's points on ``photo`` with their depth corrected as described above.

    Returns
    -------
    mesh_px : (478, 3)
        Pixels and corrected depth (pixel units), for :func:`.lift.lift`.
    residual_cm : list of float
        Median 3D distance between the tracker's triangulated points and the vertices, per round.
    """
    mesh = np.asarray(mesh_px, np.float64).copy()
    calib = ideal_rig()
    poses = []
    for yaw, pitch in VIEWS:
        poses.append(Pose(_rot(yaw, pitch), np.array([calib.baseline_cm / 2, 0.0, DISTANCE_CM])))
    history = []
    for it in range(iterations + 1):
        model = lift(photo, mesh, rest=rest)
        head = Head(model)
        X = triangulate_views(track_views(ctx, head, calib, poses, tracker_factory))
        err = X - model.neutral
        history.append(float(np.median(np.linalg.norm(err[: T.N_SURFACE], axis=1))))
        if it == iterations:
            break
        R, _, s = model.to_photo
        d = R[2]                                  # the photo's line of sight, in the head frame
        mesh[:, 2] += damping * (err @ d) / s
        log.debug("depth round %d: median residual %.3f cm", it, history[-1])
    return mesh, history
