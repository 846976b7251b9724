"""Top-down navigable maps, one per floor level.

Grid convention (DESIGN): cell ``(row, col)`` ↔ world ``x = x0 + (col + ½)·res``,
``z = z0 + (row + ½)·res``. A cell is navigable when

1. a floor surface lies within ``max_climb`` of the level's floor height under it,
2. the agent's full height is free above that surface (Embree rays up),
3. no mesh cross-section at the sampled heights crosses it (catches the
   zero-thickness walls of scanned meshes that vertical rays graze past), and
4. every blocked cell centre is farther than ``radius + res/2`` from it — so the
   true obstacle surface, which lies within half a cell of a blocked centre, is
   at least ``radius`` away.

Floors are the heights with the most up-facing surface area.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field
from functools import cached_property
from typing import Sequence

import cv2
import numpy as np

from .agent import AgentConfig
from .errors import InputError, SceneError
from .raycast import RayCaster
from .scenes.meshio import face_normals
from .scenes.model import Level, Scene
from .segmenttrace import BLOCKED, FREE_RADIUS_EPSILON, SAMPLES_FREE, SEGMENT_CLEAR  # ClearanceField.trace answers these


MIN_RESOLUTION = 0.001
"""Finest grid cell (m) a config may ask for (the default is 0.05)."""
MAX_RESOLUTION = 1.0
"""Coarsest grid cell (m): coarser and the agent (0.1 m radius) no longer fits the map's meaning."""
MAX_GRID_CELLS = 1_000_000_000
"""Upper bound of ``max_cells`` itself."""


