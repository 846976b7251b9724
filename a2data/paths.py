"""Geodesic shortest paths on a :class:`~a2data.navmap.NavMap`.

A :class:`PathFinder` is built once per level and then answers many queries.

Method (a visibility graph, exact up to the grid):

* Nodes are the reflex corners (convex obstacle corners) of the navigable mask
  eroded by ``PathConfig.wall_margin``: ``cv2.findContours`` + ``cv2.approxPolyDP``
  vertices, kept where the free-space angle exceeds 180°. A Euclidean shortest path
  in a polygonal domain bends only at such corners; taking them from the eroded
  mask keeps paths a margin away from walls, so the discrete-motion expert does
  not clip corners.
* Node–node edges join pairs with line of sight inside the eroded mask; all-pairs
  node distances and predecessors come from one Dijkstra at build time.
* A query ``s → g`` is the straight segment when it is free, else
  ``min_{i ∈ vis(s), j ∈ vis(g)} |s − c_i| + D[i, j] + |c_j − g|``. The goal side is
  searched lazily: candidates ``j`` are tested for visibility in increasing order
  of the lower bound ``d_s[j] + |c_j − g|`` (``d_s`` = start-to-node distances),
  so the first visible one is the optimum and most goals need a handful of tests.
* When the graph finds no route although both ends lie on one island (passages
  narrower than the margin, an end that sees no node) the query falls back to a
  Dijkstra over 8-connected cells followed by string pulling; ``fallback_count``
  records how often.

Line of sight is :meth:`NavMap.segment_free` with its default quarter-cell sampling
(the same sample points per segment, see :func:`_exact_free`), so every returned
segment passes ``navmap.segment_free(a, b)``, and in addition an exact cell traversal:
a segment that clips the corner of a blocked cell between two samples is not in sight
either, so paths never cross a non-navigable cell. A coarser one-cell pass rejects
most blocked segments first; it only ever rejects.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from dataclasses import dataclass
from functools import cached_property, lru_cache

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .errors import InputError
from .navmap import BLOCKED, FREE_RADIUS_EPSILON, SAMPLES_FREE, SEGMENT_CLEAR, ClearanceField, NavMap


_KERNELS = {"rect": cv2.MORPH_RECT, "ellipse": cv2.MORPH_ELLIPSE}

#: Grid steps ``((row, col), cells passed through)``, one of each ± pair: every cell passed
#: through must be navigable too, so a step never cuts a blocked corner.
EIGHT_NEIGHBOURS = (((0, 1), ()), ((1, 0), ()), ((1, 1), ((0, 1), (1, 0))), ((1, -1), ((0, -1), (1, 0))))
SIXTEEN_NEIGHBOURS = EIGHT_NEIGHBOURS + (
    ((1, 2), ((0, 1), (1, 1))), ((2, 1), ((1, 0), (1, 1))),
    ((1, -2), ((0, -1), (1, -1))), ((2, -1), ((1, 0), (1, -1))),
)


def cell_graph(navigable: np.ndarray, resolution: float, steps=EIGHT_NEIGHBOURS):
    """The navigable cells of a (H, W) mask as an undirected graph of ``steps``, edges
    weighted by their length (m). Returns (CSR matrix (n, n), (H, W) int64 cell → node
    index, −1 off the mask; (n, 2) node → (row, col), row-major)."""
    nav = np.asarray(navigable, bool)
    h, w = nav.shape
    reach = max(max(abs(dr), abs(dc)) for (dr, dc), _ in steps)
    padded = np.zeros((h + 2 * reach, w + 2 * reach), bool)
    padded[reach:reach + h, reach:reach + w] = nav

    def shifted(dr: int, dc: int) -> np.ndarray:
        return padded[reach + dr:reach + dr + h, reach + dc:reach + dc + w]

    cells = np.argwhere(nav)
    index = np.full(nav.shape, -1, np.int64)
    index[nav] = np.arange(len(cells))
    src, dst, weight = [], [], []
    for (dr, dc), through in steps:
        ok = nav & shifted(dr, dc)
        for tr, tc in through:
            ok &= shifted(tr, tc)
        r, c = np.nonzero(ok)
        src.append(index[r, c])
        dst.append(index[r + dr, c + dc])
        weight.append(np.full(len(r), math.hypot(dr, dc) * resolution))
    n = len(cells)
    graph = coo_matrix((np.concatenate(weight), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)).tocsr()
    return graph, index, cells


@dataclass(frozen=True)
class PathConfig:
    """How a :class:`PathFinder` builds its graph and answers queries."""

    wall_margin: float = 0.05
    """Erosion (m) of the navigable mask whose corners are graph nodes and inside which
    node–node edges run: paths keep this distance from walls where the passage allows."""
    edge_slack_cells: int = 1
    """Node–node edges are tested against the mask eroded by ``wall_margin`` less this many
    cells: a simplified polygon edge between two corners may cut up to the
    simplification tolerance into the eroded-away band, e.g. across a rounded corner."""
    kernel_shape: str = "ellipse"
    """Erosion kernel, ``"rect"`` (Chebyshev margin, keeps axis-aligned corners square)
    or ``"ellipse"`` (Euclidean margin)."""
    simplify_tolerance_cells: float = 1.0
    """``cv2.approxPolyDP`` tolerance (cells) when turning contours into polygons."""
    reflex_only: bool = True
    """Keep only polygon corners where the free-space angle exceeds 180° (the only
    places shortest paths bend); False keeps every simplified contour vertex."""
    corner_probe_cells: float = 2.0
    """Distance (cells) from a corner along its angle bisector at which the mask is
    probed to tell reflex from convex corners."""
    prefilter_step_cells: float = 1.0
    """Sampling step (cells) of the cheap pre-check that rejects blocked segments
    before the exact quarter-cell test."""
    max_points_per_batch: int = 1_000_000
    """Largest number of sample points one vectorised line-of-sight batch holds."""
    candidates_per_round: int = 8
    """Goal-side candidates tested per round of the lazy search."""
    max_lazy_rounds: int = 4
    """Rounds of the lazy search before all remaining candidates are tested at once."""

    def __post_init__(self) -> None:
        for name in ("simplify_tolerance_cells", "corner_probe_cells", "prefilter_step_cells"):
            if getattr(self, name) <= 0:
                raise InputError(f"PathConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.wall_margin < 0:
            raise InputError(f"PathConfig.wall_margin must be >= 0, got {self.wall_margin}")
        if self.kernel_shape not in _KERNELS:
            raise InputError(f"PathConfig.kernel_shape must be one of {sorted(_KERNELS)}, got {self.kernel_shape!r}")
        if self.edge_slack_cells < 0:
            raise InputError(f"PathConfig.edge_slack_cells must be >= 0, got {self.edge_slack_cells}")
        if self.max_points_per_batch < 1 or self.candidates_per_round < 1 or self.max_lazy_rounds < 0:
            raise InputError("PathConfig batch sizes must be positive")


@dataclass(frozen=True)
class Polyline:
    """A path on the navigable map, with arc-length queries.

    points : (k, 2) float64 x-z from start to goal inclusive (k ≥ 2).
    length : float, sum of segment lengths (m).

    Arc length ``s`` runs from 0 at the start to :attr:`arc_lengths` ``[-1]`` (the
    cumulative sum, equal to ``length`` up to rounding) at the goal. The queries work
    on plain floats: the expert asks them every step.
    """

    points: np.ndarray
    length: float

    def __post_init__(self) -> None:
        self.points.setflags(write=False)

    @cached_property
    def segment_lengths(self) -> tuple[float, ...]:
        """(k − 1) length (m) of each segment."""
        return tuple(np.linalg.norm(np.diff(self.points, axis=0), axis=1).tolist())

    @cached_property
    def arc_lengths(self) -> tuple[float, ...]:
        """(k) arc length (m) at each point: 0, then the running sum of the segment lengths."""
        return (0.0, *np.cumsum(self.segment_lengths).tolist())

    @cached_property
    def _coordinates(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        return tuple(self.points[:, 0].tolist()), tuple(self.points[:, 1].tolist())

    def at(self, s: float) -> tuple[float, float, int]:
        """Point ``(x, z)`` at arc length ``s`` (clamped to the path) and the index of its segment."""
        xs, zs = self._coordinates
        return _point_at(self.arc_lengths, self.segment_lengths, xs, zs, s)

    def project(self, x: float, z: float, s_from: float, window: float) -> tuple[float, float]:
        """Arc length in ``[s_from, s_from + window]`` of the path point closest to ``(x, z)``,
        and its distance (m); the first segment wins a tie."""
        arc, lengths = self.arc_lengths, self.segment_lengths
        xs, zs = self._coordinates
        end = arc[-1]
        s_to = s_from + window
        s_to = end if s_to > end else s_to
        best_s, best_d = s_from, math.inf
        # segments ending before s_from are skipped, and the loop stops past s_to
        first = bisect_left(arc, s_from) - 1
        for i in range(first if first > 0 else 0, len(lengths)):
            a0 = arc[i]
            if a0 > s_to:
                break
            if arc[i + 1] < s_from:
                continue
            length = lengths[i]
            dx, dz = xs[i + 1] - xs[i], zs[i + 1] - zs[i]
            t = ((x - xs[i]) * dx + (z - zs[i]) * dz) / (length * length) if length > 0 else 0.0
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            s = a0 + t * length
            s = s_from if s < s_from else s_to if s > s_to else s
            px, pz, _ = _point_at(arc, lengths, xs, zs, s)
            d = math.hypot(x - px, z - pz)
            if d < best_d:
                best_s, best_d = s, d
        return best_s, best_d


def _point_at(arc: tuple[float, ...], lengths: tuple[float, ...], xs: tuple[float, ...], zs: tuple[float, ...],
              s: float) -> tuple[float, float, int]:
    """:meth:`Polyline.at` on the path's tables (arc lengths, segment lengths, x and z of its
    points), a plain function for the expert's per-step loops."""
    # conditional expressions clamp like min/max, without their call cost
    last = len(lengths) - 1
    s = 0.0 if s < 0.0 else arc[-1] if s > arc[-1] else s
    i = bisect_right(arc, s) - 1
    i = 0 if i < 0 else last if i > last else i
    t = (s - arc[i]) / lengths[i] if lengths[i] > 0 else 0.0
    t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
    return xs[i] + t * (xs[i + 1] - xs[i]), zs[i] + t * (zs[i + 1] - zs[i]), i


