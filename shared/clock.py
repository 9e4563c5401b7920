"""Clock offset to another host, NTP style, over a :class:`~ez3d.shared.bus.Responder`.

``t_capture`` is the capture host's ``time.monotonic()``. A renderer on another host asks the
capture service for its time a few times: with local send t0, remote receive t1 and send t2,
local receive t3, offset = ((t1 − t0) + (t2 − t3)) / 2 and round trip = (t3 − t0) − (t2 − t1).
The sample with the shortest round trip is the least disturbed; its offset is kept. Then
``local = remote − offset`` for any remote time, so true latency is ``now − (t_capture − offset)``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from . import bus


@dataclass
class Offset:
    offset_s: float          # remote clock − local clock
    rtt_s: float             # round trip of the sample used
    samples: int

    def to_local(self, remote_t: float) -> float:
        return remote_t - self.offset_s


def estimate(endpoint: str, samples: int = 8, timeout_ms: int = 500, curve: dict | None = None) -> Offset | None:
    """Offset of the clock at ``endpoint`` (a Responder answering ``time``); None if it never answers."""
    best = None
    n = 0
    for _ in range(samples):
        t0 = time.monotonic()
        r = bus.request(endpoint, "time", timeout_ms=timeout_ms, curve=curve)
        t3 = time.monotonic()
        if not r or "t_recv" not in r:
            continue
        n += 1
        t1, t2 = float(r["t_recv"]), float(r["t_send"])
        rtt = (t3 - t0) - (t2 - t1)
        off = ((t1 - t0) + (t2 - t3)) / 2
        if best is None or rtt < best[1]:
            best = (off, rtt)
    return Offset(best[0], best[1], n) if best else None
