"""Metric 3D from two views.

Two models:

- :func:`triangulate` (default): undistort both views with the full calibration, linear DLT
  triangulation, per-point reprojection error in pixels (distortion included);
- :func:`triangulate_parallel`: the thesis' ideal parallel rig (eq. 2.37–2.41), for comparison.

Everything is in the left camera's frame (x right, y down, z forward), in the calibration's
unit (cm). Pure numpy/OpenCV: no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ez3d.shared.calibfile import StereoCalibration


@dataclass
class Triangulation:
    """``points``: ``(N, 3) float64`` cm; ``error_px``: ``(N,)`` mean reprojection error of each
    point over both views; ``rms_px``: over all points."""

    points: np.ndarray
    error_px: np.ndarray

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(np.mean(self.error_px ** 2))) if self.error_px.size else float("nan")


def undistort(pts: np.ndarray, K: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Pixel points ``(N, 2)`` → normalised image coordinates ``(N, 2)`` (distortion removed)."""
    p = np.ascontiguousarray(pts, np.float64).reshape(-1, 1, 2)
    return cv2.undistortPoints(p, K, D).reshape(-1, 2)


def project(points: np.ndarray, K: np.ndarray, D: np.ndarray, R: np.ndarray | None = None,
            T: np.ndarray | None = None) -> np.ndarray:
    """3D points ``(N, 3)`` in the left frame → pixels ``(N, 2)`` of a camera at (R, T)."""
    rvec = cv2.Rodrigues(np.eye(3) if R is None else R)[0]
    tvec = np.zeros(3) if T is None else np.asarray(T, float)
    out, _ = cv2.projectPoints(np.ascontiguousarray(points, np.float64).reshape(-1, 1, 3), rvec, tvec, K, D)
    return out.reshape(-1, 2)


def triangulate(calib: StereoCalibration, left_px: np.ndarray, right_px: np.ndarray) -> Triangulation:
    """Triangulate corresponding pixel points ``(N, 2)`` of the left and right view."""
    nl = undistort(left_px, calib.K1, calib.D1)
    nr = undistort(right_px, calib.K2, calib.D2)
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([calib.R, calib.T.reshape(3, 1)])
    X = cv2.triangulatePoints(P1, P2, nl.T, nr.T)
    pts = (X[:3] / X[3]).T
    el = np.linalg.norm(project(pts, calib.K1, calib.D1) - left_px, axis=1)
    er = np.linalg.norm(project(pts, calib.K2, calib.D2, calib.R, calib.T) - right_px, axis=1)
    return Triangulation(pts, 0.5 * (el + er))


def triangulate_parallel(left_px: np.ndarray, right_px: np.ndarray, f1: float, f2: float, b: float,
                         c1=(0.0, 0.0), c2=(0.0, 0.0)) -> np.ndarray:
    """The thesis' ideal parallel rig (eq. 2.37–2.41): ``(N, 3)`` points from pixel coordinates,
    ``c1``/``c2`` the principal points subtracted first, ``b`` the baseline.

    Z = f1·f2·b / (u_x·f2 − u'_x·f1), X = u_x/f1·Z, Y = u_y/f1·Z.
    """
    u = np.asarray(left_px, float) - np.asarray(c1, float)
    v = np.asarray(right_px, float) - np.asarray(c2, float)
    disparity = u[:, 0] * f2 - v[:, 0] * f1
    with np.errstate(divide="ignore", invalid="ignore"):
        Z = f1 * f2 * b / disparity
    return np.stack([u[:, 0] / f1 * Z, u[:, 1] / f1 * Z, Z], axis=1)
