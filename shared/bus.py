"""ZeroMQ helpers: publisher, latest-value subscriber, request/reply side channel (snapshots,
clock), heartbeats. Everything that touches a socket for the data topics lives here.

Latest-value streams use a small receive high-water mark plus a drain-to-latest loop
(:meth:`Subscriber.recv_latest`). ``ZMQ_CONFLATE`` is deliberately not used: it does not support
multipart messages and makes libzmq abort the subscriber.
"""
from __future__ import annotations

import logging
import threading
import time
from typing import Any, Callable, Iterable, Sequence

import msgpack
import zmq

from . import topics as T
from .metrics import Counters
from .protocol import MAX_BUFFER_BYTES, Message, ProtocolError, decode, encode

log = logging.getLogger(__name__)

HEARTBEAT_S = 1.0          # publish hb.<src> when nothing else went out for this long
PEER_LOST_BEATS = 3        # three missed beats means the peer is gone


def context() -> zmq.Context:
    return zmq.Context.instance()


class BindError(OSError):
    """A service cannot listen where its settings say (the port is taken, the address is not
    this host's): the message names the endpoint and what to do."""


def bind(sock: zmq.Socket, endpoint: str, what: str) -> None:
    """``sock.bind(endpoint)``, a :class:`BindError` with a clear message when it cannot."""
    try:
        sock.bind(endpoint)
    except zmq.ZMQError as e:
        hint = ("another ez3d process (or another program) holds it: stop it, or choose another port "
                "(`ez3d config show` lists the ports and their flags and EZ3D_… variables)"
                if e.errno == zmq.EADDRINUSE else "check the bind address and port settings")
        reason = str(e.strerror).split(" (addr=")[0]
        raise BindError(f"cannot listen on {endpoint} ({what}): {reason}; {hint}") from None


def apply_curve(sock: zmq.Socket, curve: dict | None, server: bool) -> None:
    """Configure CURVE on ``sock``: ``{"public", "secret"}`` for a server,
    ``{"public", "secret", "server_public"}`` for a client (see :mod:`ez3d.shared.keys`).
    A server also needs :func:`ez3d.shared.keys.authenticate` running to check clients."""
    if not curve:
        return
    sock.curve_secretkey = curve["secret"]
    sock.curve_publickey = curve["public"]
    if server:
        sock.curve_server = True
    else:
        sock.curve_serverkey = curve["server_public"]


class Publisher:
    """A PUB socket that numbers messages per topic and stamps ``src``/``t_pub``.

    Parameters
    ----------
    endpoint : str
        e.g. ``tcp://127.0.0.1:5551``; bound unless ``connect`` is true.
    src : str
        This service's name, written into every header and its heartbeat topic.
    """

    def __init__(self, endpoint: str, src: str, *, hwm: int = 4, connect: bool = False,
                 curve: dict | None = None, ctx: zmq.Context | None = None):
        self.src = src
        self.endpoint = endpoint
        self._sock = (ctx or context()).socket(zmq.PUB)
        self._sock.setsockopt(zmq.SNDHWM, hwm)
        self._sock.setsockopt(zmq.LINGER, 0)
        apply_curve(self._sock, curve, server=not connect)
        if connect:
            self._sock.connect(endpoint)
        else:
            try:
                bind(self._sock, endpoint, f"{src}'s publisher")
            except BindError:
                self._sock.close(0)
                raise
        self._seq: dict[str, int] = {}
        self._last_send = 0.0
        self.sent = Counters()

    def publish(self, topic: str, header: dict[str, Any], parts: Sequence = ()) -> int:
        """Send one message; returns the ``seq`` it carried."""
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        h = {"src": self.src, "seq": seq, **header}
        h["seq"] = seq
        h.setdefault("t_capture", time.monotonic())
        frames = encode(topic, h, parts)
        self._sock.send_multipart(frames, copy=len(frames) <= 2)
        self._last_send = time.monotonic()
        self.sent.inc(topic)
        return seq

    def heartbeat_if_idle(self, now: float | None = None, extra: dict | None = None) -> bool:
        """Publish ``hb.<src>`` when nothing went out for :data:`HEARTBEAT_S`."""
        now = time.monotonic() if now is None else now
        if now - self._last_send < HEARTBEAT_S:
            return False
        self.publish(T.heartbeat(self.src), {"t_capture": now, **(extra or {})})
        return True

    def close(self) -> None:
        self._sock.close(0)


