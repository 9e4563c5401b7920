"""``FastTracker``: the FaceLandmarker's networks run directly, a drop-in for ``FaceTracker``.

Same constructor, ``predict(image, t)`` → :class:`~ez3d.solver.core.tracking.TrackResult`, ``reset()``,
``status()``, ``close()``, context manager, and the same quality gating and re-initialisation
(``quality_of``, ``turn_of`` from :mod:`ez3d.solver.core.tracking`). Per frame, as the stock graph in
VIDEO mode with one face:

1. no track (first frame, after a loss, a reset or a presence score at or below
   ``min_confidence``) → BlazeFace on the letterboxed image, the ROI from the best face; with a
   track → the ROI computed from the previous frame's (unsmoothed) landmarks;
2. the mesh network on the ROI's 256×256 crop; presence = sigmoid(flag) > ``min_confidence``;
3. landmarks back to the image; the next frame's ROI from them; the one-euro smoothing;
4. from the smoothed landmarks: the mesh in pixels (OpenCV's convention, as ``FaceTracker``), the
   face transform, and, when asked for, the blendshape scores (51: ``_neutral`` is dropped).

``roi_hint``: when the view has no track, ``predict(image, t, roi_hint=points)`` may start from a
``(478, 2)`` pixel point set in the mesh's indexing (for instance the other view's landmarks
projected through the stereo geometry; non-finite rows are ignored) instead of running the
detector. The ROI is built from the points as from landmarks; if the mesh network does not find
a face there (or the hint is malformed), the detector runs on the same frame. With a track the
hint is ignored. ``detections`` counts the detector's runs.

``blendshapes``: True (all 51 scores), False (the blendshape network never runs: ``scores`` is
empty), or a set of names (only those are reported; the network runs only if one is wanted).

``precision``: ``"int8-blendshapes"`` (the default: the blendshape network with int8 weights,
derived in memory from the shipped one; the mesh as ``"float"``, score MAE against the stock graph
0.0023 instead of 0.0008, 0.6–0.8 ms less per view), ``"float"`` (the shipped networks as they are)
or ``"int8"`` (the mesh network too: slower and 0.6 px off, for measuring only); see
:mod:`.runtime` for the figures.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from ez3d.solver.core.tracking import FaceTracker, PIXEL_CENTRE_OFFSET, TrackResult

from . import blendshapes as B
from . import geometry as G
from . import roi as R
from . import runtime
from .detector import FaceDetector
from .smoothing import LandmarkSmoother

log = logging.getLogger(__name__)

MESH_INPUT = 256
N_MESH = 478
MESH_SCALE = np.float32(1.0 / 255.0)  # the mesh network's metadata: mean 0, std 255 → [0, 1]
DEFAULT_PRECISION = "int8-blendshapes"   # runtime.PRECISIONS; its figures are in runtime's docstring


def _default_precision(backend: str, name: str) -> str:
    """:data:`DEFAULT_PRECISION` where it can run: on LiteRT, with its schema classes (which the
    int8 derivation reads the networks with); else ``"float"``."""
    if backend != "litert":
        return "float"
    try:
        from ai_edge_litert import schema_py_generated  # noqa: F401
    except ImportError:
        log.warning("%s: this ai-edge-litert has no schema classes to derive int8 networks with; "
                    "precision 'float'", name)
        return "float"
    return DEFAULT_PRECISION


def _sigmoid(v: float) -> float:
    return 1.0 / (1.0 + math.exp(-max(-80.0, min(80.0, v))))


class FastTracker(FaceTracker):
    """One camera's tracker on the ``.task``'s own networks (LiteRT by default).

    Parameters as :class:`ez3d.solver.core.tracking.FaceTracker`, plus ``blendshapes`` (True, False or
    a set of names), ``backend`` (``"litert"``; ``"auto"``: the mesh network on the cheaper of
    LiteRT and an installed OpenVINO, the rest on LiteRT (:func:`.runtime.fastest_backend`); or
    ``"openvino"`` / ``"openvino-bf16"`` for all three networks, with ``precision="float"`` only)
    and ``precision`` (one of ``runtime.PRECISIONS``; None: :data:`DEFAULT_PRECISION` on LiteRT,
    ``"float"`` on OpenVINO).
    A subclass so that ``status()``, the loss bookkeeping and the context manager are
    FaceTracker's own; it never builds a MediaPipe landmarker (``__init__`` does not
    call FaceTracker's). ``takes_roi_hint`` tells the pipeline that ``predict`` accepts a hint.
    """

    takes_roi_hint = True

    def __init__(self, model=None, name: str = "cam", min_confidence: float = 0.5,
                 min_quality: float = 0.5, reinit_after: int = 15, blendshapes=True,
                 backend: str = "litert", precision: str | None = None):
        self._start(model, name, min_quality, reinit_after)
        self.min_confidence = min_confidence
        files = runtime.read_task(self.model_path)
        auto = backend == runtime.AUTO
        others = "litert" if auto else backend        # the detector's and the blendshapes' runtime
        if precision is None:
            precision = _default_precision(others, name)
        if precision not in runtime.PRECISIONS:
            raise ValueError(f"unknown precision {precision!r} (one of {', '.join(runtime.PRECISIONS)})")
        if precision != "float" and others != "litert":
            raise ValueError(f"precision {precision!r} runs on the litert backend only")
        self.backend_cpu_ms: dict[str, float] = {}     # what "auto" measured, for status()
        if auto and precision != "int8":              # an int8 mesh network runs on LiteRT only
            backend, self.backend_cpu_ms = runtime.fastest_backend(files.landmarks)
        elif auto:
            backend = "litert"
        self.backend = backend                        # the mesh network's runtime
        self.precision = precision
        self._detector = FaceDetector(runtime.open_network(files.detector, others), min_confidence)
        self._mesh_net = runtime.open_network(runtime.network(files, "landmarks", precision), backend)
        self._wanted: frozenset[str] | None = None
        if blendshapes is True:
            wants = True
        elif not blendshapes:
            wants = False
        else:
            self._wanted = frozenset(blendshapes)
            wants = bool(self._wanted)
        self._blend_net = (runtime.open_network(runtime.network(files, "blendshapes", precision), others)
                           if wants else None)
        self._face = G.parse_metadata(files.geometry)
        self._mesh_in = np.empty((1, MESH_INPUT, MESH_INPUT, 3), np.float32)
        self._blend_in = np.empty((1, len(B.SUBSET), 2), np.float32)
        self._smoother = LandmarkSmoother()
        self._roi: R.Roi | None = None
        self.detections = 0            # how often the detector ran (for benchmarks)
        self._closed = False

    # -- state -------------------------------------------------------------------------------
    def status(self) -> dict:
        """FaceTracker's status, plus the mesh network's runtime and what ``auto`` measured."""
        return {**super().status(), "runtime": self.backend, "runtime_cpu_ms": self.backend_cpu_ms}

    def _forget(self) -> None:
        self._roi = None
        self._smoother.reset()

    def reset(self) -> None:
        """Forget the track and start again from detection (after a long loss, a slipped fit or a
        cut)."""
        self._forget()
        self._last_ms = -1
        self._previous = None
        self._reinit_pending = True
        self.resets += 1
        log.info("%s tracker re-initialised (%d so far)", self.name, self.resets)

    def _lost(self, reason: str) -> TrackResult:
        self._forget()
        return super()._lost(reason)

    # -- the networks ------------------------------------------------------------------------
    def _mesh(self, image: np.ndarray, roi: R.Roi) -> tuple[np.ndarray, float]:
        """Normalised image landmarks ``(478, 3)`` and the presence score for ``roi``."""
        h, w = image.shape[:2]
        m = R.crop_matrix(roi, w, h, MESH_INPUT, MESH_INPUT)
        patch = R.crop(image, m, MESH_INPUT, MESH_INPUT)
        np.multiply(patch, MESH_SCALE, out=self._mesh_in[0], dtype=np.float32)
        out = self._mesh_net.run(self._mesh_in)
        raw = np.asarray(out[0], np.float64).reshape(N_MESH, 3)
        return R.project_landmarks(raw, roi, MESH_INPUT), _sigmoid(float(np.ravel(out[1])[0]))

    def _find(self, image: np.ndarray, roi_hint) -> tuple[np.ndarray | None, float]:
        """Landmarks for a view without a track: from the hint when it gives a face, else from
        the detector."""
        h, w = image.shape[:2]
        if roi_hint is not None:
            try:
                roi = R.roi_from_points(roi_hint, w, h)
            except (TypeError, ValueError):          # a malformed hint is no hint
                roi = None
            if roi is not None and roi.valid():
                norm, presence = self._mesh(image, roi)
                if presence > self.min_confidence:
                    return norm, presence
        self.detections += 1
        det = self._detector.detect(image)
        if det is None:
            return None, 0.0
        roi = R.roi_from_detection(det.box, det.keypoints, w, h)
        if not roi.valid():
            return None, 0.0
        return self._mesh(image, roi)

    def _track(self, image: np.ndarray, ms: int, roi_hint) -> TrackResult:
        h, w = image.shape[:2]
        if self._roi is not None:
            norm, presence = self._mesh(image, self._roi)
        else:
            norm, presence = self._find(image, roi_hint)
        if norm is None or not presence > self.min_confidence:
            return self._lost("no face")
        nxt = R.roi_from_landmarks(norm, w, h)
        self._roi = nxt if nxt.valid() else None
        smooth = self._smoother.apply(norm, ms * 1000, w, h)
        mesh = R.to_pixels(smooth, w, h, PIXEL_CENTRE_OFFSET)
        if not np.isfinite(mesh).all():
            return self._lost("tracker error: non-finite landmarks")
        matrix = G.face_transform(smooth, w, h, self._face)

        def scores():
            if self._blend_net is None:
                return {}
            return B.scores_of(self._blend_net.run(B.network_input(smooth, w, h, self._blend_in))[0], self._wanted)

        return self._judged(mesh, matrix, image.shape, scores)

    # -- the interface -----------------------------------------------------------------------
    def predict(self, image: np.ndarray, t: float, roi_hint=None) -> TrackResult:
        """Track the face in ``image`` (RGB ``(H, W, 3) uint8``) taken at ``t`` seconds;
        ``roi_hint`` as in the module's documentation."""
        if image is None or not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 \
                or image.dtype != np.uint8:
            if image is None or not isinstance(image, np.ndarray):
                return TrackResult(False, reason="bad image" if image is None else f"bad image {type(image).__name__}")
            return TrackResult(False, reason=f"bad image {image.shape} {image.dtype}")
        if image.shape[0] < 2 or image.shape[1] < 2:
            return TrackResult(False, reason=f"bad image {image.shape} {image.dtype}")
        if self._closed:
            return TrackResult(False, reason="tracker closed")
        try:
            ms = int(t * 1000)
        except (TypeError, ValueError, OverflowError):
            ms = self._last_ms + 1
        if ms <= self._last_ms:            # as FaceTracker: strictly increasing timestamps
            ms = self._last_ms + 1
        self._last_ms = ms
        try:
            return self._track(np.ascontiguousarray(image), ms, roi_hint)
        except Exception as e:  # a frame is a value, never an exception
            log.warning("%s tracker failed on a frame: %s", self.name, e)
            return self._lost(f"tracker error: {e}")

    def close(self) -> None:
        self._closed = True
        self._detector = self._mesh_net = self._blend_net = None
