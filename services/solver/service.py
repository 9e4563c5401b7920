"""The solver service: subscribes to ``frame.stereo``, runs the pipeline, publishes the results
and serves REST on :8002 and the snapshot/clock side channel on :5552. This module only wires
the rooms together and runs them (:func:`main`):

- :mod:`.loop`: the frame loop (decode, step, publish, preview, stage timings, takes);
- :mod:`.state`: what the operator changes over REST (calibration in force, filters, modes,
  expression calibration, profiles, takes), behind one lock;
- :mod:`.rig.precedence` and :mod:`.rig.capture`: which rig is in force; the capture's rig asked
  for on its ROUTER (``op: calibration``) by the frames' ``calib_id``;
- :mod:`.views`: ``/api/status`` and the snapshot;
- :mod:`.api`: the REST routers.

Published on ``tcp://<bind>:5551`` per solved frame, all with the frame's ``t_capture`` and
``frame`` (the capture's frame index), as :mod:`ez3d.shared.messages` spells them:
``landmarks.3d`` (:class:`~ez3d.shared.messages.Landmarks3D`), ``blendshapes``
(:class:`~ez3d.shared.messages.Blendshapes`: weights, raw weights, head pose, quality),
``preview`` (:class:`~ez3d.shared.messages.Preview`, ``preview_hz`` a second, for the operator
console); ``status.solver`` once a second; ``hb.solver`` when idle. The snapshot (ROUTER :5552,
``op: snapshot``; zguide Clone pattern) is a :class:`~ez3d.shared.messages.Snapshot`.

With ``curve_dir`` set (``EZ3D_CURVE_DIR``) the PUB and the snapshot ROUTER are CURVE servers
that admit only clients whose public key is in ``DIR/public/``, and the frames SUB and the
calibration request are CURVE clients of the capture (:mod:`ez3d.shared.keys`).

What arrives is checked before use and counted, never raised: bus messages that do not decode
(``bus.dropped.<reason>``: truncated, oversized, bad_header, unknown_version, buffer_count,
buffer_size, wrong_topic, ...), images that do not decode (``dropped.corrupt_image.<side>``),
a capture calibration that does not parse (``dropped.bad_calibration``), sequence gaps
(``drops.gaps``), frames older than ``max_age_ms`` (``drops.stale``). A side the capture left
out is counted under ``input.missing.<side>``; ``input`` in the status says what the last frame
lacked and why (the capture's ``faults``).
"""
from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

from ez3d.shared import calibfile, keys, topics as T
from ez3d.shared.bus import BindError, Publisher, Responder, Subscriber
from ez3d.shared.metrics import Counters
from ez3d.shared.settings import SolverSettings

from ez3d.solver import views
from ez3d.solver.core import trackers
from ez3d.solver.core.pipeline import StereoPipeline
from ez3d.solver.loop import FrameLoop
from ez3d.solver.rig.capture import CaptureRig
from ez3d.solver.state import SolverState

log = logging.getLogger("ez3d.solver")


def tracker_factory_of(settings: SolverSettings):
    """``name -> tracker`` of the kind the settings name (:mod:`.trackers`)."""
    return lambda name: trackers.make(settings.tracker, settings.tracker_model, name, settings.tracker_runtime)


class SolverService:
    """One solver: its state (:attr:`state`, which REST changes), its frame loop (:attr:`loop`,
    :meth:`run` on a thread) and the sockets between them."""

    def __init__(self, settings: SolverSettings, tracker_factory=None):
        self.s = settings
        self.tracker_factory = tracker_factory or tracker_factory_of(settings)
        self.counters = Counters()
        self.state = SolverState(settings, self.counters)
        self.loop = FrameLoop(settings, self.state, self.counters)
        self.started = time.monotonic()
        self.stop_event = threading.Event()
        self.ready = threading.Event()
        self.error: str | None = None
        self.fatal = False                 # the bus loop could not start (main exits with 2)
        self.on_fatal: Callable[[], None] = lambda: None
        self.trackers = ()
        self.sub: Subscriber | None = None
        self.http_counters: Counters | None = None      # refused REST requests (set by the API)

    def status(self) -> dict[str, Any]:
        return views.status(self)

    def snapshot(self) -> dict[str, Any]:
        return views.snapshot(self)

    def _fail(self, error: str, fatal: bool = False) -> None:
        self.error, self.fatal = error, fatal
        self.ready.set()
        if fatal:
            self.on_fatal()

    def run(self) -> None:
        s = self.s
        try:
            server = keys.server_options(s, "solver")      # the authenticator runs before any bind
            client = keys.client_options(s, "solver", "capture")
        except keys.KeysError as e:
            log.error("%s", e)
            return self._fail(f"keys: {e}")
        try:                 # a solver that cannot publish is no solver: say why and exit (2)
            pub = Publisher(s.solver_bind, "solver", curve=server)
            resp = Responder(s.snapshot_bind, {"snapshot": lambda req: self.snapshot()}, curve=server)
            try:
                resp.start()
            except BindError:
                pub.close()
                raise
        except BindError as e:
            log.error("%s", e)
            return self._fail(str(e), fatal=True)
        try:
            with ThreadPoolExecutor(2, thread_name_prefix="tracker-init") as pool:   # both at once
                left_f, right_f = pool.submit(self.tracker_factory, "left"), pool.submit(self.tracker_factory, "right")
                left_tr, right_tr = left_f.result(), right_f.result()
        except Exception as e:
            log.error("cannot start the trackers: %s", e)
            resp.stop()
            pub.close()
            return self._fail(f"tracker: {e}")
        self.trackers = (left_tr, right_tr)
        log.debug("trackers: %s (%s)", s.tracker, ", ".join(type(t).__name__ for t in self.trackers))
        self.sub = sub = Subscriber(s.frames_connect, [T.FRAME_STEREO], hwm=2, curve=client, exact=True)
        self.loop.capture_rig = CaptureRig(s.clock_connect, s.data_dir, curve=client)
        st = self.state
        with st.lock:
            pipeline = StereoPipeline((left_tr, right_tr), st.calib or calibfile.ideal_rig(), st.bank, st.expression,
                                      st.modes, auto=st.auto, neutral_after_s=s.neutral_after_s, ease_s=s.ease_s)
            st.attach(pipeline)
            self.loop.pipeline = pipeline
        self.ready.set()
        try:
            self.loop.run(sub, pub, self.stop_event, self.status)
        finally:
            if st.take is not None:
                st.stop_take()
            resp.stop()
            sub.close()
            pub.close()
            self.loop.close()
            pipeline.close()
            left_tr.close()
            right_tr.close()


def main(settings: SolverSettings) -> int:
    import uvicorn

    from ez3d.solver.api import create_app

    try:                                      # a show across machines without its keys cannot start
        keys.client_options(settings, "solver", "capture")
    except keys.KeysError as e:
        log.error("%s", e)
        return 2
    log.debug("settings: %r", settings)                # the token shows as a SecretStr: masked
    svc = SolverService(settings)
    app = create_app(svc, settings)
    # no access log: URLs may carry the operator token (?token=), and it is never logged
    config = uvicorn.Config(app, host=settings.bind, port=settings.rest_port, log_level="warning",
                            lifespan="on", ws="none", access_log=False)
    server = uvicorn.Server(config)
    svc.on_fatal = lambda: setattr(server, "should_exit", True)
    log.info("solver: frames from %s, results on %s, REST http://%s:%d", settings.frames_connect,
             settings.solver_bind, settings.bind, settings.rest_port)
    server.run()
    if svc.fatal:
        return 2
    return 0 if svc.error is None else 1
