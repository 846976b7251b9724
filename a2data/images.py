"""PNG bytes of RGB images: how goal images are stored in shards and logged to the viewer.

Encoding is deterministic and this module's own: rows filtered the way libpng 1.6 chooses
(:mod:`a2data.pngrows`), compressed by zlib at a pinned level (:data:`PNG_COMPRESSION`)
with libpng's window size for the image's size, in IDAT chunks of 8192 bytes as libpng
writes them. The bytes are those libpng (and so OpenCV's ``imencode``) writes at that
level from 1 (level 0's stored blocks are laid out as one zlib call makes them), and they
depend on no image library's build, only on zlib's: the same image gives the same bytes,
and the same seed byte-identical shards. Decoding goes through OpenCV.
"""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np

from .errors import DatasetError

#: zlib level of :func:`encode_png`, pinned so the bytes do not follow a default. At
#: 128×128 on a generated house: level 1 ≈ 14 kB in 0.6 ms, 3 ≈ 13 kB in 0.9 ms, 9 ≈ 12 kB
#: in 20 ms.
PNG_COMPRESSION = 1

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_IDAT_BYTES = 8192
"""Compressed bytes per IDAT chunk: libpng's default zlib buffer, a chunk each time it fills."""


def encode_png(rgb: np.ndarray, compression: int = PNG_COMPRESSION) -> bytes:
    """PNG bytes of an RGB image (H, W, 3) uint8 at zlib level ``compression`` (0–9);
    the same image and level always give the same bytes (with one zlib build).

    >>> image = np.zeros((2, 3, 3), np.uint8); image[0, 0] = (255, 0, 0)
    >>> bool(np.array_equal(decode_png(encode_png(image)), image))
    True
    """
    from .pngrows import filter_rows

    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"encode_png: expected an (H, W, 3) uint8 image, got {rgb.shape} {rgb.dtype}")
    if not 0 <= compression <= 9:
        raise ValueError(f"encode_png: compression must be a zlib level 0..9, got {compression}")
    height, width = rgb.shape[:2]
    if height == 0 or width == 0:
        raise ValueError(f"encode_png: expected an image of at least one pixel, got {rgb.shape}")
    rows = np.empty((height, 1 + 3 * width), np.uint8)  # filter type byte, then the filtered row
    filter_rows(np.ascontiguousarray(rgb).reshape(height, 3 * width), 3, rows)
    size = rows.size
    compressor = zlib.compressobj(int(compression), zlib.DEFLATED, _window_bits(size), 8, zlib.Z_DEFAULT_STRATEGY)
    stream = bytearray(compressor.compress(rows))
    stream += compressor.flush()
    _shrink_window_field(stream, size)
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)  # 8-bit RGB, deflate, no interlace
    parts = [_SIGNATURE, _chunk(b"IHDR", header)]
    parts += [_chunk(b"IDAT", stream[i:i + _IDAT_BYTES]) for i in range(0, len(stream), _IDAT_BYTES)]
    parts.append(_chunk(b"IEND", b""))
    return b"".join(parts)


def _window_bits(size: int) -> int:
    """zlib window of a ``size``-byte image stream, as libpng picks it: 2¹⁵, halved while
    the stream and zlib's 262-byte lookahead fit in half of it."""
    bits = 15
    if size <= 16384:
        half = 1 << (bits - 1)
        while size + 262 <= half:
            half >>= 1
            bits -= 1
    return bits


def _shrink_window_field(stream: bytearray, size: int) -> None:
    """Lower the window size the zlib header declares to the least power of two ≥ ``size``
    (its check bits recomputed), as libpng's ``optimize_cmf`` does to the first IDAT."""
    if size > 16384:
        return
    cmf = stream[0]
    if cmf & 0x0F != 8 or cmf & 0xF0 > 0x70:
        return
    info = cmf >> 4
    half = 1 << (info + 7)
    if size > half:
        return
    while True:
        half >>= 1
        info -= 1
        if not (info > 0 and size <= half):
            break
    cmf = (cmf & 0x0F) | (info << 4)
    flags = stream[1] & 0xE0
    flags += 0x1F - ((cmf << 8) + flags) % 0x1F
    stream[0], stream[1] = cmf, flags


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(data, zlib.crc32(kind)))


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
