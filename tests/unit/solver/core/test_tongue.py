"""The tongueOut detector (core/tongue.py): drawn mouths whose tongue is known, the wiring through
the pipeline and the calibration, and the real Twente frames (tongue fully out at 727/729, out to
the side at 364/365, none elsewhere) with the default tracker's landmarks.

Tolerances on Twente (measured 2026-12-16, default tracker, Xeon): scores with the tongue fully out
0.78–1.04, out to the side 0.37–0.47, no tongue ≤ 0.03 (smile ≤ 0.03). With 0.7 px of noise on
every landmark and 1 px on the whole face (harsher than the tracker's spread across CPUs) they
stayed ≥ 0.68, ≥ 0.32 and ≤ 0.23 (smile ≤ 0.06); the bounds below sit outside those ranges.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from ez3d.shared.calibfile import ideal_rig
from ez3d.solver.core import score_fusion, tongue
from ez3d.solver.core.modes import SolverModes, allowed, default_mode
from ez3d.solver.core.pipeline import StereoPipeline, solve_weights
from ez3d.solver.core.tracking import TrackResult
from ez3d.solver.expression.poses import POSES, neutral_entries, peak_entries
from ez3d.solver.expression.table import Entry, ExpressionCalibration

from tests.conftest import needs_model, shared_data

# -- a drawn face ------------------------------------------------------------------------------
SKIN, LIP, TONGUE = (200, 150, 120), (190, 100, 95), (215, 108, 118)
TEETH, CAVITY = (235, 230, 215), (45, 22, 22)
CX, CY, HALF_W = 128, 170, 34           # mouth centre and half width (px); IOD = 120 px


def _ring(indices, a: float, b: float) -> dict[int, tuple[float, float]]:
    """A lip contour's points on an ellipse: corner, the lower half, the other corner, the upper half."""
    out = {}
    for k, i in enumerate(indices):
        t = np.pi * k / 10.0
        if k <= 10:
            out[i] = (CX - a * np.cos(t), CY + b * np.sin(t))
        else:
            out[i] = (CX + a * np.cos(t - np.pi), CY - b * np.sin(t - np.pi))
    return out


def landmarks(gap: float = 1.0) -> np.ndarray:
    """``(478, 3)``: eye corners and both lip contours (the inner one ``gap`` px half open)."""
    xy = np.zeros((478, 3))
    xy[33, :2], xy[263, :2] = (68, 60), (188, 60)
    for i, p in {**_ring(tongue.OUTER_LIP, HALF_W, 10 + gap), **_ring(tongue.INNER_LIP, HALF_W - 4, gap)}.items():
        xy[i, :2] = p
    return xy


def face(tongue_at: str | None = None, gap: float = 1.0, teeth: bool = False, seed: int = 0) -> np.ndarray:
    """An RGB face: skin, lips, an opening ``gap`` px half high (dark, or teeth), a tongue out
    (``down`` over the chin or to the ``side``)."""
    img = np.full((256, 256, 3), SKIN, np.uint8)
    lm = landmarks(gap)
    cv2.fillPoly(img, [np.round(lm[list(tongue.OUTER_LIP), :2]).astype(np.int32)], LIP)
    if gap > 2:
        cv2.fillPoly(img, [np.round(lm[list(tongue.INNER_LIP), :2]).astype(np.int32)], TEETH if teeth else CAVITY)
    if tongue_at == "down":
        cv2.ellipse(img, (CX, CY + 38), (19, 32), 0, 0, 360, TONGUE, -1)
    elif tongue_at == "side":
        cv2.ellipse(img, (CX + HALF_W, CY + 4), (26, 10), 0, 0, 360, TONGUE, -1)
    img = cv2.GaussianBlur(img, (3, 3), 0).astype(np.float32)
    img += np.random.default_rng(seed).normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def relit(img: np.ndarray, gain=(1.0, 1.0, 1.0), scale: float = 1.0) -> np.ndarray:
    return np.clip(img.astype(np.float32) * scale * np.array(gain), 0, 255).astype(np.uint8)


def test_a_drawn_tongue_scores_and_no_tongue_does_not():
    lm = landmarks()
    none, down, side = (tongue.measure(face(t), lm[:, :2]) for t in (None, "down", "side"))
    assert none.score < 0.1
    assert down.score > 0.6 and down.out_area > 0.03
    assert side.score > 0.2
    # the drawn tongue's tip is 70 px below the mouth line, the mouth zone ends 19 px below it: 0.4 IOD
    assert 0.25 < down.protrusion < 0.45
    assert side.protrusion < down.protrusion


def test_the_score_holds_under_other_light():
    lm = landmarks()[:, :2]
    for t in (None, "down"):
        base = tongue.score(face(t), lm)
        for img in (relit(face(t), scale=0.5), relit(face(t), (1.15, 1.0, 0.8)), relit(face(t), (0.85, 1.0, 1.2), 1.2)):
            assert tongue.score(img, lm) == pytest.approx(base, abs=0.15)


def test_the_score_holds_on_a_smaller_face():
    lm = landmarks()[:, :2]
    for t in (None, "down", "side"):
        small = cv2.resize(face(t), None, fx=0.4, fy=0.4, interpolation=cv2.INTER_AREA)   # 48 px between the eyes
        assert tongue.score(small, lm * 0.4) == pytest.approx(tongue.score(face(t), lm), abs=0.15)


