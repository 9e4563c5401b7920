"""``ez3d desktop``: the avatar following the live weights, in a window (a projector) or
headless through EGL (``--headless --out DIR --frames N`` writes PNGs; ``--bench`` measures).
"""
from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

import numpy as np

from ez3d.shared import topics as T
from ez3d.shared.bus import Subscriber
from ez3d.shared.gl import headless_context

from ..avatar.loader import load_avatar
from ..pose import to_avatar
from .scene import Scene

log = logging.getLogger("ez3d.desktop")


class LiveState:
    """The newest weights and head pose from the solver (eases to neutral when the stream stops)."""

    def __init__(self, endpoint: str | None):
        self.sub = Subscriber(endpoint, [T.BLENDSHAPES], hwm=4) if endpoint else None
        self.weights: dict[str, float] = {}
        self.q, self.t, self.rest = [0, 0, 0, 1], [0, 0, 0], None
        self.last = 0.0
        self.frames = 0

    def poll(self, timeout_ms: int = 0) -> bool:
        if self.sub is None:
            return False
        m = self.sub.recv_latest(timeout_ms).get(T.BLENDSHAPES)
        if m is None:
            if self.weights and time.monotonic() - self.last > 1.0:      # signal lost: ease to neutral
                self.weights = {k: v * 0.9 for k, v in self.weights.items()}
            return False
        w = m.array("weights")
        self.weights = dict(zip(m.header["names"], (float(x) for x in w)))
        head = m.header.get("head") or {}
        self.q, self.t = head.get("q", self.q), head.get("t", self.t)
        if self.rest is None and m.header.get("ok"):
            self.rest = list(self.t)
        self.last = time.monotonic()
        self.frames += 1
        return True


def demo_weights(i: int, names) -> dict[str, float]:
    """Moving weights for benchmarks and offline renders: every shape in turn."""
    return {n: 0.5 + 0.5 * math.sin(0.15 * i + 0.7 * k) for k, n in enumerate(names)}


def run_headless(avatar_path, size, frames: int, out: str | None, bench: bool, endpoint: str | None) -> dict:
    ctx = headless_context()
    av = load_avatar(avatar_path)
    fbo = ctx.simple_framebuffer(size, samples=0)
    fbo.use()
    scene = Scene(ctx, av, size)
    live = LiveState(endpoint if not bench else None)
    outdir = Path(out) if out else None
    if outdir:
        outdir.mkdir(parents=True, exist_ok=True)
    times = []
    names = [n for n in av.shape_names]
    for i in range(frames):
        t0 = time.perf_counter()
        if live.sub is not None:
            live.poll(100 if live.frames == 0 else 30)
            w = live.weights
            R, t = to_avatar(live.q, live.t, live.rest)
        else:
            w = {n: v for n, v in demo_weights(i, names).items()}
            R, t = to_avatar([0, math.sin(0.05 * i) * 0.15, 0, 1], [0, 0, 0])
        scene.draw(w, R, t)
        ctx.finish()
        if outdir and not bench:
            import cv2
            img = np.frombuffer(fbo.read(components=3), np.uint8).reshape(size[1], size[0], 3)[::-1]
            cv2.imwrite(str(outdir / f"frame_{i:05d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        times.append((time.perf_counter() - t0) * 1000)
    a = np.array(times[min(10, len(times) // 4):] or times)
    return {"fps": round(1000.0 / float(np.mean(a)), 2), "ms_p50": round(float(np.percentile(a, 50)), 3),
            "ms_p99": round(float(np.percentile(a, 99)), 3), "vertices": av.n_vertices, "shapes": len(av.shape_names),
            "frames": frames, "size": list(size)}


def main(settings, headless: bool, frames: int, out: str | None, bench: bool) -> int:
    size = tuple(int(v) for v in settings.size.split("x"))
    endpoint = settings.solver_connect
    if headless or bench:
        res = run_headless(settings.avatar, size, frames, out, bench, endpoint)
        print(json.dumps(res), flush=True)
        return 0
    from .window import run_window
    return run_window(settings, size, endpoint)