@dataclass(frozen=True)
class NavMapConfig:
    """How navigable maps are computed."""

    resolution: float = 0.05
    """Cell size (m)."""
    slice_heights: tuple[float, ...] = (0.25, 0.6, 1.0, 1.4)
    """Heights above the floor (m) of the mesh cross-sections rasterised as obstacles."""
    min_floor_area: float = 2.0
    """Least up-facing area (m²) for a height to count as a floor level."""
    floor_bin: float = 0.05
    """Histogram bin (m) for finding floor heights from up-facing area."""
    min_floor_fraction: float = 0.2
    """A level's up-facing area must be at least this fraction of the largest level's
    (wall tops and table tops are not floors)."""
    min_level_separation: float = 1.0
    """Floors closer than this (m) are merged into one level (keep the lower one)."""
    up_normal_min: float = 0.9
    """A face is up-facing when its normal's y component exceeds this."""
    min_island_area: float = 0.2
    """Islands smaller than this (m²) are dropped from the navigable map: specks between
    furniture where no episode fits."""
    margin: float = 0.25
    """Extra border (m) around the scene bounds in the grid."""
    obstacle_margin_cells: float = 0.75
    """Extra clearance, in cells, beyond the agent radius from blocked cell centres: a
    rasterised surface lies within √½ cell of a blocked centre, so 0.75 keeps every
    navigable centre at least the radius away from the true surface."""

    max_cells: int = 50_000_000
    """Largest grid (cells per level) built: a scene at the wrong scale (a mesh in millimetres
    is 1000× too large) is refused before memory is allocated for it."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution) and MIN_RESOLUTION <= self.resolution <= MAX_RESOLUTION):
            raise InputError(f"navigable map resolution must be a number in {MIN_RESOLUTION}..{MAX_RESOLUTION} m, "
                             f"got {self.resolution}")
        if not 1 <= self.max_cells <= MAX_GRID_CELLS:
            raise InputError(f"navigable map max_cells must be in 1..{MAX_GRID_CELLS:,}, got {self.max_cells}")


@dataclass(frozen=True)
class NavMap:
    """The navigable cells of one floor level.

    navigable : (H, W) bool.
    islands : (H, W) int32 — connected-component label per navigable cell, -1 elsewhere;
        labels sorted by area, 0 is the largest.
    island_areas : (k,) float — area (m²) of each island.
    surface_y : (H, W) float32 — height of the walking surface per cell (nan where none).
    """

    level: int
    floor_y: float
    x0: float
    z0: float
    resolution: float
    navigable: np.ndarray
    islands: np.ndarray
    island_areas: np.ndarray
    surface_y: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        for name in ("navigable", "islands", "surface_y"):
            array = getattr(self, name)
            if array.shape != self.navigable.shape:
                raise ValueError(f"NavMap.{name}: shape {array.shape} differs from navigable {self.navigable.shape}")
            array.setflags(write=False)
        self.island_areas.setflags(write=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.navigable.shape  # type: ignore[return-value]

    @property
    def navigable_area(self) -> float:
        return float(self.navigable.sum()) * self.resolution**2

    def xz_to_cells(self, xz: np.ndarray) -> np.ndarray:
        """(n, 2) x-z metres → (n, 2) int (row, col) of the containing cell (may be off-grid)."""
        xz = np.asarray(xz, dtype=np.float64)
        cells = np.empty(xz.shape, np.int64)  # the assignments cast as astype(np.int64) does
        cells[..., 0] = np.floor((xz[..., 1] - self.z0) / self.resolution)
        cells[..., 1] = np.floor((xz[..., 0] - self.x0) / self.resolution)
        return cells

    def cells_to_xz(self, cells: np.ndarray) -> np.ndarray:
        """(n, 2) int (row, col) → (n, 2) x-z metres of the cell centres."""
        cells = np.asarray(cells, dtype=np.float64)
        x = self.x0 + (cells[..., 1] + 0.5) * self.resolution
        z = self.z0 + (cells[..., 0] + 0.5) * self.resolution
        return np.stack([x, z], axis=-1)

    def lookup(self, grid: np.ndarray, xz: np.ndarray, fill) -> np.ndarray:
        """Values of an (H, W) array on this map's grid at x-z points (n, 2); ``fill`` off the grid."""
        cells = self.xz_to_cells(xz)
        h, w = self.shape
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
        result = np.full(cells.shape[:-1], fill, dtype=grid.dtype)
        result[inside] = grid[cells[..., 0][inside], cells[..., 1][inside]]
        return result

    def is_navigable(self, xz: np.ndarray) -> np.ndarray:
        """(n, 2) x-z → (n,) bool; points off the grid are not navigable."""
        return self.lookup(self.navigable, xz, False)

    def island_of(self, xz: np.ndarray) -> np.ndarray:
        """(n, 2) x-z → (n,) island label, -1 where not navigable."""
        return self.lookup(self.islands, xz, -1).astype(np.int64)

    def height_at(self, xz: np.ndarray) -> np.ndarray:
        """(n, 2) x-z → (n,) walking-surface y (the level's floor height where unknown)."""
        cells = self.xz_to_cells(xz)
        h, w = self.shape
        rows = np.minimum(np.maximum(cells[..., 0], 0), h - 1)  # clipped (np.clip's wrapper costs more)
        cols = np.minimum(np.maximum(cells[..., 1], 0), w - 1)
        y = self.surface_y[rows, cols].astype(np.float64)
        return np.where(np.isfinite(y), y, self.floor_y)

    def segment_free(self, a_xz: np.ndarray, b_xz: np.ndarray, step: float | None = None) -> np.ndarray:
        """Whether the straight segments ``a → b`` stay on navigable cells.

        a_xz, b_xz : (n, 2) or (2,) float. The segment is sampled every
        ``step`` (default a quarter cell), both ends included.
        Returns (n,) bool (or a bool for single segments).
        """
        a = np.atleast_2d(np.asarray(a_xz, dtype=np.float64))
        b = np.atleast_2d(np.asarray(b_xz, dtype=np.float64))
        step = self.resolution / 4 if step is None else step
        length = np.linalg.norm(b - a, axis=-1)
        samples = int(np.ceil(length.max() / step)) + 1 if len(length) else 1
        t = np.linspace(0.0, 1.0, max(samples, 2))
        points = a[:, None, :] + (b - a)[:, None, :] * t[None, :, None]
        free = self.is_navigable(points.reshape(-1, 2)).reshape(len(a), -1).all(axis=1)
        return free if np.ndim(a_xz) > 1 else bool(free[0])

    @cached_property
    def clearance(self) -> np.ndarray:
        """(H, W) float64 :func:`clearance` of the navigable cells, computed on first use and kept."""
        return clearance(self.navigable, self.resolution)

    @cached_property
    def clearance_field(self) -> ClearanceField:
        """Scalar navigability queries through :attr:`clearance` (built on first use, kept)."""
        return ClearanceField(self.navigable, self.x0, self.z0, self.resolution, self.clearance)

    def to_npz_dict(self, prefix: str = "") -> dict[str, np.ndarray]:
        return {
            f"{prefix}navigable": self.navigable,
            f"{prefix}origin": np.array([self.x0, self.z0]),
            f"{prefix}resolution": np.array(self.resolution),
            f"{prefix}floor_y": np.array(self.floor_y),
            f"{prefix}islands": self.islands,
        }


