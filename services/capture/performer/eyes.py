"""Closed eyes: the photo edited into a closed-eyed version of itself, for the lids to show.

A photo holds only a thin band of upper-lid skin (often behind lashes or a fold), so a lid that
slides down over the eye cannot be the photo's own pixels stretched: that reads as a dark smear,
and the tracker then sees a narrowed open eye. Instead, the lids carry a second texture: the
photo with each eye opening (and its lash lines) inpainted from the skin around it, a convex
lid shading over the cornea and one lash line drawn along where the closed lids meet. Every lid
vertex has a second texture coordinate, the photo pixel its *closed* position covers, so a
fully closed lid shows exactly that edited photo; the renderer blends from the open to the
closed look as the blink weight rises.
"""
from __future__ import annotations

import cv2
import numpy as np

from . import topology as T

LASH = {"width_cm": 0.08, "shadow_cm": 0.09, "darkness": 0.85, "shade": 0.2, "mask_up": 0.8, "mask_down": 0.25,
        "mask_side": 0.2, "fade": 0.1}
# What the closed lid's inpainting may draw from: ring pixels within these fractions of the
# ring's median luminance (darker: a frame or lashes; brighter: a glint) count as skin.
SKIN_SOURCE = {"dark": 0.6, "bright": 1.5}


def _px(model, pts: np.ndarray) -> np.ndarray:
    """Head-frame points → padded-texture pixels."""
    R, t, s = model.to_photo
    return ((pts @ R.T + t) / s)[:, :2] + model.pad


def lash_colour(model, side: str) -> np.ndarray:
    """The darkest tenth of the photo along the upper lid margin (its lashes), RGB 0..255."""
    P = model.neutral
    up = np.array(T.EYES[side]["upper"])
    h, w = model.texture.shape[:2]
    samples = []
    for a, b in zip(up[:-1], up[1:]):
        for f in np.linspace(0, 1, 5):
            p = P[a] + f * (P[b] - P[a])
            for dy in (-0.08, -0.04, 0.0):
                samples.append(p + np.array([0.0, dy, 0.0]))
    xy = np.clip(np.round(_px(model, np.array(samples))).astype(int), 0, [w - 1, h - 1])
    c = model.texture[xy[:, 1], xy[:, 0]].astype(float)
    lum = c @ np.array([0.299, 0.587, 0.114])
    return np.median(c[lum <= np.quantile(lum, 0.15)], axis=0)


def _line_coverage(line: np.ndarray, shape, width_px: float, k: int = 8) -> np.ndarray:
    """Anti-aliased coverage ``(h, w)`` 0..1 of a polyline ``(N, 2)`` (pixels) of any width,
    sub-pixel widths included: drawn ``k`` times larger, then averaged down."""
    h, w = shape
    big = np.zeros((h * k, w * k), np.float32)
    pts = np.round((line + 0.5) * k - 0.5).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(big, [pts], False, 1.0, thickness=max(1, int(round(width_px * k))), lineType=cv2.LINE_8)
    return cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)


def _skin_source(crop: np.ndarray, mask: np.ndarray, r: int) -> np.ndarray:
    """``crop`` with what the inpainting would draw from but is not skin replaced by the skin's
    colour: the ring of pixels just outside ``mask`` that are far darker or brighter than its
    median (a spectacle frame, lashes, a lens glint). Without this a frame resting on the lid
    fold is smeared down over the closed lid, which then reads as a dark open eye."""
    src = np.ascontiguousarray(crop).copy()
    ring = (cv2.dilate(mask, np.ones((2 * r + 3, 2 * r + 3), np.uint8)) > 0) & (mask == 0)
    if ring.sum() < 8:
        return src
    c = src[ring].astype(np.float32)
    lum = c @ np.float32([0.299, 0.587, 0.114])
    med = float(np.median(lum))
    skin = (lum >= SKIN_SOURCE["dark"] * med) & (lum <= SKIN_SOURCE["bright"] * med)
    if skin.sum() < 8:
        return src
    c[~skin] = np.median(c[skin], axis=0)
    src[ring] = np.clip(c, 0, 255).astype(src.dtype)
    return src


