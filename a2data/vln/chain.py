"""VLN episodes: chains of 2–5 action sub-tasks through a house, joined end to end.

Each sub-task is sampled by its action's rule (:mod:`a2data.sampling.actions`) from a
*fixed* start, the end of the previous sub-task, with the shared core's checks
(:func:`~a2data.sampling.core.plan`: same floor and island, geodesic range) and its
goal view (:func:`~a2data.sampling.core.render_goal_view`):

| action    | landmark          | sub-path from the previous end                               | goal image            |
|-----------|-------------------|--------------------------------------------------------------|-----------------------|
| goTo      | a piece of furniture | → a point within ``object_reach`` of its footprint       | at the end, random yaw |
| goPast    | a piece of furniture | → a random point; the object's footprint is within ``pass_distance`` of the path's middle part | mid-path, travel ± 45° |
| goInto    | a room R          | start within ``entrance_radius`` of an entrance of R → a point inside R | at the end, random yaw |
| goThrough | a room R (≥ 2 entrances) | start within ``entrance_radius`` of entrance A → outside R near entrance B, crossing R | mid-path, travel |
| exit      | the room R the start is in | → outside R within ``entrance_radius`` of one of its entrances | at the start, random yaw |

Mid-chain, goInto and goThrough take their start on either side of the entrance: the
sub-task before usually ends just across a doorway (exit the bedroom → you stand in
the hallway by its door), and a strict "outside R" start would make natural chains
impossible. The reference path is the sub-paths joined; the expert walks it sub-path by
sub-path (:func:`a2data.expert.follow_paths`), so it comes within ``goal_tolerance`` of
every sub-task's end, in order, and STOPs once at the last.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..agent import yaw_to_quaternion
from ..cache import LRUCache
from ..errors import SamplingError
from ..expert import ExpertConfig, follow_paths
from ..paths import Polyline, polyline_length
from ..sampling.actions import crosses_region, exit_view, gopast_min_length, gopast_view, gothrough_view, inside_region, pick_level
from ..sampling.core import (
    LevelContext,
    Rejected,
    RegionContext,
    SamplingConfig,
    SceneContext,
    final_heading,
    island_cells,
    plan,
    random_point,
    random_yaws,
    render_goal_view,
)
from ..scenes.model import SceneObject
from ..shards import EpisodeRecord
from .instructions import write_instruction
from .record import VLNRecord, VLNSubTask

VLN_ACTION = "vln"
"""The build action name of VLN episodes."""


@dataclass(frozen=True)
class VLNConfig:
    """How VLN chains are sampled (``a2data build --action vln``)."""

    min_subtasks: int = 2
    """Fewest sub-tasks of a chain."""
    max_subtasks: int = 5
    """Most sub-tasks of a chain."""
    max_path_length: float = 30.0
    """Longest reference path (m), all sub-paths together (R2R paths are ~10 m)."""
    min_goal_distance: float = 5.0
    """The final goal is at least this geodesic distance (m) from the start (R2R: > 5 m), so
    that success within ``success_distance`` means following the instruction."""
    object_reach: float = 1.0
    """goTo: the sub-path ends within this x-z distance (m) of the object's footprint."""
    pass_distance: float = 1.0
    """goPast: the path comes within this x-z distance (m) of the object's footprint ..."""
    pass_window: tuple[float, float] = (0.2, 0.8)
    """... at a point between these fractions of the sub-path's arc length (passing, not reaching)."""
    object_level_tolerance: float = 1.0
    """An object belongs to a level when its base is within this (m) of the floor height."""
    success_distance: float = 3.0
    """Success radius (m) stored as the episode's ``goal_radius`` (VLN-CE: 3 m)."""
    attempts_per_subtask: int = 12
    """Proposals tried for one sub-task before the chain is abandoned."""
    structure_categories: tuple[str, ...] = ("floor", "ceiling", "wall", "door", "window", "stairs", "misc",
                                             "void", "unlabeled", "objects")
    """Object categories that are structure, not landmarks (scans label floors and walls too)."""
    landmark_names: tuple[tuple[str, str], ...] = (("tv stand", "tv cabinet"), ("toilet", "toilet bowl"))
    """(category, what the instruction calls it) where the category's own words read as
    something else in an instruction: a verb ("stand") or a room ("go to the toilet")."""

    def landmark_word(self, category: str) -> str:
        """The instruction's name of a furniture category."""
        return dict(self.landmark_names).get(category, category)

    def __post_init__(self) -> None:
        if not 1 <= self.min_subtasks <= self.max_subtasks:
            raise ValueError("VLNConfig: need 1 <= min_subtasks <= max_subtasks")
        if not 0 <= self.pass_window[0] < self.pass_window[1] <= 1:
            raise ValueError("VLNConfig: pass_window must be 0 <= a < b <= 1")
        if self.attempts_per_subtask < 1 or self.success_distance <= 0:
            raise ValueError("VLNConfig: attempts_per_subtask >= 1 and success_distance > 0")


