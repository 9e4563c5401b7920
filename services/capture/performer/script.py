"""Performer scripts: small timelines of expressions and head moves.

A script is a list of *keys*. Each key has a time ``t`` (seconds) and any of:

- ``weights``: the whole expression at that moment, ``{ARKit name: 0..1}`` (shapes not named
  are 0);
- ``head``: ``yaw``, ``pitch``, ``roll`` (degrees; yaw > 0 turns the face to the performer's
  left, pitch > 0 lifts the chin, roll > 0 tilts the head towards the left shoulder), ``x``, ``y``
  (cm, sideways and down from the point between the cameras) and ``distance`` (cm, depth of the
  head's origin in the left camera's frame); a field not given keeps its previous value
  (start: 0, 0, 0, 0, 0 and 60 cm);
- ``segment``: a label for the stretch that starts there (``calibration:neutral``,
  ``calibration:jawOpen``, ``performance``…), written into the ground truth;
- ``ease``: how the stretch to the next key moves: ``smooth`` (default, ease in and out),
  ``linear`` or ``hold``.

As JSON: ``{"name": ..., "loop": true, "loop_from": 6.0, "keys": [...]}`` or just the list of
keys. As CSV: a header row ``t,segment,yaw,pitch,roll,x,y,distance,<ARKit names>...`` (any
subset, any order) and one key per row; an empty cell is 0 for a weight and "keep" for the
head. A looping script starts again at ``loop_from`` (so a calibration segment at the start
plays once). Times are seconds of the performance, independent of the frame rate.

Built-in scripts: ``default`` (an expression-calibration segment, then a looping performance),
``calibration``, ``expressions``, ``head``, ``talk``, ``still``.
"""
from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from ez3d.shared.names import ARKIT_SET

HEAD_FIELDS = ("yaw", "pitch", "roll", "x", "y", "distance")
HEAD_START = {"yaw": 0.0, "pitch": 0.0, "roll": 0.0, "x": 0.0, "y": 0.0, "distance": 60.0}
EASES = ("smooth", "linear", "hold")
MAX_KEYS = 100_000


class ScriptError(ValueError):
    """A script that cannot be used; the message says where and why."""


@dataclass
class Key:
    t: float
    weights: dict[str, float]
    head: dict[str, float]
    segment: str
    ease: str = "smooth"


@dataclass
class Sample:
    """The script at one moment."""

    t: float
    weights: dict[str, float]
    head: dict[str, float]
    segment: str


@dataclass
class Script:
    name: str
    keys: list[Key]
    loop: bool = True
    loop_from: float = 0.0
    shapes: tuple[str, ...] = field(default=())

    @property
    def duration(self) -> float:
        return self.keys[-1].t

    def local_time(self, t: float) -> float:
        """Script time for performance time ``t`` (looping from ``loop_from``)."""
        end = self.duration
        if t <= end or not self.loop or end <= self.loop_from:
            return min(t, end)
        return self.loop_from + (t - end) % (end - self.loop_from)

    def sample(self, t: float) -> Sample:
        """Weights, head pose and segment at performance time ``t`` seconds."""
        tl = self.local_time(max(0.0, t))
        keys = self.keys
        lo, hi = 0, len(keys) - 1
        if tl >= keys[-1].t:
            k = keys[-1]
            return Sample(t, dict(k.weights), dict(k.head), k.segment)
        while hi - lo > 1:                      # binary search: keys[lo].t <= tl < keys[hi].t
            mid = (lo + hi) // 2
            if keys[mid].t <= tl:
                lo = mid
            else:
                hi = mid
        a, b = keys[lo], keys[hi]
        u = 0.0 if b.t <= a.t else (tl - a.t) / (b.t - a.t)
        if a.ease == "hold":
            u = 0.0
        elif a.ease == "smooth":
            u = u * u * (3 - 2 * u)
        names = set(a.weights) | set(b.weights)
        w = {n: a.weights.get(n, 0.0) + u * (b.weights.get(n, 0.0) - a.weights.get(n, 0.0)) for n in names}
        h = {f: a.head[f] + u * (b.head[f] - a.head[f]) for f in HEAD_FIELDS}
        return Sample(t, {n: v for n, v in w.items() if v > 1e-6}, h, a.segment)


