"""The stereo calibration file: versioned JSON, the one format every tool reads and writes.

Fields (lengths in cm, the unit of the chessboard square): ``version``, ``image_size`` [w, h],
``K1``, ``D1``, ``K2``, ``D2`` (intrinsics and OpenCV distortion of the left and right camera),
``R``, ``T`` (right camera from left: ``x_r = R x_l + T``), ``rms`` (stereo reprojection RMS, px),
``views_used``; optional ``E``, ``F``, ``R1``, ``R2``, ``P1``, ``P2``, ``Q`` (rectification, as
OpenCV's ``stereoRectify`` gives them; checked for shape and finiteness when present),
``per_view_rms`` (one entry per image pair: ``name``, ``found``, ``rms_left``, ``rms_right``,
``rms``, ``used``, ``reason``), ``views_rejected`` (``name``, ``reason``), ``rms_left``/``rms_right``
(each camera alone), ``epipolar_px``, ``distortion_model``, ``board`` (``kind``, ``spec``,
``inner_corners``, ``square``...), ``unit`` (``"cm"``, or ``"squares"`` when the square size was
unknown), ``created``, ``source``. Unknown fields are kept and written back.
"""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import atomic

VERSION = 1
MAX_FILE_BYTES = 1 << 20
OPTIONAL_MATRICES = {"E": (3, 3), "F": (3, 3), "R1": (3, 3), "R2": (3, 3), "P1": (3, 4), "P2": (3, 4),
                     "Q": (4, 4)}


class CalibrationError(ValueError):
    """A calibration file or body that cannot be used; the message says what is wrong."""


