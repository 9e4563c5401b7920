"""The solver service: subscribes to ``frame.stereo``, runs the pipeline, publishes the results
and serves REST on :8002 and the snapshot/clock side channel on :5552.

Published on ``tcp://<bind>:5551`` per solved frame, all with the frame's ``t_capture`` and
``frame`` (the capture's frame index):

- ``pose.head``: ``ok``, ``q`` [x, y, z, w], ``t`` [x, y, z] cm;
- ``landmarks.3d``: ``ok``, ``mono``, ``reprojection_px``; buffers ``points68`` (68, 3) and
  ``mesh`` (478, 3) float32 cm in the left camera frame (absent when not ok);
- ``blendshapes``: ``ok``, ``mono``, ``quality`` [left, right] 0..10, ``names`` (ARKit 52),
  ``head`` {q, t}; buffers ``weights`` and ``raw`` (before filtering) float32 (52,);
- ``status.solver`` once a second; ``hb.solver`` when idle.
"""
from __future__ import annotations

import logging
import os
import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from ez3d.shared import calibfile, topics as T
from ez3d.shared.bus import Publisher, Responder, Subscriber
from ez3d.shared.calibfile import CalibrationError, StereoCalibration
from ez3d.shared.codec import decode_image
from ez3d.shared.metrics import Counters, RateMeter, Window
from ez3d.shared.names import ARKIT_52
from ez3d.shared.protocol import ProtocolError, array_part
from ez3d.shared.settings import SolverSettings

from .filters import FilterBank
from .pipeline import FrameResult, StereoPipeline
from .tracking import FaceTracker

log = logging.getLogger("ez3d.solver")
STAGES = ("decode", "track", "map68", "triangulate", "pose", "solve", "filter", "publish")


