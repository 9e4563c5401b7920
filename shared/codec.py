"""Image codecs for frames on the bus (OpenCV). Failures are :class:`ProtocolError` values."""
from __future__ import annotations

import cv2
import numpy as np

from .protocol import ProtocolError, encoded_part, array_part

DEFAULT_JPEG_QUALITY = 85


def encode_image(name: str, img: np.ndarray, encoding: str = "jpeg", quality: int = DEFAULT_JPEG_QUALITY):
    """A bus part for an RGB ``(H, W, 3) uint8`` image: JPEG, PNG, or raw."""
    if encoding == "raw":
        return array_part(name, img)
    bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if img.ndim == 3 else img
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if encoding == "jpeg" else []
    ok, buf = cv2.imencode(".jpg" if encoding == "jpeg" else ".png", bgr, params)
    if not ok:
        raise ValueError(f"could not encode {name} as {encoding}")
    return encoded_part(name, buf.tobytes(), encoding, img.shape)


def decode_image(data: bytes, descriptor: dict) -> np.ndarray:
    """RGB ``(H, W, 3) uint8`` from one bus buffer; ProtocolError ``corrupt_image`` if it is not
    a decodable image of the shape its descriptor declares."""
    enc = descriptor.get("encoding")
    shape = tuple(descriptor.get("shape", ()))
    if enc == "raw":
        arr = np.frombuffer(data, dtype=descriptor["dtype"])
        if arr.size != int(np.prod(shape)):
            raise ProtocolError("buffer_size", descriptor.get("name", "?"))
        return arr.reshape(shape)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ProtocolError("corrupt_image", f"{descriptor.get('name', '?')}: not a decodable {enc}")
    if img.shape != shape:
        raise ProtocolError("corrupt_image", f"{descriptor.get('name', '?')}: decoded {img.shape}, header says {shape}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