_DEFAULTS = VLNConfig()

VLN_REJECTION_REASONS = {
    "vln_no_object": "vln: no piece of furniture on the floor to go to",
    "vln_passes_no_object": f"vln goPast: the sub-path passes no furniture within pass_distance = "
                            f"{_DEFAULTS.pass_distance} m of its middle part",
    "vln_no_entrance_near": "vln goInto / goThrough: no entrance of a usable room within entrance_radius of where "
                            "the chain stands",
    "vln_start_in_no_room": "vln exit: the chain stands in no usable room",
    "vln_repeated_landmark": "vln: a sub-task would name the landmark of the one before",
    "vln_chain_stuck": f"vln: no sub-task could follow after attempts_per_subtask = {_DEFAULTS.attempts_per_subtask} "
                       "proposals",
    "vln_too_long": f"vln: the reference path is longer than max_path_length = {_DEFAULTS.max_path_length} m",
    "vln_goal_too_close": f"vln: the final goal is nearer than min_goal_distance = {_DEFAULTS.min_goal_distance} m "
                          "(geodesic) to the start",
}
"""Rejections of VLN chains beside :data:`a2data.sampling.REJECTION_REASONS` (same words in
``--help`` and the README)."""


NEXT_ACTIONS = {
    None: ("exit", "goPast", "goTo", "goThrough", "goInto"),
    "exit": ("goThrough", "goInto", "goPast", "goTo"),
    "goThrough": ("goInto", "goThrough", "goTo", "goPast"),
    "goInto": ("goTo", "goPast"),
    "goPast": ("goTo", "goInto", "goThrough", "exit", "goPast"),
    "goTo": ("exit", "goPast", "goInto", "goThrough", "goTo"),
}
"""Which action may follow which (None: the first), as R2R instructions chain them;
the order is only the candidates' listing, they are tried in a random order."""


def footprint_distance(xz: np.ndarray, obj: SceneObject) -> np.ndarray:
    """(n, 2) x-z points → (n,) x-z distance (m) to the object's box footprint (0 inside)."""
    lo, hi = obj.aabb_min[[0, 2]], obj.aabb_max[[0, 2]]
    gap = np.maximum(np.maximum(lo - xz, xz - hi), 0.0)
    return np.linalg.norm(gap, axis=1)


@dataclass(frozen=True)
class Step:
    """One sampled sub-task before the chain is recorded."""

    action: str
    landmark_kind: str
    region: RegionContext | None
    obj: SceneObject | None
    path: Polyline
    image_xz: np.ndarray
    image_yaw: float
    goal_image: bytes


