"""The web server's bus side: a thread that follows the solver (Clone pattern: subscribe, ask for a
snapshot, then apply updates newer than it) and hands each message to the hubs on the event loop.

- ``blendshapes`` → the audience hub (``/ws``, the contract's message) and, while an operator
  is connected, the operator hub (``type: "weights"``: names, filtered ``weights`` and ``raw``
  arrays, ``quality`` per camera, ``ok``/``mono``/``reason``, head);
- ``preview`` (solver: header ``{t_capture, frame, size: [w, h], landmarks: {"left": [[x, y]*68]
  | null, "right": ...}}``, buffers ``left``/``right`` JPEG) → the operator hub as
  ``type: "preview"`` with the JPEGs as base64;
- ``status.solver`` → kept, and sent to operators once a second with the web server's own.

With ``curve_dir`` set the bus sockets use the ``web`` CURVE keys (:mod:`ez3d.shared.keys`).
Capture-to-relay latency is measured against the capture host's clock (the offset from
:mod:`ez3d.shared.clock`, renewed every :data:`CLOCK_EVERY_S`; 0 when it does not answer,
as on one host) and reported in ``/api/status`` (``relay.latency_ms``).

A message that cannot be used is counted (``dropped.*``) and logged once; the loop goes on.
"""
from __future__ import annotations

import asyncio
import base64
import logging
import threading
import time

from ez3d.shared import bus, clock, keys, topics as T
from ez3d.shared.bus import Subscriber
from ez3d.shared.metrics import Counters, RateMeter, Window

from .hub import Frame, Hub, finite

log = logging.getLogger("ez3d.web")
SIGNAL_LOST_S = 1.0
PEER_GONE_S = 5.0
CLOCK_EVERY_S = 30.0
MAX_PREVIEW_BYTES = 512 * 1024


def _head(header: dict) -> dict:
    head = header.get("head") or {}
    q, t = head.get("q", (0, 0, 0, 1)), head.get("t", (0, 0, 0))
    if len(q) != 4 or len(t) != 3:
        raise ValueError("head needs q [x, y, z, w] and t [x, y, z]")
    return {"q": [finite(v, 6) for v in q], "t": [finite(v, 3) for v in t]}


def frame_message(header: dict, names, weights, seq: int) -> dict:
    """The ``/ws`` message for one solved frame."""
    return {"type": "blendshapes", "seq": int(seq), "frame": header.get("frame"),
            "t_capture": float(header.get("t_capture", 0.0)), "ok": bool(header.get("ok", True)),
            "mono": bool(header.get("mono", False)),
            "weights": {n: finite(w) for n, w in zip(names, weights)},
            "head": _head(header)}


def operator_message(header: dict, names, weights, raw, seq: int) -> dict:
    """The operator socket's message for one solved frame: raw and filtered weights side by side."""
    q = header.get("quality") or []
    return {"type": "weights", "seq": int(seq), "frame": header.get("frame"),
            "t_capture": float(header.get("t_capture", 0.0)), "ok": bool(header.get("ok", True)),
            "mono": bool(header.get("mono", False)), "reason": str(header.get("reason") or "")[:80],
            "quality": [finite(v, 2) for v in list(q)[:2]], "names": list(names),
            "weights": [finite(v) for v in weights], "raw": [finite(v) for v in raw] if raw is not None else None,
            "head": _head(header)}


def preview_message(msg) -> dict:
    """The operator socket's message for one ``preview``: both views and their 2D landmarks."""
    h = msg.header
    out = {"type": "preview", "frame": h.get("frame"), "t_capture": float(h.get("t_capture", 0.0)),
           "size": [int(v) for v in (h.get("size") or [0, 0])[:2]], "quality": h.get("quality"),
           "landmarks": {}, "images": {}}
    lms = h.get("landmarks") or {}
    for side in ("left", "right"):
        pts = lms.get(side)
        out["landmarks"][side] = [[finite(p[0], 1), finite(p[1], 1)] for p in pts[:500]] if pts else None
        try:
            data, d = msg.encoded(side)
        except Exception:
            out["images"][side] = None
            continue
        if d.get("encoding") != "jpeg" or len(data) > MAX_PREVIEW_BYTES:
            raise ValueError(f"{side} view is not a JPEG under {MAX_PREVIEW_BYTES} bytes")
        out["images"][side] = "data:image/jpeg;base64," + base64.b64encode(data).decode()
    return out


