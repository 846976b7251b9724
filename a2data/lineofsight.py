"""Compiled line-of-sight tests on a grid of cells (numba): the inner loops of the path
queries (:mod:`a2data.paths`), the motion model (:mod:`a2data.sim`) and the expert.

Every function here works on a mask of grid cells in a navigable map's frame: cell
``(row, col)`` holds the points with ``col = floor((x − x0) / res)``,
``row = floor((z − z0) / res)`` (:meth:`NavMap.xz_to_cells`' arithmetic), and a segment
``a → b`` is sampled at ``a + (b − a)·t``. The arithmetic is the same IEEE double
arithmetic, in the same order, as the numpy code these loops replaced, so their answers
are the same to the bit (no fastmath); :func:`hypot` is CPython's ``math.hypot``, whose
correction step libm's ``hypot`` lacks.

Numba compiles each function on its first call and keeps the machine code in the cache
beside this file (``__pycache__``; a first run compiles, about 5 CPU-s for both modules,
later ones load it). The entry points of an episode build, :func:`segments_free`,
:func:`start_costs`, :func:`first_free` and :func:`a2data.pursuit.follow` / :func:`~a2data.pursuit.point_at`,
carry explicit signatures and load when their module is imported: ``a2data build`` imports
them before its pool workers fork (:data:`a2data.executors.PRELOAD`), so workers inherit
them, and callers import these modules lazily, where a loop first needs them (numba's own
import is ~0.3 s).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from .segmenttrace import BLOCKED, FREE_RADIUS_EPSILON, SAMPLES_FREE, SEGMENT_CLEAR

# Signature types. Input arrays are read-only (a writable array converts to one): the maps'
# arrays are frozen.
F8, I8, B1 = types.float64, types.int64, types.boolean
VECTOR = types.Array(F8, 1, "C", readonly=True)
"""(n,) float64, contiguous."""
FIELD = types.Array(F8, 2, "C", readonly=True)
"""(H, W) float64 per cell, contiguous."""
MASK = types.Array(B1, 2, "C", readonly=True)
"""(H + 2, W + 2) bool mask with a blocked border, contiguous."""
POINTS = types.Array(F8, 2, "A", readonly=True)
"""(n, 2) float64 x-z, any strides (broadcast views too)."""
INDICES = types.Array(I8, 2, "A", readonly=True)
"""(n, m) int64."""
MATRIX = types.Array(F8, 2, "A", readonly=True)
"""(n, m) float64."""

_VELTKAMP = 134217729.0
"""2²⁷ + 1: multiplying by it splits a double into two halves of 26 bits (Veltkamp)."""


@njit(cache=True)
def _split(x):
    scaled = x * _VELTKAMP
    high = scaled - (scaled - x)
    return high, x - high


@njit(cache=True)
def _scaled_norm(x, y):
    """``√(x² + y²)`` for ``0 ≤ y ≤ x`` or ``0 ≤ x ≤ y``, the larger one normal: the squares of
    the scaled coordinates summed in double-double (Veltkamp–Dekker squares, compensated
    sums), the square root corrected by one Newton step."""
    _, exponent = math.frexp(x if x > y else y)
    scale = math.ldexp(1.0, -exponent)  # a power of two: scaling is exact
    total, frac1, frac2, frac3 = 1.0, 0.0, 0.0, 0.0  # 1 + Σ squares, and three error terms
    for value in (x, y):
        high, low = _split(value * scale)
        term = high * high
        before = total
        total += term
        frac1 += (before - total) + term
        term = 2.0 * high * low
        before = total
        total += term
        frac2 += (before - total) + term
        frac3 += low * low
    root = math.sqrt(total - 1.0 + (frac1 + frac2 + frac3))
    high, low = _split(root)
    term = -high * high
    before = total
    total += term
    frac1 += (before - total) + term
    term = -2.0 * high * low
    before = total
    total += term
    frac2 += (before - total) + term
    term = -low * low
    before = total
    total += term
    frac3 += (before - total) + term
    residual = total - 1.0 + (frac1 + frac2 + frac3)
    return (root + residual / (2.0 * root)) / scale


@njit(cache=True)
def hypot(x, y):
    """``math.hypot(x, y)`` to the bit (CPython's ``vector_norm``; libm's ``hypot`` rounds some
    results the other way)."""
    x, y = abs(x), abs(y)
    largest = 0.0  # CPython's running maximum: a NaN never is, an infinity wins over it
    largest = x if x > largest else largest
    largest = y if y > largest else largest
    if math.isinf(largest):
        return largest
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if largest == 0.0:
        return largest
    if math.frexp(largest)[1] < -1023:  # subnormal: the plain compensated sum of (v / largest)²
        total, frac = 1.0, 0.0
        for value in (x, y):
            term = (value / largest) * (value / largest)
            before = total
            total += term
            frac += (before - total) + term
        return largest * math.sqrt(total - 1.0 + frac)
    return _scaled_norm(x, y)


@njit(cache=True)
def bisect_left(values, x, lo):
    """``bisect.bisect_left(values, x, lo)`` on a sorted array."""
    hi = len(values)
    while lo < hi:
        mid = (lo + hi) // 2
        if values[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def sample_fractions(count):
    """(count,) ``k / (count − 1)`` as ``np.linspace(0, 1, count)`` computes it: ``k`` times
    the reciprocal, the last exactly 1."""
    fractions = np.empty(count)
    step = 1.0 / (count - 1)
    for k in range(count):
        fractions[k] = k * step
    fractions[count - 1] = 1.0
    return fractions


@njit(cache=True)
def sample_count(length, step):
    """Points ``max(ceil(length / step) + 1, 2)`` of a segment sampled every ``step``."""
    count = int(math.ceil(length / step)) + 1
    return count if count > 2 else 2


@njit(cache=True)
def trace(radius_cells, gap_cells, x0, z0, res, ax, az, dx, dz, fractions):
    """:data:`BLOCKED` when a point ``(ax + dx·t, az + dz·t)``, ``t`` in ``fractions``
    (increasing, the first 0 and the last 1 for :data:`SEGMENT_CLEAR`), lies off the mask;
    else :data:`SEGMENT_CLEAR` when the free discs of the looked-up points cover the whole
    segment, else :data:`SAMPLES_FREE`.

    radius_cells, gap_cells : (H, W) free radius and gap of each cell in cells, 0 off the
    mask (:class:`a2data.navmap.ClearanceField`). The points within a looked-up point's
    free radius are in the mask and skipped: the answer is the per-point test's."""
    rows, cols = radius_cells.shape
    length = math.sqrt(dx * dx + dz * dz)
    per_cell = res / length if length > 0 else math.inf  # fraction of the segment per cell
    margin = FREE_RADIUS_EPSILON / res
    n, i = len(fractions), 0
    covered, reach = True, 0.0  # reach: fraction up to which the discs so far cover the segment
    while i < n:
        t = fractions[i]
        u, v = (ax + dx * t - x0) / res, (az + dz * t - z0) / res
        col, row = np.floor(u), np.floor(v)
        if not (0.0 <= row < rows and 0.0 <= col < cols):
            return BLOCKED
        free = radius_cells[int(row), int(col)]
        if free <= 0:  # outside the mask (every cell in it has radius ≥ 1 − √½ cells)
            return BLOCKED
        free -= hypot(u - col - 0.5, v - row - 0.5)
        gap = gap_cells[int(row), int(col)]
        free = ((gap if gap > free else free) - margin) * per_cell
        if free > 0:
            covered = covered and t - free <= reach
            reach = t + free
            i = bisect_left(fractions, reach, i + 1)
        else:
            covered, i = False, i + 1
    return SEGMENT_CLEAR if covered and reach >= 1.0 else SAMPLES_FREE