class Subscriber:
    """A SUB socket with a small queue, a drain-to-latest receive and counters.

    Malformed messages, unknown schema versions and wrong topics are counted under
    ``dropped.<reason>`` and logged once per reason; they never raise out of a receive call.
    With ``exact`` a message whose topic is not one of ``topics`` itself (a ZeroMQ filter is only
    a prefix: ``frame.stereo`` lets ``frame.stereoX`` through) is ``dropped.wrong_topic``.
    Sequence gaps (per ``src`` and topic) are counted under ``gaps``; messages read but replaced
    by a newer one in :meth:`recv_latest` under ``superseded``. A single frame larger than
    ``max_message`` bytes never reaches memory: libzmq drops the connection (and reconnects).
    """

    def __init__(self, endpoint: str, topics: Iterable[str] = ("",), *, hwm: int = 2,
                 bind: bool = False, curve: dict | None = None, ctx: zmq.Context | None = None,
                 exact: bool = False, max_message: int = MAX_BUFFER_BYTES + (1 << 20)):
        self.endpoint = endpoint
        self._sock = (ctx or context()).socket(zmq.SUB)
        self._sock.setsockopt(zmq.RCVHWM, hwm)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.MAXMSGSIZE, max_message)
        self._exact = exact
        apply_curve(self._sock, curve, server=bind)
        self._topics = tuple(topics)
        for t in self._topics:
            self._sock.setsockopt(zmq.SUBSCRIBE, t.encode())
        (self._sock.bind if bind else self._sock.connect)(endpoint)
        self.counters = Counters()
        self.last_seen = 0.0          # monotonic time of the last message of any kind
        self._last_seq: dict[tuple[str, str], int] = {}
        self._logged: set[str] = set()

    # -- one message -------------------------------------------------------------------
    def _accept(self, frames: list) -> Message | None:
        self.last_seen = time.monotonic()
        try:
            msg = decode(frames)
            if self._exact and msg.topic not in self._topics:
                raise ProtocolError("wrong_topic", msg.topic[:40])
        except ProtocolError as e:
            self.counters.inc(f"dropped.{e.reason}")
            if e.reason not in self._logged:
                self._logged.add(e.reason)
                log.warning("dropping bus message from %s: %s (logged once per reason)", self.endpoint, e)
            return None
        self.counters.inc("received")
        key = (msg.src, msg.topic)
        last = self._last_seq.get(key)
        if last is not None:
            if msg.seq > last + 1:
                self.counters.inc("gaps", msg.seq - last - 1)
            elif msg.seq <= last:
                self.counters.inc("restarts")      # the publisher restarted and counts again
        self._last_seq[key] = msg.seq
        return msg

    def recv(self, timeout_ms: int = 100) -> Message | None:
        """The next valid message, or None after ``timeout_ms`` (or if it was invalid)."""
        if not self._sock.poll(timeout_ms, zmq.POLLIN):
            return None
        return self._accept(self._sock.recv_multipart(copy=True))

    def recv_latest(self, timeout_ms: int = 100) -> dict[str, Message]:
        """Wait up to ``timeout_ms`` for traffic, then drain the queue keeping only the newest
        message per topic. Returns ``{topic: Message}`` (empty on timeout)."""
        out: dict[str, Message] = {}
        if not self._sock.poll(timeout_ms, zmq.POLLIN):
            return out
        while True:
            try:
                frames = self._sock.recv_multipart(zmq.NOBLOCK, copy=True)
            except zmq.Again:
                break
            msg = self._accept(frames)
            if msg is None:
                continue
            if msg.topic in out:
                self.counters.inc("superseded")
            out[msg.topic] = msg
        return out

    def peer_alive(self, now: float | None = None) -> bool:
        now = time.monotonic() if now is None else now
        return self.last_seen > 0 and now - self.last_seen < PEER_LOST_BEATS * HEARTBEAT_S

    def close(self) -> None:
        self._sock.close(0)


