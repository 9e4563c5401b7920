"""Counters and latency windows that services expose in ``/api/status`` and ``status.*``."""
from __future__ import annotations

import threading
from collections import Counter, deque

import numpy as np


class Counters:
    """Named monotonically increasing counts, safe to bump from several threads."""

    def __init__(self):
        self._c: Counter[str] = Counter()
        self._lock = threading.Lock()

    def inc(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._c[name] += n

    def get(self, name: str) -> int:
        return self._c.get(name, 0)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._c)


class Window:
    """The last ``size`` samples of a quantity (e.g. latency in ms) with percentiles."""

    def __init__(self, size: int = 600):
        self._d: deque[float] = deque(maxlen=size)

    def add(self, x: float) -> None:
        self._d.append(float(x))

    def __len__(self) -> int:
        return len(self._d)

    def summary(self) -> dict[str, float | None]:
        if not self._d:
            return {"n": 0, "p50": None, "p99": None, "mean": None}
        a = np.fromiter(self._d, float)
        return {"n": len(a), "p50": round(float(np.percentile(a, 50)), 3),
                "p99": round(float(np.percentile(a, 99)), 3), "mean": round(float(a.mean()), 3)}


class RateMeter:
    """Events per second over a sliding window of recent event times."""

    def __init__(self, size: int = 120):
        self._t: deque[float] = deque(maxlen=size)

    def tick(self, t: float) -> None:
        self._t.append(t)

    def rate(self, now: float | None = None) -> float:
        if len(self._t) < 2:
            return 0.0
        span = self._t[-1] - self._t[0]
        if now is not None and now - self._t[-1] > 2.0:   # stream stopped
            return 0.0
        return (len(self._t) - 1) / span if span > 0 else 0.0
