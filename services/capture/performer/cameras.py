"""The virtual stereo rig: presets, OpenGL projections of OpenCV cameras, and lens distortion.

A rig is a :class:`~ez3d.shared.calibfile.StereoCalibration` (the one calibration format): the
performer renders exactly the cameras the file describes, distortion included, so the file it
writes beside a take is the truth. Pixel convention: OpenCV's (pixel centres at integers,
row 0 at the top).

Presets (``--rig``): ``thesis`` (default: the thesis' two cameras, Table 4.1 intrinsics at
640×480, 18 cm baseline, the mild barrel distortion of a cheap webcam and a small mounting
misalignment, as a real board has), ``ideal`` (:func:`~ez3d.shared.calibfile.ideal_rig`:
identical distortion-free parallel cameras, f = 850 px) or the path of a calibration file.
Options after a colon override a preset: ``thesis:baseline=12,k1=-0.2,fps=60`` (keys
``baseline``, ``f``, ``k1``, ``k2``, ``p1``, ``p2``, ``k3``, ``toe``; a size as ``size=1280x720``).
"""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from ez3d.shared import calibfile
from ez3d.shared.calibfile import StereoCalibration


def _rot(axis: str, deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def thesis_rig(width: int = 640, height: int = 480, baseline_cm: float = 18.0,
               distortion: tuple[float, ...] = (-0.06, 0.05, 0.0004, -0.0003, 0.0),
               misalign_deg: tuple[float, float, float] = (0.25, -0.4, 0.15)) -> StereoCalibration:
    """The thesis' board: Table 4.1's intrinsics (fc ≈ 854/858 and 834/836 px, principal points
    ≈ (298, 232) and (300, 217) at 640×480, scaled to ``width``×``height``), ``baseline_cm``
    apart, a little barrel distortion (the right camera's slightly different) and the right camera
    turned by ``misalign_deg`` (about x, y, z) as a hand-built board is."""
    sx, sy = width / 640.0, height / 480.0
    K1 = np.array([[854.0 * sx, 0, 298.0 * sx], [0, 858.0 * sy, 232.0 * sy], [0, 0, 1]])
    K2 = np.array([[834.0 * sx, 0, 300.0 * sx], [0, 836.0 * sy, 217.0 * sy], [0, 0, 1]])
    D1 = np.asarray(distortion, float)
    D2 = D1 * np.array([1.1, 0.9, -1.0, 1.0, 1.0])[: len(D1)]
    R = _rot("x", misalign_deg[0]) @ _rot("y", misalign_deg[1]) @ _rot("z", misalign_deg[2])
    T = -R @ np.array([baseline_cm, 0.0, 0.0])
    return StereoCalibration((width, height), K1, D1, K2, D2, R, T, rms=0.0, views_used=0,
                             extra={"source": "synthetic performer (thesis rig)"})


def parse_rig(spec: str | None) -> StereoCalibration:
    """A rig from ``thesis`` / ``ideal`` (+ ``:key=value,...``) or a calibration file path.

    Raises
    ------
    ValueError
        Unknown preset or option, or an unreadable file (the message says which).
    """
    spec = (spec or "thesis").strip()
    name, _, opts = spec.partition(":")
    if name not in ("thesis", "ideal"):
        p = Path(spec)
        if not p.is_file():
            raise ValueError(f"rig {spec!r}: neither a preset (thesis, ideal) nor a calibration file")
        return calibfile.load(p)
    kv: dict[str, str] = {}
    for item in filter(None, (o.strip() for o in opts.split(","))):
        k, eq, v = item.partition("=")
        if not eq:
            raise ValueError(f"rig option {item!r} is not key=value")
        kv[k.strip()] = v.strip()
    known = {"baseline", "f", "k1", "k2", "p1", "p2", "k3", "toe", "size"}
    bad = set(kv) - known
    if bad:
        raise ValueError(f"unknown rig option(s) {', '.join(sorted(bad))} (known: {', '.join(sorted(known))})")
    try:
        w, h = (int(x) for x in kv.get("size", "640x480").lower().split("x"))
        num = {k: float(v) for k, v in kv.items() if k != "size"}
    except ValueError:
        raise ValueError(f"rig {spec!r}: values must be numbers (size as WxH)") from None
    base = num.get("baseline", 18.0)
    if name == "ideal":
        D = tuple(num.get(k, 0.0) for k in ("k1", "k2", "p1", "p2", "k3"))
        return ideal_with(w, h, num.get("f", 850.0 * w / 640.0), base, D, num.get("toe", 0.0))
    D0 = (-0.06, 0.05, 0.0004, -0.0003, 0.0)
    D = tuple(num.get(k, d) for k, d in zip(("k1", "k2", "p1", "p2", "k3"), D0))
    c = thesis_rig(w, h, base, D)
    if "f" in num:
        r = num["f"] / c.K1[0, 0]
        for K in (c.K1, c.K2):
            K[0, 0] *= r
            K[1, 1] *= r
    return c


def ideal_with(w, h, f, base, D, toe) -> StereoCalibration:
    c = calibfile.ideal_rig(w, h, f, base, D, toe)
    c.extra["source"] = "synthetic performer (ideal rig)"
    return c


def camera_pose(calib: StereoCalibration, cam: int) -> tuple[np.ndarray, np.ndarray]:
    """``(R, T)`` with ``x_cam = R x_left + T`` for camera 0 (left) or 1 (right)."""
    return (np.eye(3), np.zeros(3)) if cam == 0 else (calib.R, calib.T.ravel())


def gl_projection(K: np.ndarray, size: tuple[int, int], offset=(0.0, 0.0), near: float = 5.0,
                  far: float = 2000.0) -> np.ndarray:
    """4×4 projection of camera coordinates (OpenCV axes, cm) to clip space, such that window
    pixel (u + ox, v + oy) holds the point that the pinhole ``K`` puts at pixel (u, v), and the
    framebuffer's first row (OpenGL's bottom) is image row 0 (so a plain read is top-down)."""
    W, H = size
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2] + offset[0], K[1, 2] + offset[1]
    s = K[0, 1]
    return np.array([
        [2 * fx / W, 2 * s / W, 2 * (cx + 0.5) / W - 1, 0],
        [0, 2 * fy / H, 2 * (cy + 0.5) / H - 1, 0],
        [0, 0, (far + near) / (far - near), -2 * far * near / (far - near)],
        [0, 0, 1, 0]], np.float32)


