"""``ez3d desktop``: the avatar following the live weights, in a window (a projector) or
headless through EGL (``--headless --out DIR --frames N`` writes PNGs; ``--bench`` measures).

``--bench`` renders ``--frames`` frames with moving weights (every shape at once, the heaviest
case), finishing each frame on the GL side, and prints one JSON line
``{"fps", "ms_p50", "ms_p99", "vertices", "shapes", "blend", "renderer", "size", "frames"}``;
the first frames (warm-up) are left out of the figures.
"""
from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

import numpy as np

from ez3d.shared import bus, keys, topics as T
from ez3d.shared.bus import Subscriber
from ez3d.shared.gl import headless_context

from ..avatar.loader import load_avatar
from ..pose import to_avatar
from .scene import Scene

log = logging.getLogger("ez3d.desktop")
SIGNAL_LOST_S = 1.0          # no frame for this long: ease to neutral
EASE_LIVE_S = 0.035          # time constant towards the newest weights while live
EASE_LOST_S = 0.4            # ... and towards neutral once the signal is lost


class LiveState:
    """The newest weights and head pose from the solver, eased at the display's rate.

    Late joiner: subscribes first, then asks the solver for its snapshot (Clone pattern). When
    the stream stops for :data:`SIGNAL_LOST_S`, the face eases to neutral and the head to rest.
    """

    def __init__(self, endpoint: str | None, snapshot_endpoint: str | None = None, curve: dict | None = None):
        self.sub = Subscriber(endpoint, [T.BLENDSHAPES], hwm=4, curve=curve) if endpoint else None
        self.target: dict[str, float] = {}
        self.current: dict[str, float] = {}
        self.q, self.t, self.rest = [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0], None
        self.cq = np.array([0.0, 0.0, 0.0, 1.0])
        self.last = 0.0
        self.frames = 0
        self._tick = time.monotonic()
        if self.sub is not None and snapshot_endpoint:
            snap = bus.request(snapshot_endpoint, "snapshot", timeout_ms=300, curve=curve)
            if snap and "names" in snap:
                self._take(snap["names"], snap["weights"], snap.get("head") or {}, bool(snap.get("ok")))

    @property
    def live(self) -> bool:
        return bool(self.last) and time.monotonic() - self.last < SIGNAL_LOST_S

    def _take(self, names, weights, head, ok) -> None:
        self.target = {n: float(v) for n, v in zip(names, weights) if math.isfinite(float(v))}
        if ok and head:
            self.q, self.t = list(head.get("q", self.q)), list(head.get("t", self.t))
            if self.rest is None:
                self.rest = list(self.t)
        self.last = time.monotonic()

    def poll(self, timeout_ms: int = 0) -> bool:
        """Take the newest message, if any; True when one came."""
        if self.sub is None:
            return False
        m = self.sub.recv_latest(timeout_ms).get(T.BLENDSHAPES)
        if m is None:
            return False
        try:
            names, w = m.header["names"], m.array("weights")
            if len(names) != len(w):
                raise ValueError("names and weights differ")
        except Exception as e:                 # a bad message never stops the show
            log.warning("bad blendshapes message: %s", e)
            return False
        self._take(names, w, m.header.get("head") or {}, bool(m.header.get("ok")))
        self.frames += 1
        return True

    def step(self, now: float | None = None) -> tuple[dict[str, float], np.ndarray, np.ndarray]:
        """Ease towards the target (or neutral) for the time since the last call; returns the
        weights to draw and the head (R, t) in avatar axes."""
        now = time.monotonic() if now is None else now
        dt = min(0.1, max(0.0, now - self._tick))
        self._tick = now
        live = self.live
        k = 1.0 - math.exp(-dt / (EASE_LIVE_S if live else EASE_LOST_S))
        target = self.target if live else {}
        for n in set(self.current) | set(target):
            c = self.current.get(n, 0.0)
            self.current[n] = c + (target.get(n, 0.0) - c) * k
        q = np.asarray(self.q if live else [0.0, 0.0, 0.0, 1.0], float)
        if np.dot(q, self.cq) < 0:
            q = -q
        self.cq = self.cq + (q - self.cq) * k
        self.cq /= np.linalg.norm(self.cq) or 1.0
        t = self.t if live else (self.rest or self.t)
        R, tt = to_avatar(self.cq, t, self.rest)
        return self.current, R, tt

    @classmethod
    def for_settings(cls, settings) -> "LiveState":
        """Following the solver of ``settings`` (with the ``desktop`` CURVE keys when set)."""
        c = keys.for_settings(settings, "desktop")
        return cls(settings.solver_connect, settings.snapshot_connect, c.as_client("solver") if c else None)

    def close(self) -> None:
        if self.sub is not None:
            self.sub.close()


def demo_weights(i: int, names) -> dict[str, float]:
    """Moving weights for benchmarks and offline renders: every shape at once, each on its own phase."""
    return {n: 0.5 + 0.5 * math.sin(0.15 * i + 0.7 * k) for k, n in enumerate(names)}