def clearance(mask: np.ndarray, resolution: float) -> np.ndarray:
    """(H, W) bool → (H, W) float64: distance (m) from each cell centre to the nearest centre
    of a cell outside the mask (cells off the grid count as outside); 0 outside the mask.
    The exact Euclidean distance transform."""
    from scipy.ndimage import distance_transform_edt

    padded = np.zeros((mask.shape[0] + 2, mask.shape[1] + 2), bool)
    padded[1:-1, 1:-1] = mask
    result = distance_transform_edt(padded)[1:-1, 1:-1] * resolution
    result.setflags(write=False)
    return result


class ClearanceField:
    """Point tests on a mask of grid cells (a map's navigable cells) for runs of points along
    one segment: the per-step queries of the motion model and the expert, compiled
    (:func:`a2data.lineofsight.trace`); the points within the free radius of one looked-up
    point are accepted without a lookup of their own.

    A point ``p`` of a cell in the mask is at least ``max(gap, radius − |p − centre|)``
    from every point of every cell outside the mask (off the grid included), where

    * ``radius = clearance − res/√2``: every point of a cell outside the mask lies within
      ``res/√2`` of that cell's centre, which is at least ``clearance`` away;
    * ``gap`` is the distance between the cell's square and the nearest square outside the
      mask: the distance transform of the outside grown by one cell (3 × 3), since the
      squares of cells ``(di, dj)`` apart are ``hypot(max(|di| − 1, 0), max(|dj| − 1, 0))``
      cells apart.

    The sample points nearer ``p`` than that lie in the mask. Answers equal
    ``NavMap.is_navigable(points).all()`` exactly: points are formed and binned with the
    same float arithmetic.

    ``radius``, ``gap`` : (H, W) float64 (m), 0 outside the mask; ``radius_cells``,
    ``gap_cells`` the same in cells, as the compiled trace reads them.
    """

    def __init__(self, mask: np.ndarray, x0: float, z0: float, resolution: float, clearance_m: np.ndarray | None = None):
        self.x0, self.z0, self.resolution = x0, z0, resolution
        self.rows, self.cols = mask.shape
        clearance_m = clearance(mask, resolution) if clearance_m is None else clearance_m
        self.radius = np.where(mask, clearance_m - resolution / math.sqrt(2), 0.0)
        outside_grown = cv2.dilate((~mask).astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1)
        self.gap = np.where(mask, clearance(outside_grown == 0, resolution), 0.0)
        self.radius_cells = np.ascontiguousarray(self.radius / resolution, np.float64)
        self.gap_cells = np.ascontiguousarray(self.gap / resolution, np.float64)
        for array_m in (self.radius, self.gap, self.radius_cells, self.gap_cells):
            array_m.setflags(write=False)

    def samples_free(self, ax: float, az: float, dx: float, dz: float, fractions: Sequence[float]) -> bool:
        """Whether every point ``(ax + dx·t, az + dz·t)`` for ``t`` in ``fractions``
        (increasing) lies on a cell of the mask; points off the grid do not."""
        return self.trace(ax, az, dx, dz, fractions) != BLOCKED

    def trace(self, ax: float, az: float, dx: float, dz: float, fractions: Sequence[float]) -> int:
        """:data:`BLOCKED` when a point ``(ax + dx·t, az + dz·t)``, ``t`` in ``fractions``
        (increasing, the first 0 and the last 1 for :data:`SEGMENT_CLEAR`), lies off the
        mask; else :data:`SEGMENT_CLEAR` when the free discs of the looked-up points cover
        the whole segment (every point of it is at least ``FREE_RADIUS_EPSILON`` from
        every cell outside the mask), else :data:`SAMPLES_FREE`."""
        from .lineofsight import trace

        return trace(self.radius_cells, self.gap_cells, self.x0, self.z0, self.resolution, ax, az, dx, dz,
                     np.asarray(fractions, np.float64))