class Responder:
    """A ROUTER side channel answering msgpack requests ``{"op": name, ...}`` from a thread.

    Used for the Clone-pattern state snapshot (``op: snapshot``) and the NTP-style clock exchange
    (``op: time``). Handlers return a msgpack-able dict; a bad request gets ``{"error": ...}``.
    """

    def __init__(self, endpoint: str, handlers: dict[str, Callable[[dict], dict]], *,
                 curve: dict | None = None, ctx: zmq.Context | None = None, clock=time.monotonic):
        self.endpoint = endpoint
        self.clock = clock
        self.handlers = {"time": lambda req: {"t": clock()}, **handlers}
        self._ctx = ctx or context()
        self._curve = curve
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"responder {endpoint}", daemon=True)
        self.counters = Counters()
        self.error: Exception | None = None

    def start(self) -> "Responder":
        self._thread.start()
        self._ready.wait(5)
        if self.error:
            raise self.error
        return self

    def _run(self) -> None:
        sock = self._ctx.socket(zmq.ROUTER)
        sock.setsockopt(zmq.LINGER, 0)
        apply_curve(sock, self._curve, server=True)
        try:
            bind(sock, self.endpoint, "side channel: snapshots, clock, status")
        except BindError as e:
            self.error = e
            self._ready.set()
            sock.close(0)
            return
        self._ready.set()
        try:
            while not self._stop.is_set():
                if not sock.poll(100, zmq.POLLIN):
                    continue
                frames = sock.recv_multipart()
                ident, body = frames[0], frames[-1]
                t_recv = self.clock()
                try:
                    req = msgpack.unpackb(body[:65536], raw=False) if len(body) <= 65536 else None
                    if not isinstance(req, dict) or req.get("op") not in self.handlers:
                        raise ValueError(f"unknown op {req.get('op') if isinstance(req, dict) else req!r}")
                    reply = self.handlers[req["op"]](req)
                    self.counters.inc(f"op.{req['op']}")
                except Exception as e:   # a bad request must not stop the side channel
                    self.counters.inc("bad_request")
                    reply = {"error": str(e)[:200]}
                reply = {**reply, "t_recv": t_recv, "t_send": self.clock()}
                sock.send_multipart([ident, b"", msgpack.packb(reply, use_bin_type=True, default=_default)])
        finally:
            sock.close(0)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)


def _default(o):
    import numpy as np
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"cannot pack {type(o).__name__}")


def request(endpoint: str, op: str, *, timeout_ms: int = 1000, curve: dict | None = None,
            ctx: zmq.Context | None = None, **fields) -> dict | None:
    """One request to a :class:`Responder`; None if it did not answer in time (lazy pirate:
    the socket is thrown away, so a dead peer never wedges the caller)."""
    sock = (ctx or context()).socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    apply_curve(sock, curve, server=False)
    try:
        sock.connect(endpoint)
        sock.send_multipart([b"", msgpack.packb({"op": op, **fields}, use_bin_type=True)])
        if not sock.poll(timeout_ms, zmq.POLLIN):
            return None
        body = sock.recv_multipart()[-1]
        reply = msgpack.unpackb(body, raw=False)
        return reply if isinstance(reply, dict) else None
    except (zmq.ZMQError, ValueError, msgpack.UnpackException):
        return None
    finally:
        sock.close(0)
