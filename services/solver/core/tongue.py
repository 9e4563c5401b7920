"""``tongueOut``, which the tracker does not score: a colour detector on each view's mouth crop,
seeded by that view's landmarks.

Per view (:func:`measure`): the mouth is warped into a small canonical crop (the eye line
horizontal, 40 pixels per eye-corner distance, the origin between the mouth corners), so every
length below is in face units (IOD: outer eye corner to outer eye corner). Each pixel's redness
``log(R/G)`` is measured against the same frame's skin (the cheeks beside the mouth corners) and
lips (the upper lip's band between the tracker's outer and inner contours, its upper quartile):
``(redness − skin) / (lip − skin)``, so a colour cast, a brighter or darker frame and the
performer's own complexion cancel. Tongue-coloured: at least :data:`RED` of the lip's redness and
not dark (the open mouth's cavity); teeth are white, so never red. Two areas count:

- ``out_area``: tongue-coloured pixels beyond the mouth zone (the tracker's outer lip contour and
  an ellipse of a lip's height around the mouth line, since a pressed lip is wider than its
  contour) and below the mouth corners, in regions that hold a clearly red pixel and reach the
  mouth zone: the tongue over the chin or out of a corner;
- ``in_area``: lit tongue-coloured pixels well inside the mouth opening (the inner contour less a
  margin): the tongue between the lips; half weight, since a tongue resting in an open mouth
  shows there too.

``score = (out_area + in_area / 2) / FULL_AREA`` is about 0 without a tongue and 1 for a tongue
fully out. The two views are fused like the tracker's scores (by quality and frontality:
:func:`ez3d.solver.core.score_fusion.fuse`) and calibrated per performer like them (neutral → 0,
the ``tongue_out`` pose → 1). ``protrusion`` (IOD beyond the mouth zone) is reported beside.
Where the tracker draws its inner lip contour round the whole tongue (it did on the synthetic
performer's rendered tongue, not on the real Twente frames) only ``in_area`` is left: a low score.

Pure numpy/OpenCV, no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

SHAPE = "tongueOut"
SHAPES: tuple[str, ...] = (SHAPE,)

# The tracker's lip contours (MediaPipe's 468/478-point topology).
OUTER_LIP = (61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291, 409, 270, 269, 267, 0, 37, 39, 40, 185)
INNER_LIP = (78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308, 415, 310, 311, 312, 13, 82, 81, 80, 191)
UPPER_LIP_BAND = (61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291,     # outer contour, left to right,
                  308, 415, 310, 311, 312, 13, 82, 81, 80, 191, 78)    # then the inner one back
CORNERS = (61, 291)
EYE_CORNERS = (33, 263)

PX = 40                                   # crop pixels per IOD
BOX = (-0.65, 0.65, -0.35, 1.1)           # crop x0, x1, y0, y1 (IOD; y down the face)
LIP_QUANTILE = 0.75                       # the lip's redness: this quantile of the upper lip's band
RED = 0.6                                 # tongue-coloured: this share of the lip's redness
SEED = 1.0                                # a region beyond the lips needs one pixel this red
MIN_LIGHT = 0.35                          # not dark: brightness ≥ this share of the skin's
LIT_INSIDE = 0.5                          # inside the mouth: lit, ≥ this share of the skin's
LIP_HEIGHT = 0.16                         # the mouth zone's ellipse: half height (IOD),
CORNER_MARGIN = 0.03                      # and how far past each corner it reaches (IOD)
OUT_MARGIN = 0.02                         # beyond the mouth zone by at least this (IOD)
INSIDE_MARGIN = 0.05                      # inside the opening by at least this (IOD)
ABOVE_CORNERS = -0.04                     # the search stops this far above the corners (IOD)
FULL_AREA = 0.08                          # IOD²: a tongue fully out (0.06–0.08 on the Twente frames)
MIN_CONTRAST = 0.03                       # lip − skin redness floor (lips as pale as skin)

_W, _H = round((BOX[1] - BOX[0]) * PX), round((BOX[3] - BOX[2]) * PX)
_Y, _X = np.mgrid[0:_H, 0:_W]
_CX, _CY = _X / PX + BOX[0], _Y / PX + BOX[2]
_SKIN = ((np.abs(_CX) > 0.3) & (np.abs(_CX) < 0.55) & (_CY > -0.3) & (_CY < -0.05)).ravel()
_BELOW = _CY > ABOVE_CORNERS
_LOG = np.log(np.arange(256, dtype=np.float32) + 4.0)      # log of a channel value (+4: dark noise)
_ORIGIN = (round(-BOX[0] * PX), round(-BOX[2] * PX))


@dataclass(frozen=True)
class TongueView:
    """One view's measurement: ``score`` (about 0 without a tongue, 1 fully out), the areas
    (IOD²), ``protrusion`` (IOD beyond the mouth zone, 90th percentile), the frame's lip − skin
    redness ``contrast`` (what the colours were normalised by) and the ``opening`` searched for
    ``in_area`` (IOD²)."""

    score: float
    out_area: float = 0.0
    in_area: float = 0.0
    protrusion: float = 0.0
    contrast: float = 0.0
    opening: float = 0.0


NONE = TongueView(0.0)


def crop_transform(xy: np.ndarray) -> np.ndarray | None:
    """The ``(2, 3)`` affine map from image pixels to the canonical crop, or None when the eye
    corners coincide."""
    a, b = xy[EYE_CORNERS[0], :2].astype(float), xy[EYE_CORNERS[1], :2].astype(float)
    d = b - a
    iod = float(np.hypot(d[0], d[1]))
    if iod < 1e-3:
        return None
    c, s = d * (PX / iod / iod)
    o = (xy[CORNERS[0], :2] + xy[CORNERS[1], :2]) * 0.5
    return np.array([[c, s, -(c * o[0] + s * o[1]) - BOX[0] * PX],
                     [-s, c, -(-s * o[0] + c * o[1]) - BOX[2] * PX]])


def _fill(points: np.ndarray) -> np.ndarray:
    m = np.zeros((_H, _W), np.uint8)
    cv2.fillPoly(m, [np.round(points).astype(np.int32)], 1)
    return m


def _quantile(x: np.ndarray, q: float) -> float:
    k = int(q * (len(x) - 1))
    return float(np.partition(x, k)[k])


def _median(x: np.ndarray) -> float:
    return _quantile(x, 0.5)


def measure(image: np.ndarray, xy: np.ndarray, rgb: bool = True) -> TongueView:
    """The tongue in one view: ``image`` ``(h, w, 3)`` uint8 (RGB, or BGR with ``rgb=False``),
    ``xy`` ``(≥468, 2)`` the tracker's landmarks in that image's pixels."""
    M = crop_transform(xy)
    if M is None:
        return NONE
    crop = cv2.warpAffine(image, M, (_W, _H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    p = xy[:, :2] @ M[:, :2].T + M[:, 2]
    redness = _LOG[crop[..., 0 if rgb else 2]] - _LOG[crop[..., 1]]
    light = cv2.cvtColor(crop, cv2.COLOR_RGB2GRAY if rgb else cv2.COLOR_BGR2GRAY)
    skin_light = _median(light.ravel()[_SKIN])
    if skin_light < 10:                                      # the cheeks are outside the image or black
        return NONE
    skin_red = _median(redness.ravel()[_SKIN])
    lip, inner = _fill(p[list(OUTER_LIP)]), _fill(p[list(INNER_LIP)])
    band = redness[(_fill(p[list(UPPER_LIP_BAND)]) > inner)]
    lip_red = _quantile(band, LIP_QUANTILE) if len(band) else skin_red + 0.08
    contrast = max(lip_red - skin_red, MIN_CONTRAST)
    rel = (redness - skin_red) * (1.0 / contrast)
    lit = light > MIN_LIGHT * skin_light
    red = (rel > RED) & lit

    half = float(np.hypot(*(p[CORNERS[1]] - p[CORNERS[0]]))) / 2.0
    zone = lip.copy()
    cv2.ellipse(zone, _ORIGIN, (round(half + CORNER_MARGIN * PX), round(LIP_HEIGHT * PX)), 0, 0, 360, 1, -1)
    beyond = cv2.distanceTransform(1 - zone, cv2.DIST_L2, 3)
    # regions of tongue colour below the corners, beyond the mouth zone, that reach the zone and
    # hold a clearly red pixel
    outside = red & _BELOW & (beyond > 0)
    far = outside & (beyond > OUT_MARGIN * PX)
    seeds = far & (rel > SEED)
    out_area = protrusion = 0.0
    if seeds.any():
        n, lab = cv2.connectedComponents(outside.view(np.uint8), connectivity=8)
        keep = np.zeros(n, bool)
        keep[lab[outside & (beyond < 1.5)]] = True            # touching the zone
        seeded = np.zeros(n, bool)
        seeded[lab[seeds]] = True
        keep &= seeded
        keep[0] = False
        sel = keep[lab] & far
        k = int(sel.sum())
        if k:
            out_area = k / PX ** 2
            d = beyond[sel]
            protrusion = float(np.partition(d, int(0.9 * (k - 1)))[int(0.9 * (k - 1))]) / PX
    deep = cv2.distanceTransform(inner, cv2.DIST_L2, 3) > INSIDE_MARGIN * PX
    in_area = float((red & deep & (light > LIT_INSIDE * skin_light)).sum()) / PX ** 2
    opening = float(deep.sum()) / PX ** 2
    score = (out_area + 0.5 * in_area) / FULL_AREA
    return TongueView(score, out_area, in_area, protrusion, lip_red - skin_red, opening)


def score(image: np.ndarray, xy: np.ndarray, rgb: bool = True) -> float:
    """:func:`measure`'s ``score`` alone."""
    return measure(image, xy, rgb).score
