"""Fan-out to browsers: each client holds only the newest message (a slot), never a queue.

The relay encodes a frame once (JSON text and, lazily, msgpack) and drops it into every slot; a
client's sender task wakes up and sends what its slot holds *now*. A slow or stuck client
therefore skips frames, its memory stays one message, and the others never wait for it.
"""
from __future__ import annotations

import asyncio
import json
import math
from dataclasses import dataclass, field
from typing import Any

import msgpack


@dataclass
class Frame:
    """One solved frame as browsers get it, encoded once for all clients."""

    data: dict[str, Any]
    _text: str | None = None
    _packed: bytes | None = None

    @property
    def text(self) -> str:
        if self._text is None:
            self._text = json.dumps(self.data, separators=(",", ":"), allow_nan=False)
        return self._text

    @property
    def packed(self) -> bytes:
        if self._packed is None:
            self._packed = msgpack.packb(self.data, use_bin_type=True)
        return self._packed


@dataclass(eq=False)
class Client:
    binary: bool = False
    slot: Frame | None = None
    event: asyncio.Event = field(default_factory=asyncio.Event)
    sent: int = 0
    skipped: int = 0


class Hub:
    def __init__(self, max_clients: int = 1000):
        self.clients: set[Client] = set()
        self.max_clients = max_clients
        self.latest: Frame | None = None
        self.frames = 0
        self.rejected = 0

    def add(self, binary: bool = False) -> Client | None:
        if len(self.clients) >= self.max_clients:
            self.rejected += 1
            return None
        c = Client(binary)
        if self.latest is not None:           # a late joiner gets the current state at once
            c.slot = self.latest
            c.event.set()
        self.clients.add(c)
        return c

    def remove(self, c: Client) -> None:
        self.clients.discard(c)

    def publish(self, frame: Frame) -> None:
        """Called on the event loop for every new frame."""
        self.latest = frame
        self.frames += 1
        for c in self.clients:
            if c.event.is_set():
                c.skipped += 1                 # the previous frame was never sent: dropped
            c.slot = frame
            c.event.set()

    async def sender(self, c: Client, send_text, send_bytes) -> None:
        """Runs per client until its socket closes (a failed send ends it quietly)."""
        try:
            await self._send_loop(c, send_text, send_bytes)
        except Exception:
            pass

    async def _send_loop(self, c: Client, send_text, send_bytes) -> None:
        while True:
            await c.event.wait()
            c.event.clear()
            f = c.slot
            if f is None:
                continue
            if c.binary:
                await send_bytes(f.packed)
            else:
                await send_text(f.text)
            c.sent += 1


def finite(x: float, nd: int = 4) -> float:
    x = float(x)
    return round(x, nd) if math.isfinite(x) else 0.0
