"""PNG bytes of RGB images: exact round trip, pinned bytes, RGB order on disk, libpng's
bytes (filters, window, chunks), and which error each bad input raises."""

from __future__ import annotations

import doctest
import io
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

import cv2

import a2data.images as images_module
from a2data.errors import DatasetError
from a2data.images import decode_png, encode_png


def test_module_doctests():
    assert doctest.testmod(images_module).failed == 0


def test_png_round_trip_exact_deterministic_rgb_order():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    data = encode_png(image)
    np.testing.assert_array_equal(decode_png(data), image)
    assert encode_png(image.copy()) == data
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    # Channel order on disk is RGB for any other reader.
    red = np.zeros((4, 4, 3), np.uint8)
    red[..., 0] = 255
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(encode_png(red))).convert("RGB")), red)
    # A grey PNG written by another tool decodes to RGB.
    grey = io.BytesIO()
    Image.fromarray(np.full((3, 2), 77, np.uint8)).save(grey, format="PNG")
    np.testing.assert_array_equal(decode_png(grey.getvalue()), np.full((3, 2, 3), 77, np.uint8))


def test_bad_bytes_are_dataset_errors_and_bad_arrays_value_errors():
    with pytest.raises(DatasetError, match="not a readable PNG"):  # bytes read from a file
        decode_png(b"not a png")
    with pytest.raises(DatasetError):
        decode_png(b"")
    with pytest.raises(ValueError, match="uint8"):  # an array of the toolkit's own
        encode_png(np.zeros((2, 2, 3), np.float32))
    with pytest.raises(ValueError, match="zlib level"):
        encode_png(np.zeros((2, 2, 3), np.uint8), compression=10)
    with pytest.raises(ValueError, match="at least one pixel"):
        encode_png(np.zeros((0, 4, 3), np.uint8))


def libpng_filters(image: np.ndarray) -> np.ndarray:
    """Filter type per row by libpng's rule, written out plainly: the least sum of the
    filtered bytes as signed magnitudes, the earlier filter on a tie; a one-row image is not
    offered Up/Average/Paeth, a one-pixel-wide one not Sub/Average/Paeth."""
    h, w, _ = image.shape
    rows = image.reshape(h, 3 * w).astype(np.int64)
    allowed = [True, w > 1, h > 1, h > 1 and w > 1, h > 1 and w > 1]
    prev = np.zeros(3 * w, np.int64)
    chosen = []
    for x in rows:
        a = np.concatenate([np.zeros(3, np.int64), x[:-3]])
        c = np.concatenate([np.zeros(3, np.int64), prev[:-3]])
        p = a + prev - c
        pa, pb, pc = np.abs(p - a), np.abs(p - prev), np.abs(p - c)
        paeth = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, prev, c))
        costs = []
        for k, filtered in enumerate([x, x - a, x - prev, x - (a + prev) // 2, x - paeth]):
            v = filtered & 0xFF
            costs.append(int(np.minimum(v, 256 - v).sum()) if allowed[k] else np.inf)
        chosen.append(int(np.argmin(costs)))  # argmin: the first of equal costs
        prev = x
    return np.array(chosen)


def png_chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    chunks, pos = [], 8
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        assert struct.unpack(">I", data[pos + 8 + n:pos + 12 + n])[0] == zlib.crc32(kind + body)
        chunks.append((kind, body))
        pos += 12 + n
    return chunks


SHAPES = [(1, 1), (1, 40), (30, 1), (5, 7), (48, 64), (128, 128), (200, 300)]


def test_rows_are_filtered_by_libpngs_rule_and_chunked_as_libpng_writes():
    rng = np.random.default_rng(5)
    for h, w in SHAPES:
        smooth = np.clip(np.cumsum(rng.integers(-3, 4, (h, w, 3)), axis=1) + 128, 0, 255).astype(np.uint8)
        for image in (rng.integers(0, 256, (h, w, 3), dtype=np.uint8), smooth):
            chunks = png_chunks(encode_png(image))
            assert [k for k, _ in chunks][:2] == [b"IHDR", b"IDAT"] and chunks[-1] == (b"IEND", b"")
            idat = [body for kind, body in chunks if kind == b"IDAT"]
            assert all(len(body) == 8192 for body in idat[:-1]) and 0 < len(idat[-1]) <= 8192
            raw = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8).reshape(h, 1 + 3 * w)
            assert np.array_equal(raw[:, 0], libpng_filters(image)), (h, w)
            # the header's window: 2¹⁵ past 16 kB, else the least power of two ≥ 256 holding the stream
            window = 1 << ((b"".join(idat)[0] >> 4) + 8)
            assert window == (32768 if raw.size > 16384 else max(256, 1 << (raw.size - 1).bit_length())), (h, w)


def test_bytes_equal_opencvs_libpng_writer():
    """In the reference environment (OpenCV with libpng 1.6 and zlib) the encoder writes
    imencode's bytes at every level from 1, so shards kept their digests when it replaced it."""
    rng = np.random.default_rng(6)
    for h, w in SHAPES:
        image = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        image[h // 2:] = image[h // 2:, :1]  # half noise, half flat rows: every filter gets chosen
        for level in (1, 3, 9):
            ok, expected = cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, level])
            assert ok and encode_png(image, level) == expected.tobytes(), (h, w, level)