def closed_texture(model, closed_face: np.ndarray) -> np.ndarray:
    """The padded photo with both eyes closed (same size as ``model.texture``).

    Parameters
    ----------
    closed_face : (478, 3)
        The face with both eyes fully closed (head frame), from the rig.
    """
    tex = model.texture.copy()
    P = model.neutral
    s = model.to_photo[2]
    h, w = tex.shape[:2]
    for side in ("right", "left"):
        e = T.EYES[side]
        up, lo = np.array(e["upper"]), np.array(e["lower"])
        h_eye = float(np.mean(P[lo[2:-2], 1] - P[up[2:-2], 1]))
        # the opening, grown upwards over the upper lashes and a little below the lower ones
        top = P[up] + np.array([0.0, -LASH["mask_up"] * h_eye, 0.0])
        bot = P[lo[::-1]] + np.array([0.0, LASH["mask_down"] * h_eye, 0.0])
        ends = P[[up[0], up[-1]]]
        reach = LASH["mask_side"] * (ends[1] - ends[0])           # beyond the corners (canthi)
        top = np.vstack([ends[0] - reach, top, ends[1] + reach])
        poly = np.round(_px(model, np.vstack([top, bot]))).astype(np.int32)
        x0, y0 = np.maximum(poly.min(axis=0) - 12, 0)
        x1, y1 = np.minimum(poly.max(axis=0) + 12, [w - 1, h - 1])
        crop = tex[y0:y1 + 1, x0:x1 + 1]
        mask = np.zeros(crop.shape[:2], np.uint8)
        cv2.fillPoly(mask, [poly - [x0, y0]], 255)
        r = max(2, int(round(0.25 * h_eye / s)))
        filled = cv2.inpaint(_skin_source(crop, mask, r), mask, r, cv2.INPAINT_TELEA)
        filled = cv2.GaussianBlur(filled, (0, 0), 0.6) * (mask[..., None] > 0) + filled * (mask[..., None] == 0)
        crop = filled.astype(np.float32)
        # lid convexity: a soft highlight where the closed lid lies over the cornea (centred on
        # the iris), shadow towards the corners
        yy, xx = np.mgrid[0:crop.shape[0], 0:crop.shape[1]].astype(np.float32)
        c = _px(model, P[[e["iris"][0]]])[0] - [x0, y0]
        ew = float(np.linalg.norm(_px(model, P[[up[0]]]) - _px(model, P[[up[-1]]])))
        g = np.exp(-(((xx - c[0]) / (0.45 * ew)) ** 2 + ((yy - c[1]) / (0.5 * h_eye / s)) ** 2))
        soft = cv2.GaussianBlur(mask.astype(np.float32) / 255.0, (0, 0), 2.0)
        crop *= (1.0 + LASH["shade"] * (g - 0.4) * soft)[..., None]
        # the lash line where the closed lids meet, with a soft shadow just above it
        line = _px(model, closed_face[up]) - [x0, y0]
        lash = lash_colour(model, side)
        for width_cm, strength, blur in ((LASH["shadow_cm"], 0.30, 0.8), (LASH["width_cm"], LASH["darkness"], 0.0)):
            layer = _line_coverage(line, crop.shape[:2], width_cm / s)
            if blur:
                layer = cv2.GaussianBlur(layer, (0, 0), blur)
            # thinner towards the corners, as lashes are
            fade = np.clip(1.0 - (np.abs(xx - c[0]) / (0.55 * ew)) ** 4, LASH['fade'], 1.0)
            a = np.clip(layer * strength * fade, 0, 1)[..., None]
            crop = crop * (1 - a) + lash * a
        tex[y0:y1 + 1, x0:x1 + 1] = np.clip(crop, 0, 255).astype(np.uint8)
    return tex