@njit(cache=True)
def _padded_free(padded, row, col):
    """The padded mask at cell ``(row, col)`` of the unpadded grid, off-grid cells clamped
    onto the blocked border."""
    h, w = padded.shape
    r = min(max(row + 1, 0.0), h - 1.0)
    c = min(max(col + 1, 0.0), w - 1.0)
    return padded[int(r), int(c)]


@njit(cache=True)
def samples_free(padded, x0, z0, res, ax, az, bx, bz, step):
    """Every sample of ``a → b`` at ``step`` (:func:`sample_count` points at
    :func:`sample_fractions`) lies in the mask; ``padded`` (H + 2, W + 2) is the mask with a
    blocked border."""
    dx, dz = bx - ax, bz - az
    count = sample_count(math.sqrt(dx * dx + dz * dz), step)
    reciprocal = 1.0 / (count - 1)
    for k in range(count):
        t = 1.0 if k == count - 1 else k * reciprocal
        if not _padded_free(padded, np.floor((az + dz * t - z0) / res), np.floor((ax + dx * t - x0) / res)):
            return False
    return True


@njit(cache=True)
def supercover_free(padded, x0, z0, res, ax, az, bx, bz):
    """No cell the continuous segment ``a → b`` passes through is outside the mask.

    Exact cell traversal: besides the end cells, every crossing of a grid line
    ``x = x0 + i·res`` visits the cells on both sides of it at the crossing's z (and the
    same for z lines), so a segment that only clips a cell corner is caught too."""
    ua = ((ax - x0) / res, (az - z0) / res)  # col, row in cell units
    ub = ((bx - x0) / res, (bz - z0) / res)
    if not _padded_free(padded, np.floor(ua[1]), np.floor(ua[0])):
        return False
    if not _padded_free(padded, np.floor(ub[1]), np.floor(ub[0])):
        return False
    for axis in range(2):  # 0: lines of constant column (x), 1: of constant row (z)
        other = 1 - axis
        lo = np.floor(min(ua[axis], ub[axis]))
        hi = np.floor(max(ua[axis], ub[axis]))
        for k in range(int(hi - lo)):
            line = lo + 1 + k
            t = (line - ua[axis]) / (ub[axis] - ua[axis])
            across = np.floor(ua[other] + t * (ub[other] - ua[other]))
            for side in (line - 1, line):
                row, col = (across, side) if axis == 0 else (side, across)
                if not _padded_free(padded, row, col):
                    return False
    return True


