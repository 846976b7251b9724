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
either, so paths never cross a non-navigable cell. A coarser one-cell pass, traced
through the clearance field, rejects most blocked segments first and proves most open
ones clear. These tests run compiled, one segment at a time (:mod:`a2data.lineofsight`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .errors import InputError
from .navmap import ClearanceField, NavMap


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


MIN_CELLS = 0.05
"""Smallest step or tolerance (cells) a path config may ask for."""
MAX_CELLS = 100
"""Largest step, tolerance or slack (cells) a path config may ask for."""
MAX_WALL_MARGIN = 5.0
"""Largest wall margin (m)."""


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
    def __post_init__(self) -> None:
        # bounded as well as positive: a prefilter step of 1e-9 cells asks for 10^9 samples per segment
        for name in ("simplify_tolerance_cells", "corner_probe_cells", "prefilter_step_cells"):
            if not MIN_CELLS <= getattr(self, name) <= MAX_CELLS:
                raise InputError(f"PathConfig.{name} must be in {MIN_CELLS}..{MAX_CELLS} cells, got {getattr(self, name)}")
        if not 0 <= self.wall_margin <= MAX_WALL_MARGIN:
            raise InputError(f"PathConfig.wall_margin must be in 0..{MAX_WALL_MARGIN} m, got {self.wall_margin}")
        if self.kernel_shape not in _KERNELS:
            raise InputError(f"PathConfig.kernel_shape must be one of {sorted(_KERNELS)}, got {self.kernel_shape!r}")
        if not 0 <= self.edge_slack_cells <= MAX_CELLS:
            raise InputError(f"PathConfig.edge_slack_cells must be in 0..{MAX_CELLS}, got {self.edge_slack_cells}")


@dataclass(frozen=True)
class Polyline:
    """A path on the navigable map, with arc-length queries.

    points : (k, 2) float64 x-z from start to goal inclusive (k ≥ 2).
    length : float, sum of segment lengths (m).

    Arc length ``s`` runs from 0 at the start to :attr:`arc_lengths` ``[-1]`` (the
    cumulative sum, equal to ``length`` up to rounding) at the goal. The queries run
    compiled (:mod:`a2data.pursuit`, which the expert calls every step).
    """

    points: np.ndarray
    length: float

    def __post_init__(self) -> None:
        self.points.setflags(write=False)

    @cached_property
    def segment_lengths(self) -> np.ndarray:
        """(k − 1,) read-only length (m) of each segment."""
        lengths = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        lengths.setflags(write=False)
        return lengths

    @cached_property
    def arc_lengths(self) -> np.ndarray:
        """(k,) read-only arc length (m) at each point: 0, then the running sum of the segment lengths."""
        arc = np.concatenate([[0.0], np.cumsum(self.segment_lengths)])
        arc.setflags(write=False)
        return arc

    @cached_property
    def arc_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(arc lengths, segment lengths, contiguous points): the path as the compiled queries take it."""
        points = np.ascontiguousarray(self.points, np.float64)
        points.setflags(write=False)
        return self.arc_lengths, self.segment_lengths, points

    def at(self, s: float) -> tuple[float, float, int]:
        """Point ``(x, z)`` at arc length ``s`` (clamped to the path) and the index of its segment."""
        from .pursuit import point_at

        return point_at(*self.arc_tables, s)

    def project(self, x: float, z: float, s_from: float, window: float) -> tuple[float, float]:
        """Arc length in ``[s_from, s_from + window]`` of the path point closest to ``(x, z)``,
        and its distance (m); the first segment wins a tie."""
        from .pursuit import project

        return project(*self.arc_tables, x, z, s_from, window)


def polyline_length(points: np.ndarray) -> float:
    """(k, 2) → total length of the polyline."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def arc_length_at(points: np.ndarray, xz: np.ndarray) -> float:
    """Arc length (m) along the polyline (k, 2) of its point nearest ``xz`` (2,), projected onto
    the segments, not only the vertices.

    >>> arc_length_at(np.array([[0.0, 0.0], [4.0, 0.0]]), np.array([1.0, 0.5]))
    1.0
    >>> arc_length_at(np.array([[0.0, 0.0]]), np.array([1.0, 1.0]))
    0.0
    """
    points = np.asarray(points, np.float64)
    if len(points) < 2:
        return 0.0
    a, d = points[:-1], np.diff(points, axis=0)
    lengths = np.linalg.norm(d, axis=1)
    t = np.clip(np.einsum("ij,ij->i", np.asarray(xz, np.float64) - a, d) / np.maximum(lengths ** 2, 1e-18), 0.0, 1.0)
    nearest = int(np.argmin(np.linalg.norm(a + t[:, None] * d - xz, axis=1)))
    return float(lengths[:nearest].sum() + t[nearest] * lengths[nearest])


# ---------------------------------------------------------------------------------------
# Line of sight on a grid (compiled: a2data.lineofsight).


@dataclass(frozen=True)
class _Grid:
    """A boolean mask in the navmap's frame, padded by one blocked cell for cheap lookups,
    with its clearance field: free radii per cell for tracing segments."""

    x0: float
    z0: float
    resolution: float
    padded: np.ndarray  # (H + 2, W + 2) bool, border False, read-only
    field: ClearanceField

    @classmethod
    def of(cls, navmap: NavMap, mask: np.ndarray, field: ClearanceField | None = None) -> _Grid:
        """``field``: the mask's clearance field when one exists (the map's own)."""
        field = field if field is not None else ClearanceField(mask, navmap.x0, navmap.z0, navmap.resolution)
        padded = np.zeros((mask.shape[0] + 2, mask.shape[1] + 2), bool)
        padded[1:-1, 1:-1] = mask
        padded.setflags(write=False)
        return cls(navmap.x0, navmap.z0, navmap.resolution, padded, field)

    def arguments(self, config: PathConfig) -> tuple:
        """The grid arguments of the compiled tests (:func:`a2data.lineofsight.segment_free`), up
        to the segments: padded mask, free radii and gaps (cells), origin, resolution; then
        the two sampling steps (m), the one-cell pre-check's and the quarter-cell one."""
        field = self.field
        return ((self.padded, field.radius_cells, field.gap_cells, self.x0, self.z0, self.resolution),
                (self.resolution * config.prefilter_step_cells, self.resolution / 4))


def _exact_free(grid: _Grid, a: np.ndarray, b: np.ndarray, config: PathConfig) -> np.ndarray:
    """(n,) bool line of sight ``a[i] → b[i]`` (a and b (n, 2), or one of them (2,) or (1, 2)
    for all): the segment passes ``navmap.segment_free(a[i], b[i])`` (on ``grid``'s mask, the
    very same quarter-cell samples) and touches no blocked cell at all (exact traversal);
    see :func:`a2data.lineofsight.segment_free`."""
    from .lineofsight import segments_free

    a = np.asarray(a, np.float64).reshape(-1, 2)
    b = np.asarray(b, np.float64).reshape(-1, 2)
    if len(a) != len(b) and 1 not in (len(a), len(b)):
        raise ValueError(f"line of sight: {len(a)} segment starts for {len(b)} ends")
    mask_args, steps = grid.arguments(config)
    return segments_free(*mask_args, a, b, *steps)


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
        from .lineofsight import start_costs

        candidates = np.nonzero(self.node_islands == island)[0]
        mask_args, steps = self._nav_grid.arguments(self.config)
        return start_costs(*mask_args, float(start[0]), float(start[1]), self.nodes, candidates, self.node_distances,
                           *steps)

    def _goal_search(self, start_cost: np.ndarray, goals: np.ndarray, island: int) -> tuple[np.ndarray, np.ndarray]:
        """For goals (n, 2): min over visible nodes j of start_cost[j] + |c_j − g| and its j:
        the first node in sight in increasing order of that (lower-bound) cost, so most
        goals need a handful of tests."""
        from .lineofsight import first_free

        n = len(goals)
        distance = np.full(n, np.inf)
        chosen = np.full(n, -1, np.int64)
        candidates = np.nonzero((self.node_islands == island) & np.isfinite(start_cost))[0]
        if len(candidates) == 0 or n == 0:
            return distance, chosen
        cost = start_cost[candidates][None, :] + np.linalg.norm(goals[:, None, :] - self.nodes[candidates][None], axis=2)
        order = np.argsort(cost, axis=1, kind="stable")  # ties in input order, whatever sort the CPU runs
        mask_args, steps = self._nav_grid.arguments(self.config)
        first = first_free(*mask_args, goals, self.nodes, candidates[order], *steps)
        hit = np.nonzero(first >= 0)[0]
        pick = order[hit, first[hit]]
        distance[hit] = cost[hit, pick]
        chosen[hit] = candidates[pick]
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
