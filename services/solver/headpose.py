"""Rigid head pose: the rotation and translation that carry the performer's neutral shape onto
the current 3D landmarks (Kabsch/Umeyama on the points that expressions do not move).

Pose convention: ``x_cam = R @ x_head + t``; ``q`` is R as a unit quaternion ``[x, y, z, w]``
(scalar last, as three.js and glTF use), ``t`` in cm in the left camera frame. The head frame is
the neutral shape's own: origin at its centroid of stable points, x towards the performer's left
eye... (see :func:`head_frame`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .landmarks68 import STABLE


@dataclass
class Pose:
    R: np.ndarray          # (3, 3)
    t: np.ndarray          # (3,) cm
    rms_cm: float = 0.0    # residual of the rigid fit over the stable points

    @property
    def q(self) -> np.ndarray:
        return quaternion_from_matrix(self.R)

    def to_head(self, pts: np.ndarray) -> np.ndarray:
        """Camera-frame points → head frame (undo the pose)."""
        return (pts - self.t) @ self.R

    def to_dict(self) -> dict:
        return {"q": [round(float(v), 6) for v in self.q], "t": [round(float(v), 4) for v in self.t]}


IDENTITY = Pose(np.eye(3), np.zeros(3))


def kabsch(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> Pose:
    """Best rotation + translation (no scale) with ``dst ≈ R @ src + t`` for ``(N, 3)`` points."""
    w = np.ones(len(src)) if weights is None else np.asarray(weights, float)
    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    H = (src - cs).T @ ((dst - cd) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    t = cd - R @ cs
    res = dst - (src @ R.T + t)
    return Pose(R, t, float(np.sqrt(w @ np.sum(res ** 2, axis=1))))


def head_frame(neutral68: np.ndarray) -> np.ndarray:
    """Express a neutral 68-point shape (camera frame) in its own head frame: origin at the
    centroid of the stable points, x from the right to the left eye corners, y down the face,
    z out of the face towards the camera's direction of view."""
    c = neutral68[list(STABLE)].mean(axis=0)
    x = neutral68[45] - neutral68[36]                   # right outer → left outer eye corner
    x /= np.linalg.norm(x)
    down = neutral68[8] - neutral68[27]                 # nose bridge → chin
    z = np.cross(x, down)
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    B = np.stack([x, y, z])                             # rows: head axes in camera coordinates
    return (neutral68 - c) @ B.T


def solve_pose(reference68: np.ndarray, current68: np.ndarray, stable=STABLE) -> Pose:
    """Pose of ``current68`` (camera frame) relative to ``reference68`` (head frame)."""
    idx = list(stable)
    ok = np.all(np.isfinite(current68[idx]), axis=1)
    idx = [i for i, k in zip(idx, ok) if k]
    if len(idx) < 4:
        return IDENTITY
    return kabsch(reference68[idx], current68[idx])


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[x, y, z, w]`` (w ≥ 0) of a rotation matrix."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.asarray(q, float)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_quaternion(q) -> np.ndarray:
    x, y, z, w = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def angle_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle of the rotation between two rotation matrices, in degrees."""
    c = (np.trace(R1.T @ R2) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