@njit(cache=True)
def segment_free(padded, radius_cells, gap_cells, x0, z0, res, ax, az, bx, bz, coarse_step, fine_step):
    """Line of sight ``a → b``: every sample at ``coarse_step`` and at ``fine_step`` in the mask
    and no cell the segment touches outside it. The coarse samples are traced through the
    clearance field first (:func:`trace`): it rejects most blocked segments and proves most
    open ones clear of every blocked cell, which then need neither exact test."""
    dx, dz = bx - ax, bz - az
    fractions = sample_fractions(sample_count(math.sqrt(dx * dx + dz * dz), coarse_step))
    outcome = trace(radius_cells, gap_cells, x0, z0, res, ax, az, dx, dz, fractions)
    if outcome == BLOCKED:
        return False
    if outcome == SEGMENT_CLEAR:
        return True
    return supercover_free(padded, x0, z0, res, ax, az, bx, bz) and samples_free(padded, x0, z0, res, ax, az, bx, bz, fine_step)


@njit(types.Array(B1, 1, "C")(MASK, FIELD, FIELD, F8, F8, F8, POINTS, POINTS, F8, F8), cache=True)
def segments_free(padded, radius_cells, gap_cells, x0, z0, res, a, b, coarse_step, fine_step):
    """(n,) :func:`segment_free` of segments ``a[i] → b[i]``, a and b (n, 2) x-z, or one of
    them (1, 2): the same point for every segment."""
    n = len(b) if len(a) == 1 else len(a)  # numpy's broadcasting of (1, 2) against (n, 2), n ≥ 0
    result = np.empty(n, np.bool_)
    for i in range(n):
        ia, ib = (0 if len(a) == 1 else i), (0 if len(b) == 1 else i)
        result[i] = segment_free(padded, radius_cells, gap_cells, x0, z0, res, a[ia, 0], a[ia, 1], b[ib, 0], b[ib, 1],
                                 coarse_step, fine_step)
    return result


