"""Head pose from the solver's camera frame to the renderers' frames.

The solver's pose is ``x_cam = R x_head + t`` in the left camera's OpenCV frame (x to the image's
right = the performer's left, y down, z from the camera towards the performer), ``q`` scalar
last, ``t`` in cm; at the performer's rest pose R is (nearly) the identity.

- **Avatar / glTF / three.js** (right-handed; +x the avatar's own left, +y up, +z out of its face
  towards the viewer): the axes are the camera's with y and z flipped, F = diag(1, −1, −1), so
  R_a = F R F, i.e. ``q_a = (x, −y, −z, w)``, and ``t_a = F (t − t_rest)``. The avatar moves like a
  puppet seen through the camera, not like a mirror: the performer turns to their left, the
  avatar turns to its own left.
- **Unity / VMC** (left-handed; +x the character's right, +y up, +z its forward): the axes are
  the camera's negated, U = −I, so R_u = U R U = R: ``q_u = q`` unchanged, and
  ``p_u = −(t − t_rest)``, in metres (Unity's unit).

The head turns about a pivot low in the neck: x and z at the centre of the avatar's bounding box,
y at :data:`PIVOT_HEIGHT` of its height from the bottom (the browser uses the same rule).
"""
from __future__ import annotations

import numpy as np

FLIP = np.diag([1.0, -1.0, -1.0])
PIVOT_HEIGHT = 0.35          # the pivot's height, as a fraction of the avatar's height from its lowest point
TRANSLATE_SCALE = 0.5        # performer cm → avatar cm (half: the avatar stays framed)


def matrix(q) -> np.ndarray:
    """3×3 rotation of a quaternion ``[x, y, z, w]`` (normalised here; zero → identity)."""
    qa = np.asarray(q, float)
    n = np.linalg.norm(qa)
    if not np.isfinite(n) or n == 0:
        return np.eye(3)
    x, y, z, w = qa / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def to_avatar(q, t, rest_t=None, translate_scale: float = TRANSLATE_SCALE):
    """Solver ``q`` [x, y, z, w] and ``t`` cm → (3×3 rotation, translation cm) in avatar axes;
    translation relative to ``rest_t`` (the performer's rest position), 0 when unknown."""
    x, y, z, w = [float(v) for v in q]
    R = matrix([x, -y, -z, w])
    if rest_t is None:
        return R, np.zeros(3)
    d = np.asarray(t, float) - np.asarray(rest_t, float)
    if not np.all(np.isfinite(d)):
        d = np.zeros(3)
    return R, FLIP @ d * translate_scale


def to_unity(q, t, rest_t=None) -> tuple[list[float], list[float]]:
    """Solver pose → Unity's left-handed frame: (position [x, y, z] metres relative to the rest
    position, quaternion [x, y, z, w]); see the module's note."""
    qa = np.asarray(q, float)
    n = np.linalg.norm(qa)
    qa = qa / n if np.isfinite(n) and n > 0 else np.array([0.0, 0.0, 0.0, 1.0])
    if rest_t is None:
        p = np.zeros(3)
    else:
        p = -(np.asarray(t, float) - np.asarray(rest_t, float)) / 100.0
        if not np.all(np.isfinite(p)):
            p = np.zeros(3)
    return [float(v) for v in p], [float(v) for v in qa]


def pivot(vertices: np.ndarray) -> np.ndarray:
    """The point the head turns about (see the module's note), ``(3,)``."""
    lo, hi = vertices.min(0), vertices.max(0)
    c = (lo + hi) / 2
    return np.array([c[0], lo[1] + PIVOT_HEIGHT * (hi[1] - lo[1]), c[2]])


def model_matrix(R: np.ndarray, t: np.ndarray, pivot_point: np.ndarray) -> np.ndarray:
    """4×4 model matrix: rotate ``R`` about ``pivot_point``, then translate by ``t``."""
    m = np.eye(4)
    m[:3, :3] = R
    m[:3, 3] = pivot_point - R @ pivot_point + t
    return m