def polyline_length(points: np.ndarray) -> float:
    """(k, 2) → total length of the polyline."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


# ---------------------------------------------------------------------------------------
# Line of sight on a grid, vectorised over many segments of different lengths.


@dataclass(frozen=True)
class _Grid:
    """A boolean mask in the navmap's frame, padded by one blocked cell for cheap lookups,
    with its clearance field: free radii (m) per cell for tracing segments."""

    x0: float
    z0: float
    resolution: float
    padded: np.ndarray  # (H + 2, W + 2) bool, border False
    field: ClearanceField
    radius: np.ndarray  # (H + 2, W + 2) float64 field radius (m), 0 off the mask and on the border
    gap: np.ndarray  # (H + 2, W + 2) float64 field gap (m), likewise

    @classmethod
    def of(cls, navmap: NavMap, mask: np.ndarray, field: ClearanceField | None = None) -> _Grid:
        """``field``: the mask's clearance field when one exists (the map's own)."""
        field = field if field is not None else ClearanceField(mask, navmap.x0, navmap.z0, navmap.resolution)
        padded = np.zeros((mask.shape[0] + 2, mask.shape[1] + 2), bool)
        padded[1:-1, 1:-1] = mask
        radius, gap = np.zeros(padded.shape), np.zeros(padded.shape)
        radius[1:-1, 1:-1], gap[1:-1, 1:-1] = field.radius, field.gap
        return cls(navmap.x0, navmap.z0, navmap.resolution, padded, field, radius, gap)

    def cells(self, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Padded (row, col) indices of points, off-grid clamped onto the blocked border, and
        the unclamped (row, col) cells (float), with NavMap.xz_to_cells' arithmetic."""
        h, w = self.padded.shape
        col = np.floor((x - self.x0) / self.resolution)
        row = np.floor((z - self.z0) / self.resolution)
        # np.minimum/np.maximum: np.clip's Python wrapper costs more than the work here
        padded_col = np.minimum(np.maximum(col + 1, 0), w - 1).astype(np.intp)
        padded_row = np.minimum(np.maximum(row + 1, 0), h - 1).astype(np.intp)
        return padded_row, padded_col, row, col

    def lookup(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Mask value at points (off-grid → False)."""
        row, col, _, _ = self.cells(x, z)
        return self.padded[row, col]


def _sample_counts(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """(n,) int64 ``m_i = max(ceil(|b−a|/step) + 1, 2)`` points per segment."""
    return np.maximum(np.ceil(np.linalg.norm(b - a, axis=-1) / step).astype(np.int64) + 1, 2)


def _ragged_samples(
    a: np.ndarray, b: np.ndarray, step: float, first: np.ndarray | None = None, stride: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample points of each segment the way ``NavMap.segment_free`` samples a single one.

    a, b : (n, 2). Segment i gets ``m_i = max(ceil(|b−a|/step) + 1, 2)`` points at
    ``t = k / (m_i − 1)`` (the last exactly 1), i.e. ``np.linspace(0, 1, m_i)``; only
    ``k = first[i], first[i] + stride, …`` when ``first`` (n,) int is given.
    Returns x (M,), z (M,), segment index (M,).
    """
    delta = b - a
    total = _sample_counts(a, b, step)
    first = np.zeros(len(a), np.int64) if first is None else first
    counts = (total - first + stride - 1) // stride
    seg = np.repeat(np.arange(len(a)), counts)
    starts = np.cumsum(counts) - counts
    k = (np.arange(len(seg)) - starts[seg]) * stride + first[seg]
    div = (total - 1)[seg].astype(np.float64)
    t = k * (1.0 / div)
    t[k == total[seg] - 1] = 1.0
    x = a[seg, 0] + delta[seg, 0] * t
    z = a[seg, 1] + delta[seg, 1] * t
    return x, z, seg


def _free(
    grid: _Grid, a: np.ndarray, b: np.ndarray, step: float, max_points: int,
    first: np.ndarray | None = None, stride: int = 1,
) -> np.ndarray:
    """(n, 2), (n, 2) → (n,) bool: every sample point of segment i (those of
    :func:`_ragged_samples` with ``first`` and ``stride``) lies in the mask."""
    n = len(a)
    result = np.zeros(n, bool)
    if n == 0:
        return result
    first = np.zeros(n, np.int64) if first is None else first
    cumulative = np.cumsum((_sample_counts(a, b, step) - first + stride - 1) // stride)
    begin = 0
    while begin < n:
        before = cumulative[begin - 1] if begin else 0
        end = max(int(np.searchsorted(cumulative, before + max_points, side="right")), begin + 1)
        x, z, seg = _ragged_samples(a[begin:end], b[begin:end], step, first[begin:end], stride)
        blocked = np.bincount(seg[~grid.lookup(x, z)], minlength=end - begin)
        result[begin:end] = blocked == 0
        begin = end
    return result


@lru_cache(maxsize=4096)
def _fractions(count: int) -> tuple[float, ...]:
    """The sample fractions of :func:`_ragged_samples` for a segment of ``count`` points."""
    t = np.arange(count) * (1.0 / float(count - 1))
    t[-1] = 1.0
    return tuple(t.tolist())


_SCALAR_SEGMENTS = 16
"""Batches of up to this many segments are traced one by one in plain floats (numpy's
per-call cost dominates there); larger batches first take the coarse pass at once."""

_SCALAR_SURVIVORS = 64
"""After the coarse pass, up to this many segments left are traced one by one; more are
traced vectorised."""

_COARSE_STRIDE = 4
"""Larger batches first look up every this many samples of every segment at once: a wall
crossing spans more samples than that, so most blocked segments end there."""

_TRACE_ROUNDS = 8
"""Rounds of the vectorised trace; the samples a segment has left after them are looked
up all at once."""


def _trace(grid: _Grid, a: np.ndarray, b: np.ndarray, step: float, max_points: int) -> np.ndarray:
    """(n,) int8 :meth:`ClearanceField.trace` outcome of each segment's samples at ``step``
    (:func:`_ragged_samples`): BLOCKED exactly when :func:`_free` is False, SEGMENT_CLEAR
    only when the whole continuous segment is clear of cells off the mask."""
    n = len(a)
    if n <= _SCALAR_SEGMENTS:
        return _trace_scalar(grid, a, b, step)
    outcome = np.full(n, BLOCKED, np.int8)
    left = np.nonzero(_free(grid, a, b, step, max_points, stride=_COARSE_STRIDE))[0]
    if len(left) > _SCALAR_SURVIVORS:
        outcome[left] = _trace_vectorised(grid, a[left], b[left], step, max_points)
    elif len(left):
        outcome[left] = _trace_scalar(grid, a[left], b[left], step)
    return outcome


def _trace_scalar(grid: _Grid, a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """:func:`_trace` one segment at a time with :meth:`ClearanceField.trace`."""
    counts = _sample_counts(a, b, step).tolist()
    return np.array(
        [grid.field.trace(ax, az, bx - ax, bz - az, _fractions(m)) for (ax, az), (bx, bz), m in zip(a.tolist(), b.tolist(), counts)],
        np.int8,
    )


def _trace_vectorised(grid: _Grid, a: np.ndarray, b: np.ndarray, step: float, max_points: int) -> np.ndarray:
    """:func:`_trace` of every segment, in rounds over all segments at once."""
    n = len(a)
    delta = b - a
    length = np.linalg.norm(delta, axis=-1)
    last = _sample_counts(a, b, step) - 1
    with np.errstate(divide="ignore"):
        per_metre = 1.0 / length  # fraction of the segment per metre (inf for a point)
    outcome = np.full(n, SEGMENT_CLEAR, np.int8)
    k = np.zeros(n, np.int64)
    reach = np.zeros(n)  # fraction up to which the free discs so far cover the segment
    covered = np.ones(n, bool)
    active = np.arange(n)
    for _ in range(_TRACE_ROUNDS):
        if len(active) == 0:
            break
        kk, end = k[active], last[active]
        t = kk * (1.0 / end.astype(np.float64))
        t[kk == end] = 1.0
        x = a[active, 0] + delta[active, 0] * t
        z = a[active, 1] + delta[active, 1] * t
        padded_row, padded_col, row, col = grid.cells(x, z)
        radius = grid.radius[padded_row, padded_col]
        blocked = radius <= 0
        offset = np.hypot(x - (grid.x0 + (col + 0.5) * grid.resolution), z - (grid.z0 + (row + 0.5) * grid.resolution))
        free = np.maximum(radius - offset, grid.gap[padded_row, padded_col])  # see ClearanceField
        with np.errstate(invalid="ignore"):
            free = (free - FREE_RADIUS_EPSILON) * per_metre[active]
            positive = free > 0  # False for nan (a point: 0 · inf)
        cover = positive & (t - free <= reach[active])
        covered[active] &= cover
        reach[active] = np.where(positive, t + free, reach[active])
        # the next sample not within the free radius: first j with j / (m − 1) ≥ t + free
        skip = np.ceil(np.minimum(np.where(positive, free, 0.0), 2.0) * end).astype(np.int64)
        k[active] = kk + np.maximum(skip, 1)
        outcome[active[blocked]] = BLOCKED
        finished = ~blocked & (k[active] > end)
        done = active[finished]
        outcome[done] = np.where(covered[done] & (reach[done] >= 1.0), SEGMENT_CLEAR, SAMPLES_FREE)
        active = active[~blocked & ~finished]
    if len(active):
        free = _free(grid, a[active], b[active], step, max_points, k[active])
        outcome[active] = np.where(free, SAMPLES_FREE, BLOCKED)
    return outcome


def _crossings(ua: np.ndarray, ub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grid lines ``u = i`` (integers) strictly crossed by segments from ``ua`` to ``ub`` (cell units):
    returns the segment index and ``i`` of every crossing, ragged."""
    lo, hi = np.floor(np.minimum(ua, ub)), np.floor(np.maximum(ua, ub))
    counts = (hi - lo).astype(np.int64)
    seg = np.repeat(np.arange(len(ua)), counts)
    starts = np.cumsum(counts) - counts
    line = lo[seg] + 1 + (np.arange(len(seg)) - starts[seg])
    return seg, line


def _supercover_free(grid: _Grid, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) bool: no cell the continuous segment passes through is outside the mask.

    Exact cell traversal: besides the end cells, every crossing of a grid line
    ``x = x0 + i·res`` visits the cells on both sides of it at the crossing's z (and the
    same for z lines), so a segment that only clips a cell corner is caught too."""
    h, w = grid.padded.shape
    ua = (a - np.array([grid.x0, grid.z0])) / grid.resolution  # (n, 2) col, row in cell units
    ub = (b - np.array([grid.x0, grid.z0])) / grid.resolution
    blocked = np.zeros(len(a), np.int64)

    def count_blocked(seg: np.ndarray, row: np.ndarray, col: np.ndarray) -> None:
        r = np.minimum(np.maximum(row + 1, 0), h - 1).astype(np.intp)
        c = np.minimum(np.maximum(col + 1, 0), w - 1).astype(np.intp)
        blocked[:] += np.bincount(seg[~grid.padded[r, c]], minlength=len(a))

    ends = np.arange(len(a))
    count_blocked(ends, np.floor(ua[:, 1]), np.floor(ua[:, 0]))
    count_blocked(ends, np.floor(ub[:, 1]), np.floor(ub[:, 0]))
    for axis in (0, 1):  # 0: lines of constant column (x), 1: of constant row (z)
        seg, line = _crossings(ua[:, axis], ub[:, axis])
        if len(seg) == 0:
            continue
        other = 1 - axis
        t = (line - ua[seg, axis]) / (ub[seg, axis] - ua[seg, axis])
        across = np.floor(ua[seg, other] + t * (ub[seg, other] - ua[seg, other]))
        for side in (line - 1, line):
            row, col = (across, side) if axis == 0 else (side, across)
            count_blocked(seg, row, col)
    return blocked == 0


def _exact_free(grid: _Grid, a: np.ndarray, b: np.ndarray, config: PathConfig) -> np.ndarray:
    """Line of sight: the segment passes ``navmap.segment_free(a[i], b[i])`` (on ``grid``'s mask,
    the very same quarter-cell samples) and touches no blocked cell at all (exact traversal).
    A one-cell pre-check rejects most blocked segments first; it only rejects. It is traced
    through the clearance field, which also proves most open segments clear of every
    blocked cell, and those need neither of the two exact tests."""
    a = np.asarray(a, np.float64).reshape(-1, 2)
    b = np.asarray(b, np.float64).reshape(-1, 2)
    a, b = np.broadcast_arrays(a, b)
    outcome = _trace(grid, a, b, grid.resolution * config.prefilter_step_cells, config.max_points_per_batch)
    result = outcome != BLOCKED
    todo = np.nonzero(outcome == SAMPLES_FREE)[0]
    if len(todo):
        result[todo] = _supercover_free(grid, a[todo], b[todo])
        todo = todo[result[todo]]
        result[todo] = _free(grid, a[todo], b[todo], grid.resolution / 4, config.max_points_per_batch)
    return result


# ---------------------------------------------------------------------------------------
# Graph nodes: reflex corners of the eroded navigable mask.


def _corner_nodes(mask: np.ndarray, config: PathConfig) -> np.ndarray:
    """(H, W) bool → (m, 2) int (row, col) of polygon corners of the mask's contours."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    corners = []
    h, w = mask.shape
    for contour in contours:
        poly = cv2.approxPolyDP(contour, config.simplify_tolerance_cells, True).reshape(-1, 2).astype(np.float64)
        if len(poly) < 3 or not config.reflex_only:
            corners.append(poly)
            continue
        prev = np.roll(poly, 1, axis=0) - poly
        nxt = np.roll(poly, -1, axis=0) - poly
        prev /= np.maximum(np.linalg.norm(prev, axis=1, keepdims=True), 1e-12)
        nxt /= np.maximum(np.linalg.norm(nxt, axis=1, keepdims=True), 1e-12)
        bisector = prev + nxt
        norm = np.linalg.norm(bisector, axis=1, keepdims=True)
        straight = norm[:, 0] < 1e-6
        # The bisector of the smaller angle at a vertex points into free space at a
        # convex free corner and into the obstacle at a reflex one.
        probe = np.rint(poly + config.corner_probe_cells * bisector / np.maximum(norm, 1e-12)).astype(np.int64)
        px, py = np.clip(probe[:, 0], 0, w - 1), np.clip(probe[:, 1], 0, h - 1)
        inside = (probe[:, 0] >= 0) & (probe[:, 0] < w) & (probe[:, 1] >= 0) & (probe[:, 1] < h)
        reflex = ~(inside & mask[py, px]) & ~straight
        corners.append(poly[reflex])
    if not corners:
        return np.zeros((0, 2), np.int64)
    cols_rows = np.unique(np.concatenate(corners).astype(np.int64), axis=0)
    return cols_rows[:, ::-1].copy()


def _erode(navigable: np.ndarray, margin_cells: int, kernel_shape: str) -> np.ndarray:
    """(H, W) bool → the cells whose whole kernel neighbourhood of radius ``margin_cells`` is
    navigable; off-grid counts as blocked."""
    if margin_cells <= 0:
        return navigable.copy()
    kernel = cv2.getStructuringElement(_KERNELS[kernel_shape], (2 * margin_cells + 1, 2 * margin_cells + 1))
    eroded = cv2.erode(navigable.astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return eroded.astype(bool)


# ---------------------------------------------------------------------------------------


class PathFinder:
    """Shortest paths and geodesic distances on one navigable map (see the module docstring).

    Attributes: ``nodes`` (m, 2) float x-z graph nodes; ``node_distances`` (m, m);
    ``fallback_count`` queries answered by the grid fallback; ``query_count``.
    """

    def __init__(self, navmap: NavMap, config: PathConfig = PathConfig()):
        self.navmap = navmap
        self.config = config
        self.fallback_count = 0
        self.query_count = 0
        margin_cells = int(round(config.wall_margin / navmap.resolution))
        self._eroded = _erode(navmap.navigable, margin_cells, config.kernel_shape)
        edge_mask = _erode(navmap.navigable, margin_cells - config.edge_slack_cells, config.kernel_shape)
        self._nav_grid = _Grid.of(navmap, navmap.navigable, navmap.clearance_field)
        self._edge_grid = _Grid.of(navmap, edge_mask)
        cells = _corner_nodes(self._eroded, config)
        self.nodes = navmap.cells_to_xz(cells).reshape(-1, 2)
        self.node_islands = navmap.island_of(self.nodes).reshape(-1)
        self.node_distances, self._predecessors = self._all_pairs()
        self._cell_graph = None  # built on the first fallback

    # -- build ----------------------------------------------------------------------------

    def _all_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        m = len(self.nodes)
        if m == 0:
            return np.zeros((0, 0)), np.zeros((0, 0), np.int32)
        i, j = np.triu_indices(m, k=1)
        same = self.node_islands[i] == self.node_islands[j]
        i, j = i[same], j[same]
        visible = _exact_free(self._edge_grid, self.nodes[i], self.nodes[j], self.config)
        i, j = i[visible], j[visible]
        weight = np.linalg.norm(self.nodes[i] - self.nodes[j], axis=1)
        graph = coo_matrix((weight, (i, j)), shape=(m, m)).tocsr()
        distances, predecessors = dijkstra(graph, directed=False, return_predecessors=True)
        return distances, predecessors.astype(np.int32)

    # -- queries --------------------------------------------------------------------------

    def shortest_path(self, start_xz: np.ndarray, goal_xz: np.ndarray) -> Polyline | None:
        """Shortest path ``start → goal`` (both (2,) x-z), or None where the goal cannot be
        reached (not navigable, another island, or only through diagonal pinches)."""
        start = np.asarray(start_xz, np.float64).reshape(2)
        goal = np.asarray(goal_xz, np.float64).reshape(2)
        self.query_count += 1
        island = self.navmap.island_of(np.stack([start, goal]))
        if island[0] < 0 or island[0] != island[1]:
            return None
        if _exact_free(self._nav_grid, start[None], goal[None], self.config)[0]:
            return Polyline(np.stack([start, goal]), float(np.linalg.norm(goal - start)))
        start_cost, start_node = self._start_costs(start, int(island[0]))
        distance, node = self._goal_search(start_cost, goal[None], int(island[0]))
        if np.isfinite(distance[0]):
            chain = self._node_chain(int(start_node[node[0]]), int(node[0]))
            points = np.concatenate([start[None], self.nodes[chain], goal[None]])
            if _exact_free(self._nav_grid, points[:-1], points[1:], self.config).all():
                return Polyline(points, polyline_length(points))
        self.fallback_count += 1
        points = self._grid_path(start, goal)
        return None if points is None else Polyline(points, polyline_length(points))

    def geodesic_distance(self, start_xz: np.ndarray, goals_xz: np.ndarray) -> np.ndarray:
        """Geodesic distances from one start (2,) to many goals (n, 2) → (n,) float64, inf where
        unreachable. Equal to ``shortest_path(start, goal).length`` goal by goal."""
        start = np.asarray(start_xz, np.float64).reshape(2)
        goals = np.asarray(goals_xz, np.float64).reshape(-1, 2)
        self.query_count += len(goals)
        result = np.full(len(goals), np.inf)
        island = int(self.navmap.island_of(start[None])[0])
        if island < 0 or len(goals) == 0:
            return result
        todo = np.nonzero(self.navmap.island_of(goals) == island)[0]
        direct = _exact_free(self._nav_grid, start[None], goals[todo], self.config)
        result[todo[direct]] = np.linalg.norm(goals[todo[direct]] - start, axis=1)
        todo = todo[~direct]
        if len(todo) == 0:
            return result
        start_cost, _ = self._start_costs(start, island)
        distance, _ = self._goal_search(start_cost, goals[todo], island)
        result[todo] = distance
        for k in todo[~np.isfinite(distance)]:
            self.fallback_count += 1
            points = self._grid_path(start, goals[k])
            result[k] = np.inf if points is None else polyline_length(points)
        return result

    def _start_costs(self, start: np.ndarray, island: int) -> tuple[np.ndarray, np.ndarray]:
        """(m,) cost of reaching each node from ``start`` through a visible node, and that node."""
        m = len(self.nodes)
        candidates = np.nonzero(self.node_islands == island)[0]
        visible = candidates[_exact_free(self._nav_grid, start[None], self.nodes[candidates], self.config)]
        if len(visible) == 0:
            return np.full(m, np.inf), np.zeros(m, np.int64)
        via = np.linalg.norm(self.nodes[visible] - start, axis=1)[:, None] + self.node_distances[visible]
        best = np.argmin(via, axis=0)
        return via[best, np.arange(m)], visible[best]

    def _goal_search(self, start_cost: np.ndarray, goals: np.ndarray, island: int) -> tuple[np.ndarray, np.ndarray]:
        """For goals (n, 2): min over visible nodes j of start_cost[j] + |c_j − g| and its j,
        testing nodes in increasing order of that (lower-bound) cost."""
        n = len(goals)
        distance = np.full(n, np.inf)
        chosen = np.full(n, -1, np.int64)
        candidates = np.nonzero((self.node_islands == island) & np.isfinite(start_cost))[0]
        if len(candidates) == 0 or n == 0:
            return distance, chosen
        cost = start_cost[candidates][None, :] + np.linalg.norm(goals[:, None, :] - self.nodes[candidates][None], axis=2)
        order = np.argsort(cost, axis=1)
        pending = np.arange(n)
        begin, per_round = 0, self.config.candidates_per_round
        for round_index in range(self.config.max_lazy_rounds + 1):
            if len(pending) == 0 or begin >= len(candidates):
                break
            end = len(candidates) if round_index == self.config.max_lazy_rounds else min(begin + per_round, len(candidates))
            block = order[pending, begin:end]  # (p, b) indices into candidates
            goal_rep = np.repeat(pending, block.shape[1])
            visible = _exact_free(self._nav_grid, goals[goal_rep], self.nodes[candidates[block.ravel()]], self.config)
            visible = visible.reshape(block.shape)
            found = visible.any(axis=1)
            first = np.argmax(visible, axis=1)
            hit, pick = pending[found], block[found, first[found]]
            distance[hit] = cost[hit, pick]
            chosen[hit] = candidates[pick]
            pending = pending[~found]
            begin = end
        return distance, chosen

    def _node_chain(self, first: int, last: int) -> np.ndarray:
        """Node indices first → … → last from the predecessor matrix."""
        chain = [last]
        while chain[-1] != first:
            chain.append(int(self._predecessors[first, chain[-1]]))
        return np.array(chain[::-1], np.int64)

    # -- fallback: 8-connected cell Dijkstra + string pulling -----------------------------

    def _build_cell_graph(self):
        self._cell_graph = cell_graph(self.navmap.navigable, self.navmap.resolution)

    def _grid_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
        """(k, 2) string-pulled cell path start → goal, or None."""
        if self._cell_graph is None:
            self._build_cell_graph()
        graph, index, cells = self._cell_graph
        s_cell, g_cell = self.navmap.xz_to_cells(np.stack([start, goal]))
        s, g = int(index[s_cell[0], s_cell[1]]), int(index[g_cell[0], g_cell[1]])
        distance, predecessors = dijkstra(graph, directed=False, indices=s, return_predecessors=True)
        if not np.isfinite(distance[g]):
            return None
        chain = [g]
        while chain[-1] != s:
            chain.append(int(predecessors[chain[-1]]))
        points = np.concatenate([start[None], self.navmap.cells_to_xz(cells[chain[::-1]]), goal[None]])
        return self._string_pull(points)

    def _string_pull(self, points: np.ndarray) -> np.ndarray | None:
        """Greedy shortcutting: from each kept point jump to the farthest later point in sight."""
        kept = [0]
        last = len(points) - 1
        while kept[-1] != last:
            i = kept[-1]
            later = np.arange(i + 1, last + 1)
            visible = _exact_free(self._nav_grid, points[i][None], points[later], self.config)
            if not visible.any():
                return None
            kept.append(int(later[np.nonzero(visible)[0][-1]]))
        return points[kept]
