"""Region success: whether a trajectory did what its action says about its region or landmark.

Point success ("STOP within 1 m of the episode's end point") asks for one end point
per episode; the actions mean more and less than that. An exit episode ends beside
*one* of its room's entrances, a goPast episode somewhere beyond its landmark: a
navigator that leaves by another door, or stops 2 m further on, did what it was told
and fails point success. Region success scores the action itself (the A²Nav paper's
intent), always with the agent's own STOP:

=========  ==========================================================================
goInto     stopped inside R
exit       stopped outside R, within ``entrance_radius`` (1.5 m) of one of R's entrances
goThrough  entered R through one entrance and stopped outside it, within
           ``entrance_radius`` of another: the entrance nearest the first pose inside R
           differs from the one nearest the last pose inside R, and the stop is outside
           R within ``entrance_radius`` of the latter
goPast     came within ``pass_distance`` (1 m) of the landmark (the goal image camera's
           position) and stopped beyond it along the direction of travel: the stop lies
           more than ``pass_margin`` (1 m, the point-success radius) ahead of the landmark
           along the reference path's direction there, so stopping at the landmark (a goTo
           success) is not going past it
goTo       no region: region success is point success
=========  ==========================================================================

Inside R means a navigable-map cell inside the region's floor polygon (its box when
it has none), the cells :mod:`a2data.entrances` finds entrances on. Distances are x-z.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from a2data.entrances import region_mask
from a2data.paths import arc_length_at
from a2data.errors import InputError

#: Actions with a region rule (goTo has none).
REGION_ACTIONS = ("goPast", "goInto", "goThrough", "exit")


@dataclass(frozen=True)
class RegionConfig:
    """Thresholds of region success."""

    entrance_radius: float = 1.5
    """exit / goThrough: the stop lies within this x-z distance (m) of an entrance's centre (the sampler's radius)."""
    pass_distance: float = 1.0
    """goPast: the agent came within this distance (m) of the landmark."""
    pass_margin: float = 1.0
    """goPast: the stop lies more than this (m) ahead of the landmark along the direction of
    travel. The point-success radius: a navigator that stops at the landmark, as goTo's does,
    has not gone past it."""
    tangent_arc: float = 0.5
    """goPast: the direction of travel is the reference path's chord from this arc length (m)
    before the landmark to this far after it."""

    def __post_init__(self) -> None:
        if not (self.entrance_radius > 0 and self.pass_distance > 0 and self.tangent_arc > 0
                and self.pass_margin >= 0):
            raise InputError(f"RegionConfig: entrance_radius, pass_distance and tangent_arc must be > 0 and "
                             f"pass_margin >= 0, got {self.entrance_radius}, {self.pass_distance}, {self.tangent_arc}, "
                             f"{self.pass_margin}")


@dataclass(frozen=True)
class RegionTask:
    """What region success checks in one episode (small: it travels to the evaluator).

    inside : (h, w) bool cells of R in a window of the level's grid whose cell (0, 0) is
    ``origin_cell`` (row, col) of a grid with corner ``(x0, z0)`` and cell ``resolution``.
    entrances_xz : (k, 2) centres of R's entrances. landmark_xz : (2,), travel_xz : (2,) unit (goPast).
    """

    action: str
    config: RegionConfig
    inside: np.ndarray | None = None
    origin_cell: tuple[int, int] = (0, 0)
    x0: float = 0.0
    z0: float = 0.0
    resolution: float = 0.05
    entrances_xz: np.ndarray | None = None
    landmark_xz: np.ndarray | None = None
    travel_xz: np.ndarray | None = None

    def is_inside(self, xz: np.ndarray) -> np.ndarray:
        """(n, 2) x-z → (n,) bool: in a cell of R."""
        xz = np.atleast_2d(np.asarray(xz, np.float64))
        rows = np.floor((xz[:, 1] - self.z0) / self.resolution).astype(np.int64) - self.origin_cell[0]
        cols = np.floor((xz[:, 0] - self.x0) / self.resolution).astype(np.int64) - self.origin_cell[1]
        h, w = self.inside.shape
        ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        out = np.zeros(len(xz), bool)
        out[ok] = self.inside[rows[ok], cols[ok]]
        return out


def travel_direction(path_xz: np.ndarray, landmark_xz: np.ndarray, arc: float) -> np.ndarray:
    """(2,) unit direction of travel of a path (n, 2) at its point nearest ``landmark_xz`` (on its segments):
    the chord from ``arc`` metres of arc length before it to ``arc`` after (clipped at the ends).

    >>> travel_direction(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), np.array([1.0, 0.2]), 0.5).tolist()
    [1.0, 0.0]
    """
    path_xz = np.asarray(path_xz, np.float64)
    if len(path_xz) < 2:
        return np.zeros(2)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path_xz, axis=0), axis=1))])
    here = arc_length_at(path_xz, np.asarray(landmark_xz, np.float64))
    a = np.array([np.interp(here - arc, s, path_xz[:, k]) for k in range(2)])
    b = np.array([np.interp(here + arc, s, path_xz[:, k]) for k in range(2)])
    d = b - a
    norm = float(np.linalg.norm(d))
    return d / norm if norm > 1e-9 else np.zeros(2)


def region_task(action: str, region_id: int, level: int, landmark_xz: np.ndarray, path_xz: np.ndarray, scene,
                navmap, entrances: Callable[[], tuple], config: RegionConfig,
                use_polygon: bool = True) -> RegionTask | None:
    """The :class:`RegionTask` of one episode (or VLN sub-task) on its level's ``navmap``; None for an
    action without a region rule. ``landmark_xz`` (2,): the goal image camera's position; ``path_xz``
    (n, 2): the reference path; ``entrances()`` gives the scene's entrances (called for exit / goThrough)."""
    if action not in REGION_ACTIONS:
        return None
    if action == "goPast":
        landmark = np.asarray(landmark_xz, np.float64).reshape(2)
        return RegionTask(action, config, landmark_xz=landmark,
                          travel_xz=travel_direction(np.asarray(path_xz, np.float64), landmark, config.tangent_arc))
    region = next((r for r in scene.regions if r.id == region_id), None)
    if region is None:
        raise InputError(f"{action}: region {region_id} is not in the scene (it has "
                         f"{', '.join(str(r.id) for r in scene.regions) or 'none'})")
    mask = region_mask(region, navmap, use_polygon and region.floor_polygon is not None) & navmap.navigable
    cells = np.argwhere(mask)
    lo, hi = (cells.min(axis=0), cells.max(axis=0) + 1) if len(cells) else (np.zeros(2, int), np.ones(2, int))
    window = mask[lo[0]:hi[0], lo[1]:hi[1]].copy()
    centres = None
    if action in ("exit", "goThrough"):
        own = [e for e in entrances() if e.region_id == region.id and e.level == level]
        centres = np.array([e.center[[0, 2]] for e in own], np.float64).reshape(-1, 2)
    return RegionTask(action, config, window, (int(lo[0]), int(lo[1])), navmap.x0, navmap.z0, navmap.resolution,
                      centres)


