"""Stereo sources: the built-in synthetic inputs, two video files, two cameras.

A source's :meth:`read` returns a :class:`StereoFrame` (either image may be None when that side
failed: the pair is still published, and the failure counted) or None when the input has ended.
Sources never raise on a bad frame; opening a missing file or camera raises :class:`SourceError`
with a message that says which.
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from ez3d.shared.calibfile import StereoCalibration
from ez3d.shared.metrics import Counters

log = logging.getLogger(__name__)


class SourceError(RuntimeError):
    """An input that cannot be opened."""


@dataclass
class StereoFrame:
    left: np.ndarray | None           # RGB (H, W, 3) uint8
    right: np.ndarray | None
    t_capture: float                  # time.monotonic() when the pair was taken
    index: int
    meta: dict[str, Any] = field(default_factory=dict)   # e.g. ground truth of synthetic inputs


class Source:
    """Base class: ``calibration`` is known for synthetic rigs, None for real cameras/files."""

    calibration: StereoCalibration | None = None
    paced = False          # True when read() already waits for the frame time (cameras)
    name = "source"

    def __init__(self):
        self.counters = Counters()

    def read(self) -> StereoFrame | None:
        raise NotImplementedError

    def status(self) -> dict[str, Any]:
        return {"source": self.name, **self.counters.snapshot()}

    def close(self) -> None:
        pass


class PhotoSource(Source):
    """A real photo on a plane seen by two virtual cameras, animated (see :mod:`.photo`)."""

    name = "photo"

    def __init__(self, photo: str | None = None, fps: float = 30.0, model=None):
        super().__init__()
        from ez3d.solver.tracking import FaceTracker
        from .faces import load_photo
        from .photo import PhotoRig

        img = load_photo(photo)
        with FaceTracker(model, name="photo") as tr:
            r = tr.predict(img, 0.0)
        if not r.ok:
            raise SourceError(f"no face found in the photo {photo or 'astronaut'}")
        self.rig = PhotoRig(img, r.mesh)
        self.calibration = self.rig.calib
        self.fps = fps
        self._i = 0
        self._t0 = time.monotonic()

    def read(self) -> StereoFrame:
        from .photo import default_motion
        t = self._i / self.fps
        weights, yaw, pitch, tr = default_motion(t)
        left, right = self.rig.render(weights, yaw, pitch, tr)
        f = StereoFrame(left, right, time.monotonic(), self._i, {"weights": weights})
        self._i += 1
        return f


class FileSource(Source):
    """Two video files (or image sequences OpenCV can open), read in step."""

    name = "files"

    def __init__(self, left: str, right: str, loop: bool = True):
        super().__init__()
        self.paths = (left, right)
        self.loop = loop
        self._caps = [self._open(p) for p in self.paths]
        self._i = 0
        fps = self._caps[0].get(cv2.CAP_PROP_FPS)
        self.native_fps = fps if fps and fps > 0 else None

    @staticmethod
    def _open(path: str) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(path)
        if not cap.isOpened():
            raise SourceError(f"cannot open video {path}")
        return cap

    def read(self) -> StereoFrame | None:
        imgs = []
        for side, cap in zip(("left", "right"), self._caps):
            ok, img = cap.read()
            imgs.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if ok and img is not None else None)
        if imgs[0] is None and imgs[1] is None:
            if not self.loop:
                return None
            self.counters.inc("loops")
            self._caps = [self._open(p) for p in self.paths]
            return self.read() if self._i > 0 else None
        for side, img in zip(("left", "right"), imgs):
            if img is None:
                self.counters.inc(f"missing.{side}")   # one file ended early or is damaged
        f = StereoFrame(imgs[0], imgs[1], time.monotonic(), self._i)
        self._i += 1
        return f

    def close(self) -> None:
        for c in self._caps:
            c.release()


class _Grabber(threading.Thread):
    """Reads one camera as fast as it delivers, keeping only the newest frame and its time."""

    def __init__(self, index: int, width: int, height: int, fps: float):
        super().__init__(name=f"camera {index}", daemon=True)
        self.index, self.size, self.fps = index, (width, height), fps
        self.latest: tuple[np.ndarray, float, int] | None = None
        self.frames = 0
        self.failures = 0
        self.cond = threading.Condition()
        self._stop = threading.Event()
        self.cap = self._open()

    def _open(self):
        cap = cv2.VideoCapture(self.index)
        if not cap.isOpened():
            return None
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        cap.set(cv2.CAP_PROP_FPS, self.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        return cap

    def run(self):
        while not self._stop.is_set():
            if self.cap is None:                # unplugged: try again every second
                time.sleep(1.0)
                self.cap = self._open()
                continue
            ok, img = self.cap.read()
            t = time.monotonic()
            if not ok or img is None:
                self.failures += 1
                if self.failures % 30 == 0:
                    self.cap.release()
                    self.cap = None
                time.sleep(0.01)
                continue
            with self.cond:
                self.frames += 1
                self.latest = (cv2.cvtColor(img, cv2.COLOR_BGR2RGB), t, self.frames)
                self.cond.notify_all()

    def stop(self):
        self._stop.set()


class CameraSource(Source):
    """Two USB cameras, each on its own thread; a pair is the two newest frames, taken when the
    left camera delivers, and accepted if the right one is within ``max_skew_s`` of it."""

    name = "cameras"
    paced = True

    def __init__(self, indices=(0, 1), width=640, height=480, fps=30.0, max_skew_s: float | None = None):
        super().__init__()
        self.grabbers = [_Grabber(i, width, height, fps) for i in indices]
        missing = [g.index for g in self.grabbers if g.cap is None]
        if len(missing) == len(self.grabbers):
            raise SourceError(f"no camera could be opened (indices {list(indices)}): check the cables "
                              f"and /dev/video*")
        for i in missing:
            log.warning("camera %d cannot be opened yet; it will be retried every second", i)
        self.max_skew_s = max_skew_s if max_skew_s is not None else 0.5 / fps
        for g in self.grabbers:
            g.start()
        self._i = 0
        self._last_left = 0

    def read(self) -> StereoFrame | None:
        from .pairing import pick_pair
        g0, g1 = self.grabbers
        with g0.cond:
            g0.cond.wait_for(lambda: g0.latest is not None and g0.latest[2] != self._last_left, timeout=1.0)
            a = g0.latest
        b = g1.latest
        pair = pick_pair(a, b, self.max_skew_s, time.monotonic())
        for side, reason in pair.problems:
            self.counters.inc(f"{reason}.{side}")
        if a is not None:
            self._last_left = a[2]
        f = StereoFrame(pair.left, pair.right, pair.t, self._i)
        self._i += 1
        return f

    def close(self):
        for g in self.grabbers:
            g.stop()
