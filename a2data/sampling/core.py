"""The one core every action sampler shares: scene context, point sampling, paths,
goal views, the expert and the episode record.

A sampler proposes ``(start, goal, image pose, goal heading)`` for its action; the
core checks it (same floor, same island, geodesic range, near-straight rule),
renders and checks the goal view, runs the expert and builds the record. Each
rejection raises :class:`Rejected` with a named reason that the caller counts.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np

from ..agent import AgentConfig, yaw_from_direction, yaw_to_quaternion
from ..entrances import Entrance, EntranceConfig, find_entrances, region_mask
from ..errors import InputError
from ..expert import ExpertConfig, follow_path
from ..images import encode_png
from ..navmap import NavMap, NavMapConfig, scene_navmaps
from ..paths import PathConfig, PathFinder, Polyline
from ..records import EpisodeRecord
from ..render import PoseTrace, RenderConfig, Renderer
from ..scenes.model import Region, Scene

ACTIONS = ("goTo", "goPast", "goInto", "goThrough", "exit")
"""The A²Nav actions, in the paper's order."""
REGION_ACTIONS = ("goInto", "goThrough", "exit")
"""Actions that need regions with entrances."""


EXIT_IMAGES = ("start", "door")
"""Where an exit episode's goal image is taken (:attr:`SamplingConfig.exit_image`)."""
GOTHROUGH_IMAGES = ("middle", "door")
"""Where a goThrough episode's goal image is taken (:attr:`SamplingConfig.gothrough_image`)."""


@dataclass(frozen=True)
class SamplingConfig:
    """Every number of the episode samplers (DESIGN table, habitat PointNav rules)."""

    min_geodesic: float = 1.0
    """Shortest geodesic start–goal distance (m) of goTo, goInto, goThrough and exit."""
    max_geodesic: float = 30.0
    """Longest geodesic start–goal distance (m) of every action."""
    gopast_min_geodesic: float = 1.5
    """goPast: the path is longer than this (m)."""
    gopast_yaw_jitter_deg: float = 45.0
    """goPast: the goal image faces the direction of travel ± U(−j, j) degrees."""
    gothrough_yaw_jitter_deg: float = 0.0
    """goThrough: jitter of the goal image heading around the direction of travel."""
    entrance_radius: float = 1.5
    """goInto / goThrough / exit: start or goal lies within this x-z distance (m) of the entrance."""
    through_entrance_tolerance: float = 1.0
    """goThrough: the path enters the region within this distance (m) of entrance A and
    leaves it within this distance of entrance B."""
    max_floor_delta: float = 0.5
    """Start and goal heights differ by at most this (m): the same floor."""
    reject_near_straight: bool = False
    """Apply habitat's near-straight rule: drop episodes with geodesic/euclidean below
    ``near_straight_ratio`` except with probability ``near_straight_keep_prob``."""
    near_straight_ratio: float = 1.1
    """habitat's ``geodesic_to_euclid_ratio``."""
    near_straight_keep_prob: float = 0.02
    """habitat's ``geodesic_to_euclid_min_ratio_prob``."""
    view_near_depth: float = 1.0
    """A goal-view pixel nearer than this (m) counts as 'near wall'."""
    view_max_near_fraction: float = 0.5
    """Reject goal views whose near-wall pixels exceed this fraction."""
    view_max_empty_fraction: float = 0.5
    """Reject goal views whose rays hit nothing for more than this fraction."""
    view_attempts: int = 4
    """Random goal-image headings tried before the proposal is rejected (random-yaw actions)."""
    max_proposals_per_episode: int = 200
    """A shard gives up when it needs more proposals than this per episode on average."""
    min_region_area: float = 0.5
    """Regions with less navigable area inside (m²) are not used by region actions."""
    gopast_beyond: float | None = None
    """goPast: None (the paper's rule) takes the goal image at the path's middle, so the
    path ends anywhere from 0.75 m to 15 m beyond it. A distance (m) takes it that arc
    length before the path's end instead, so every episode ends the same way past its
    landmark; the path is then at least ``gopast_min_geodesic + gopast_beyond`` long."""
    exit_image: str = "start"
    """exit: ``"start"`` (the paper's rule) takes the goal image at the path's start inside
    R, with a random yaw; it shows the room but not the entrance left by. ``"door"`` takes
    it at the path's last point inside R, facing back into R: the room as seen from the
    entrance the episode leaves by."""
    gothrough_image: str = "middle"
    """goThrough: ``"middle"`` (the paper's rule) takes the goal image at the path's middle,
    facing the direction of travel; ``"door"`` at its last point inside R, facing back into
    R: the room as seen from entrance B, which the episode leaves by."""

    def __post_init__(self) -> None:
        if not 0 <= self.min_geodesic < self.max_geodesic:
            raise InputError("SamplingConfig: need 0 <= min_geodesic < max_geodesic")
        if self.gopast_beyond is not None and not 0 < self.gopast_beyond < self.max_geodesic - self.gopast_min_geodesic:
            raise InputError(f"SamplingConfig: gopast_beyond must be None or a distance in (0, max_geodesic - "
                             f"gopast_min_geodesic = {self.max_geodesic - self.gopast_min_geodesic:g} m): a goPast path "
                             f"is at least gopast_min_geodesic + gopast_beyond long; got {self.gopast_beyond!r}")
        for name, rules in (("exit_image", EXIT_IMAGES), ("gothrough_image", GOTHROUGH_IMAGES)):
            if getattr(self, name) not in rules:
                raise InputError(f"SamplingConfig: {name} must be one of {', '.join(map(repr, rules))}, "
                                 f"got {getattr(self, name)!r}")
        if self.view_attempts < 1 or self.max_proposals_per_episode < 1:
            raise InputError("SamplingConfig: view_attempts and max_proposals_per_episode must be >= 1")