# -- parsing --------------------------------------------------------------------------------
def _num(v, where: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ScriptError(f"{where}: {v!r} is not a number") from None
    if not math.isfinite(x):
        raise ScriptError(f"{where}: {v!r} is not finite")
    return x


def build(raw_keys, name: str = "script", loop: bool = True, loop_from: float = 0.0) -> Script:
    """A :class:`Script` from key dicts (``t``, ``weights``, ``head``, ``segment``, ``ease``)."""
    if not isinstance(raw_keys, list) or not raw_keys:
        raise ScriptError(f"{name}: needs a non-empty list of keys")
    if len(raw_keys) > MAX_KEYS:
        raise ScriptError(f"{name}: {len(raw_keys)} keys is too many (at most {MAX_KEYS})")
    head = dict(HEAD_START)
    segment = "performance"
    keys: list[Key] = []
    last_t = -math.inf
    for i, k in enumerate(raw_keys):
        where = f"{name}: key {i}"
        if not isinstance(k, dict):
            raise ScriptError(f"{where}: not an object")
        unknown = set(k) - {"t", "weights", "head", "segment", "ease"}
        if unknown:
            raise ScriptError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}")
        if "t" not in k:
            raise ScriptError(f"{where}: lacks t")
        t = _num(k["t"], f"{where} t")
        if t < last_t:
            raise ScriptError(f"{where}: t = {t} goes back in time (previous {last_t})")
        last_t = t
        w = k.get("weights") or {}
        if not isinstance(w, dict):
            raise ScriptError(f"{where}: weights must be an object")
        weights = {}
        for n, v in w.items():
            if n not in ARKIT_SET:
                raise ScriptError(f"{where}: {n!r} is not an ARKit blendshape name")
            x = _num(v, f"{where} {n}")
            if not 0.0 <= x <= 1.0:
                raise ScriptError(f"{where}: {n} = {x} is outside 0..1")
            if x:
                weights[n] = x
        h = k.get("head") or {}
        if not isinstance(h, dict):
            raise ScriptError(f"{where}: head must be an object")
        for f, v in h.items():
            if f not in HEAD_FIELDS:
                raise ScriptError(f"{where}: unknown head field {f!r} (known: {', '.join(HEAD_FIELDS)})")
            head[f] = _num(v, f"{where} head.{f}")
        if not 10.0 <= head["distance"] <= 500.0:
            raise ScriptError(f"{where}: distance {head['distance']} cm is outside 10..500")
        if "segment" in k:
            segment = str(k["segment"])[:80]
        ease = k.get("ease", "smooth")
        if ease not in EASES:
            raise ScriptError(f"{where}: ease {ease!r} is not one of {', '.join(EASES)}")
        keys.append(Key(t, weights, dict(head), segment, ease))
    if keys[0].t != 0.0:
        keys.insert(0, Key(0.0, dict(keys[0].weights), dict(keys[0].head), keys[0].segment, "hold"))
    shapes = tuple(sorted({n for k in keys for n in k.weights}))
    if not 0.0 <= loop_from <= keys[-1].t:
        raise ScriptError(f"{name}: loop_from {loop_from} is outside the script (0..{keys[-1].t})")
    return Script(name, keys, bool(loop), float(loop_from), shapes)


def parse_json(text: str, name: str = "script") -> Script:
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise ScriptError(f"{name}: not JSON ({e})") from None
    if isinstance(d, list):
        return build(d, name)
    if not isinstance(d, dict) or "keys" not in d:
        raise ScriptError(f"{name}: expected a list of keys or an object with \"keys\"")
    return build(d["keys"], str(d.get("name", name)), bool(d.get("loop", True)),
                 _num(d.get("loop_from", 0.0), f"{name}: loop_from"))


def parse_csv(text: str, name: str = "script") -> Script:
    rows = list(csv.DictReader(io.StringIO(text)))
    if not rows:
        raise ScriptError(f"{name}: no rows")
    cols = [c.strip() for c in rows[0].keys() if c is not None]
    if "t" not in cols:
        raise ScriptError(f"{name}: the header needs a t column")
    bad = [c for c in cols if c not in ("t", "segment", "ease") and c not in HEAD_FIELDS and c not in ARKIT_SET]
    if bad:
        raise ScriptError(f"{name}: unknown column(s) {', '.join(bad)}")
    keys = []
    for r in rows:
        r = {(k or "").strip(): (v or "").strip() for k, v in r.items()}
        k = {"t": r["t"], "weights": {c: r[c] for c in cols if c in ARKIT_SET and r.get(c)},
             "head": {c: r[c] for c in cols if c in HEAD_FIELDS and r.get(c)}}
        if r.get("segment"):
            k["segment"] = r["segment"]
        if r.get("ease"):
            k["ease"] = r["ease"]
        keys.append(k)
    return build(keys, name)


def load(spec: str | None) -> Script:
    """A built-in script by name, or a ``.json`` / ``.csv`` file."""
    spec = (spec or "default").strip()
    if spec in BUILTIN:
        return BUILTIN[spec]()
    p = Path(spec)
    if not p.is_file():
        raise ScriptError(f"script {spec!r}: neither a built-in ({', '.join(BUILTIN)}) nor a file")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ScriptError(f"{p}: cannot read ({e})") from None
    if len(text) > 20_000_000:
        raise ScriptError(f"{p}: too large for a script")
    return parse_csv(text, p.name) if p.suffix.lower() == ".csv" else parse_json(text, p.name)


