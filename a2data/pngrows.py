"""Compiled PNG row filtering (numba): libpng's adaptive filter choice for 8-bit RGB rows.

Each row is filtered five ways (None, Sub, Up, Average, Paeth; PNG spec §9) and the one
with the least sum of its bytes read as signed magnitudes (``v`` for ``v < 128``, else
``256 − v``) is kept, the earlier filter winning a tie: the heuristic of libpng 1.6's
``png_write_find_filter`` with its default for 8-bit colour, every filter allowed (less
those libpng leaves out for an image one row high or one pixel wide), so
:func:`a2data.images.encode_png` writes the bytes libpng would. The row above the first
is zeros. Imported lazily, like :mod:`a2data.lineofsight`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types

_IMAGE = types.Array(types.uint8, 2, "C", readonly=True)
"""(H, W·3) uint8 rows."""
_OUT = types.Array(types.uint8, 2, "C")
"""(H, 1 + W·3) uint8: filter type, then the filtered row."""

NONE, SUB, UP, AVERAGE, PAETH = 0, 1, 2, 3, 4


@njit(types.int32(types.int32), cache=True, inline="always")
def _magnitude(v):
    """libpng's cost of a filtered byte ``v & 0xFF``: 128 − |v − 128|."""
    v &= 0xFF
    return v if v < 128 else 256 - v


@njit(types.int32(types.int32, types.int32, types.int32), cache=True, inline="always")
def _paeth(a, b, c):
    """The Paeth predictor of left ``a``, up ``b`` and up-left ``c``."""
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    if pa <= pb and pa <= pc:
        return a
    return b if pb <= pc else c


@njit(types.void(_IMAGE, types.int64, _OUT), cache=True)
def filter_rows(rows, bpp, out):
    """Write into ``out`` each row of ``rows`` (bytes of ``bpp`` per pixel) behind its
    filter type byte, filtered the way that costs least. One pass per row sums all five
    costs; the rows are copied behind ``bpp`` zeros (the left of the first pixel). As in
    libpng, an image one row high is not offered Up, Average or Paeth, and one pixel wide
    not Sub, Average or Paeth."""
    height, width = rows.shape
    one_row, one_pixel = height == 1, width == bpp
    prev = np.zeros(width + bpp, np.int32)
    cur = np.zeros(width + bpp, np.int32)
    for r in range(height):
        for i in range(width):
            cur[bpp + i] = rows[r, i]
        s0 = s1 = s2 = s3 = s4 = 0
        for i in range(width):
            x, a, b, c = cur[bpp + i], cur[i], prev[bpp + i], prev[i]
            s0 += _magnitude(x)
            s1 += _magnitude(x - a)
            s2 += _magnitude(x - b)
            s3 += _magnitude(x - ((a + b) >> 1))
            s4 += _magnitude(x - _paeth(a, b, c))
        best, least = NONE, s0
        if s1 < least and not one_pixel:
            best, least = SUB, s1
        if s2 < least and not one_row:
            best, least = UP, s2
        if s3 < least and not (one_row or one_pixel):
            best, least = AVERAGE, s3
        if s4 < least and not (one_row or one_pixel):
            best = PAETH
        out[r, 0] = best
        for i in range(width):
            x, a, b, c = cur[bpp + i], cur[i], prev[bpp + i], prev[i]
            if best == NONE:
                v = x
            elif best == SUB:
                v = x - a
            elif best == UP:
                v = x - b
            elif best == AVERAGE:
                v = x - ((a + b) >> 1)
            else:
                v = x - _paeth(a, b, c)
            out[r, 1 + i] = v & 0xFF
        prev, cur = cur, prev