class ChainSampler:
    """Per scene: the objects of each level and the proposers with a fixed start."""

    def __init__(self, context: SceneContext, sampling: SamplingConfig, config: VLNConfig):
        self.context, self.sampling, self.config = context, sampling, config

    @cached_property
    def objects_by_level(self) -> dict[int, tuple[SceneObject, ...]]:
        regions = {r.id: r for r in self.context.scene.regions}
        out: dict[int, list[SceneObject]] = {level.navmap.level: [] for level in self.context.levels}
        for obj in self.context.scene.objects:
            if obj.category in self.config.structure_categories:
                continue
            for level in self.context.levels:
                region = regions.get(obj.region_id)
                same = region.level == level.navmap.level if region is not None else (
                    abs(obj.aabb_min[1] - level.navmap.floor_y) <= self.config.object_level_tolerance)
                if same:
                    out[level.navmap.level].append(obj)
        return {k: tuple(v) for k, v in out.items()}

    @cached_property
    def _reach_cells(self) -> dict[int, np.ndarray]:
        """Object id → (k, 2) navigable cells within ``object_reach`` of its footprint."""
        out = {}
        for level in self.context.levels:
            xz = level.navmap.cells_to_xz(level.cells)
            for obj in self.objects_by_level[level.navmap.level]:
                out[obj.id] = level.cells[footprint_distance(xz, obj) <= self.config.object_reach]
        return out

    def region_at(self, level: LevelContext, xz: np.ndarray) -> RegionContext | None:
        for region in self.context.regions:
            if region.level == level.navmap.level and inside_region(region, level, xz)[0]:
                return region
        return None

    def _near_entrances(self, level: LevelContext, xz: np.ndarray, min_entrances: int):
        """(region, entrance index) pairs of usable regions with an entrance within
        ``entrance_radius`` of ``xz`` on its island."""
        island = int(level.navmap.island_of(xz[None])[0])
        pairs = []
        for region in self.context.regions_with(min_entrances):
            if region.level != level.navmap.level:
                continue
            for k, entrance in enumerate(region.entrances):
                near = np.linalg.norm(entrance.center[[0, 2]] - xz) <= self.sampling.entrance_radius
                if near and level.navmap.islands[entrance.cells[0, 0], entrance.cells[0, 1]] == island:
                    pairs.append((region, k))
        return pairs

    # --- one proposer per action, each from a fixed start -------------------------------

    def _goto(self, level, start, rng):
        objects = [o for o in self.objects_by_level[level.navmap.level] if len(self._reach_cells[o.id])]
        if not objects:
            raise Rejected("vln_no_object")
        obj = objects[int(rng.integers(len(objects)))]
        cells = self._reach_cells[obj.id]
        island = int(level.navmap.island_of(start[None])[0])
        cells = cells[level.navmap.islands[cells[:, 0], cells[:, 1]] == island]
        goal = random_point(level.navmap, cells, rng)
        path = plan(level, start, goal, self.sampling, self.sampling.min_geodesic)
        return "object", None, obj, path, goal, random_yaws(rng, self.sampling.view_attempts)

    def _gopast(self, level, start, rng):
        end = random_point(level.navmap, island_cells(level, start), rng)
        path = plan(level, start, end, self.sampling, gopast_min_length(self.sampling))
        a, b = self.config.pass_window
        if self.sampling.gopast_beyond is None:
            at = np.linspace(a, b, 16) * path.length
        else:  # the same window, centred on the goal image's arc length
            centre = path.length - self.sampling.gopast_beyond
            half = (b - a) * min(centre, self.sampling.gopast_beyond)
            at = np.linspace(centre - half, centre + half, 16)
        samples = np.array([path.at(s)[:2] for s in at])
        passed = [o for o in self.objects_by_level[level.navmap.level]
                  if footprint_distance(samples, o).min() <= self.config.pass_distance
                  and footprint_distance(path.points[-1:], o)[0] > self.config.pass_distance]
        if not passed:
            raise Rejected("vln_passes_no_object")
        obj = passed[int(rng.integers(len(passed)))]
        image_xz, yaws = gopast_view(path, self.sampling, rng)
        return "object", None, obj, path, image_xz, yaws

    def _gointo(self, level, start, rng):
        pairs = self._near_entrances(level, start, 1)
        if not pairs:
            raise Rejected("vln_no_entrance_near")
        region, _ = pairs[int(rng.integers(len(pairs)))]
        goal = random_point(level.navmap, region.inside_cells, rng)
        path = plan(level, start, goal, self.sampling, self.sampling.min_geodesic)
        return "region", region, None, path, goal, random_yaws(rng, self.sampling.view_attempts)

    def _gothrough(self, level, start, rng):
        pairs = self._near_entrances(level, start, 2)
        if not pairs:
            raise Rejected("vln_no_entrance_near")
        region, a = pairs[int(rng.integers(len(pairs)))]
        others = [k for k in range(len(region.entrances)) if k != a]
        b = others[int(rng.integers(len(others)))]
        end = random_point(level.navmap, region.outside_near[b], rng)
        path = plan(level, start, end, self.sampling, self.sampling.min_geodesic)
        if not crosses_region(region, level, path, region.entrances[a], region.entrances[b], self.sampling):
            raise Rejected("path_misses_region")
        image_xz, yaws = gothrough_view(region, level, path, self.sampling, rng)
        return "region", region, None, path, image_xz, yaws

    def _exit(self, level, start, rng):
        region = self.region_at(level, start)
        if region is None:
            raise Rejected("vln_start_in_no_room")
        k = int(rng.integers(len(region.entrances)))
        goal = random_point(level.navmap, region.outside_near[k], rng)
        path = plan(level, start, goal, self.sampling, self.sampling.min_geodesic)
        image_xz, yaws = exit_view(region, level, path, start, self.sampling, rng)
        return "region", region, None, path, image_xz, yaws

    def propose(self, action: str, level: LevelContext, start: np.ndarray, rng: np.random.Generator,
                stats: Counter) -> Step:
        kind, region, obj, path, image_xz, yaws = getattr(self, "_" + action.lower())(level, start, rng)
        image_yaw, png = render_goal_view(self.context, level, image_xz, yaws, self.sampling, stats)
        return Step(action, kind, region, obj, path, np.asarray(image_xz, np.float64), image_yaw, png)

    # --- chains ---------------------------------------------------------------------------

    def chain(self, rng: np.random.Generator, stats: Counter) -> tuple[LevelContext, list[Step]]:
        """One chain of sub-tasks; raises :class:`Rejected` when it gets stuck."""
        level = pick_level(self.context, rng)
        position = random_point(level.navmap, level.cells, rng)
        count = int(rng.integers(self.config.min_subtasks, self.config.max_subtasks + 1))
        steps: list[Step] = []
        length = 0.0
        while len(steps) < count:
            previous = steps[-1] if steps else None
            candidates = list(NEXT_ACTIONS[previous.action if previous else None])
            rng.shuffle(candidates)
            step = None
            for attempt in range(self.config.attempts_per_subtask):
                action = candidates[attempt % len(candidates)]
                try:
                    step = self.propose(action, level, position, rng, stats)
                except Rejected as rejection:
                    stats[rejection.reason] += 1
                    continue
                if previous is not None and _repeats(previous, step):
                    stats["vln_repeated_landmark"] += 1
                    step = None
                    continue
                break
            if step is None:
                raise Rejected("vln_chain_stuck")
            length += step.path.length
            if length > self.config.max_path_length:
                raise Rejected("vln_too_long")
            steps.append(step)
            position = step.path.points[-1]
        return level, steps


