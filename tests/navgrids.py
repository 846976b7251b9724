"""Small synthetic navigable maps built straight from boolean grids.

Every builder returns a :class:`a2data.navmap.NavMap` with ``x0 = z0 = 0`` and
``res = 0.05`` unless told otherwise, so cell ``(row, col)`` has its centre at
``x = (col + ½)·res``, ``z = (row + ½)·res``.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from a2data.navmap import NavMap

RES = 0.05


def navmap_from_grid(navigable: np.ndarray, resolution: float = RES, x0: float = 0.0, z0: float = 0.0) -> NavMap:
    """(H, W) bool → NavMap with 8-connected islands sorted by area (0 = largest)."""
    navigable = np.ascontiguousarray(navigable, dtype=bool)
    count, labels = cv2.connectedComponents(navigable.astype(np.uint8), connectivity=8)
    areas = np.bincount(labels.ravel(), minlength=count)[1:]
    order = np.argsort(-areas, kind="stable")
    relabel = np.full(count, -1, dtype=np.int32)
    relabel[order + 1] = np.arange(len(order), dtype=np.int32)
    islands = relabel[labels]
    return NavMap(
        level=0,
        floor_y=0.0,
        x0=x0,
        z0=z0,
        resolution=resolution,
        navigable=navigable,
        islands=islands,
        island_areas=areas[order].astype(np.float64) * resolution**2,
        surface_y=np.zeros(navigable.shape, np.float32),
    )


def empty_room(rows: int = 60, cols: int = 80) -> np.ndarray:
    """A rectangle of free cells with a one-cell blocked border."""
    grid = np.zeros((rows, cols), bool)
    grid[1:-1, 1:-1] = True
    return grid


def two_rooms(rows: int = 60, cols: int = 100, wall_col: int = 50, door: tuple[int, int] = (25, 35)) -> np.ndarray:
    """Two rooms split by a wall at ``wall_col`` (3 cells thick) with a doorway over rows ``door``."""
    grid = empty_room(rows, cols)
    grid[:, wall_col - 1 : wall_col + 2] = False
    grid[door[0] : door[1], wall_col - 1 : wall_col + 2] = True
    return grid


def pillar_room(rows: int = 80, cols: int = 80, pillar: tuple[int, int, int, int] = (30, 50, 30, 50)) -> np.ndarray:
    """An empty room with a square blocked pillar over rows/cols ``pillar = (r0, r1, c0, c1)``."""
    grid = empty_room(rows, cols)
    r0, r1, c0, c1 = pillar
    grid[r0:r1, c0:c1] = False
    return grid


def islands(rows: int = 40, cols: int = 90) -> np.ndarray:
    """Two rooms with no connection between them."""
    grid = empty_room(rows, cols)
    grid[:, 40:50] = False
    return grid


def u_corridor(rows: int = 80, cols: int = 80, width: int = 14) -> np.ndarray:
    """A U-shaped corridor ``width`` cells wide: down the left, along the bottom, up the right."""
    grid = np.zeros((rows, cols), bool)
    grid[1:-1, 1 : 1 + width] = True
    grid[-1 - width : -1, 1:-1] = True
    grid[1:-1, -1 - width : -1] = True
    return grid


def multi_room(rng: np.random.Generator, rows: int = 120, cols: int = 160, splits: int = 3, door: int = 16) -> np.ndarray:
    """A house-like grid: a recursive split into rooms by 3-cell walls, each split wall with one doorway
    of ``door`` cells, plus a few blocked furniture boxes. All rooms stay connected."""
    grid = empty_room(rows, cols)

    def split(r0: int, r1: int, c0: int, c1: int, depth: int) -> None:
        if depth == 0 or min(r1 - r0, c1 - c0) < 3 * door:
            return
        if (r1 - r0) > (c1 - c0):
            wall = int(rng.integers(r0 + door, r1 - door))
            grid[wall - 1 : wall + 2, c0:c1] = False
            d = int(rng.integers(c0 + 2, c1 - door - 2))
            grid[wall - 1 : wall + 2, d : d + door] = True
            split(r0, wall - 1, c0, c1, depth - 1)
            split(wall + 2, r1, c0, c1, depth - 1)
        else:
            wall = int(rng.integers(c0 + door, c1 - door))
            grid[r0:r1, wall - 1 : wall + 2] = False
            d = int(rng.integers(r0 + 2, r1 - door - 2))
            grid[d : d + door, wall - 1 : wall + 2] = True
            split(r0, r1, c0, wall - 1, depth - 1)
            split(r0, r1, wall + 2, c1, depth - 1)

    split(1, rows - 1, 1, cols - 1, splits)
    for _ in range(splits * 2):
        r, c = int(rng.integers(5, rows - 12)), int(rng.integers(5, cols - 12))
        h, w = int(rng.integers(3, 8)), int(rng.integers(3, 8))
        trial = grid.copy()
        trial[r : r + h, c : c + w] = False
        # keep the furniture only where it does not cut the house apart
        if cv2.connectedComponents(trial.astype(np.uint8), connectivity=4)[0] == 2:
            grid = trial
    return grid


def random_free_points(navmap: NavMap, rng: np.random.Generator, n: int, island: int = 0) -> np.ndarray:
    """(n, 2) x-z points uniformly inside random navigable cells of ``island``."""
    rows, cols = np.nonzero(navmap.islands == island)
    pick = rng.integers(0, len(rows), n)
    jitter = rng.uniform(0.05, 0.95, (n, 2))
    x = navmap.x0 + (cols[pick] + jitter[:, 0]) * navmap.resolution
    z = navmap.z0 + (rows[pick] + jitter[:, 1]) * navmap.resolution
    return np.stack([x, z], axis=1)


def grid_dijkstra_length(navmap: NavMap, start_xz: np.ndarray, goal_xz: np.ndarray, connectivity: int = 16) -> float:
    """Reference geodesic length on the grid of cell centres with 8- or 16-connected moves
    (16 adds knight moves, worst-case overestimate ~2.7 % instead of 8 %). Moves whose
    straight segment leaves the navigable cells are not allowed."""
    nav = navmap.navigable
    h, w = nav.shape
    index = -np.ones(nav.shape, np.int64)
    index[nav] = np.arange(nav.sum())
    offsets = [(0, 1), (1, 0), (1, 1), (1, -1)]
    if connectivity == 16:
        offsets += [(1, 2), (2, 1), (2, -1), (1, -2)]
    src, dst, weight = [], [], []
    rows, cols = np.nonzero(nav)
    for dr, dc in offsets:
        r2, c2 = rows + dr, cols + dc
        ok = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
        ok[ok] &= nav[r2[ok], c2[ok]]
        a = navmap.cells_to_xz(np.stack([rows[ok], cols[ok]], 1))
        b = navmap.cells_to_xz(np.stack([r2[ok], c2[ok]], 1))
        free = navmap.segment_free(a, b) if len(a) else np.zeros(0, bool)
        src.append(index[rows[ok], cols[ok]][free])
        dst.append(index[r2[ok], c2[ok]][free])
        weight.append(np.full(free.sum(), np.hypot(dr, dc) * navmap.resolution))
    src, dst, weight = np.concatenate(src), np.concatenate(dst), np.concatenate(weight)
    n = int(nav.sum())
    graph = coo_matrix((weight, (src, dst)), shape=(n, n)).tocsr()
    s_cell, g_cell = navmap.xz_to_cells(np.stack([start_xz, goal_xz]))
    dist = dijkstra(graph, directed=False, indices=index[s_cell[0], s_cell[1]])
    d = dist[index[g_cell[0], g_cell[1]]]
    s_c, g_c = navmap.cells_to_xz(np.stack([s_cell, g_cell]))
    return float(d + np.linalg.norm(start_xz - s_c) + np.linalg.norm(goal_xz - g_c))