_DEFAULTS = SamplingConfig()

WELL_POSED = {"gopast_beyond": 1.5, "gopast_yaw_jitter_deg": 0.0, "exit_image": "door", "gothrough_image": "door"}
"""The goal-image rules that make every action's end follow from its goal image
(docs/action_probe.md): goPast ends 1.5 m past its image, which faces the direction of
travel (the paper's ±45° would leave the end ±1 m to either side), exit and goThrough
take theirs at the entrance they leave by. The defaults are the paper's."""

REJECTION_REASONS = {
    "no_candidate_cells": "the sampler had no navigable cell to draw a point from (e.g. none within "
                          f"entrance_radius = {_DEFAULTS.entrance_radius} m of the entrance, on its island)",
    "floor_change": f"start and goal heights differ by more than max_floor_delta = {_DEFAULTS.max_floor_delta} m "
                    "(another floor)",
    "different_island": "start and goal lie on different islands (no navigable connection)",
    "unreachable": "the path graph found no path from start to goal",
    "too_short": f"geodesic distance below min_geodesic = {_DEFAULTS.min_geodesic} m "
                 f"(goPast: gopast_min_geodesic = {_DEFAULTS.gopast_min_geodesic} m)",
    "too_long": f"geodesic distance above max_geodesic = {_DEFAULTS.max_geodesic} m",
    "near_straight": f"habitat's rule: geodesic / euclidean below {_DEFAULTS.near_straight_ratio} "
                     "(only with reject_near_straight, off by default)",
    "view_empty": f"over {_DEFAULTS.view_max_empty_fraction:.0%} of the goal image's rays hit nothing "
                  "(it looks out of the mesh); counted per heading tried, up to view_attempts = "
                  f"{_DEFAULTS.view_attempts} per proposal",
    "view_near_wall": f"over {_DEFAULTS.view_max_near_fraction:.0%} of the goal image is nearer than "
                      f"view_near_depth = {_DEFAULTS.view_near_depth} m (it shows a wall); counted per heading tried",
    "expert_failed": "the expert's STOP / MOVE_FORWARD / TURN actions could not follow the path to the goal",
    "no_eligible_region": "no region with the entrances the action needs (goThrough: two)",
    "path_misses_region": "goThrough: the shortest path does not enter the region near entrance A and leave it "
                          f"near entrance B (through_entrance_tolerance = {_DEFAULTS.through_entrance_tolerance} m)",
}
"""Every reason a proposal is rejected for (:class:`Rejected`), explained: the one place
the build summary, ``a2data build --help`` and the README take their words from."""


_JITTER = 0.45
"""Sampled points lie within ±0.45 cell of a cell centre: inside the cell, off the grid lattice."""