@dataclass
class StereoCalibration:
    image_size: tuple[int, int]
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    rms: float = float("nan")
    views_used: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def baseline_cm(self) -> float:
        return float(np.linalg.norm(self.T))

    def projection_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """``P1 = K1 [I|0]``, ``P2 = K2 [R|T]`` (3×4, pixels, for distorted-free points)."""
        P1 = self.K1 @ np.hstack([np.eye(3), np.zeros((3, 1))])
        P2 = self.K2 @ np.hstack([self.R, self.T.reshape(3, 1)])
        return P1, P2

    def scaled_to(self, size: tuple[int, int]) -> "StereoCalibration":
        """The same rig for images resized to ``size`` (w, h): focal lengths and principal
        points scaled (pixel centres kept), distortion, R and T unchanged. Rectification fields
        are dropped (recompute them for the new size)."""
        sx, sy = size[0] / self.image_size[0], size[1] / self.image_size[1]

        def k(K):
            K = K.copy()
            K[0, 0], K[0, 1], K[1, 1] = K[0, 0] * sx, K[0, 1] * sx, K[1, 1] * sy
            K[0, 2], K[1, 2] = (K[0, 2] + 0.5) * sx - 0.5, (K[1, 2] + 0.5) * sy - 0.5
            return K

        extra = {key: v for key, v in self.extra.items() if key not in OPTIONAL_MATRICES}
        extra["scaled_from"] = [int(self.image_size[0]), int(self.image_size[1])]
        return StereoCalibration((int(size[0]), int(size[1])), k(self.K1), self.D1.copy(), k(self.K2),
                                 self.D2.copy(), self.R.copy(), self.T.copy(), self.rms, self.views_used, extra)

    def to_dict(self) -> dict[str, Any]:
        d = {
            "version": VERSION,
            "image_size": [int(self.image_size[0]), int(self.image_size[1])],
            "K1": self.K1.tolist(), "D1": self.D1.ravel().tolist(),
            "K2": self.K2.tolist(), "D2": self.D2.ravel().tolist(),
            "R": self.R.tolist(), "T": self.T.ravel().tolist(),
            "rms": None if not math.isfinite(self.rms) else float(self.rms),
            "views_used": int(self.views_used),
        }
        for k, v in self.extra.items():
            d[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return d

    @classmethod
    def from_dict(cls, d: Any, where: str = "calibration") -> "StereoCalibration":
        if not isinstance(d, dict):
            raise CalibrationError(f"{where}: not a JSON object")
        if d.get("version") != VERSION:
            raise CalibrationError(f"{where}: version {d.get('version')!r}, this build reads version {VERSION}")
        missing = [k for k in ("image_size", "K1", "D1", "K2", "D2", "R", "T") if k not in d]
        if missing:
            raise CalibrationError(f"{where}: lacks {', '.join(missing)}")

        def arr(k, shape=None, sizes=None):
            try:
                a = np.asarray(d[k], dtype=np.float64)
            except (TypeError, ValueError):
                raise CalibrationError(f"{where}: {k} is not numeric") from None
            if shape and a.shape != shape:
                raise CalibrationError(f"{where}: {k} has shape {a.shape}, expected {shape}")
            if sizes and a.ndim == 1 and a.size not in sizes:
                raise CalibrationError(f"{where}: {k} has {a.size} coefficients, expected one of {sizes}")
            if sizes and a.ndim != 1:
                raise CalibrationError(f"{where}: {k} must be a flat list")
            if not np.all(np.isfinite(a)):
                raise CalibrationError(f"{where}: {k} holds NaN or infinity")
            return a

        size = d["image_size"]
        if (not isinstance(size, (list, tuple)) or len(size) != 2
                or not all(isinstance(v, int) and 0 < v <= 16384 for v in size)):
            raise CalibrationError(f"{where}: image_size must be [width, height] in pixels")
        K1, K2 = arr("K1", (3, 3)), arr("K2", (3, 3))
        for name, K in (("K1", K1), ("K2", K2)):
            if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1:
                raise CalibrationError(f"{where}: {name} is not a camera matrix (fx, fy > 0, K[2][2] = 1)")
        R = arr("R", (3, 3))
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise CalibrationError(f"{where}: R is not a rotation matrix")
        T = arr("T", (3,))
        if np.linalg.norm(T) <= 0:
            raise CalibrationError(f"{where}: T is zero (no baseline)")
        rms = d.get("rms")
        if rms is not None and not (isinstance(rms, (int, float)) and not isinstance(rms, bool)
                                    and math.isfinite(rms) and rms >= 0):
            raise CalibrationError(f"{where}: rms must be a non-negative number of pixels")
        views = d.get("views_used", 0)
        if not (isinstance(views, int) and not isinstance(views, bool) and views >= 0):
            raise CalibrationError(f"{where}: views_used must be a non-negative integer")
        optional = {k: arr(k, shape) for k, shape in OPTIONAL_MATRICES.items() if d.get(k) is not None}
        known = {"version", "image_size", "K1", "D1", "K2", "D2", "R", "T", "rms", "views_used"}
        return cls(image_size=(size[0], size[1]), K1=K1, D1=arr("D1", sizes=(4, 5, 8, 12, 14)), K2=K2,
                   D2=arr("D2", sizes=(4, 5, 8, 12, 14)), R=R, T=T,
                   rms=float(rms) if isinstance(rms, (int, float)) else float("nan"),
                   views_used=views,
                   extra={**{k: v for k, v in d.items() if k not in known}, **optional})


def loads(text: str | bytes, where: str = "calibration") -> StereoCalibration:
    if len(text) > MAX_FILE_BYTES:
        raise CalibrationError(f"{where}: {len(text)} bytes is too large for a calibration file")
    try:
        d = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
        raise CalibrationError(f"{where}: not JSON ({e})") from None
    return StereoCalibration.from_dict(d, where)


def load(path: str | os.PathLike) -> StereoCalibration:
    """Read and validate a calibration file; CalibrationError says what is wrong."""
    p = Path(path)
    try:
        data = p.read_bytes()[: MAX_FILE_BYTES + 1]
    except OSError as e:
        raise CalibrationError(f"{p}: cannot read ({e.strerror})") from None
    return loads(data, str(p))


def save(path: str | os.PathLike, calib: StereoCalibration) -> Path:
    """Write atomically (temp file + rename)."""
    d = calib.to_dict()
    d.setdefault("created", time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    return atomic.write_json(path, d)


def ideal_rig(width: int = 640, height: int = 480, f_px: float = 850.0, baseline_cm: float = 18.0,
              distortion: tuple[float, ...] = (0, 0, 0, 0, 0), toe_in_deg: float = 0.0) -> StereoCalibration:
    """The thesis' rig as a calibration: two identical cameras side by side, the right one
    ``baseline_cm`` to the left camera's +x, optionally toed in towards each other."""
    K = np.array([[f_px, 0, (width - 1) / 2], [0, f_px, (height - 1) / 2], [0, 0, 1]], float)
    a = math.radians(toe_in_deg)
    # right camera turned by -a about y (towards the left camera's axis), positioned at +b x
    R = np.array([[math.cos(a), 0, -math.sin(a)], [0, 1, 0], [math.sin(a), 0, math.cos(a)]])
    C = np.array([baseline_cm, 0.0, 0.0])        # right camera centre in the left frame
    T = -R @ C
    D = np.asarray(distortion, float)
    return StereoCalibration((width, height), K, D.copy(), K.copy(), D.copy(), R, T, rms=0.0, views_used=0,
                             extra={"source": "synthetic"})
