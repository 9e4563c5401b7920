"""Head pose from the solver's camera frame (OpenCV: x right, y down, z forward) to the
avatar's glTF frame (y up, z towards the viewer). Performer's left is camera +x and avatar +x,
so the avatar moves like a puppet (not a mirror)."""
from __future__ import annotations

import numpy as np

FLIP = np.diag([1.0, -1.0, -1.0])


def to_avatar(q, t, rest_t=None, translate_scale: float = 1.0):
    """Solver ``q`` [x, y, z, w] and ``t`` cm → (3×3 rotation, translation) in avatar axes;
    translation relative to ``rest_t`` (the performer's rest position), 0 when unknown."""
    x, y, z, w = [float(v) for v in q]
    qa = np.array([x, -y, -z, w])
    n = np.linalg.norm(qa)
    qa = qa / n if n > 0 else np.array([0, 0, 0, 1.0])
    x, y, z, w = qa
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    tt = np.zeros(3) if rest_t is None else FLIP @ (np.asarray(t, float) - np.asarray(rest_t, float)) * translate_scale
    return R, tt
