"""VMC protocol output (OSC over UDP): drives VSeeFace, Warudo, VNyan, Unity (EVMC4U) and
Blender (VMC4B) rigs from the live weights.

One OSC bundle per solved frame, in this order:

- ``/VMC/Ext/OK (int 1)`` (the model is loaded) and ``/VMC/Ext/T (float seconds)``;
- ``/VMC/Ext/Bone/Pos (string "Head", p.x, p.y, p.z, q.x, q.y, q.z, q.w)``: the head in Unity's
  left-handed frame (+x the character's right, +y up, +z its forward), which is what VMC
  receivers expect. From the solver's OpenCV camera frame that is a point reflection, so the
  quaternion passes unchanged and the position is −(t − t_rest) in metres (see
  :func:`ez3d.renderer.pose.to_unity`). Receivers take a bone's position as a local offset and
  most ignore it for humanoid bones; the rotation is what turns the head.
- ``/VMC/Ext/Blend/Val (string name, float value)`` for every shape, then ``/VMC/Ext/Blend/Apply``.

Names: ARKit's (``--names arkit``, case-sensitive as receivers want: ``eyeBlinkLeft``, ...) or
VRM 0.x presets (``--names vrm``: ``A I U E O Blink Blink_L Blink_R Joy Angry Sorrow Fun LookUp
LookDown LookLeft LookRight``), mapped by :data:`VRM_PRESETS`. When the stream stops the face
eases to neutral over half a second and then only ``OK``/``T`` go out once a second.
"""
from __future__ import annotations

import logging
import math
import signal
import socket
import threading
import time
from typing import Callable

from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from ez3d.shared import bus, keys, topics as T
from ez3d.shared.bus import Subscriber
from ez3d.shared.metrics import Counters, RateMeter

from .pose import to_unity

log = logging.getLogger("ez3d.vmc")
DEFAULT_PORT = 39539
SIGNAL_LOST_S = 0.5
EASE_S = 0.15
IDLE_EVERY_S = 1.0


def _mean(*names: str) -> Callable[[dict], float]:
    return lambda w: sum(w.get(n, 0.0) for n in names) / len(names)


def _blink_both(w: dict) -> float:
    return min(w.get("eyeBlinkLeft", 0.0), w.get("eyeBlinkRight", 0.0))


# VRM 0.x presets from ARKit weights. Blink carries what both eyes share and Blink_L/Blink_R the
# rest, so a receiver that adds them closes each eye exactly as far as the performer did.
VRM_PRESETS: dict[str, Callable[[dict], float]] = {
    "A": lambda w: w.get("jawOpen", 0.0) * (1.0 - 0.5 * w.get("mouthPucker", 0.0) - 0.5 * w.get("mouthFunnel", 0.0)),
    "I": _mean("mouthStretchLeft", "mouthStretchRight"),
    "U": lambda w: w.get("mouthPucker", 0.0),
    "E": _mean("mouthLowerDownLeft", "mouthLowerDownRight"),
    "O": lambda w: w.get("mouthFunnel", 0.0),
    "Blink": _blink_both,
    "Blink_L": lambda w: w.get("eyeBlinkLeft", 0.0) - _blink_both(w),
    "Blink_R": lambda w: w.get("eyeBlinkRight", 0.0) - _blink_both(w),
    "Joy": _mean("mouthSmileLeft", "mouthSmileRight"),
    "Angry": _mean("browDownLeft", "browDownRight"),
    "Sorrow": lambda w: max(_mean("mouthFrownLeft", "mouthFrownRight")(w), 0.6 * w.get("browInnerUp", 0.0)),
    "Fun": _mean("cheekSquintLeft", "cheekSquintRight"),
    "LookUp": _mean("eyeLookUpLeft", "eyeLookUpRight"),
    "LookDown": _mean("eyeLookDownLeft", "eyeLookDownRight"),
    "LookLeft": _mean("eyeLookOutLeft", "eyeLookInRight"),       # towards the character's left
    "LookRight": _mean("eyeLookInLeft", "eyeLookOutRight"),
}


def vrm_weights(weights: dict[str, float]) -> dict[str, float]:
    """VRM preset weights (0..1) from ARKit-named ``weights``."""
    return {k: min(1.0, max(0.0, float(f(weights)))) for k, f in VRM_PRESETS.items()}


def _msg(address: str, *args) -> OscMessageBuilder:
    m = OscMessageBuilder(address=address)
    for a in args:
        m.add_arg(a, "s" if isinstance(a, str) else ("i" if isinstance(a, int) else "f"))
    return m