# --------------------------------------------------------------------------------------
# Building
# --------------------------------------------------------------------------------------

_RAY_EPSILON = 0.02
"""Offset (m) of clearance rays from the surface they start on, above float noise."""


_RAY_NUDGE = (1.37e-4, 0.91e-4)
"""x-z offset (m) of the clearance rays from the cell centres (see :func:`build_navmap`)."""


def closed_faces(vertices: np.ndarray, faces: np.ndarray, decimals: int = 5) -> np.ndarray:
    """(m,) bool: the face belongs to a closed surface — a connected component (through
    shared edges, vertices merged at ``decimals``) whose every edge has an even number
    of faces (two, or four where closed parts touch).

    Only a ray that first meets the back of a *closed* surface started inside a solid;
    the one-sided surfaces of scans (a floor quad, a ceiling) say nothing about that.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = len(faces)
    if m == 0:
        return np.zeros(0, dtype=bool)
    _, merged = np.unique(np.round(vertices.astype(np.float64), decimals), axis=0, return_inverse=True)
    f = merged.reshape(-1)[faces]
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, edge_id, edge_count = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    edge_id = edge_id.reshape(-1)
    face_of_edge = np.tile(np.arange(m), 3)
    # faces joined through shared edges: face–edge incidence, components of the bipartite graph
    k = len(edge_count)
    graph = coo_matrix((np.ones(3 * m), (face_of_edge, m + edge_id)), shape=(m + k, m + k))
    _, labels = connected_components(graph, directed=False)
    face_label = labels[:m]
    open_edge = edge_count[edge_id] % 2 == 1  # touching closed parts share edges 4 times
    open_component = np.zeros(labels.max() + 1, dtype=bool)
    open_component[face_label[face_of_edge[open_edge]]] = True
    return ~open_component[face_label]


INSIDE_OUT_BAND = 0.25
"""Height (m) above the mesh's lowest point searched for its floor when checking for inverted normals."""
INSIDE_OUT_RATIO = 0.1
"""The lowest band counts as inside-out when its up-facing area is below this fraction of its down-facing area."""


class InsideOutWarning(UserWarning):
    """A mesh's lowest surface faces down: its normals look inverted, so its roof would be taken for the floor."""


def _warn_if_inside_out(scene: Scene, normals: np.ndarray, areas: np.ndarray, up: np.ndarray,
                        config: NavMapConfig) -> None:
    """Warn when the lowest surfaces of the mesh face down and none face up: a closed room
    whose normals point outward (inside-out), whose ceiling would become its floor."""
    if not len(scene.faces):
        return
    import warnings

    face_y = scene.vertices[scene.faces][:, :, 1].mean(axis=1)
    band = face_y <= float(scene.vertices[:, 1].min()) + INSIDE_OUT_BAND
    down_area = float(areas[band & (normals[:, 1] < -config.up_normal_min)].sum())
    up_area = float(areas[band & up].sum())
    if down_area >= config.min_floor_area and up_area < INSIDE_OUT_RATIO * down_area:
        warnings.warn(f"scene {scene.uri or scene.scene_id}: its lowest surface ({down_area:.1f} m²) faces down and "
                      f"nothing there faces up: the mesh's normals look inverted (inside-out), so a ceiling would be "
                      f"taken for the floor; fix the winding of its faces", InsideOutWarning, stacklevel=3)