def _nearest(entrances_xz: np.ndarray, xz: np.ndarray) -> tuple[int, float]:
    d = np.linalg.norm(entrances_xz - xz, axis=1)
    i = int(np.argmin(d))
    return i, float(d[i])


def region_success(task: RegionTask, positions_xz: np.ndarray, stopped: bool) -> bool:
    """Whether the trajectory (m, 2) x-z poses, start first, ending with the agent's own STOP
    when ``stopped``, meets the rule of ``task.action`` (table in the module docstring)."""
    positions_xz = np.atleast_2d(np.asarray(positions_xz, np.float64))
    if not stopped or not len(positions_xz):
        return False
    end = positions_xz[-1]
    if task.action == "goPast":
        near = np.linalg.norm(positions_xz - task.landmark_xz, axis=1) <= task.config.pass_distance
        return bool(near.any() and float(np.dot(end - task.landmark_xz, task.travel_xz)) > task.config.pass_margin)
    inside = task.is_inside(positions_xz)
    if task.action == "goInto":
        return bool(inside[-1])
    if inside[-1] or task.entrances_xz is None or not len(task.entrances_xz):
        return False
    radius = task.config.entrance_radius
    if task.action == "exit":
        return _nearest(task.entrances_xz, end)[1] <= radius
    # goThrough
    visits = np.nonzero(inside)[0]
    if not len(visits) or len(task.entrances_xz) < 2:
        return False
    entered, _ = _nearest(task.entrances_xz, positions_xz[visits[0]])
    left, _ = _nearest(task.entrances_xz, positions_xz[visits[-1]])
    return entered != left and float(np.linalg.norm(task.entrances_xz[left] - end)) <= radius
