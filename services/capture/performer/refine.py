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

OBSERVE = (0, 2)      # the looks of a fresh tracker at each view that count (0: its first, as offline
                      # tools see a still; 2: as it follows a video)
# (yaw, pitch) in degrees and distance in cm of the views each round tracks (both cameras)
VIEWS = ((0.0, 0.0, 55.0), (-14.0, 0.0, 55.0), (14.0, 0.0, 55.0), (0.0, -9.0, 55.0), (0.0, 9.0, 55.0),
         (0.0, 0.0, 40.0), (0.0, 0.0, 47.0), (0.0, 0.0, 65.0), (0.0, 0.0, 80.0))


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
                    for k in range(3):
                        res = tr.predict(img, 0.04 * k)
                        if k in OBSERVE:
                            if not res.ok:
                                out.append((P, None))
                                continue
                            px = res.mesh[:, :2].astype(np.float64)
                            out.append((P, cv2.undistortPoints(px.reshape(-1, 1, 2), K, D).reshape(-1, 2)))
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


def texture_at(query: np.ndarray, pts: np.ndarray, tex: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Where on the texture the surface shows at photo-plane points ``query`` ``(Q, 2)``, for a
    mesh with vertices at ``pts`` ``(N, 2)`` textured from ``tex`` ``(N, 2)``: barycentric
    interpolation in the triangle holding each point (or, outside the mesh, extrapolation from
    the nearest one)."""
    a, b, c = pts[tris[:, 0]], pts[tris[:, 1]], pts[tris[:, 2]]
    v0, v1 = b - a, c - a
    det = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
    det = np.where(np.abs(det) < 1e-12, 1e-12, det)
    d = query[:, None, :] - a[None]                               # (Q, T, 2)
    l1 = (d[..., 0] * v1[:, 1] - d[..., 1] * v1[:, 0]) / det
    l2 = (v0[:, 0] * d[..., 1] - v0[:, 1] * d[..., 0]) / det
    l0 = 1 - l1 - l2
    worst = np.minimum(np.minimum(l0, l1), l2)                    # ≥ 0 inside
    k = np.argmax(worst, axis=1)
    q = np.arange(len(query))
    l0, l1, l2 = l0[q, k], l1[q, k], l2[q, k]
    t = tris[k]
    return l0[:, None] * tex[t[:, 0]] + l1[:, None] * tex[t[:, 1]] + l2[:, None] * tex[t[:, 2]]


def consistent_head(photo: np.ndarray, mesh_px: np.ndarray, ctx, tracker_factory, iterations: int = 4,
                    damping: float = 0.8, rest: dict[str, float] | None = None):
    """The tracker's points on ``photo`` moved to where the tracker sees them on the rendered head.

    Each round renders the neutral head from :data:`VIEWS`, tracks every view, triangulates the
    478 points over all views and moves each vertex towards that point: along the photo's line
    of sight as such, and across it *together with its texture coordinate* (the texture under
    the vertex's new place), so the image does not change while the vertex comes to sit where
    the tracker reports it.

    Returns
    -------
    mesh_px, uv_px : (478, 3), (478, 2)
        Vertices (photo pixels and depth, pixel units) and their texture pixels, for
        :func:`.lift.lift` (``rest`` already applied).
    residual_cm : list of float
        Median 3D distance between the tracker's triangulated points and the vertices, per round.
    """
    model = lift(photo, np.asarray(mesh_px, np.float64), rest=rest)
    mesh, uv_px = model.photo_points(), model.texture_px()
    calib = ideal_rig()
    poses = [Pose(_rot(yaw, pitch), np.array([calib.baseline_cm / 2, 0.0, dist])) for yaw, pitch, dist in VIEWS]
    history = []
    for it in range(iterations + 1):
        model = lift(photo, mesh, uv_px=uv_px)
        head = Head(model)
        X = triangulate_views(track_views(ctx, head, calib, poses, tracker_factory))
        err = X - model.neutral
        history.append(float(np.median(np.linalg.norm(err[: T.N_SURFACE], axis=1))))
        log.debug("head round %d: median residual %.3f cm", it, history[-1])
        if it == iterations:
            break
        new = model.photo_points(model.neutral + damping * err)
        surf = slice(0, T.N_SURFACE)
        uv_px = uv_px.copy()
        uv_px[surf] = texture_at(new[surf, :2], mesh[surf, :2], uv_px[surf], model.tris)
        mesh = new
    return mesh, uv_px, history