def find_floor_levels(scene: Scene, config: NavMapConfig = NavMapConfig()) -> tuple[Level, ...]:
    """Floor heights of a scene: its declared levels, else the heights with the most
    up-facing surface area (at least ``min_floor_area`` m², ``min_level_separation`` apart).

    Raises :class:`SceneError` when no surface qualifies.
    """
    if scene.levels:
        return scene.levels
    normals, areas = face_normals(scene.vertices, scene.faces)
    up = normals[:, 1] > config.up_normal_min
    _warn_if_inside_out(scene, normals, areas, up, config)
    if not up.any():
        raise SceneError(f"scene {scene.uri or scene.scene_id}: no floor: the mesh has no up-facing surface")
    heights = scene.vertices[scene.faces[up]][:, :, 1].mean(axis=1).astype(np.float64)
    weights = areas[up]
    lo = heights.min()
    bins = np.floor((heights - lo) / config.floor_bin).astype(np.int64)
    bin_area = np.bincount(bins, weights=weights)
    # Area of a bin and its neighbours: a floor split across a bin edge still counts.
    smoothed = bin_area + np.concatenate([[0], bin_area[:-1]]) + np.concatenate([bin_area[1:], [0]])
    chosen: list[float] = []
    least = max(config.min_floor_area, config.min_floor_fraction * smoothed.max())
    for b in np.argsort(-smoothed, kind="stable"):
        if smoothed[b] < least:
            break
        near = np.abs(bins - b) <= 1
        floor_y = float(np.average(heights[near], weights=weights[near]))
        if all(abs(floor_y - y) >= config.min_level_separation for y in chosen):
            chosen.append(floor_y)
    if not chosen:
        raise SceneError(
            f"scene {scene.uri or scene.scene_id}: no floor: no up-facing surface of at least "
            f"{config.min_floor_area} m² at one height"
        )
    return tuple(Level(i, y) for i, y in enumerate(sorted(chosen)))


def rasterise_sections(mesh, heights: list[float], shape, x0: float, z0: float, res: float) -> np.ndarray:
    """Cells crossed by the horizontal cross-sections (:func:`a2data.sections.plane_sections`)
    at ``heights`` of ``mesh`` (anything with ``vertices`` and ``faces``: a
    :class:`~a2data.scenes.Scene`) → (H, W) bool.

    The grid is (H, W) = ``shape`` with cell (row, col) centred at
    ``(x0 + (col + ½)·res, z0 + (row + ½)·res)``; the map builder uses it for zero-thickness
    walls, room inference for full-height structure beside a passage."""
    from .sections import plane_sections

    blocked = np.zeros(shape, dtype=np.uint8)
    shift = 4  # sub-pixel precision bits for cv2.polylines
    for y in heights:
        segments = plane_sections(mesh.vertices, mesh.faces, y)
        if len(segments) == 0:
            continue
        # pixel coordinates (col, row) of the segment ends, cell centres at integers
        px = (segments[:, :, 0] - x0) / res - 0.5
        pz = (segments[:, :, 2] - z0) / res - 0.5
        points = np.round(np.stack([px, pz], axis=-1) * (1 << shift)).astype(np.int32)
        cv2.polylines(blocked, list(points.reshape(-1, 2, 1, 2)), False, 1, thickness=1, lineType=cv2.LINE_8, shift=shift)
    return blocked.astype(bool)


@dataclass(frozen=True)
class MeshQueries:
    """What every level's map of one scene queries: its Embree scene, the mesh for
    cross-sections (the scene), and per-face unit normals and closedness. Built once per scene."""

    caster: RayCaster
    mesh: Scene
    normals: np.ndarray
    closed: np.ndarray

    @classmethod
    def of(cls, scene: Scene, raycaster=None) -> MeshQueries:
        """``raycaster``: an existing :class:`~a2data.raycast.RayCaster` of the same mesh
        (e.g. a renderer's) to share instead of building a second Embree scene."""
        caster = raycaster if raycaster is not None else RayCaster(scene.vertices, scene.faces)
        normals, _ = face_normals(scene.vertices, scene.faces)
        return cls(caster, scene, normals, closed_faces(scene.vertices, scene.faces))