def _repeats(previous: Step, step: Step) -> bool:
    """The same kind of landmark twice in a row ("exit the kitchen, go into the kitchen",
    "go to the plant, then go to the plant"): the instruction would read as one step."""
    if previous.region is not None and step.region is not None:
        return previous.region.region.label == step.region.region.label
    if previous.obj is not None and step.obj is not None:
        return previous.obj.category == step.obj.category
    return False


def join_paths(paths: list[Polyline]) -> tuple[np.ndarray, np.ndarray]:
    """Sub-paths (each starting where the one before ends) → ((n, 2) x-z points of the
    joined path, (k + 1,) index of each sub-path's first point, then the last point's)."""
    points = [paths[0].points]
    bounds = [0, len(paths[0].points) - 1]
    for path in paths[1:]:
        points.append(path.points[1:])
        bounds.append(bounds[-1] + len(path.points) - 1)
    return np.concatenate(points), np.asarray(bounds, dtype=np.int32)


def record_chain(context: SceneContext, level: LevelContext, steps: list[Step], rng: np.random.Generator,
                 episode_id: int, seed: int, config: VLNConfig, expert_config: ExpertConfig) -> VLNRecord:
    """The stored VLN episode of a sampled chain (the expert may still reject it)."""
    navmap = level.navmap
    xz, bounds = join_paths([s.path for s in steps])
    if float(level.pathfinder.geodesic_distance(xz[0], xz[-1:])[0]) < config.min_goal_distance:
        raise Rejected("vln_goal_too_close")
    joined = Polyline(xz, polyline_length(xz))
    start_yaw = float(rng.uniform(-np.pi, np.pi))
    goal_yaw = final_heading(joined)
    # sub-path by sub-path: the joined path may pass near a later sub-goal (or its own end)
    # before it gets there, and a follower of the whole would cut across (expert.follow_paths)
    expert = follow_paths(navmap, level.pathfinder, [s.path for s in steps], start_yaw, goal_yaw, context.agent,
                          expert_config)
    if expert is None:
        raise Rejected("expert_failed")
    path3 = np.column_stack([xz[:, 0], navmap.height_at(xz), xz[:, 1]])
    subtasks = []
    for k, step in enumerate(steps):
        image_y = float(navmap.height_at(step.image_xz[None])[0])
        region = step.region.region if step.region is not None else None
        subtasks.append(VLNSubTask(
            action=step.action,
            landmark=landmark_name(context, step, level, config),
            kind=step.landmark_kind,
            category=step.obj.category if step.obj is not None else region.label,
            region_id=region.id if region is not None else -1,
            object_id=step.obj.id if step.obj is not None else -1,
            path_start=int(bounds[k]),
            path_end=int(bounds[k + 1]),
            goal_position=path3[bounds[k + 1]],
            goal_image_position=np.array([step.image_xz[0], image_y, step.image_xz[1]]),
            goal_image_rotation=yaw_to_quaternion(step.image_yaw),
            goal_image=step.goal_image,
            span=(0, 0),
        ))
    instruction, spans = write_instruction(subtasks, rng)
    subtasks = [s.with_span(span) for s, span in zip(subtasks, spans)]
    last = subtasks[-1]
    episode = EpisodeRecord(
        episode_id=episode_id,
        scene_id=context.scene.scene_id,
        action=VLN_ACTION,
        level=navmap.level,
        region_id=-1,
        region_label="",
        entrance_ids=np.zeros(0, dtype=np.int32),
        start_position=path3[0],
        start_rotation=yaw_to_quaternion(start_yaw),
        goal_position=path3[-1],
        goal_rotation=yaw_to_quaternion(goal_yaw),
        goal_radius=config.success_distance,
        goal_image_position=last.goal_image_position,
        goal_image_rotation=last.goal_image_rotation,
        goal_image=last.goal_image,
        geodesic_distance=joined.length,
        euclidean_distance=float(np.linalg.norm(path3[-1] - path3[0])),
        path=path3,
        expert_actions=expert.actions,
        seed=seed,
    )
    return VLNRecord(episode, instruction, tuple(subtasks))