def distortion_map(K: np.ndarray, D: np.ndarray, size: tuple[int, int]):
    """Where each pixel of the distorted image looks in the ideal pinhole image.

    Returns
    -------
    map : (H, W, 2) float32
        Ideal pixel coordinates (OpenCV convention) of every output pixel.
    box : (x0, y0, x1, y1)
        Bounding box of ``map`` (the ideal image must cover it).
    """
    W, H = size
    D = np.asarray(D, float).ravel()
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    pts = np.stack([xx.ravel(), yy.ravel()], axis=1).reshape(-1, 1, 2)
    if not np.any(D):
        m = pts.reshape(H, W, 2).astype(np.float32)
    else:
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-7)
        und = cv2.undistortPoints(pts, K, D, None, None, K, crit)
        m = und.reshape(H, W, 2).astype(np.float32)
    box = (float(m[..., 0].min()), float(m[..., 1].min()), float(m[..., 0].max()), float(m[..., 1].max()))
    return m, box


def project(points_left: np.ndarray, calib: StereoCalibration, cam: int) -> np.ndarray:
    """``(N, 3)`` points (cm, left camera frame) → ``(N, 2)`` distorted pixels of camera ``cam``."""
    R, T = camera_pose(calib, cam)
    K, D = (calib.K1, calib.D1) if cam == 0 else (calib.K2, calib.D2)
    rvec, _ = cv2.Rodrigues(R)
    px, _ = cv2.projectPoints(np.asarray(points_left, np.float64).reshape(-1, 1, 3), rvec, T.astype(np.float64), K, D)
    return px.reshape(-1, 2)