class Relay:
    def __init__(self, settings, hub: Hub, loop: asyncio.AbstractEventLoop, operators: Hub | None = None):
        self.s, self.hub, self.loop = settings, hub, loop
        self.operators = operators
        self.stop_event = threading.Event()
        self.counters = Counters()
        self.rate = RateMeter()
        self.last_msg = 0.0
        self.solver_status: dict | None = None
        self.latency_ms = Window(300)
        self.offset_s = 0.0
        self.sub: Subscriber | None = None
        curve = keys.for_settings(settings, "web")
        self.curve = curve.as_client("solver") if curve else None
        self.capture_curve = curve.as_client("capture") if curve else None
        self._logged: set[str] = set()
        self._thread = threading.Thread(target=self.run, name="web relay", daemon=True)

    def start(self):
        self._thread.start()

    def stop(self):
        self.stop_event.set()
        self._thread.join(3)

    def _post(self, hub: Hub, data: dict, kind: str = "frame") -> None:
        self.loop.call_soon_threadsafe(hub.publish, Frame(data), kind)

    def _bad(self, reason: str, e: Exception) -> None:
        self.counters.inc(f"dropped.{reason}")
        if reason not in self._logged:
            self._logged.add(reason)
            log.warning("dropping %s message: %s (logged once)", reason, e)

    def _snapshot(self) -> int:
        snap = bus.request(self.s.snapshot_connect, "snapshot", timeout_ms=500, curve=self.curve)
        if not snap or "names" not in snap or not isinstance(snap.get("t_capture"), (int, float)):
            return -1                        # no solver, or one that has solved nothing yet: no state to give
        try:
            msg = frame_message({"head": snap.get("head"), "t_capture": snap["t_capture"],
                                 "frame": snap.get("frame"), "ok": snap.get("ok")}, snap["names"], snap["weights"], -1)
        except Exception as e:
            self._bad("snapshot", e)
            return -1
        msg["snapshot"] = True
        self._post(self.hub, msg)
        self.counters.inc("snapshots")
        f = snap.get("frame")
        return int(f) if isinstance(f, int) else -1

    def _follow_clock(self) -> None:
        """The capture host's clock offset, renewed every :data:`CLOCK_EVERY_S` (off the relay's thread)."""
        while not self.stop_event.is_set():
            off = clock.estimate(self.s.clock_connect, samples=4, timeout_ms=200, curve=self.capture_curve)
            self.offset_s = off.offset_s if off else 0.0
            self.stop_event.wait(CLOCK_EVERY_S)

    def _operators_listening(self) -> bool:
        return self.operators is not None and bool(self.operators.clients)

    def run(self):
        self.sub = Subscriber(self.s.solver_connect, [T.BLENDSHAPES, T.PREVIEW, T.status("solver"), T.HB], hwm=8,
                              curve=self.curve)
        snap_frame = self._snapshot()
        last_status = 0.0
        threading.Thread(target=self._follow_clock, name="web clock", daemon=True).start()
        while not self.stop_event.is_set():
            msgs = self.sub.recv_latest(200)
            now = time.monotonic()
            st = msgs.get(T.status("solver"))
            if st is not None:
                self.solver_status = {k: v for k, v in st.header.items() if k not in ("buffers",)}
            pv = msgs.get(T.PREVIEW)
            if pv is not None and self._operators_listening():
                try:
                    self._post(self.operators, preview_message(pv), "preview")
                    self.counters.inc("previews")
                except Exception as e:
                    self._bad("preview", e)
            if self.operators is not None and now - last_status >= 1.0:
                last_status = now
                self._post(self.operators, {"type": "status", "solver": self.solver_status, "web": self.status(),
                                            "audience": self.hub.describe()}, "status")
            m = msgs.get(T.BLENDSHAPES)
            if m is None:
                if self.last_msg and now - self.last_msg > PEER_GONE_S and not self.sub.peer_alive():
                    # the solver went away (e.g. restarted): re-take the snapshot when it is back
                    snap_frame = self._snapshot()
                    self.last_msg = 0.0 if snap_frame < 0 else now
                continue
            frame_no = m.header.get("frame", -1)
            if isinstance(frame_no, int) and 0 <= frame_no <= snap_frame:
                self.counters.inc("older_than_snapshot")
                continue
            snap_frame = -1
            try:
                names, w = m.header["names"], m.array("weights")
                if not isinstance(names, list) or len(names) != len(w):
                    raise ValueError("names and weights differ in length")
                msg = frame_message(m.header, names, w, m.seq)
                op = None
                if self._operators_listening():
                    try:
                        raw = m.array("raw")
                        raw = raw if len(raw) == len(w) else None
                    except Exception:
                        raw = None
                    op = operator_message(m.header, names, w, raw, m.seq)
            except Exception as e:
                self._bad("bad_blendshapes", e)
                continue
            self.last_msg = now
            self.rate.tick(now)
            self.latency_ms.add((now - (msg["t_capture"] - self.offset_s)) * 1000)
            self.counters.inc("frames")
            self._post(self.hub, msg)
            if op is not None:
                self._post(self.operators, op)

    def status(self) -> dict:
        now = time.monotonic()
        return {"rate": round(self.rate.rate(now), 2), "signal": bool(self.last_msg and now - self.last_msg < SIGNAL_LOST_S),
                "latency_ms": self.latency_ms.summary(), "clock_offset_s": round(self.offset_s, 6),
                **self.counters.snapshot(), **({f"bus.{k}": v for k, v in self.sub.counters.snapshot().items()} if self.sub else {})}
