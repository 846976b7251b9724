"""Compiled colour lookup of ray hits (numba): the unlit (``shading="none"``) path of the
renderer's :class:`~a2data.render._Shader`, one pass over the hits instead of a dozen
numpy gathers and temporaries.

The arithmetic is the float32 arithmetic of the numpy code it replaced, operation for
operation (no fastmath, so no fused multiply-adds), and every pixel is the same to the
bit: barycentric interpolation ``(a0 + u·(a1 − a0)) + v·(a2 − a0)``, nearest texel
``floor`` then wrap-around with a floor modulo, a glTF vertex colour multiplied in as
``texel · (colour · (1/255))``, and rounding half to even, clipped to 0–255. The casts
where numpy relies on the x86 conversion instruction (a NaN uv or colour) are spelt out
with its results. Imported lazily, like :mod:`a2data.lineofsight`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types

F4, I1, I4, I8, U1, B1 = types.float32, types.int8, types.int32, types.int64, types.uint8, types.boolean
_HITS_I = types.Array(I4, 1, "C", readonly=True)
_HITS_F = types.Array(F4, 1, "C", readonly=True)
_TABLE = types.Array(F4, 2, "C", readonly=True)
"""(d, m + 1) float32 per-face corner attribute, one row per component (``_corner_tables``)."""
_RGB = types.Array(U1, 2, "C", readonly=True)
_OUT = types.Array(U1, 2, "C")

#: Face kinds, as :mod:`a2data.render` numbers them.
FLAT, INTERPOLATED, TEXTURED = 0, 1, 2

_INT32_MIN = -2147483648
_INV_255 = np.float32(1 / 255)


@njit(I4(F4), cache=True)
def _floor_int32(x):
    """``np.floor(x).astype(np.int32)`` of a float32 on x86: INT32_MIN for NaN and out of
    range (the conversion instruction's answer), else the floor, taken from the truncation
    (libm's ``floorf`` is a call per pixel)."""
    if x >= -2147483648.0 and x < 2147483648.0:
        i = np.int32(x)
        return i - np.int32(1) if i > x else i
    return np.int32(_INT32_MIN)


@njit(U1(F4), cache=True)
def _to_uint8(x):
    """``np.clip(np.rint(x), 0, 255).astype(np.uint8)`` of a float32 (NaN → 0, as numpy's cast gives)."""
    r = np.rint(x)
    if r != r:
        return np.uint8(0)
    if r < 0:
        r = np.float32(0)
    elif r > 255:
        r = np.float32(255)
    return np.uint8(r)


@njit(I8(I4, F4, F4, _TABLE, _TABLE, _TABLE, types.Array(I4, 1, "C", readonly=True),
         types.Array(I4, 1, "C", readonly=True), types.Array(I8, 1, "C", readonly=True)), cache=True, inline="always")
def _texel(face, u, v, base, edge1, edge2, height, width, offset):
    """Index into the texel array of the nearest texel under a hit on textured ``face``."""
    column = base[0, face] + u * edge1[0, face]
    column = column + v * edge2[0, face]
    row = base[1, face] + u * edge1[1, face]
    row = row + v * edge2[1, face]
    h, w = height[face], width[face]
    c, r = _floor_int32(column), _floor_int32(row)
    # wrap around: Python's floor modulo, as numpy's on int32 (a mask for the usual
    # power-of-two sizes: the same answer in two's complement, without a division)
    if c < 0 or c >= w:
        c = c & (w - 1) if w & (w - 1) == 0 else c % w
    if r < 0 or r >= h:
        r = r & (h - 1) if h & (h - 1) == 0 else r % h
    return offset[face] + np.int64(np.int32(r * w)) + c


@njit(types.void(_HITS_I, _HITS_F, _HITS_F, types.Array(I1, 1, "C", readonly=True), _RGB,
                 B1, _TABLE, _TABLE, _TABLE,
                 B1, _TABLE, _TABLE, _TABLE, types.Array(I4, 1, "C", readonly=True),
                 types.Array(I4, 1, "C", readonly=True), types.Array(I8, 1, "C", readonly=True), _RGB,
                 _OUT), cache=True)
def shade_unlit(prim_ids, u, v, kind, flat, has_corners, c_base, c_edge1, c_edge2,
                has_texels, t_base, t_edge1, t_edge2, t_height, t_width, t_offset, texels, out):
    """Write into ``out`` (k, 3) the colours of hits on faces ``prim_ids`` (k,) (−1: miss,
    the tables' last row) at barycentrics ``u``, ``v`` (k,).

    kind (m + 1,): FLAT faces take ``flat`` (m + 1, 3); with ``has_corners`` the others
    interpolate the corner-colour tables ``c_*`` (3, m + 1), and TEXTURED ones (with
    ``has_texels``) look up ``texels`` (T, 3) through the texel-coordinate tables ``t_*``
    (2, m + 1), face texture sizes and offsets (m + 1,), times the corner colour / 255
    when there are corner colours."""
    rows = kind.shape[0]
    for i in range(prim_ids.shape[0]):
        face = prim_ids[i]
        if face < 0:
            face += rows
        k = kind[face]
        if k == FLAT:
            out[i, 0], out[i, 1], out[i, 2] = flat[face, 0], flat[face, 1], flat[face, 2]
            continue
        if not has_corners:  # textured (the only other kind without corner colours)
            t = _texel(face, u[i], v[i], t_base, t_edge1, t_edge2, t_height, t_width, t_offset)
            out[i, 0], out[i, 1], out[i, 2] = texels[t, 0], texels[t, 1], texels[t, 2]
            continue
        for j in range(3):
            color = c_base[j, face] + u[i] * c_edge1[j, face]
            color = color + v[i] * c_edge2[j, face]
            out[i, j] = _to_uint8(color)
        if k == TEXTURED and has_texels:
            t = _texel(face, u[i], v[i], t_base, t_edge1, t_edge2, t_height, t_width, t_offset)
            for j in range(3):
                color = c_base[j, face] + u[i] * c_edge1[j, face]
                color = color + v[i] * c_edge2[j, face]
                out[i, j] = _to_uint8(np.float32(texels[t, j]) * (color * _INV_255))