# -- the built-in scripts -------------------------------------------------------------------
# The calibration poses in the order a performer holds them: the first four (with the neutral)
# fit in the first three seconds, so even a short take holds the thesis' main poses.
CALIBRATION_POSES: tuple[tuple[str, dict[str, float]], ...] = (
    ("jawOpen", {"jawOpen": 1.0}),
    ("smile", {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0}),
    ("blink", {"eyeBlinkLeft": 1.0, "eyeBlinkRight": 1.0}),
    ("browsUp", {"browOuterUpLeft": 1.0, "browOuterUpRight": 1.0}),
    ("browInnerUp", {"browInnerUp": 1.0}),
    ("mouthPucker", {"mouthPucker": 1.0}),
    ("cheekPuff", {"cheekPuff": 1.0}),
    ("eyeBlinkLeft", {"eyeBlinkLeft": 1.0}),
    ("eyeBlinkRight", {"eyeBlinkRight": 1.0}),
    ("browOuterUpLeft", {"browOuterUpLeft": 1.0}),
    ("browOuterUpRight", {"browOuterUpRight": 1.0}),
    ("mouthSmileLeft", {"mouthSmileLeft": 1.0}),
    ("mouthSmileRight", {"mouthSmileRight": 1.0}),
)
NEUTRAL_S, RAMP_S, HOLD_S = 0.6, 0.1, 0.4


def _calibration_keys(t0: float = 0.0) -> list[dict]:
    keys = [{"t": t0, "segment": "calibration:neutral", "weights": {}, "head": dict(HEAD_START)},
            {"t": t0 + NEUTRAL_S - 1e-3, "weights": {}}]
    t = t0 + NEUTRAL_S
    for name, w in CALIBRATION_POSES:
        keys += [{"t": t, "segment": f"calibration:{name}", "weights": {}},
                 {"t": t + RAMP_S, "weights": w},
                 {"t": t + RAMP_S + HOLD_S, "weights": w},
                 {"t": t + 2 * RAMP_S + HOLD_S - 1e-3, "weights": {}}]
        t += 2 * RAMP_S + HOLD_S
    keys.append({"t": t, "segment": "calibration:neutral", "weights": {}})
    keys.append({"t": t + NEUTRAL_S, "weights": {}})
    return keys


def _performance_keys(t0: float) -> list[dict]:
    """About 24 s of a performer talking, smiling, raising brows and blinking while the head
    turns (±20° yaw, ±10° pitch, ±8° roll) and moves between 45 and 85 cm."""
    P = []
    t = t0

    def key(dt, w=None, **head):
        nonlocal t
        t += dt
        k = {"t": round(t, 4), "weights": w or {}}
        if head:
            k["head"] = head
        P.append(k)

    P.append({"t": t0, "segment": "performance", "weights": {}})
    talk = lambda a: {"jawOpen": a, "mouthLowerDownLeft": 0.3 * a, "mouthLowerDownRight": 0.3 * a}
    key(0.5, {}, yaw=8, pitch=2)
    for a in (0.5, 0.1, 0.7, 0.2, 0.4, 0.0):
        key(0.25, talk(a))
    key(0.5, {"mouthSmileLeft": 0.7, "mouthSmileRight": 0.7}, yaw=15, distance=55)
    key(0.8, {"mouthSmileLeft": 0.9, "mouthSmileRight": 0.9, "cheekSquintLeft": 0.3, "cheekSquintRight": 0.3})
    key(0.12, {"mouthSmileLeft": 0.9, "mouthSmileRight": 0.9, "eyeBlinkLeft": 1, "eyeBlinkRight": 1})
    key(0.12, {"mouthSmileLeft": 0.8, "mouthSmileRight": 0.8})
    key(0.8, {}, yaw=0, pitch=-6, roll=5)
    key(0.6, {"browOuterUpLeft": 0.9, "browOuterUpRight": 0.9, "browInnerUp": 0.6}, distance=50)
    key(0.5, {"browOuterUpLeft": 0.9, "browOuterUpRight": 0.9, "browInnerUp": 0.6, "jawOpen": 0.6})
    key(0.6, {}, yaw=-12, roll=-4)
    for a in (0.6, 0.2, 0.8, 0.1, 0.5, 0.0):
        key(0.22, talk(a))
    key(0.12, {"eyeBlinkLeft": 1, "eyeBlinkRight": 1})
    key(0.12, {})
    key(0.8, {"mouthSmileLeft": 0.6}, yaw=-20, pitch=5, distance=65)
    key(0.6, {"mouthSmileLeft": 0.8, "browOuterUpLeft": 0.6})
    key(0.6, {"mouthPucker": 0.8}, yaw=-5, roll=0)
    key(0.5, {"mouthPucker": 0.8})
    key(0.4, {"cheekPuff": 0.8})
    key(0.5, {"cheekPuff": 0.8}, pitch=10)
    key(0.5, {}, pitch=0, x=3, distance=75)
    key(0.12, {"eyeBlinkLeft": 1, "eyeBlinkRight": 1})
    key(0.12, {})
    key(0.7, {"jawOpen": 1.0}, yaw=10, y=2)
    key(0.4, {"jawOpen": 1.0})
    key(0.5, {"jawOpen": 0.2, "mouthSmileRight": 0.5}, roll=8, distance=85)
    key(0.7, {"mouthSmileRight": 0.9, "browDownLeft": 0.5, "browDownRight": 0.5})
    key(0.6, {"browDownLeft": 0.7, "browDownRight": 0.7, "mouthFrownLeft": 0.5, "mouthFrownRight": 0.5}, yaw=0, roll=0)
    key(0.4, {"browDownLeft": 0.7, "browDownRight": 0.7, "mouthFrownLeft": 0.5, "mouthFrownRight": 0.5})
    key(0.12, {"eyeBlinkLeft": 1, "eyeBlinkRight": 1}, x=-3)
    key(0.12, {})
    key(0.6, {"eyeBlinkLeft": 1.0, "mouthSmileLeft": 0.6}, yaw=12, distance=70)   # a wink
    key(0.3, {"eyeBlinkLeft": 1.0, "mouthSmileLeft": 0.6})
    key(0.3, {})
    for a in (0.4, 0.1, 0.6, 0.3, 0.7, 0.0):
        key(0.24, talk(a), yaw=12 - 4 * a)
    key(0.7, {"browInnerUp": 0.9, "eyeWideLeft": 0.5, "eyeWideRight": 0.5}, yaw=-8, pitch=-8, distance=48, y=0)
    key(0.5, {"browInnerUp": 0.9, "eyeWideLeft": 0.5, "eyeWideRight": 0.5})
    key(0.12, {"eyeBlinkLeft": 1, "eyeBlinkRight": 1})
    key(0.12, {})
    key(0.8, {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0}, yaw=18, pitch=3, x=0, distance=60)
    key(0.6, {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0, "jawOpen": 0.3})
    key(0.8, {}, yaw=0, pitch=0, roll=0, x=0, y=0, distance=60)
    key(0.4, {})
    return P


