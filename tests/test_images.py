"""PNG bytes of RGB images: exact round trip, pinned bytes, RGB order on disk, and
which error each bad input raises."""

from __future__ import annotations

import doctest
import io

import numpy as np
import pytest
from PIL import Image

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