def bundle(weights: dict[str, float], q, p, t: float) -> bytes:
    """One frame as OSC bundle bytes (see the module's order)."""
    b = OscBundleBuilder(IMMEDIATELY)
    b.add_content(_msg("/VMC/Ext/OK", 1).build())
    b.add_content(_msg("/VMC/Ext/T", float(t)).build())
    b.add_content(_msg("/VMC/Ext/Bone/Pos", "Head", *(float(v) for v in p), *(float(v) for v in q)).build())
    for name, value in weights.items():
        b.add_content(_msg("/VMC/Ext/Blend/Val", str(name), float(value)).build())
    b.add_content(_msg("/VMC/Ext/Blend/Apply").build())
    return b.build().dgram


def idle_bundle(t: float) -> bytes:
    b = OscBundleBuilder(IMMEDIATELY)
    b.add_content(_msg("/VMC/Ext/OK", 1).build())
    b.add_content(_msg("/VMC/Ext/T", float(t)).build())
    return b.build().dgram


class VmcSender:
    """Follows the solver and sends a bundle per frame to ``host:port``."""

    def __init__(self, settings, host: str, port: int, names: str = "arkit"):
        if names not in ("arkit", "vrm"):
            raise ValueError(f"names must be arkit or vrm, not {names!r}")
        self.s, self.names = settings, names
        self.addr = (host, int(port))
        self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        self.stop_event = threading.Event()
        self.counters = Counters()
        self.rate = RateMeter()
        self.weights: dict[str, float] = {}
        self.q, self.t, self.rest = [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0], None
        self.t0 = time.monotonic()

    def _send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.addr)
            self.counters.inc("bundles")
        except OSError as e:                   # a receiver that is not there yet is not an error
            self.counters.inc("send_errors")
            if self.counters.get("send_errors") == 1:
                log.warning("cannot send to %s:%d: %s (counting further errors)", *self.addr, e)

    def frame(self, weights: dict[str, float], q, t, ok: bool) -> bytes:
        """Bundle bytes for one frame (and remember it)."""
        self.weights = {k: float(v) if math.isfinite(float(v)) else 0.0 for k, v in weights.items()}
        if ok:
            self.q, self.t = list(q), list(t)
            if self.rest is None:
                self.rest = list(self.t)
        out = vrm_weights(self.weights) if self.names == "vrm" else self.weights
        p, qu = to_unity(self.q, self.t, self.rest)
        return bundle(out, qu, p, time.monotonic() - self.t0)

    def run(self) -> int:
        c = keys.for_settings(self.s, "vmc")
        curve = c.as_client("solver") if c else None
        sub = Subscriber(self.s.solver_connect, [T.BLENDSHAPES], hwm=4, curve=curve)
        snap = bus.request(self.s.snapshot_connect, "snapshot", timeout_ms=300, curve=curve)
        if snap and "names" in snap:
            self._send(self.frame(dict(zip(snap["names"], snap["weights"])), (snap.get("head") or {}).get("q", self.q),
                                  (snap.get("head") or {}).get("t", self.t), bool(snap.get("ok"))))
        log.info("vmc: %s names to udp://%s:%d, following %s", self.names, *self.addr, self.s.solver_connect)
        last, last_idle = 0.0, 0.0
        try:
            while not self.stop_event.is_set():
                m = sub.recv_latest(33).get(T.BLENDSHAPES)
                now = time.monotonic()
                if m is not None:
                    try:
                        names, w = m.header["names"], m.array("weights")
                        if len(names) != len(w):
                            raise ValueError("names and weights differ in length")
                        head = m.header.get("head") or {}
                        data = self.frame(dict(zip(names, (float(x) for x in w))), head.get("q", self.q),
                                          head.get("t", self.t), bool(m.header.get("ok")))
                    except Exception as e:
                        self.counters.inc("dropped.bad_blendshapes")
                        log.warning("bad blendshapes message: %s", e)
                        continue
                    self._send(data)
                    self.rate.tick(now)
                    last = now
                elif last and now - last > SIGNAL_LOST_S and any(abs(v) > 1e-3 for v in self.weights.values()):
                    k = math.exp(-0.033 / EASE_S)            # signal lost: ease to neutral
                    self._send(self.frame({n: v * k for n, v in self.weights.items()}, [0, 0, 0, 1],
                                          self.rest or self.t, True))
                elif now - last_idle > IDLE_EVERY_S and (not last or now - last > IDLE_EVERY_S):
                    last_idle = now
                    self._send(idle_bundle(now - self.t0))
        finally:
            sub.close()
            self.sock.close()
        return 0


def main(settings, host: str, port: int, names: str) -> int:
    sender = VmcSender(settings, host, port, names)
    signal.signal(signal.SIGTERM, lambda *a: sender.stop_event.set())
    try:
        return sender.run()
    except KeyboardInterrupt:
        return 0
