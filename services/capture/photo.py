"""A light stereo source: a real face photo on a plane in front of two virtual cameras, with a
little head motion and 2D expression warps (mouth, smile, brows, blinks) so the weights move.

The full textured-3D performer with ground truth is :mod:`ez3d.capture.performer`; this one is
cheaper and needs no OpenGL. The photo's landmarks are found once with the tracker.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from ez3d.shared.calibfile import StereoCalibration, ideal_rig


def _gauss(x, y, cx, cy, s):
    return np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * s * s))


class PhotoRig:
    """Render stereo pairs of an animated photo.

    Parameters
    ----------
    photo : (H, W, 3) uint8
    mesh : (478, 2) float
        The tracker's landmarks on ``photo`` (pixels).
    calib : StereoCalibration
        The virtual cameras (default: the thesis' rig, 18 cm baseline, f = 850 px).
    """

    def __init__(self, photo: np.ndarray, mesh: np.ndarray, calib: StereoCalibration | None = None,
                 distance_cm: float = 60.0, face_width_cm: float = 14.0):
        self.photo = photo
        self.calib = calib or ideal_rig()
        self.distance = distance_cm
        h, w = photo.shape[:2]
        m = mesh[:, :2].astype(np.float32)
        self.m = m
        face_px = float(np.linalg.norm(m[454] - m[234]))
        self.cm_per_px = face_width_cm / face_px
        self.centre = m[[1, 168]].mean(axis=0)        # nose, between the eyes
        # expressions only change the face: work in its bounding box, expanded
        lo, hi = m.min(0), m.max(0)
        pad = 0.35 * (hi - lo)
        x0, y0 = np.maximum(0, (lo - pad)).astype(int)
        x1, y1 = np.minimum([w, h], (hi + pad)).astype(int)
        self.roi = (x0, y0, x1, y1)
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
        self._xx, self._yy = xx, yy
        mouth_w = float(np.linalg.norm(m[291] - m[61]))
        self._fields = self._expression_fields(m, mouth_w)
        self._gap = self._mouth_gap(m, mouth_w)

    def _expression_fields(self, m, mouth_w):
        xx, yy = self._xx, self._yy
        f = {}
        # open jaw: everything below the lip line moves down, fading towards the jaw's sides
        lip_y = float(m[[13, 14]].mean(axis=0)[1])
        chin = m[152]
        cx = float(m[[61, 291]].mean(axis=0)[0])
        side = np.exp(-((xx - cx) / (1.1 * mouth_w)) ** 2)
        below = np.clip((yy - lip_y) / (0.08 * mouth_w), 0, 1) * np.clip(1 - (yy - chin[1]) / (0.6 * mouth_w), 0, 1)
        f["jawOpen"] = (np.zeros_like(xx), -0.45 * mouth_w * side * below)
        for name, corner, sgn in (("mouthSmileLeft", m[291], 1), ("mouthSmileRight", m[61], -1)):
            g = _gauss(xx, yy, corner[0], corner[1], 0.35 * mouth_w)
            f[name] = (-sgn * 0.18 * mouth_w * g, 0.10 * mouth_w * g)
        for name, brow in (("browOuterUpLeft", m[[334, 296, 300]].mean(0)), ("browOuterUpRight", m[[105, 66, 70]].mean(0))):
            g = _gauss(xx, yy, brow[0], brow[1] + 0.1 * mouth_w, 0.45 * mouth_w)
            f[name] = (np.zeros_like(xx), 0.22 * mouth_w * g)
        for name, up, lo, a, b in (("eyeBlinkLeft", 386, 374, 362, 263), ("eyeBlinkRight", 159, 145, 33, 133)):
            ex = float((m[a, 0] + m[b, 0]) / 2)
            ew = float(abs(m[b, 0] - m[a, 0]))
            top, bot = float(m[up, 1]), float(m[lo, 1])
            h = bot - top
            inside = np.exp(-((xx - ex) / (0.55 * ew)) ** 4) * np.clip((yy - (top - 0.8 * h)) / (0.8 * h), 0, 1) \
                * np.clip(((bot + 0.3 * h) - yy) / (0.3 * h + 1e-3), 0, 1)
            f[name] = (np.zeros_like(xx), 1.15 * h * inside * np.clip((yy - top + 0.8 * h) / (1.8 * h), 0, 1))
        return f

    def _mouth_gap(self, m, mouth_w):
        cx = float(m[[61, 291]].mean(axis=0)[0])
        lip_y = float(m[[13, 14]].mean(axis=0)[1])
        return cx, lip_y, mouth_w

    def warp(self, weights: dict[str, float]) -> np.ndarray:
        """The photo with expression ``weights`` (0..1) applied, as an inverse map (cv2.remap)."""
        dx = np.zeros_like(self._xx)
        dy = np.zeros_like(self._yy)
        for k, w in weights.items():
            if k in self._fields and w:
                fx, fy = self._fields[k]
                dx += w * fx
                dy += w * fy
        x0, y0, x1, y1 = self.roi
        img = self.photo.copy()
        face = cv2.remap(self.photo, self._xx + dx, self._yy + dy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        jaw = weights.get("jawOpen", 0.0)
        if jaw > 0.02:   # a dark mouth interior in the opening, softly shaded
            cx, lip_y, mw = self._gap
            gap = 0.45 * mw * jaw
            xx, yy = self._xx, self._yy
            mask = np.exp(-((xx - cx) / (0.42 * mw)) ** 4) * np.exp(-((yy - (lip_y + gap / 2)) / (0.5 * gap + 1)) ** 4)
            face = (face * (1 - 0.75 * mask[..., None]) + np.array([60, 20, 25]) * 0.75 * mask[..., None]).astype(np.uint8)
        img[y0:y1, x0:x1] = face
        return img

    def homography(self, cam: int, yaw: float, pitch: float, t: np.ndarray) -> np.ndarray:
        """Photo pixels → image pixels of camera ``cam`` (0 left, 1 right) for a head pose."""
        c = self.calib
        K = c.K1 if cam == 0 else c.K2
        Rc, Tc = (np.eye(3), np.zeros(3)) if cam == 0 else (c.R, c.T)
        ry = np.array([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]])
        rx = np.array([[1, 0, 0], [0, math.cos(pitch), -math.sin(pitch)], [0, math.sin(pitch), math.cos(pitch)]])
        Ro = ry @ rx
        mid = -c.R.T @ c.T / 2                        # halfway between the camera centres
        origin = mid + np.array([0, 0, self.distance]) + t
        s = self.cm_per_px
        A = np.column_stack([Ro[:, 0] * s, Ro[:, 1] * s, origin - Ro @ np.array([self.centre[0] * s, self.centre[1] * s, 0])])
        return K @ (Rc @ A + np.outer(Tc, [0, 0, 1]))

    def render(self, weights: dict[str, float], yaw=0.0, pitch=0.0, t=(0, 0, 0)) -> tuple[np.ndarray, np.ndarray]:
        img = self.warp(weights)
        w, h = self.calib.image_size
        out = []
        for cam in (0, 1):
            H = self.homography(cam, yaw, pitch, np.asarray(t, float))
            out.append(cv2.warpPerspective(img, H, (w, h), flags=cv2.INTER_LINEAR,
                                           borderMode=cv2.BORDER_CONSTANT, borderValue=(40, 40, 48)))
        return out[0], out[1]


def default_motion(t: float) -> tuple[dict[str, float], float, float, tuple[float, float, float]]:
    """A gentle loop: mouth, smile, brows and blinks at different rates, and a small head sway."""
    s = lambda f, ph=0.0: 0.5 - 0.5 * math.cos(2 * math.pi * f * t + ph)
    blink = max(0.0, 1 - abs(((t % 3.7) - 0.2) / 0.15)) if (t % 3.7) < 0.35 else 0.0
    weights = {"jawOpen": s(0.23) ** 2, "mouthSmileLeft": s(0.11, 1.0) * 0.8, "mouthSmileRight": s(0.11, 1.0) * 0.8,
               "browOuterUpLeft": s(0.17, 2.0) * 0.7, "browOuterUpRight": s(0.17, 2.0) * 0.7,
               "eyeBlinkLeft": blink, "eyeBlinkRight": blink}
    yaw = math.radians(6) * math.sin(2 * math.pi * 0.07 * t)
    pitch = math.radians(3) * math.sin(2 * math.pi * 0.05 * t)
    return weights, yaw, pitch, (1.5 * math.sin(2 * math.pi * 0.09 * t), 0.0, 4.0 * math.sin(2 * math.pi * 0.04 * t))