def demo_head(i: int):
    """A head turning slowly left and right (avatar axes)."""
    return to_avatar([0.0, math.sin(0.05 * i) * 0.15, 0.0, 1.0], [0, 0, 0])


def bench_scene(ctx, fbo, avatar, size, frames: int, blend: str) -> dict:
    """Render ``frames`` frames of moving weights through ``blend``; timing summary."""
    fbo.use()
    scene = Scene(ctx, avatar, size, blend)
    names = list(avatar.shape_names)
    times = []
    for i in range(frames):
        t0 = time.perf_counter()
        R, t = demo_head(i)
        scene.draw(demo_weights(i, names), R, t)
        ctx.finish()
        times.append((time.perf_counter() - t0) * 1000)
    a = np.array(times[min(10, len(times) // 4):] or times)
    return {"fps": round(1000.0 / float(np.mean(a)), 2), "ms_p50": round(float(np.percentile(a, 50)), 3),
            "ms_p99": round(float(np.percentile(a, 99)), 3), "vertices": avatar.n_vertices,
            "shapes": len(avatar.shape_names), "blend": scene.mode, "renderer": ctx.info.get("GL_RENDERER"),
            "size": list(size), "frames": frames}


def read_pixels(fbo, size) -> np.ndarray:
    """The framebuffer as an ``(H, W, 3) uint8`` RGB image, top row first."""
    return np.frombuffer(fbo.read(components=3), np.uint8).reshape(size[1], size[0], 3)[::-1]


def run_headless(settings, size, frames: int, out: str | None, bench: bool, blend: str = "auto",
                 neutral: str | None = None, demo: bool = False) -> dict:
    """Render ``frames`` frames offscreen: the live stream (or ``demo`` weights), PNGs into
    ``out`` when given; ``bench`` measures instead (see the module's note)."""
    ctx = headless_context()
    av = load_avatar(settings.avatar, neutral, cache_dir=Path(settings.data_dir) / "cache" / "avatars")
    fbo = ctx.simple_framebuffer(size, samples=0)
    if bench:
        return bench_scene(ctx, fbo, av, size, frames, blend)
    fbo.use()
    scene = Scene(ctx, av, size, blend)
    live = None if demo else LiveState.for_settings(settings)
    outdir = Path(out) if out else None
    if outdir:
        outdir.mkdir(parents=True, exist_ok=True)
    names = list(av.shape_names)
    for i in range(frames):
        if live is not None:
            live.poll(100 if live.frames == 0 else 30)
            w, R, t = live.step()
        else:
            w = demo_weights(i, names)
            R, t = demo_head(i)
        scene.draw(w, R, t)
        ctx.finish()
        if outdir:
            import cv2
            cv2.imwrite(str(outdir / f"frame_{i:05d}.png"), cv2.cvtColor(read_pixels(fbo, size), cv2.COLOR_RGB2BGR))
    if live is not None:
        live.close()
    return {"frames": frames, "out": str(outdir) if outdir else None, "blend": scene.mode,
            "vertices": av.n_vertices, "shapes": len(av.shape_names)}


def main(settings, headless: bool, frames: int, out: str | None, bench: bool, blend: str = "auto",
         neutral: str | None = None, demo: bool = False) -> int:
    from ..avatar.loader import AvatarError
    size = tuple(int(v) for v in settings.size.split("x"))
    try:
        if headless or bench or out:
            res = run_headless(settings, size, frames, out, bench, blend, neutral, demo)
            print(json.dumps(res), flush=True)
            return 0
        from .window import run_window
        return run_window(settings, size, blend, neutral, demo)
    except AvatarError as e:
        log.error("%s", e)
        return 2


def render_sheet(settings, path: str, neutral: str | None = None, tile: tuple[int, int] = (240, 240),
                 shapes: list[str] | None = None, blend: str = "auto") -> dict:
    """A contact sheet: the neutral, then every shape at weight 1, labelled, as one PNG (to
    check a rig by eye)."""
    import cv2

    ctx = headless_context()
    av = load_avatar(settings.avatar, neutral, cache_dir=Path(settings.data_dir) / "cache" / "avatars")
    fbo = ctx.simple_framebuffer(tile, samples=0)
    fbo.use()
    scene = Scene(ctx, av, tile, blend)
    names = shapes or list(av.shape_names)
    cells = []
    for name in ["neutral", *names]:
        w = np.zeros(len(av.shape_names), np.float32)
        if name != "neutral":
            w[av.shape_names.index(name)] = 1.0
        scene.draw(w)
        img = np.ascontiguousarray(read_pixels(fbo, tile))
        cv2.putText(img, name, (6, tile[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (235, 235, 235), 1, cv2.LINE_AA)
        cells.append(img)
    cols = 8
    while len(cells) % cols:
        cells.append(np.zeros_like(cells[0]))
    rows = [np.concatenate(cells[i:i + cols], axis=1) for i in range(0, len(cells), cols)]
    sheet = np.concatenate(rows, axis=0)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    return {"sheet": str(path), "shapes": len(names), "vertices": av.n_vertices}
