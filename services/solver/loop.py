"""The solver's frame loop: receive a ``frame.stereo`` pair, decode it, step the pipeline,
publish the results, now and then a preview; the stage timings and the take being recorded.

- Decoding: :meth:`StereoFrame.from_bus <ez3d.shared.messages.StereoFrame.from_bus>` (its rule
  for a missing side); the left image is decoded on a thread of its own while the right one is
  decoded here. A side the capture listed as missing counts ``input.missing.<side>``, one whose
  buffer did not come ``dropped.missing_buffer``, one that does not decode
  ``dropped.corrupt_image.<side>``.
- The rig: a frame's ``calib_id`` that is not the rig in force is asked for on the capture's
  ROUTER (:class:`~ez3d.solver.rig.capture.CaptureRig`, never waited for here) and weighed by
  :class:`~ez3d.solver.rig.precedence.RigPrecedence`; until it comes (at most 60 pairs,
  ``waiting_for_calibration``) pairs are not solved, then the thesis' rig is assumed.
- Publishing, per solved pair: :class:`~ez3d.shared.messages.Landmarks3D` and
  :class:`~ez3d.shared.messages.Blendshapes`, built first and sent back to back;
  :class:`~ez3d.shared.messages.Preview` ``preview_hz`` times a second.
- Timings (ms) per stage, :data:`STAGES`; ``other`` is the sum of :data:`OTHER`.
"""
from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

import cv2

from ez3d.shared import topics as T
from ez3d.shared.bus import Publisher, Subscriber
from ez3d.shared.messages import SIDES, Blendshapes, Landmarks3D, Preview, StereoFrame
from ez3d.shared.metrics import Counters, RateMeter, Window
from ez3d.shared.protocol import Message, ProtocolError
from ez3d.shared.settings import SolverSettings

from ez3d.solver.core.pipeline import FrameResult, StereoPipeline
from ez3d.solver.rig.capture import CaptureRig
from ez3d.solver.state import SolverState

log = logging.getLogger("ez3d.solver")
STAGES = ("decode", "track", "track_left", "track_right", "tongue", "map68", "triangulate", "pose", "solve", "filter",
          "publish", "preview", "other")
# Everything a pair costs besides tracking and the operator's preview (the ``other`` stage).
OTHER = ("decode", "map68", "triangulate", "pose", "solve", "filter", "publish")
MAX_WAIT_FOR_RIG = 60          # pairs left unsolved while the capture's rig is asked for


