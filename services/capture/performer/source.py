"""The synthetic performer as a capture source: ``ez3d capture --source performer`` (the default).

The script plays in real time (performance time = time since the source opened, so a slow
moment never slows the show down); each pair carries its ground truth in ``meta["truth"]``,
which the capture service publishes in the ``frame.stereo`` header (compact form, see
:func:`.truth.compact`). A camera that the effects drop is a None image (published as missing).
"""
from __future__ import annotations

import logging
import time

from ez3d.shared.settings import CaptureSettings

from ..sources import Source, SourceError, StereoFrame
from . import truth
from .stage import Performer

log = logging.getLogger(__name__)


class PerformerSource(Source):
    name = "performer"
    calibration_exact = True

    def __init__(self, settings: CaptureSettings, clock=time.monotonic):
        super().__init__()
        try:
            self.performer = Performer(photo=settings.photo, script=settings.script, rig=settings.performer_rig,
                                       effects=settings.performer_effects, fps=settings.fps,
                                       cache_dir=settings.data_dir / "performer")
        except (ValueError, OSError, RuntimeError) as e:
            raise SourceError(f"synthetic performer: {e}") from None
        c = self.performer.calib
        if tuple(c.image_size) != (settings.width, settings.height):
            log.info("the performer renders its rig's %dx%d (another size: --rig thesis:size=WxH)", *c.image_size)
        self.calibration = c
        self.clock = clock
        self._t0 = clock()
        self._i = 0
        log.info("performer: %s photo, script %s (%.0f s, loops from %.1f s), rig %s, %.1f cm baseline",
                 self.performer.face.name, self.performer.script.name, self.performer.script.duration,
                 self.performer.script.loop_from, settings.performer_rig, c.baseline_cm)

    def read(self) -> StereoFrame:
        now = self.clock()
        f = self.performer.frame(self._i, now - self._t0)
        for side in ("left", "right"):
            if getattr(f, side) is None:
                self.counters.inc(f"dropped.{side}")
        if "late" in f.truth:
            self.counters.inc("late." + next(iter(f.truth["late"])))
        # stamped when the pair is delivered, as a camera's is (sources.CameraSource): the
        # rendering is the synthetic camera's readout, not the product's latency
        out = StereoFrame(f.left, f.right, self.clock(), self._i, {"truth": truth.compact(f.truth)})
        self._i += 1
        return out

    def status(self):
        return {**super().status(), "script": self.performer.script.name, "photo": self.performer.face.name}

    def close(self) -> None:
        self.performer.close()
