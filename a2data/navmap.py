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

from dataclasses import dataclass, field

import cv2
import numpy as np

from .agent import AgentConfig
from .errors import SceneError
from .scenes.model import Level, Scene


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
    min_level_separation: float = 1.0
    """Floors closer than this (m) are merged into one level (keep the lower one)."""
    up_normal_min: float = 0.9
    """A face is up-facing when its normal's y component exceeds this."""
    min_island_area: float = 0.0
    """Islands smaller than this (m²) are dropped from the navigable map."""
    margin: float = 0.25
    """Extra border (m) around the scene bounds in the grid."""

    def __post_init__(self) -> None:
        if self.resolution <= 0:
            raise ValueError(f"NavMapConfig.resolution must be > 0, got {self.resolution}")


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
        col = np.floor((xz[..., 0] - self.x0) / self.resolution)
        row = np.floor((xz[..., 1] - self.z0) / self.resolution)
        return np.stack([row, col], axis=-1).astype(np.int64)

    def cells_to_xz(self, cells: np.ndarray) -> np.ndarray:
        """(n, 2) int (row, col) → (n, 2) x-z metres of the cell centres."""
        cells = np.asarray(cells, dtype=np.float64)
        x = self.x0 + (cells[..., 1] + 0.5) * self.resolution
        z = self.z0 + (cells[..., 0] + 0.5) * self.resolution
        return np.stack([x, z], axis=-1)

    def is_navigable(self, xz: np.ndarray) -> np.ndarray:
        """(n, 2) x-z → (n,) bool; points off the grid are not navigable."""
        cells = self.xz_to_cells(xz)
        h, w = self.shape
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
        result = np.zeros(cells.shape[:-1], dtype=bool)
        rows, cols = cells[..., 0][inside], cells[..., 1][inside]
        result[inside] = self.navigable[rows, cols]
        return result

    def island_of(self, xz: np.ndarray) -> np.ndarray:
        """(n, 2) x-z → (n,) island label, -1 where not navigable."""
        cells = self.xz_to_cells(xz)
        h, w = self.shape
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
        result = np.full(cells.shape[:-1], -1, dtype=np.int64)
        result[inside] = self.islands[cells[..., 0][inside], cells[..., 1][inside]]
        return result

    def height_at(self, xz: np.ndarray) -> np.ndarray:
        """(n, 2) x-z → (n,) walking-surface y (the level's floor height where unknown)."""
        cells = self.xz_to_cells(xz)
        h, w = self.shape
        rows = np.clip(cells[..., 0], 0, h - 1)
        cols = np.clip(cells[..., 1], 0, w - 1)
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

    def to_npz_dict(self, prefix: str = "") -> dict[str, np.ndarray]:
        return {
            f"{prefix}navigable": self.navigable,
            f"{prefix}origin": np.array([self.x0, self.z0]),
            f"{prefix}resolution": np.array(self.resolution),
            f"{prefix}floor_y": np.array(self.floor_y),
            f"{prefix}islands": self.islands,
        }
