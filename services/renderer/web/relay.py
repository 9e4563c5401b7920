"""The web server's bus side: a thread that follows the solver (Clone pattern: subscribe, ask for a
snapshot, then apply updates newer than it) and hands each frame to the hub on the event loop."""
from __future__ import annotations

import asyncio
import logging
import threading
import time

from ez3d.shared import bus, topics as T
from ez3d.shared.bus import Subscriber
from ez3d.shared.metrics import Counters, RateMeter

from .hub import Frame, Hub, finite

log = logging.getLogger("ez3d.web")
SIGNAL_LOST_S = 1.0


def frame_message(header: dict, names, weights, seq: int) -> dict:
    """The ``/ws`` message for one solved frame."""
    head = header.get("head") or {"q": [0, 0, 0, 1], "t": [0, 0, 0]}
    return {"type": "blendshapes", "seq": int(seq), "frame": header.get("frame"),
            "t_capture": float(header.get("t_capture", 0.0)), "ok": bool(header.get("ok", True)),
            "mono": bool(header.get("mono", False)),
            "weights": {n: finite(w) for n, w in zip(names, weights)},
            "head": {"q": [finite(v, 6) for v in head.get("q", (0, 0, 0, 1))],
                     "t": [finite(v, 3) for v in head.get("t", (0, 0, 0))]}}


class Relay:
    def __init__(self, settings, hub: Hub, loop: asyncio.AbstractEventLoop):
        self.s, self.hub, self.loop = settings, hub, loop
        self.stop_event = threading.Event()
        self.counters = Counters()
        self.rate = RateMeter()
        self.last_msg = 0.0
        self.sub: Subscriber | None = None
        self._thread = threading.Thread(target=self.run, name="web relay", daemon=True)

    def start(self):
        self._thread.start()

    def stop(self):
        self.stop_event.set()
        self._thread.join(3)

    def _snapshot(self) -> int:
        snap = bus.request(self.s.snapshot_connect, "snapshot", timeout_ms=500)
        if not snap or "names" not in snap:
            return -1
        msg = frame_message({"head": snap.get("head"), "t_capture": snap.get("t_capture") or 0.0,
                             "frame": snap.get("frame"), "ok": snap.get("ok")}, snap["names"], snap["weights"], -1)
        msg["snapshot"] = True
        self.loop.call_soon_threadsafe(self.hub.publish, Frame(msg))
        self.counters.inc("snapshots")
        return int(snap.get("frame") or -1)

    def run(self):
        self.sub = Subscriber(self.s.solver_connect, [T.BLENDSHAPES, T.HB], hwm=4)
        snap_frame = self._snapshot()
        while not self.stop_event.is_set():
            msgs = self.sub.recv_latest(200)
            m = msgs.get(T.BLENDSHAPES)
            if m is None:
                if self.last_msg and time.monotonic() - self.last_msg > 5 and not self.sub.peer_alive():
                    # the solver went away (e.g. restarted): re-take the snapshot when it is back
                    snap_frame = self._snapshot()
                continue
            frame_no = m.header.get("frame", -1)
            if isinstance(frame_no, int) and frame_no <= snap_frame:
                self.counters.inc("older_than_snapshot")
                continue
            snap_frame = -1
            try:
                names, w = m.header["names"], m.array("weights")
                if len(names) != len(w):
                    raise ValueError("names and weights differ in length")
                msg = frame_message(m.header, names, w, m.seq)
            except Exception as e:
                self.counters.inc("dropped.bad_blendshapes")
                log.warning("bad blendshapes message: %s", e)
                continue
            self.last_msg = time.monotonic()
            self.rate.tick(self.last_msg)
            self.counters.inc("frames")
            self.loop.call_soon_threadsafe(self.hub.publish, Frame(msg))

    def status(self) -> dict:
        now = time.monotonic()
        return {"rate": round(self.rate.rate(now), 2), "signal": bool(self.last_msg and now - self.last_msg < SIGNAL_LOST_S),
                **self.counters.snapshot(), **({f"bus.{k}": v for k, v in self.sub.counters.snapshot().items()} if self.sub else {})}