class Rejected(Exception):
    """A proposal failed a check; ``reason`` (a key of :data:`REJECTION_REASONS`) names which."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


# --------------------------------------------------------------------------------------
# Scene context: everything per scene, built once and shared by all episodes
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LevelContext:
    """Per level: the map, its path finder, and the navigable cells (flat indices)."""

    navmap: NavMap
    pathfinder: PathFinder
    cells: np.ndarray
    """(k, 2) int (row, col) of all navigable cells."""
    islands: tuple[np.ndarray, ...]
    """Per island label: (k_i, 2) int cells of that island."""

    @classmethod
    def of(cls, navmap: NavMap, pathfinder: PathFinder) -> LevelContext:
        cells = np.argwhere(navmap.navigable)
        labels = navmap.islands[cells[:, 0], cells[:, 1]]
        return cls(navmap, pathfinder, cells, tuple(cells[labels == i] for i in range(len(navmap.island_areas))))


@dataclass(frozen=True)
class RegionContext:
    """A region usable by region actions on its level."""

    region: Region
    level: int
    mask: np.ndarray
    """(H, W) bool: the region as the entrances saw it."""
    inside_cells: np.ndarray
    """(k, 2) int navigable cells inside the region."""
    entrances: tuple[Entrance, ...]
    outside_near: tuple[np.ndarray, ...]
    """Per entrance: (k, 2) navigable cells outside the region within ``entrance_radius``
    of its centre, on the entrance's island."""


@dataclass(frozen=True)
class SceneContext:
    scene: Scene
    agent: AgentConfig
    levels: tuple[LevelContext, ...]
    entrances: tuple[Entrance, ...]
    regions: tuple[RegionContext, ...]
    renderer: Renderer = field(repr=False)

    def level(self, index: int) -> LevelContext:
        for level in self.levels:
            if level.navmap.level == index:
                return level
        raise KeyError(index)

    @property
    def navigable_area(self) -> float:
        return float(sum(level.navmap.navigable_area for level in self.levels))

    # Per-scene facts the samplers ask for on every proposal, computed once.
    @cached_property
    def level_probabilities(self) -> np.ndarray:
        """(k,) probability of each level, proportional to its navigable cells."""
        cells = np.array([len(level.cells) for level in self.levels], dtype=np.float64)
        return cells / cells.sum()

    @cached_property
    def _regions_by_entrances(self) -> dict[int, tuple[RegionContext, ...]]:
        return {n: tuple(r for r in self.regions if len(r.entrances) >= n) for n in (1, 2)}

    def regions_with(self, min_entrances: int) -> tuple[RegionContext, ...]:
        """Usable regions with at least ``min_entrances`` (1 or 2) entrances, in id order."""
        return self._regions_by_entrances[min_entrances]


def prepare_scene(
    scene: Scene,
    agent: AgentConfig = AgentConfig(),
    navmap_config: NavMapConfig = NavMapConfig(),
    entrance_config: EntranceConfig = EntranceConfig(),
    path_config: PathConfig = PathConfig(),
    render_config: RenderConfig = RenderConfig(),
    sampling: SamplingConfig = SamplingConfig(),
) -> SceneContext:
    """Navigable maps, entrances, path finders, region masks and the renderer of a scene.

    The maps of a ``?regions=infer`` scene are the ones its rooms were inferred on when
    ``agent`` and ``navmap_config`` equal theirs (:func:`~a2data.navmap.scene_navmaps`)."""
    renderer = Renderer(scene, agent, render_config)
    # One Embree scene serves the map and the camera, unless the renderer's is the robust kind.
    navmaps = scene_navmaps(scene, agent, navmap_config, raycaster=None if render_config.robust else renderer.caster)
    entrances = find_entrances(scene, navmaps, entrance_config)
    levels = tuple(LevelContext.of(m, PathFinder(m, path_config)) for m in navmaps if m.navigable.any())
    by_level = {level.navmap.level: level for level in levels}
    regions = []
    for region in sorted(scene.regions, key=lambda r: r.id):
        level = by_level.get(region.level)
        if level is None:
            continue
        navmap = level.navmap
        use_polygon = entrance_config.mode in ("auto", "polygon") and region.floor_polygon is not None
        mask = region_mask(region, navmap, use_polygon)
        inside = np.argwhere(mask & navmap.navigable)
        own = tuple(e for e in entrances if e.region_id == region.id)
        if len(inside) * navmap.resolution**2 < sampling.min_region_area or not own:
            continue
        outside_cells = np.argwhere(navmap.navigable & ~mask)
        outside_xz = navmap.cells_to_xz(outside_cells)
        near = []
        for entrance in own:
            island = navmap.islands[entrance.cells[0, 0], entrance.cells[0, 1]]
            # cell centres far enough in that a point jittered inside the cell stays in range
            reach = sampling.entrance_radius - _JITTER * navmap.resolution * np.sqrt(2)
            close = np.linalg.norm(outside_xz - entrance.center[[0, 2]], axis=1) <= reach
            close &= navmap.islands[outside_cells[:, 0], outside_cells[:, 1]] == island
            near.append(outside_cells[close])
        regions.append(RegionContext(region, region.level, mask, inside, own, tuple(near)))
    return SceneContext(scene, agent, levels, entrances, tuple(regions), renderer)