class SolverService:
    """The solver's state and its bus loop (run on a thread; REST reads the state)."""

    def __init__(self, settings: SolverSettings, tracker_factory=None):
        self.s = settings
        self.tracker_factory = tracker_factory or (lambda name: FaceTracker(settings.model, name))
        self.counters = Counters()
        self.rate = RateMeter()
        self.latency_ms = Window()
        self.stage_ms = {k: Window(300) for k in STAGES}
        self.bank = FilterBank()
        self.calib: StereoCalibration | None = None
        self.calib_source = "none"
        self.calib_id: str | None = None
        self.latest: FrameResult | None = None
        self.latest_frame = -1
        self.started = time.monotonic()
        self.stop_event = threading.Event()
        self.ready = threading.Event()
        self.error: str | None = None
        self._pipeline: StereoPipeline | None = None
        self._decode_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="decode")
        self._lock = threading.Lock()
        self._sub: Subscriber | None = None
        if settings.calib:
            self.load_calibration(calibfile.load(settings.calib), f"file {settings.calib}")

    # -- calibration -------------------------------------------------------------------
    def load_calibration(self, calib: StereoCalibration, source: str) -> None:
        """Use ``calib`` from the next frame on (no restart)."""
        with self._lock:
            self.calib, self.calib_source = calib, source
            if self._pipeline is not None:
                self._pipeline.set_calibration(calib)
        log.info("calibration in force: %s (baseline %.1f cm)", source, calib.baseline_cm)

    def _adopt_capture_calibration(self, header: dict) -> None:
        cid = header.get("calib_id")
        if not cid or cid == self.calib_id or "calib" not in header:
            return
        if self.calib_source.startswith(("file", "rest")):
            return                    # an operator's calibration wins over the capture's own
        try:
            calib = StereoCalibration.from_dict(header["calib"], "capture's calibration")
        except CalibrationError as e:
            self.counters.inc("dropped.bad_calibration")
            log.warning("%s", e)
            return
        self.calib_id = cid
        self.load_calibration(calib, "capture (synthetic rig)")

    # -- the loop ----------------------------------------------------------------------
    def _decode(self, msg) -> tuple[np.ndarray | None, np.ndarray | None]:
        out = []
        missing = set(msg.header.get("missing") or ())
        futs = {}
        for side in ("left", "right"):
            if side in missing:
                continue
            try:
                data, desc = msg.encoded(side)
            except ProtocolError:
                self.counters.inc("dropped.missing_buffer")
                continue
            futs[side] = self._decode_pool.submit(decode_image, data, desc) if side == "left" else (data, desc)
        for side in ("left", "right"):
            f = futs.get(side)
            try:
                out.append(None if f is None else (f.result() if side == "left" else decode_image(*f)))
            except ProtocolError as e:
                self.counters.inc(f"dropped.{e.reason}.{side}")
                out.append(None)
        return out[0], out[1]

    def _publish(self, pub: Publisher, msg, res: FrameResult) -> None:
        base = {"t_capture": msg.t_capture, "frame": msg.header.get("frame", msg.seq)}
        head = res.pose.to_dict()
        pub.publish(T.POSE_HEAD, {**base, "ok": res.ok, **head})
        parts = []
        if res.points68 is not None:
            parts = [array_part("points68", res.points68.astype(np.float32)),
                     array_part("mesh", res.mesh3d.astype(np.float32))]
        pub.publish(T.LANDMARKS_3D, {**base, "ok": res.ok, "mono": res.mono,
                                     "reprojection_px": _finite(res.reprojection_px)}, parts)
        w = np.array([res.weights.get(n, 0.0) for n in ARKIT_52], np.float32)
        raw = np.array([res.raw_weights.get(n, 0.0) for n in ARKIT_52], np.float32)
        pub.publish(T.BLENDSHAPES, {**base, "ok": res.ok, "mono": res.mono, "reason": res.reason,
                                    "quality": [round(q, 2) for q in res.quality], "names": list(ARKIT_52),
                                    "head": head}, [array_part("weights", w), array_part("raw", raw)])

    def step(self, pub: Publisher, msg) -> FrameResult | None:
        """Solve and publish one frame message."""
        now = time.monotonic()
        if (now - msg.t_capture) * 1000 > self.s.max_age_ms:
            self.counters.inc("stale")
            return None
        self._adopt_capture_calibration(msg.header)
        if self.calib is None and msg.header.get("calib_id") and self.counters.get("waiting_for_calibration") < 60:
            self.counters.inc("waiting_for_calibration")   # the capture sends its rig within a second
            return None
        if self.calib is None:
            self.load_calibration(calibfile.ideal_rig(), "assumed (thesis rig; calibrate!)")
        t0 = time.perf_counter()
        left, right = self._decode(msg)
        dec_ms = (time.perf_counter() - t0) * 1000
        with self._lock:
            res = self._pipeline.process(left, right, msg.t_capture)
        res.timings["decode"] = dec_ms
        t1 = time.perf_counter()
        self._publish(pub, msg, res)
        res.timings["publish"] = (time.perf_counter() - t1) * 1000
        done = time.monotonic()
        for k, v in res.timings.items():
            if k in self.stage_ms:
                self.stage_ms[k].add(v)
        self.latency_ms.add((done - msg.t_capture) * 1000)
        self.rate.tick(done)
        self.counters.inc("solved")
        self.counters.inc("ok" if res.ok else "not_ok")
        if res.mono:
            self.counters.inc("mono")
        self.latest, self.latest_frame = res, msg.header.get("frame", msg.seq)
        return res

    def run(self) -> None:
        s = self.s
        try:
            left_tr, right_tr = self.tracker_factory("left"), self.tracker_factory("right")
        except Exception as e:
            self.error = f"tracker: {e}"
            log.error("cannot start the trackers: %s", e)
            self.ready.set()
            return
        sub = Subscriber(s.frames_connect, [T.FRAME_STEREO], hwm=2)
        pub = Publisher(s.solver_bind, "solver")
        resp = Responder(s.snapshot_bind, {"snapshot": lambda req: self.snapshot()})
        try:
            resp.start()
        except Exception as e:
            self.error = f"snapshot port: {e}"
            log.error("cannot bind %s: %s", s.snapshot_bind, e)
        self._sub = sub
        self._pipeline = StereoPipeline((left_tr, right_tr), self.calib or calibfile.ideal_rig(), self.bank,
                                        neutral_after_s=s.neutral_after_s)
        self.ready.set()
        last_status = 0.0
        try:
            while not self.stop_event.is_set():
                msgs = sub.recv_latest(100)
                msg = msgs.get(T.FRAME_STEREO)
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
                    pub.publish(T.status("solver"), {"t_capture": now, **self.status()})
        finally:
            resp.stop()
            sub.close()
            pub.close()
            self._pipeline.close()
            left_tr.close()
            right_tr.close()

    # -- views for REST and the snapshot -----------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Clone-pattern state for late joiners: names, current weights, head, calibration."""
        r = self.latest
        return {"names": list(ARKIT_52),
                "weights": [float(r.weights.get(n, 0.0)) if r else 0.0 for n in ARKIT_52],
                "head": r.pose.to_dict() if r else {"q": [0, 0, 0, 1], "t": [0, 0, 0]},
                "frame": self.latest_frame, "t_capture": r.t_capture if r else None,
                "ok": bool(r and r.ok), "calibration": self.calibration_summary()}

    def calibration_summary(self) -> dict[str, Any]:
        c = self.calib
        if c is None:
            return {"source": self.calib_source}
        return {"source": self.calib_source, "image_size": list(c.image_size), "baseline_cm": round(c.baseline_cm, 3),
                "rms": _finite(c.rms), "views_used": c.views_used}

    def status(self) -> dict[str, Any]:
        now = time.monotonic()
        r = self.latest
        sub = self._sub.counters.snapshot() if self._sub else {}
        return {
            "service": "solver", "pid": os.getpid(), "uptime_s": round(now - self.started, 1), "error": self.error,
            "fps": round(self.rate.rate(now), 2),
            "latency_ms": self.latency_ms.summary(),
            "stages_ms": {k: w.summary()["p50"] for k, w in self.stage_ms.items()},
            "counters": {**self.counters.snapshot(), **{f"bus.{k}": v for k, v in sub.items()}},
            "frames_peer_alive": bool(self._sub and self._sub.peer_alive(now)),
            "tracking": {"ok": bool(r and r.ok), "mono": bool(r and r.mono), "reason": r.reason if r else "no frame yet",
                         "quality": list(r.quality) if r else [0.0, 0.0],
                         "reprojection_px": _finite(r.reprojection_px) if r else None},
            "calibration": self.calibration_summary(),
        }


def _finite(x) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return round(x, 4) if np.isfinite(x) else None


def main(settings: SolverSettings) -> int:
    import uvicorn

    from .api import create_app

    svc = SolverService(settings)
    app = create_app(svc, settings)
    config = uvicorn.Config(app, host=settings.bind, port=settings.rest_port, log_level="warning",
                            lifespan="on", ws="none")
    server = uvicorn.Server(config)
    log.info("solver: frames from %s, results on %s, REST http://%s:%d", settings.frames_connect,
             settings.solver_bind, settings.bind, settings.rest_port)
    server.run()
    return 0 if svc.error is None else 1