class FrameLoop:
    """Solves what arrives with ``pipeline`` (set before :meth:`run`) under ``state``'s lock."""

    def __init__(self, settings: SolverSettings, state: SolverState, counters: Counters,
                 capture_rig: CaptureRig | None = None):
        self.s, self.state, self.counters = settings, state, counters
        self.capture_rig = capture_rig
        self.pipeline: StereoPipeline | None = None
        self.rate = RateMeter()
        self.latency_ms = Window()
        self.stage_ms = {k: Window(300) for k in STAGES}
        self.latest: FrameResult | None = None
        self.latest_frame = -1
        self.latest_seq = -1
        self.last_input: dict[str, Any] = {"missing": [], "faults": {}}
        self.preview_ms_total = 0.0
        self._last_preview = 0.0
        self._decode_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="decode")

    def run(self, sub: Subscriber, pub: Publisher, stop: threading.Event, status: Callable[[], dict]) -> None:
        """Until ``stop``: solve the newest pair, heartbeat when idle, ``status.solver`` every second."""
        last_status = 0.0
        while not stop.is_set():
            msg = sub.recv_latest(100).get(T.FRAME_STEREO)
            if msg is not None:
                try:
                    self.step(pub, msg)
                except Exception:            # one bad frame never stops the show
                    self.counters.inc("errors")
                    log.exception("frame %s failed", msg.header.get("frame"))
            now = time.monotonic()
            pub.heartbeat_if_idle(now)
            if now - last_status >= 1.0:
                last_status = now
                pub.publish(T.status("solver"), {"t_capture": now, **status()})

    def close(self) -> None:
        self._decode_pool.shutdown(wait=False)
        if self.capture_rig is not None:
            self.capture_rig.close()

    # -- one pair ---------------------------------------------------------------------------
    def step(self, pub: Publisher, msg: Message) -> FrameResult | None:
        """Solve and publish one frame message."""
        now = time.monotonic()
        if (now - msg.t_capture) * 1000 > self.s.max_age_ms:
            self.counters.inc("stale")
            return None
        f = StereoFrame.from_bus(msg)
        self._note_input(f)
        if not self._calibration(f):
            return None
        t0 = time.perf_counter()
        left, right = self._decode(f)
        dec_ms = (time.perf_counter() - t0) * 1000
        with self.state.lock:
            res = self.pipeline.process(left, right, f.t_capture)
            self.state.feed_wizard(res)
        res.timings["decode"] = dec_ms
        t1 = time.perf_counter()
        self.publish(pub, f, res)
        res.timings["publish"] = (time.perf_counter() - t1) * 1000
        done = time.monotonic()
        take = self.state.take
        if take is not None:
            take.add(res, f.frame)
        if self.s.preview_hz > 0 and done - self._last_preview >= 1.0 / self.s.preview_hz:
            self._last_preview = done
            t2 = time.perf_counter()
            try:
                self.publish_preview(pub, f, res, (left, right))
            except Exception:                         # a preview must never cost a frame
                self.counters.inc("errors.preview")
                log.exception("preview failed")
            res.timings["preview"] = (time.perf_counter() - t2) * 1000
            self.preview_ms_total += res.timings["preview"]
        res.timings["other"] = sum(res.timings.get(k, 0.0) for k in OTHER)
        for k, v in res.timings.items():
            if k in self.stage_ms:
                self.stage_ms[k].add(v)
        self.latency_ms.add((done - f.t_capture) * 1000)
        self.rate.tick(done)
        self.counters.inc("solved")
        self.counters.inc("ok" if res.ok else "not_ok")
        if res.mono:
            self.counters.inc("mono")
        if res.reinit:
            self.counters.inc("filter_resets")
        self.latest, self.latest_frame = res, f.frame
        return res

    def _note_input(self, f: StereoFrame) -> None:
        for side in f.missing:
            self.counters.inc(f"input.missing.{side}")
        self.last_input = {"missing": list(f.missing), "faults": dict(f.faults)}

    def _calibration(self, f: StereoFrame) -> bool:
        """The rig for this pair (see the module docstring); False: not solved, waiting for it."""
        rig, cid, exact = self.state.rig, f.calib_id, f.calib_exact
        with self.state.lock:
            if not rig.frame(cid, exact) and self.capture_rig is not None:
                if rig.calib is None and rig.remembered(cid, self.capture_rig.cached(cid)):
                    pass
                elif rig.wants(cid, exact):
                    self._ask_capture(cid, exact)
            if rig.calib is None and cid and self.counters.get("waiting_for_calibration") < MAX_WAIT_FOR_RIG:
                self.counters.inc("waiting_for_calibration")   # the capture answers within a second
                return False
            rig.assume()
        return True

    def _ask_capture(self, cid: str, exact: bool) -> None:
        try:
            got = self.capture_rig.fetch()
        except ProtocolError as e:
            self.counters.inc(f"dropped.{e.reason}")
            log.warning("the capture's calibration: %s", e)
            return
        if got is not None and got.calib_id == cid and self.state.rig.offer(cid, got.calibration, exact) is not None:
            self.capture_rig.remember(cid, self.state.rig.calib)

    def _decode(self, f: StereoFrame):
        for side in f.absent():
            if side not in f.missing:
                self.counters.inc("dropped.missing_buffer")
        left = self._decode_pool.submit(f.image, "left") if "left" in f.parts else None
        out = []
        for side in SIDES:
            try:
                if side == "left":
                    out.append(None if left is None else left.result())
                else:
                    out.append(f.image(side))        # None when absent
            except ProtocolError as e:
                self.counters.inc(f"dropped.{e.reason}.{side}")
                out.append(None)
        return out[0], out[1]

    # -- what goes out -------------------------------------------------------------------
    def publish(self, pub: Publisher, f: StereoFrame, res: FrameResult) -> None:
        """The pair's 3D landmarks and weights: both built first, then sent back to back (on a
        busy machine the send that wakes the bus's I/O thread costs the most; the one after it
        follows at once)."""
        landmarks = Landmarks3D(frame=f.frame, t_capture=f.t_capture, ok=res.ok, mono=res.mono,
                                reprojection_px=res.reprojection_px, points68=res.points68, mesh=res.mesh3d).to_bus()
        weights = Blendshapes(frame=f.frame, t_capture=f.t_capture, weights=res.weights, raw=res.raw_weights,
                              head=res.pose.to_dict(), ok=res.ok, mono=res.mono, reason=res.reason,
                              quality=res.quality).to_bus()
        pub.publish(*landmarks)
        self.latest_seq = pub.publish(*weights)

    def publish_preview(self, pub: Publisher, f: StereoFrame, res: FrameResult, images) -> None:
        width = self.s.preview_width
        jpegs, shapes, lms, size = {}, {}, {}, None
        for side, img, l2d in zip(SIDES, images, res.landmarks2d):
            if img is None:
                lms[side] = None
                continue
            h, w = img.shape[:2]
            k = min(1.0, width / w)
            small = cv2.resize(img, (max(1, round(w * k)), max(1, round(h * k))), interpolation=cv2.INTER_AREA) if k < 1 else img
            size = (small.shape[1], small.shape[0])
            ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 70])
            if not ok:
                lms[side] = None
                continue
            jpegs[side], shapes[side] = jpg.tobytes(), small.shape
            lms[side] = None if l2d is None else [[round(float(x) * k, 1), round(float(y) * k, 1)] for x, y in l2d]
        if jpegs:
            pub.publish(*Preview(frame=f.frame, t_capture=f.t_capture, size=size, landmarks=lms, jpegs=jpegs,
                                 shapes=shapes, ok=res.ok, mono=res.mono, quality=res.quality).to_bus())