@njit(types.Tuple((types.Array(F8, 1, "C"), types.Array(I8, 1, "C")))(
    MASK, FIELD, FIELD, F8, F8, F8, F8, F8, POINTS, types.Array(I8, 1, "A", readonly=True), MATRIX, F8, F8), cache=True)
def start_costs(padded, radius_cells, gap_cells, x0, z0, res, sx, sz, nodes, candidates, distances, coarse_step,
                fine_step):
    """(m,) least cost ``|s − c_i| + distances[i, j]`` of reaching each node ``j`` from the start
    ``(sx, sz)`` through a node ``i`` of ``candidates`` in sight of it (:func:`segment_free`,
    start → node), and that ``i`` (the first on a tie, as ``np.argmin``); inf and 0 where no
    candidate is in sight. nodes (m, 2) x-z, distances (m, m)."""
    m = len(nodes)
    cost = np.full(m, np.inf)
    via = np.zeros(m, np.int64)
    visible = np.empty(len(candidates), np.int64)
    near = np.empty(len(candidates))
    count = 0
    for c in candidates:
        if segment_free(padded, radius_cells, gap_cells, x0, z0, res, sx, sz, nodes[c, 0], nodes[c, 1], coarse_step,
                        fine_step):
            dx, dz = nodes[c, 0] - sx, nodes[c, 1] - sz
            visible[count], near[count] = c, math.sqrt(dx * dx + dz * dz)
            count += 1
    if count == 0:
        return cost, via
    for j in range(m):
        best, least = 0, near[0] + distances[visible[0], j]
        for i in range(1, count):
            value = near[i] + distances[visible[i], j]
            if value < least:
                best, least = i, value
        cost[j], via[j] = least, visible[best]
    return cost, via


@njit(types.Array(I8, 1, "C")(MASK, FIELD, FIELD, F8, F8, F8, POINTS, POINTS, INDICES, F8, F8), cache=True)
def first_free(padded, radius_cells, gap_cells, x0, z0, res, goals, nodes, order, coarse_step, fine_step):
    """(n,) for each goal ``i`` the first ``k`` of ``order[i]`` whose node ``nodes[order[i, k]]``
    is in sight of ``goals[i]`` (:func:`segment_free`, goal → node), −1 where none is."""
    n, m = order.shape
    result = np.full(n, -1, np.int64)
    for i in range(n):
        for k in range(m):
            j = order[i, k]
            if segment_free(padded, radius_cells, gap_cells, x0, z0, res, goals[i, 0], goals[i, 1], nodes[j, 0],
                            nodes[j, 1], coarse_step, fine_step):
                result[i] = k
                break
    return result


@njit(cache=True)
def forward_xz(radius_cells, gap_cells, x0, z0, res, x, z, yaw, step, fractions):
    """MOVE_FORWARD by ``step`` (m) from ``(x, z)`` facing ``yaw`` → (x, z, collided): the move
    along the heading ``(−sin yaw, −cos yaw)`` when its samples at ``fractions`` all lie in
    the mask, else no move at all."""
    mx, mz = step * -math.sin(yaw), step * -math.cos(yaw)
    if trace(radius_cells, gap_cells, x0, z0, res, x, z, mx, mz, fractions) != BLOCKED:
        return x + mx, z + mz, False
    return x, z, True
