"""PNG bytes of RGB images: how goal images are stored in shards and logged to the viewer.

Encoding is deterministic: the zlib level is pinned (:data:`PNG_COMPRESSION`), so
the same image gives the same bytes with one OpenCV / zlib build, and with them
byte-identical shards.
"""

from __future__ import annotations

import cv2
import numpy as np

from .errors import DatasetError

#: zlib level of :func:`encode_png`, pinned so the bytes do not follow OpenCV's
#: default. At 128×128 on a generated house: level 1 ≈ 13 kB in 0.9 ms, 3 ≈ 12 kB
#: in 1.3 ms, 9 ≈ 11 kB in 22 ms.
PNG_COMPRESSION = 1


def encode_png(rgb: np.ndarray, compression: int = PNG_COMPRESSION) -> bytes:
    """PNG bytes of an RGB image (H, W, 3) uint8 at zlib level ``compression`` (0–9);
    the same image and level always give the same bytes (with one OpenCV / zlib build).

    >>> image = np.zeros((2, 3, 3), np.uint8); image[0, 0] = (255, 0, 0)
    >>> bool(np.array_equal(decode_png(encode_png(image)), image))
    True
    """
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"encode_png: expected an (H, W, 3) uint8 image, got {rgb.shape} {rgb.dtype}")
    if not 0 <= compression <= 9:
        raise ValueError(f"encode_png: compression must be a zlib level 0..9, got {compression}")
    params = [cv2.IMWRITE_PNG_COMPRESSION, int(compression)]
    ok, data = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]), params)
    if not ok:
        raise ValueError(f"encode_png: OpenCV could not encode an image of shape {rgb.shape}")
    return data.tobytes()


def decode_png(data: bytes) -> np.ndarray:
    """(H, W, 3) uint8 RGB image of PNG bytes (grey or alpha PNGs become RGB).

    The bytes come from a file (a shard's goal image), so unreadable bytes raise
    :class:`~a2data.errors.DatasetError`; callers add the file and row.
    """
    buffer = np.frombuffer(data, dtype=np.uint8)
    bgr = cv2.imdecode(buffer, cv2.IMREAD_COLOR) if len(buffer) else None
    if bgr is None:
        raise DatasetError(f"decode_png: {len(data)} bytes are not a readable PNG image")
    return np.ascontiguousarray(bgr[..., ::-1])