def _default() -> Script:
    cal = _calibration_keys()
    perf = _performance_keys(cal[-1]["t"])
    return build(cal + perf, "default", loop=True, loop_from=perf[0]["t"])


def _calibration() -> Script:
    return build(_calibration_keys(), "calibration", loop=False)


def _expressions() -> Script:
    keys, t = [{"t": 0.0, "segment": "neutral", "weights": {}}], 0.5
    from .rig import SHAPES
    for n in SHAPES:
        keys += [{"t": t, "segment": n, "weights": {}}, {"t": t + 0.2, "weights": {n: 1.0}},
                 {"t": t + 0.7, "weights": {n: 1.0}}, {"t": t + 0.9, "weights": {}}]
        t += 1.0
    return build(keys, "expressions", loop=True)


def _head() -> Script:
    keys = [{"t": 0.0, "segment": "head", "weights": {}}]
    moves = [dict(yaw=25), dict(yaw=-25), dict(yaw=0, pitch=12), dict(pitch=-12), dict(pitch=0, roll=10),
             dict(roll=-10), dict(roll=0, distance=40), dict(distance=120), dict(distance=60, x=8),
             dict(x=-8), dict(x=0, y=5), dict(y=-5), dict(y=0)]
    for i, m in enumerate(moves):
        keys.append({"t": 1.2 * (i + 1), "weights": {}, "head": m})
    return build(keys, "head", loop=True)


def _talk() -> Script:
    keys, t = [{"t": 0.0, "segment": "talk", "weights": {}}], 0.0
    seq = (0.5, 0.1, 0.7, 0.0, 0.3, 0.6, 0.2, 0.8, 0.1, 0.4, 0.0, 0.6, 0.3, 0.0)
    for i, a in enumerate(seq):
        t += 0.2
        w = {"jawOpen": a} if a else {}
        if i == 6:
            w.update(eyeBlinkLeft=1.0, eyeBlinkRight=1.0)
        keys.append({"t": round(t, 3), "weights": w, "head": {"yaw": 6 * math.sin(i / 2.0)}})
    return build(keys, "talk", loop=True)


def _still() -> Script:
    return build([{"t": 0.0, "segment": "still", "weights": {}}, {"t": 1.0, "weights": {}}], "still", loop=True)


BUILTIN = {"default": _default, "calibration": _calibration, "expressions": _expressions, "head": _head,
           "talk": _talk, "still": _still}
