"""The synthetic performer on its stage: a face, a script, two cameras, and the truth of it all.

:class:`Performer` turns a moment of a script into a stereo pair and its ground truth:
script sample → rig (expression) → head pose → both views (moderngl) → camera faults → truth
record. It owns its OpenGL context (EGL, headless), so create and use it on one thread.
"""
from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ez3d.shared.calibfile import StereoCalibration

from . import anchors, cameras, truth
from .effects import CameraEffects
from .face import PerformerFace, build
from .head import Pose
from .render import StereoRenderer
from .rig import SHAPES
from .script import Sample, Script, load as load_script

log = logging.getLogger(__name__)
LP_THREADS = "0"           # llvmpipe's rasteriser threads: none, the caller's own (see Performer)


def head_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """R (head → left camera) for yaw/pitch/roll in degrees, as the script defines them: yaw > 0
    turns the face to the performer's left, pitch > 0 lifts the chin, roll > 0 tilts the head
    towards the performer's left shoulder. ``R = Ry(−yaw) · Rx(−pitch) · Rz(roll)``."""
    a, b, c = (math.radians(v) for v in (-yaw, -pitch, roll))
    Ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    Rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    Rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return Ry @ Rx @ Rz


@dataclass
class PerformerFrame:
    left: np.ndarray | None           # RGB (H, W, 3) uint8, None when that camera dropped it
    right: np.ndarray | None
    truth: dict
    index: int
    t: float


class Performer:
    """Renders a script through a stereo rig.

    Parameters
    ----------
    photo : str or None
        ``astronaut`` (default), ``grace_hopper`` or an image file.
    script : str or Script
        A built-in name or a JSON/CSV file (see :mod:`.script`).
    rig : str or StereoCalibration
        ``thesis`` (default), ``ideal``, options, or a calibration file (see :mod:`.cameras`).
    effects : str
        Camera faults (see :mod:`.effects`); empty for clean images.
    fps : float
        Frame rate of :meth:`frame` (frame i is at t = i / fps).
    cache_dir : path or None
        Where a user photo's prepared head is kept.
    shapes : str
        The rig's expression shapes: ``builtin`` (default) or ``ict`` (see :data:`.rig.SHAPE_SOURCES`).
    ctx : moderngl.Context or None
        Made here when None (headless EGL). Mesa's software rasteriser then rasterises on the
        calling thread (``LP_NUM_THREADS=0`` unless the environment says otherwise): its own
        threads cost more CPU per pair in all than they save in time, and the cores are the
        solver's.
    """

    def __init__(self, photo: str | None = None, script: str | Script = "default", rig: str | StereoCalibration = "thesis",
                 effects: str = "", fps: float = 30.0, cache_dir: Path | None = None, ctx=None, tracker_factory=None,
                 shapes: str = "builtin"):
        from ez3d.capture.faces import load_photo
        from ez3d.shared.gl import headless_context

        if ctx is None:
            os.environ.setdefault("LP_NUM_THREADS", LP_THREADS)        # read when the context is made
        self.ctx = ctx or headless_context()
        self.calib = rig if isinstance(rig, StereoCalibration) else cameras.parse_rig(rig)
        self.script = script if isinstance(script, Script) else load_script(script)
        self.effects = CameraEffects.parse(effects)
        self.fps = float(fps)
        name = photo if photo in (None, "", "astronaut", "grace_hopper") else ""
        if tracker_factory is None:
            from ez3d.solver.core.tracking import FaceTracker as tracker_factory
        name = name or ("astronaut" if not photo else "")
        image = load_photo(photo)
        self.face: PerformerFace = build(image, name, self.ctx, tracker_factory, cache_dir, shapes)
        rig = self.face.head.rig
        self._shapes = SHAPES + tuple(s for s in rig.shapes if s not in SHAPES)
        # the independent landmark truth (dlib's points fixed to the skin); None for a user photo
        self.anchors = anchors.load(name, image, self.face.model, self.face.record)
        h, m = self.face.head, self.face.model
        self.renderer = StereoRenderer(self.ctx, self.calib, m.texture, self.face.closed, h.uv, h.color, h.aux,
                                       h.tris, h.tri_kind, m.backdrop)
        self._prev: dict[str, np.ndarray] = {}
        self.rendered = 0

    @property
    def shapes(self) -> tuple[str, ...]:
        """The shapes the rig drives: :data:`.rig.SHAPES`, and with ``ict`` every further one it has."""
        return self._shapes

    def pose(self, sample: Sample) -> Pose:
        h = sample.head
        R = head_rotation(h["yaw"], h["pitch"], h["roll"])
        mid = -self.calib.R.T @ self.calib.T.ravel() / 2          # halfway between the cameras
        t = np.array([mid[0] + h["x"], mid[1] + h["y"], h["distance"]])
        return Pose(R, t)

    def render(self, sample: Sample, index: int = 0):
        """Both views and the truth of one script sample (no camera faults)."""
        weights = {k: v for k, v in sample.weights.items() if k in self._shapes}
        pose = self.pose(sample)
        positions, face_cam = self.face.head.pose_points(weights, pose)
        blink = (weights.get("eyeBlinkRight", 0.0), weights.get("eyeBlinkLeft", 0.0))
        faults = self.effects.frame(index) if self.effects.active else None
        fx = (faults.left, faults.right) if faults else None
        left, right = self.renderer.render(positions, blink, fx) if fx else self.renderer.render(positions, blink)
        rec = truth.record(index, sample.t, weights, self._shapes, pose.R, pose.t, face_cam, self.calib, sample.segment,
                           extra={"shapes": self.face.head.rig.source}, anchors=self.anchors, positions=positions)
        self.rendered += 1
        return np.array(left), np.array(right), rec, faults          # the renderer reuses its images

    def frame(self, index: int, t: float | None = None) -> PerformerFrame:
        """Frame ``index`` of the take (at ``t`` seconds, default ``index / fps``), faults applied."""
        t = index / self.fps if t is None else t
        return self.frame_of(self.script.sample(t), index)

    def frame_of(self, sample: Sample, index: int) -> PerformerFrame:
        """A frame for a given script sample (e.g. one with its distance overridden)."""
        left, right, rec, faults = self.render(sample, index)
        views = {"left": left, "right": right}
        fresh = dict(views)
        if faults and faults.late and self._prev.get(faults.late) is not None:
            views[faults.late] = self._prev[faults.late]          # that camera's previous frame again
            rec["late"] = {faults.late: round(1000.0 / self.fps, 1)}
        self._prev = fresh
        if faults and faults.dropped:
            views[faults.dropped] = None
            rec["dropped"] = [faults.dropped]
        return PerformerFrame(views["left"], views["right"], rec, index, sample.t)

    def close(self) -> None:
        self.renderer.release()