# --------------------------------------------------------------------------------------
# Shared steps
# --------------------------------------------------------------------------------------


def random_point(navmap: NavMap, cells: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A uniform random x-z point inside a random one of ``cells`` (k, 2)."""
    if len(cells) == 0:
        raise Rejected("no_candidate_cells")
    cell = cells[rng.integers(len(cells))]
    jitter = rng.uniform(-_JITTER, _JITTER, size=2) * navmap.resolution
    return navmap.cells_to_xz(cell) + jitter


def island_cells(level: LevelContext, xz: np.ndarray) -> np.ndarray:
    """Navigable cells on the island of point ``xz``."""
    island = int(level.navmap.island_of(xz[None])[0])
    return level.islands[island] if island >= 0 else level.cells[:0]


def plan(level: LevelContext, start: np.ndarray, goal: np.ndarray, config: SamplingConfig, min_geodesic: float) -> Polyline:
    """The shortest path with habitat's checks: same floor and island, geodesic range."""
    navmap = level.navmap
    heights = navmap.height_at(np.stack([start, goal]))
    if abs(heights[0] - heights[1]) > config.max_floor_delta:
        raise Rejected("floor_change")
    islands = navmap.island_of(np.stack([start, goal]))
    if islands[0] < 0 or islands[0] != islands[1]:
        raise Rejected("different_island")
    path = level.pathfinder.shortest_path(start, goal)
    if path is None:
        raise Rejected("unreachable")
    if path.length < min_geodesic:
        raise Rejected("too_short")
    if path.length > config.max_geodesic:
        raise Rejected("too_long")
    return path


def near_straight_check(path: Polyline, config: SamplingConfig, rng: np.random.Generator) -> None:
    if not config.reject_near_straight:
        return
    euclid = float(np.linalg.norm(path.points[-1] - path.points[0]))
    ratio = path.length / max(euclid, 1e-9)
    if ratio < config.near_straight_ratio and rng.random() > config.near_straight_keep_prob:
        raise Rejected("near_straight")


def point_at_arc_length(path: Polyline, fraction: float) -> tuple[np.ndarray, float]:
    """The x-z point at ``fraction`` of the path's arc length and the travel yaw there."""
    x, z, i = path.at(fraction * path.arc_lengths[-1])
    d = path.points[i + 1] - path.points[i]
    return np.array([x, z]), float(yaw_from_direction(d[0], d[1]))


def final_heading(path: Polyline) -> float:
    """Travel yaw along the last segment of the path."""
    d = path.points[-1] - path.points[-2]
    return float(yaw_from_direction(d[0], d[1]))


_LIKELY_PASS = 0.8
"""A goal view whose first half shows under this share of the rejection fractions is traced
to the end in one go (it most likely passes) rather than block by block."""


def view_rejection(trace: PoseTrace, config: SamplingConfig) -> str | None:
    """Why a goal view is unusable, or None: over ``view_max_empty_fraction`` of its rays hit
    nothing ("view_empty"), else over ``view_max_near_fraction`` of its pixels are hits nearer
    than ``view_near_depth`` ("view_near_wall").

    Every other row is traced first (half the image, spread over all of it); a view that
    half shows far from rejected has the rest traced at once, any other one block by block
    (:func:`trace_order`) until the rows traced decide the answer whatever the rest hold. A
    rejected view (mostly a wall) is thus not traced to the end, and the caller shades only
    accepted ones. The answer is the one the whole image gives."""
    total = trace.height * trace.width
    hits = near = traced = 0
    first, rest, blocks = trace_order(trace.height)
    todo = [first]
    while todo:
        rows = todo.pop(0)
        hit, depth = trace.trace_rows(rows)
        hits += int(np.count_nonzero(hit))
        near += int(np.count_nonzero(hit & (depth < config.view_near_depth)))
        traced += len(hit)
        untraced = total - traced
        # the whole image's fractions (as its mean() gives them) at the extremes the rest allows
        if 1.0 - (hits + untraced) / total > config.view_max_empty_fraction:
            return "view_empty"
        if 1.0 - hits / total <= config.view_max_empty_fraction and near / total > config.view_max_near_fraction:
            return "view_near_wall"
        if untraced == 0:
            return None
        if rows is first:
            likely_pass = max(near / traced, 1.0 - hits / traced) < _LIKELY_PASS * min(
                config.view_max_near_fraction, config.view_max_empty_fraction)
            todo = [rest] if likely_pass else list(blocks)
    return None


@lru_cache(maxsize=8)
def trace_order(height: int) -> tuple[slice, slice, tuple[slice, ...]]:
    """Image rows in the order :func:`view_rejection` traces them: every other row first
    (half the image, spread over all of it), then the rest either at once or in eight
    interleaved blocks, so that a decision needs little more than the half every one needs."""
    blocks = tuple(slice(1 + 2 * k, height, 16) for k in (0, 4, 2, 6, 1, 5, 3, 7) if 1 + 2 * k < height)
    return slice(0, height, 2), slice(1, height, 2), blocks


def render_goal_view(
    context: SceneContext, level: LevelContext, xz: np.ndarray, yaws: np.ndarray, config: SamplingConfig, stats: Counter
) -> tuple[float, bytes]:
    """Try candidate headings at ``xz`` one by one (the first usually passes); the first
    usable one (:func:`view_rejection`) is shaded and wins. Returns (yaw, PNG bytes);
    rejected headings are counted in ``stats`` and the last reason is raised when none passes."""
    y = float(level.navmap.height_at(xz[None])[0])
    position = np.array([xz[0], y, xz[1]])
    reason = "view_empty"
    for i, yaw in enumerate(yaws):
        trace = context.renderer.trace_agent(position, float(yaw))
        reason = view_rejection(trace, config)
        if reason is None:
            return float(yaw), encode_png(trace.rgb())
        if i < len(yaws) - 1:
            stats[reason] += 1
    raise Rejected(reason)


@dataclass(frozen=True)
class Proposal:
    """What an action sampler decides; the core does the rest."""

    level: LevelContext
    path: Polyline
    start_yaw: float
    goal_yaw: float | None
    """Heading the expert turns to before STOP and the goal rotation (None: keep the
    image heading, decided when the view is rendered)."""
    image_xz: np.ndarray
    image_yaws: np.ndarray
    """Candidate goal-image headings, tried in order."""
    goal_heading_is_image: bool
    """Angle success is measured against the goal image heading (goTo, goInto)."""
    region: Region | None = None
    entrance_ids: tuple[int, ...] = ()


def complete(
    context: SceneContext,
    proposal: Proposal,
    config: SamplingConfig,
    expert_config: ExpertConfig,
    rng: np.random.Generator,
    stats: Counter,
    episode_id: int,
    action: str,
    seed: int,
) -> EpisodeRecord:
    """Goal view, expert and record for an accepted proposal (may still reject)."""
    near_straight_check(proposal.path, config, rng)
    level = proposal.level
    navmap = level.navmap
    image_yaw, png = render_goal_view(context, level, proposal.image_xz, proposal.image_yaws, config, stats)
    goal_yaw = image_yaw if proposal.goal_heading_is_image else proposal.goal_yaw
    expert = follow_path(navmap, level.pathfinder, proposal.path, proposal.start_yaw, goal_yaw, context.agent, expert_config)
    if expert is None:
        raise Rejected("expert_failed")
    xz = proposal.path.points
    path3 = np.column_stack([xz[:, 0], navmap.height_at(xz), xz[:, 1]])
    image_y = float(navmap.height_at(proposal.image_xz[None])[0])
    return EpisodeRecord(
        episode_id=episode_id,
        scene_id=context.scene.scene_id,
        action=action,
        level=navmap.level,
        region_id=proposal.region.id if proposal.region is not None else -1,
        region_label=proposal.region.label if proposal.region is not None else "",
        entrance_ids=np.asarray(proposal.entrance_ids, dtype=np.int32),
        start_position=path3[0],
        start_rotation=yaw_to_quaternion(proposal.start_yaw),
        goal_position=path3[-1],
        goal_rotation=yaw_to_quaternion(goal_yaw),
        goal_radius=context.agent.success_distance,
        goal_image_position=np.array([proposal.image_xz[0], image_y, proposal.image_xz[1]]),
        goal_image_rotation=yaw_to_quaternion(image_yaw),
        goal_image=png,
        geodesic_distance=proposal.path.length,
        euclidean_distance=float(np.linalg.norm(path3[-1] - path3[0])),
        path=path3,
        expert_actions=expert.actions,
        seed=seed,
    )


def random_yaws(rng: np.random.Generator, count: int) -> np.ndarray:
    return rng.uniform(-math.pi, math.pi, size=count)


def jittered_yaws(rng: np.random.Generator, base: float, jitter_deg: float, count: int) -> np.ndarray:
    if jitter_deg <= 0:
        return np.array([base])
    return base + np.radians(rng.uniform(-jitter_deg, jitter_deg, size=count))
