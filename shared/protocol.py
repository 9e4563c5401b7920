"""The wire protocol: every bus message is ``[topic][msgpack header][raw buffer ...]``.

The header is a msgpack map. Every header carries

- ``v``: schema major version (:data:`SCHEMA_VERSION`); other majors are dropped and counted,
- ``src``: the publishing service, ``seq``: a per-publisher, per-topic counter (a gap means drops),
- ``t_capture``: ``time.monotonic()`` seconds on the capture host when the frame was taken,
  inherited by everything derived from that frame, and ``t_pub``: the publisher's clock at send,
- ``buffers``: one descriptor per raw buffer that follows: ``{"name", "dtype", "shape", "encoding"}``
  where ``encoding`` is ``raw`` (C-order array of ``dtype``/``shape``) or an image codec
  (``jpeg``, ``png``: then ``shape`` is the decoded image shape).

Receivers ignore header fields they do not know. Decoding never trusts the sender: a malformed
message raises :class:`ProtocolError` carrying a short machine-readable ``reason`` that receive
loops count; nothing else escapes :func:`decode`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import msgpack
import numpy as np

SCHEMA_VERSION = 1
MAX_HEADER_BYTES = 64 * 1024
MAX_BUFFERS = 8
MAX_BUFFER_BYTES = 64 * 1024 * 1024
ENCODINGS = ("raw", "jpeg", "png")
_DTYPES = ("uint8", "uint16", "int16", "int32", "float32", "float64")


class ProtocolError(ValueError):
    """A message that cannot be used. ``reason`` is a short stable code for counters."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


@dataclass
class Message:
    """A decoded bus message. ``buffers`` are the raw frames after the header, in order."""

    topic: str
    header: dict[str, Any]
    buffers: list[bytes] = field(default_factory=list)

    @property
    def seq(self) -> int:
        return self.header["seq"]

    @property
    def t_capture(self) -> float:
        return self.header["t_capture"]

    @property
    def src(self) -> str:
        return self.header["src"]

    def descriptor(self, name: str) -> tuple[int, dict[str, Any]]:
        """Index and descriptor of the buffer called ``name``; ProtocolError if absent."""
        for i, d in enumerate(self.header.get("buffers", ())):
            if d.get("name") == name:
                return i, d
        raise ProtocolError("missing_buffer", name)

    def array(self, name: str) -> np.ndarray:
        """The raw buffer ``name`` as a read-only numpy array of its declared dtype and shape."""
        i, d = self.descriptor(name)
        if d["encoding"] != "raw":
            raise ProtocolError("bad_encoding", f"{name} is {d['encoding']}, not raw")
        return np.frombuffer(self.buffers[i], dtype=d["dtype"]).reshape(d["shape"])

    def encoded(self, name: str) -> tuple[bytes, dict[str, Any]]:
        """The still-encoded buffer ``name`` (e.g. JPEG bytes) and its descriptor."""
        i, d = self.descriptor(name)
        return self.buffers[i], d


def array_part(name: str, arr: np.ndarray) -> tuple[dict[str, Any], bytes]:
    """Descriptor and bytes of a numpy array sent as a raw buffer."""
    a = np.ascontiguousarray(arr)
    if a.dtype.name not in _DTYPES:
        raise ValueError(f"dtype {a.dtype} cannot travel on the bus")
    return {"name": name, "dtype": a.dtype.name, "shape": list(a.shape), "encoding": "raw"}, a.tobytes()


def encoded_part(name: str, data: bytes, encoding: str, shape: Sequence[int]) -> tuple[dict[str, Any], bytes]:
    """Descriptor and bytes of an already-encoded image (``jpeg``/``png``) of decoded ``shape``."""
    if encoding not in ENCODINGS or encoding == "raw":
        raise ValueError(f"unknown image encoding {encoding!r}")
    return {"name": name, "dtype": "uint8", "shape": list(shape), "encoding": encoding}, bytes(data)