def landmark_name(context: SceneContext, step: Step, level: LevelContext, config: VLNConfig = VLNConfig()) -> str:
    """The landmark as the instruction names it, with an attribute where the scene
    tells similar ones apart: a room for furniture that is alone of its kind in its
    room (``chair in the kitchen``), else ``large`` / ``small`` for the biggest /
    smallest footprint of its kind on the floor."""
    if step.obj is None:
        return step.region.region.label
    obj = step.obj
    word = config.landmark_word(obj.category)
    same = [o for o in context.scene.objects if o.category == obj.category]  # one category: never structure
    if len(same) == 1:
        return word
    regions = {r.id: r for r in context.scene.regions}
    room = regions.get(obj.region_id)
    if room is not None and sum(o.region_id == obj.region_id for o in same) == 1 \
            and sum(r.label == room.label for r in regions.values()) == 1:
        return f"{word} in the {room.label}"
    areas = {o.id: float(np.prod((o.aabb_max - o.aabb_min)[[0, 2]])) for o in same}
    if areas[obj.id] == max(areas.values()) and list(areas.values()).count(areas[obj.id]) == 1:
        return f"large {word}"
    if areas[obj.id] == min(areas.values()) and list(areas.values()).count(areas[obj.id]) == 1:
        return f"small {word}"
    return word


def eligibility_problem(context: SceneContext, config: VLNConfig = VLNConfig()) -> str | None:
    """Why a scene gives no VLN episodes (skip it), or None."""
    if not context.levels:
        return "no navigable floor"
    if not context.regions and not any(o.category not in config.structure_categories for o in context.scene.objects):
        return "no furniture and no regions with entrances (vln needs landmarks)"
    return None


_SAMPLERS: LRUCache[tuple, ChainSampler] = LRUCache(2)
"""Chain samplers of the scenes a worker prepared last (its tasks come scene by scene)."""


def sample_vln_episodes(context: SceneContext, count: int, first_episode_id: int, seed: int,
                        sampling: SamplingConfig = SamplingConfig(), config: VLNConfig = VLNConfig(),
                        expert_config: ExpertConfig = ExpertConfig(), progress=None) -> tuple[list, Counter]:
    """``count`` VLN episodes with ids from ``first_episode_id``, all randomness from
    ``seed``. Returns (records, rejection counts); :class:`SamplingError` past the budget."""
    # the per-scene tables (objects by level, reach cells) once per scene, not once per shard;
    # an entry holds its context, so the context's id cannot be reused while the entry lives
    sampler = _SAMPLERS.get_or_make((id(context), sampling, config), lambda: ChainSampler(context, sampling, config))
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    stats: Counter = Counter()
    records: list[VLNRecord] = []
    budget = count * sampling.max_proposals_per_episode
    proposals = 0
    while len(records) < count:
        if proposals >= budget:
            top = ", ".join(f"{k} {v}" for k, v in stats.most_common(4))
            raise SamplingError(f"scene {context.scene.scene_id}: only {len(records)} of {count} vln episodes "
                                f"after {proposals} chains (rejections: {top})")
        proposals += 1
        try:
            level, steps = sampler.chain(rng, stats)
            record = record_chain(context, level, steps, rng, first_episode_id + len(records), seed, config,
                                  expert_config)
        except Rejected as rejection:
            stats[rejection.reason] += 1
            continue
        records.append(record)
        if progress is not None:
            progress(1)
    return records, stats
