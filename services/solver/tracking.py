"""One face tracker per camera: MediaPipe Tasks ``FaceLandmarker`` in VIDEO mode.

Each :class:`FaceTracker` keeps its own state (as the thesis kept two trackers), so the two
views never share a track. ``predict(image, t)`` returns a :class:`TrackResult` value: a lost
face is a result with ``ok=False``, never an exception.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from . import model as model_file

log = logging.getLogger(__name__)

N_MESH = 478
BLENDSHAPE_NAMES: tuple[str, ...] = ()   # filled from the model on first result (52 incl. _neutral)


@dataclass
class TrackResult:
    """What one tracker saw in one image.

    ``mesh``: ``(478, 3) float32`` pixel x, y and MediaPipe's relative depth (pixels, same scale
    as x), or None when ``ok`` is false. ``scores``: ``{ARKit name: 0..1}`` from the model.
    ``matrix``: MediaPipe's 4×4 face transform (cm, its canonical face), or None.
    ``quality``: 0..10 as in the thesis (0 = lost).
    """

    ok: bool
    quality: float = 0.0
    mesh: np.ndarray | None = None
    scores: dict[str, float] = field(default_factory=dict)
    matrix: np.ndarray | None = None
    reason: str = ""

    @property
    def xy(self) -> np.ndarray:
        return self.mesh[:, :2]


def quality_of(mesh: np.ndarray, matrix: np.ndarray | None, image_shape) -> float:
    """A 0..10 tracking quality: 10 for a large, frontal face well inside the image, lower for
    small faces, strong turns and faces cut by the image border."""
    h, w = image_shape[:2]
    xy = mesh[:, :2]
    width = float(np.ptp(xy[:, 0]))
    size = min(1.0, width / 120.0)                      # < 120 px across loses detail
    inside = np.mean((xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h))
    frontal = 1.0
    if matrix is not None:
        fwd = matrix[:3, 2] / (np.linalg.norm(matrix[:3, 2]) + 1e-9)
        angle = math.degrees(math.acos(min(1.0, abs(float(fwd[2])))))
        frontal = float(np.clip(1.0 - max(0.0, angle - 25.0) / 45.0, 0.0, 1.0))
    return round(10.0 * size * float(inside) ** 2 * frontal, 2)


class FaceTracker:
    """A MediaPipe FaceLandmarker of its own (one per camera). Use as a context manager or call
    :meth:`close`: MediaPipe prints a TypeError at exit when a landmarker is left open.

    Parameters
    ----------
    model : path or None
        ``face_landmarker.task``; resolved by :func:`ez3d.solver.model.resolve`.
    name : str
        Which camera this tracker follows, for logs.
    """

    def __init__(self, model=None, name: str = "cam", min_confidence: float = 0.5):
        from mediapipe.tasks.python import BaseOptions, vision   # heavy: import on use

        self.name = name
        self.model_path = model_file.resolve(model)
        self._opts = vision.FaceLandmarkerOptions(
            base_options=BaseOptions(model_asset_path=str(self.model_path)),
            running_mode=vision.RunningMode.VIDEO, num_faces=1,
            min_face_detection_confidence=min_confidence, min_face_presence_confidence=min_confidence,
            min_tracking_confidence=min_confidence,
            output_face_blendshapes=True, output_facial_transformation_matrixes=True)
        self._vision = vision
        self._lm = vision.FaceLandmarker.create_from_options(self._opts)
        self._last_ms = -1
        self.lost_frames = 0
        self.resets = 0

    def reset(self) -> None:
        """Forget the track and start again from detection (after a long loss or a cut)."""
        self._lm.close()
        self._lm = self._vision.FaceLandmarker.create_from_options(self._opts)
        self._last_ms = -1
        self.resets += 1

    def predict(self, image: np.ndarray, t: float) -> TrackResult:
        """Track the face in ``image`` (RGB ``(H, W, 3) uint8``) taken at ``t`` seconds."""
        import mediapipe as mp

        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            return TrackResult(False, reason=f"bad image {image.shape} {image.dtype}")
        ms = int(t * 1000)
        if ms <= self._last_ms:            # VIDEO mode needs strictly increasing timestamps
            ms = self._last_ms + 1
        self._last_ms = ms
        try:
            r = self._lm.detect_for_video(mp.Image(image_format=mp.ImageFormat.SRGB,
                                                   data=np.ascontiguousarray(image)), ms)
        except Exception as e:  # the C++ graph reports errors as exceptions; a frame is a value
            log.warning("%s tracker failed on a frame: %s", self.name, e)
            return TrackResult(False, reason=f"tracker error: {e}")
        if not r.face_landmarks:
            self.lost_frames += 1
            return TrackResult(False, reason="no face")
        self.lost_frames = 0
        h, w = image.shape[:2]
        mesh = np.array([(p.x * w, p.y * h, p.z * w) for p in r.face_landmarks[0]], np.float32)
        scores = {c.category_name: float(c.score) for c in r.face_blendshapes[0]} if r.face_blendshapes else {}
        scores.pop("_neutral", None)
        matrix = np.array(r.facial_transformation_matrixes[0], np.float64) if r.facial_transformation_matrixes else None
        return TrackResult(True, quality_of(mesh, matrix, image.shape), mesh, scores, matrix)

    def close(self) -> None:
        if self._lm is not None:
            self._lm.close()
            self._lm = None

    def __enter__(self) -> "FaceTracker":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