def encode(topic: str, header: dict[str, Any], parts: Sequence[tuple[dict[str, Any], bytes]] = ()) -> list[bytes]:
    """Multipart frames for one message. ``header`` must hold ``src``, ``seq``, ``t_capture``;
    ``v`` and ``t_pub`` are filled in when absent, ``buffers`` from ``parts``."""
    h = dict(header)
    h.setdefault("v", SCHEMA_VERSION)
    h.setdefault("t_pub", time.monotonic())
    for k in ("src", "seq", "t_capture"):
        if k not in h:
            raise ValueError(f"header lacks {k!r}")
    h["buffers"] = [d for d, _ in parts]
    return [topic.encode(), msgpack.packb(h, use_bin_type=True)] + [b for _, b in parts]


def _check_header(h: Any) -> dict[str, Any]:
    if not isinstance(h, dict):
        raise ProtocolError("bad_header", "header is not a map")
    v = h.get("v")
    if not isinstance(v, int) or isinstance(v, bool):
        raise ProtocolError("bad_header", "no integer v")
    if v != SCHEMA_VERSION:
        raise ProtocolError("unknown_version", f"v={v}, this build speaks v={SCHEMA_VERSION}")
    if not isinstance(h.get("src"), str):
        raise ProtocolError("bad_header", "src must be a string")
    seq = h.get("seq")
    if not isinstance(seq, int) or isinstance(seq, bool) or seq < 0:
        raise ProtocolError("bad_header", "seq must be a non-negative integer")
    for k in ("t_capture", "t_pub"):
        t = h.get(k)
        if not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t):
            raise ProtocolError("bad_header", f"{k} must be a finite number")
    bufs = h.get("buffers", [])
    if not isinstance(bufs, list) or len(bufs) > MAX_BUFFERS:
        raise ProtocolError("bad_header", "buffers must be a list of at most %d" % MAX_BUFFERS)
    for d in bufs:
        if not isinstance(d, dict) or not isinstance(d.get("name"), str):
            raise ProtocolError("bad_descriptor", "buffer descriptor without a name")
        if d.get("encoding") not in ENCODINGS or d.get("dtype") not in _DTYPES:
            raise ProtocolError("bad_descriptor", f"{d.get('name')}: encoding/dtype not known")
        shape = d.get("shape")
        if (not isinstance(shape, list) or len(shape) > 4
                or not all(isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= 1 << 20 for n in shape)):
            raise ProtocolError("bad_descriptor", f"{d['name']}: bad shape")
    return h


def decode(frames: Sequence[bytes], topic_prefix: str | None = None) -> Message:
    """Parse and validate multipart ``frames``. Raises :class:`ProtocolError` and nothing else."""
    try:
        if len(frames) < 2:
            raise ProtocolError("truncated", f"{len(frames)} frame(s)")
        try:
            topic = bytes(frames[0]).decode("ascii")
        except UnicodeDecodeError:
            raise ProtocolError("bad_topic", "topic is not ASCII") from None
        if topic_prefix is not None and not topic.startswith(topic_prefix):
            raise ProtocolError("wrong_topic", topic[:40])
        raw = bytes(frames[1])
        if len(raw) > MAX_HEADER_BYTES:
            raise ProtocolError("oversized", f"header of {len(raw)} bytes")
        try:
            h = msgpack.unpackb(raw, raw=False, strict_map_key=True)
        except Exception as e:  # msgpack raises several unrelated types
            raise ProtocolError("bad_header", f"not msgpack ({type(e).__name__})") from None
        h = _check_header(h)
        buffers = [bytes(f) for f in frames[2:]]
        descs = h.get("buffers", [])
        if len(buffers) != len(descs):
            raise ProtocolError("buffer_count", f"{len(descs)} described, {len(buffers)} sent")
        for d, b in zip(descs, buffers):
            if len(b) > MAX_BUFFER_BYTES:
                raise ProtocolError("oversized", f"{d['name']}: {len(b)} bytes")
            if d["encoding"] == "raw":
                want = int(np.prod(d["shape"], dtype=np.int64)) * np.dtype(d["dtype"]).itemsize
                if want != len(b):
                    raise ProtocolError("buffer_size", f"{d['name']}: header says {want} bytes, got {len(b)}")
        return Message(topic, h, buffers)
    except ProtocolError:
        raise
    except Exception as e:  # defensive: nothing but ProtocolError leaves decode
        raise ProtocolError("malformed", f"{type(e).__name__}: {e}") from None