def build_navmap(
    scene: Scene,
    level: Level,
    agent: AgentConfig = AgentConfig(),
    config: NavMapConfig = NavMapConfig(),
    queries: MeshQueries | None = None,
) -> NavMap:
    """The navigable map of one floor level (see the module docstring for the rules)."""
    check_grid_size(scene, config)
    queries = queries if queries is not None else MeshQueries.of(scene)
    caster, mesh, normals, closed = queries.caster, queries.mesh, queries.normals, queries.closed
    res = config.resolution
    lo, hi = scene.bounds
    x0 = float(np.floor((lo[0] - config.margin) / res) * res)
    z0 = float(np.floor((lo[2] - config.margin) / res) * res)
    width = int(np.ceil((hi[0] + config.margin - x0) / res))
    height = int(np.ceil((hi[2] + config.margin - z0) / res))
    rows, cols = np.mgrid[0:height, 0:width]
    # Rays run a hair off the cell centres: generated walls sit on round coordinates, and
    # a ray grazing exactly along a face plane may report the face's far edge.
    x = x0 + (cols.ravel() + 0.5) * res + _RAY_NUDGE[0]
    z = z0 + (rows.ravel() + 0.5) * res + _RAY_NUDGE[1]
    n = len(x)

    # 1. Walking surface: first hit straight down from just above the highest climbable step.
    top = level.floor_y + agent.max_climb + _RAY_EPSILON
    origins = np.stack([x, np.full(n, top), z], axis=1)
    down = np.tile([0.0, -1.0, 0.0], (n, 1))
    t_down, prim_down = caster.cast(origins, down)
    surface = top - t_down
    has_floor = np.isfinite(t_down) & (np.abs(surface - level.floor_y) <= agent.max_climb)
    # A first hit on a face seen from behind means the ray started inside a solid.
    hit = prim_down >= 0
    inside_solid = np.zeros(n, dtype=bool)
    inside_solid[hit] = (normals[prim_down[hit], 1] < 0) & closed[prim_down[hit]]
    floor_ok = has_floor & ~inside_solid

    # 2. Vertical clearance for the agent's full height above that surface.
    start_y = np.where(floor_ok, surface, level.floor_y) + _RAY_EPSILON
    up_origins = np.stack([x, start_y, z], axis=1)
    t_up, prim_up = caster.cast(up_origins, -down)
    clear = t_up + _RAY_EPSILON >= agent.height
    # Seen from inside a closed solid, the first face above faces up as well: this
    # catches furniture whose bottom coincides with the floor's top.
    hit = prim_up >= 0
    inside_solid[hit] |= (normals[prim_up[hit], 1] > 0) & closed[prim_up[hit]]
    floor_ok &= ~inside_solid

    free = (floor_ok & clear).reshape(height, width)
    # 3. Cross-sections: thin walls that vertical rays slip past.
    sections = rasterise_sections(mesh, [level.floor_y + h for h in config.slice_heights], (height, width), x0, z0, res)
    free &= ~sections

    # 4. Agent radius: keep cells whose centre is farther than radius + margin from
    #    every blocked cell centre (the obstacle surface lies within √½ cell of one).
    dist_cells = cv2.distanceTransform(free.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    navigable = dist_cells * res > agent.radius + config.obstacle_margin_cells * res
    navigable &= free

    islands, areas = label_islands(navigable, res, config.min_island_area)
    navigable = islands >= 0
    surface_y = np.where(floor_ok, surface, np.nan).reshape(height, width).astype(np.float32)
    return NavMap(level.index, float(level.floor_y), x0, z0, res, navigable, islands, areas, surface_y)


def label_islands(navigable: np.ndarray, resolution: float, min_area: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """8-connected islands, labelled by decreasing area (0 = largest); cells of islands
    below ``min_area`` m² get -1. Returns (labels (H, W) int32, areas (k,) float)."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(navigable.astype(np.uint8), connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA].astype(np.float64) * resolution**2
    order = np.argsort(-areas, kind="stable")
    keep = order[areas[order] >= min_area] if min_area > 0 else order
    remap = np.full(count, -1, dtype=np.int32)
    remap[keep + 1] = np.arange(len(keep), dtype=np.int32)
    return remap[labels], areas[keep]


def build_navmaps(
    scene: Scene, agent: AgentConfig = AgentConfig(), config: NavMapConfig = NavMapConfig(), raycaster=None
) -> tuple[NavMap, ...]:
    """One :class:`NavMap` per floor level of the scene (see :func:`find_floor_levels`);
    ``raycaster`` as in :meth:`MeshQueries.of`."""
    check_grid_size(scene, config)
    levels = find_floor_levels(scene, config)
    queries = MeshQueries.of(scene, raycaster)
    navmaps = tuple(build_navmap(scene, level, agent, config, queries) for level in levels)
    if not any(m.navigable.any() for m in navmaps):
        floors = ", ".join(f"{m.floor_y:.2f} m" for m in navmaps)
        raise SceneError(f"scene {scene.uri or scene.scene_id}: no navigable floor: the levels found (y = {floors}) have "
                         f"no cell where the agent fits (walls with no floor? a mesh that is not Y-up? try ?up=z)")
    return navmaps


_KEPT: dict[int, tuple[AgentConfig, NavMapConfig, tuple[NavMap, ...]]] = {}
"""Maps kept with a live scene object, by its ``id``; an entry goes with its scene."""


def keep_navmaps(scene: Scene, agent: AgentConfig, config: NavMapConfig, navmaps: tuple[NavMap, ...]) -> None:
    """Keep ``navmaps``, built of ``scene`` with ``agent`` and ``config``, for :func:`scene_navmaps`
    while this very scene object lives. They are no field of the scene: a scene made from it
    (``dataclasses.replace``) has maps of its own, and a pickled scene travels without them."""
    if id(scene) not in _KEPT:
        weakref.finalize(scene, _KEPT.pop, id(scene), None)
    _KEPT[id(scene)] = (agent, config, navmaps)


def scene_navmaps(
    scene: Scene, agent: AgentConfig = AgentConfig(), config: NavMapConfig = NavMapConfig(), raycaster=None
) -> tuple[NavMap, ...]:
    """:func:`build_navmaps` of the scene, or the maps kept with it (:func:`keep_navmaps`: those
    ``?regions=infer`` inferred its rooms on) when they were built with an equal ``agent`` and
    ``config``. ``raycaster`` as in :meth:`MeshQueries.of`: a plain caster of the same mesh
    gives the same maps, so kept ones stand for any."""
    kept = _KEPT.get(id(scene))
    if kept is not None and kept[0] == agent and kept[1] == config:
        return kept[2]
    return build_navmaps(scene, agent, config, raycaster)


def check_grid_size(scene: Scene, config: NavMapConfig = NavMapConfig()) -> None:
    """:class:`SceneError` when a level's grid over the scene's bounds would exceed ``config.max_cells``."""
    lo, hi = scene.bounds
    span = (np.asarray(hi, np.float64) - np.asarray(lo, np.float64))[[0, 2]] + 2 * config.margin
    cells = float(np.prod(np.ceil(span / config.resolution) + 1))
    if cells > config.max_cells:
        raise SceneError(
            f"scene {scene.uri or scene.scene_id}: spans {span[0]:.4g} × {span[1]:.4g} m; a {config.resolution} m grid "
            f"would have {cells:.3g} cells per level (limit {config.max_cells:,}): is the mesh in millimetres or "
            f"another unit? Scenes are read in metres"
        )


def save_navmaps(path, navmaps: tuple[NavMap, ...]) -> None:
    """Write every level's grid with its origin, resolution and floor height to ``.npz``."""
    arrays: dict[str, np.ndarray] = {"num_levels": np.array(len(navmaps))}
    for navmap in navmaps:
        arrays.update(navmap.to_npz_dict(prefix=f"level{navmap.level}_"))
    np.savez_compressed(path, **arrays)