def test_teeth_and_a_dark_open_mouth_are_not_a_tongue():
    lm = landmarks(gap=9.0)[:, :2]
    assert tongue.score(face(None, gap=9.0, teeth=True), lm) < 0.15
    assert tongue.score(face(None, gap=9.0), lm) < 0.15
    assert tongue.score(face("down", gap=9.0, teeth=True), lm) > 0.6


def test_channel_order_and_a_face_off_the_image():
    img, lm = face("down"), landmarks()[:, :2]
    assert tongue.score(img[..., ::-1].copy(), lm, rgb=False) == pytest.approx(tongue.score(img, lm))
    assert tongue.measure(img, lm + 400.0).score == 0.0          # the crop lies outside the image
    assert tongue.measure(img, np.zeros_like(lm)) is tongue.NONE  # eye corners on one pixel


# -- wiring ------------------------------------------------------------------------------------
class _Still:
    """A tracker that sees the drawn face's landmarks in every image."""

    def __init__(self, lm):
        self.lm = lm

    def predict(self, image, t):
        return TrackResult(True, 10.0, self.lm.astype(np.float32), {"jawOpen": 0.1})

    def reset(self):
        pass


def test_the_pipeline_scores_tongue_out_only_in_detector_mode():
    assert default_mode("tongueOut") == "detector" and allowed("tongueOut") == ("detector", "off")
    lm = landmarks()
    for mode, expect in (("detector", True), ("off", False)):
        p = StereoPipeline((_Still(lm), _Still(lm)), ideal_rig(), modes=SolverModes({"tongueOut": mode}))
        tm: dict[str, float] = {}
        rl, rr = p.track(face("down"), face("down", seed=1), 0.0, tm)
        p.close()
        assert ("tongueOut" in rl.scores, "tongueOut" in rr.scores, "tongue" in tm) == (expect,) * 3
        if expect:
            assert rl.scores["tongueOut"] > 0.6 and rl.scores["jawOpen"] == 0.1
            fused = score_fusion.fuse((r.scores, r.quality, r.frontal, r.yaw_deg) for r in (rl, rr))
            assert fused["tongueOut"] == pytest.approx((rl.scores["tongueOut"] + rr.scores["tongueOut"]) / 2)


def test_tongue_out_is_calibrated_like_a_score():
    cal = ExpressionCalibration()
    assert cal.learned["tongueOut"].peak == 1.0
    cal.learned["tongueOut"] = Entry(0.1, 0.9, "wizard")
    assert ExpressionCalibration.from_dict(cal.to_dict()).learned["tongueOut"].neutral == 0.1
    w = solve_weights({}, {"tongueOut": 0.5}, cal, SolverModes())
    assert w["tongueOut"] == pytest.approx(0.5)
    assert solve_weights({}, {"tongueOut": 0.5}, cal, SolverModes({"tongueOut": "off"}))["tongueOut"] == 0.0
    # the wizard's pose: neutral frames → 0, the pose's frames → 1
    cal, _ = neutral_entries(ExpressionCalibration(), [{}] * 5, [{"tongueOut": s} for s in (0.0, 0.02, 0.01, 0.0, 0.03)], "wizard")
    report = peak_entries(cal, POSES["tongue_out"], [{}] * 5, [{"tongueOut": s} for s in (0.7, 0.8, 0.9, 0.85, 0.8)], "wizard")
    assert report[0]["ok"] and cal.learned["tongueOut"].neutral == pytest.approx(0.01)
    assert 0.8 <= cal.learned["tongueOut"].peak <= 0.9


# -- the Twente frames -------------------------------------------------------------------------
FULL, SIDE = ("727", "729"), ("364", "365")


@pytest.fixture(scope="module")
def twente_scores():
    from ez3d.solver.core import trackers

    folder = shared_data("stereo-faces-twente", "subject1")
    tracker = trackers.make(trackers.DEFAULT, name="twente")
    out = {}
    try:
        for path in sorted(folder.glob("subject1_*.jpg")):
            img = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
            tracker.reset()
            r = tracker.predict(img, 0.0)
            assert r.ok, path.name
            cam, moment = path.stem.split("_")[1:]
            out[(cam, moment)] = tongue.score(img, r.xy)
    finally:
        tracker.close()
    return out


@needs_model
def test_twente_tongue_fully_out_is_clearly_above_every_frame_without(twente_scores):
    none = {k: s for k, s in twente_scores.items() if k[1] not in FULL + SIDE}
    assert len(none) == 10 and max(none.values()) <= 0.25, none
    for cam in ("Left", "Middle", "Right"):
        full = [s for (c, m), s in twente_scores.items() if c == cam and m in FULL]
        assert len(full) == 1 and full[0] >= 0.6 and full[0] > max(none.values()) + 0.3, (cam, full)


@needs_model
def test_twente_tongue_to_the_side_is_above_the_frames_without_and_the_smile_is_low(twente_scores):
    none = max(s for k, s in twente_scores.items() if k[1] not in FULL + SIDE)
    side = [s for k, s in twente_scores.items() if k[1] in SIDE]
    assert len(side) == 3 and min(side) >= 0.3 and min(side) > none, side
    smile = [s for k, s in twente_scores.items() if k[1] == "1"]
    assert len(smile) == 3 and max(smile) <= 0.1, smile
