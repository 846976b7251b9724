"""The five action samplers (DESIGN table). Each only decides start, goal and the goal
image pose; :mod:`a2data.sampling.core` checks, renders and records.

| action    | path                                   | goal image                          | goal heading      |
|-----------|----------------------------------------|-------------------------------------|-------------------|
| goTo      | random start → random goal, 1–30 m      | at the goal, random yaw             | the image's       |
| goPast    | two points, > 1.5 m                     | mid-path, travel direction ± 45°    | final heading     |
| goInto    | ≤ 1.5 m from an entrance, outside → in  | at the goal, random yaw             | the image's       |
| goThrough | entrance A → entrance B, through R      | mid-path, travel direction          | final heading     |
| exit      | inside R → ≤ 1.5 m from an entrance     | at the start, random yaw            | final heading     |
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from ..errors import InputError, SamplingError
from ..agent import yaw_from_direction
from ..expert import ExpertConfig
from .core import (
    ACTIONS,
    REGION_ACTIONS,
    Proposal,
    Rejected,
    SamplingConfig,
    SceneContext,
    complete,
    final_heading,
    island_cells,
    jittered_yaws,
    plan,
    point_at_arc_length,
    random_point,
    random_yaws,
)


def pick_level(context: SceneContext, rng: np.random.Generator):
    """A level chosen with probability proportional to its navigable area."""
    p = context.level_probabilities
    return context.levels[int(rng.choice(len(p), p=p))]


def propose_goto(context: SceneContext, config: SamplingConfig, rng: np.random.Generator) -> Proposal:
    level = pick_level(context, rng)
    start = random_point(level.navmap, level.cells, rng)
    goal = random_point(level.navmap, island_cells(level, start), rng)
    path = plan(level, start, goal, config, config.min_geodesic)
    return Proposal(level, path, float(rng.uniform(-np.pi, np.pi)), None, goal, random_yaws(rng, config.view_attempts), True)


def propose_gopast(context: SceneContext, config: SamplingConfig, rng: np.random.Generator) -> Proposal:
    level = pick_level(context, rng)
    start = random_point(level.navmap, level.cells, rng)
    end = random_point(level.navmap, island_cells(level, start), rng)
    path = plan(level, start, end, config, gopast_min_length(config))
    image_xz, yaws = gopast_view(path, config, rng)
    return Proposal(level, path, float(rng.uniform(-np.pi, np.pi)), final_heading(path), image_xz, yaws, False)


def _pick_region(context: SceneContext, rng: np.random.Generator, min_entrances: int):
    eligible = context.regions_with(min_entrances)
    if not eligible:
        raise Rejected("no_eligible_region")
    return eligible[int(rng.integers(len(eligible)))]


def inside_region(region_ctx, level, xz: np.ndarray) -> np.ndarray:
    """(n,) bool: which x-z points (n, 2) of ``level`` lie in the region's cells."""
    return level.navmap.lookup(region_ctx.mask, np.atleast_2d(xz), False)


def propose_gointo(context: SceneContext, config: SamplingConfig, rng: np.random.Generator) -> Proposal:
    region_ctx = _pick_region(context, rng, 1)
    level = context.level(region_ctx.level)
    k = int(rng.integers(len(region_ctx.entrances)))
    start = random_point(level.navmap, region_ctx.outside_near[k], rng)
    goal = random_point(level.navmap, region_ctx.inside_cells, rng)
    path = plan(level, start, goal, config, config.min_geodesic)
    return Proposal(
        level, path, float(rng.uniform(-np.pi, np.pi)), None, goal, random_yaws(rng, config.view_attempts), True,
        region_ctx.region, (region_ctx.entrances[k].id,),
    )


def propose_exit(context: SceneContext, config: SamplingConfig, rng: np.random.Generator) -> Proposal:
    region_ctx = _pick_region(context, rng, 1)
    level = context.level(region_ctx.level)
    k = int(rng.integers(len(region_ctx.entrances)))
    start = random_point(level.navmap, region_ctx.inside_cells, rng)
    goal = random_point(level.navmap, region_ctx.outside_near[k], rng)
    path = plan(level, start, goal, config, config.min_geodesic)
    start_yaw = float(rng.uniform(-np.pi, np.pi))  # drawn before the image headings
    image_xz, yaws = exit_view(region_ctx, level, path, start, config, rng)
    return Proposal(
        level, path, start_yaw, final_heading(path), image_xz, yaws, False, region_ctx.region,
        (region_ctx.entrances[k].id,),
    )


def exit_view(region_ctx, level, path, start, config: SamplingConfig, rng: np.random.Generator):
    """exit's goal image point and candidate headings (:attr:`SamplingConfig.exit_image`)."""
    if config.exit_image == "door":
        return door_view(region_ctx, level, path)
    return start, random_yaws(rng, config.view_attempts)


def path_samples(level, path) -> tuple[np.ndarray, np.ndarray]:
    """The path's x-z points every map cell or closer, (n, 2), and the segment each lies on, (n,)."""
    points = path.points
    seg = np.diff(points, axis=0)
    steps = np.maximum(np.ceil(np.linalg.norm(seg, axis=1) / level.navmap.resolution), 1).astype(int)
    samples = np.concatenate(
        [points[i] + seg[i] * np.linspace(0, 1, s, endpoint=False)[:, None] for i, s in enumerate(steps)] + [points[-1:]]
    )
    segment = np.concatenate([np.repeat(np.arange(len(steps)), steps), [len(steps) - 1]])
    return samples, segment


def crosses_region(region_ctx, level, path, entrance_a, entrance_b, config: SamplingConfig) -> bool:
    """The path enters the region near entrance A and leaves it near entrance B."""
    samples, _ = path_samples(level, path)
    inside = inside_region(region_ctx, level, samples)
    if not inside.any():
        return False
    first, last = samples[np.argmax(inside)], samples[len(inside) - 1 - np.argmax(inside[::-1])]
    tol = config.through_entrance_tolerance
    return (
        np.linalg.norm(first - entrance_a.center[[0, 2]]) <= tol
        and np.linalg.norm(last - entrance_b.center[[0, 2]]) <= tol
    )


def door_view(region_ctx, level, path) -> tuple[np.ndarray, np.ndarray]:
    """The goal image pose of the ``"door"`` rule (exit, goThrough): the path's last point
    inside the region, facing back into it (against the direction of travel there), as
    (x-z point, one-heading array). Rejects paths that never are inside."""
    samples, segment = path_samples(level, path)
    inside = inside_region(region_ctx, level, samples)
    if not inside.any():
        raise Rejected("path_misses_region")
    last = len(inside) - 1 - int(np.argmax(inside[::-1]))
    d = path.points[segment[last] + 1] - path.points[segment[last]]
    return samples[last].copy(), np.array([float(yaw_from_direction(-d[0], -d[1]))])


def gopast_view(path, config: SamplingConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """goPast's goal image point and candidate headings: at the path's middle (the paper's
    rule) or ``gopast_beyond`` metres before its end, facing the direction of travel ± jitter."""
    fraction = 0.5 if config.gopast_beyond is None else 1.0 - config.gopast_beyond / path.length
    point, travel_yaw = point_at_arc_length(path, fraction)
    return point, jittered_yaws(rng, travel_yaw, config.gopast_yaw_jitter_deg, config.view_attempts)


def gopast_min_length(config: SamplingConfig) -> float:
    """Shortest goPast path: ``gopast_min_geodesic``, plus ``gopast_beyond`` when the image is
    taken that far before the end (the landmark is then at least as far from the start)."""
    return config.gopast_min_geodesic + (config.gopast_beyond or 0.0)


def propose_gothrough(context: SceneContext, config: SamplingConfig, rng: np.random.Generator) -> Proposal:
    region_ctx = _pick_region(context, rng, 2)
    level = context.level(region_ctx.level)
    a, b = rng.choice(len(region_ctx.entrances), size=2, replace=False)
    entrance_a, entrance_b = region_ctx.entrances[a], region_ctx.entrances[b]
    start = random_point(level.navmap, region_ctx.outside_near[a], rng)
    end = random_point(level.navmap, region_ctx.outside_near[b], rng)
    path = plan(level, start, end, config, config.min_geodesic)
    if not crosses_region(region_ctx, level, path, entrance_a, entrance_b, config):
        raise Rejected("path_misses_region")
    image_xz, yaws = gothrough_view(region_ctx, level, path, config, rng)
    return Proposal(
        level, path, float(rng.uniform(-np.pi, np.pi)), final_heading(path), image_xz, yaws, False,
        region_ctx.region, (entrance_a.id, entrance_b.id),
    )


def gothrough_view(region_ctx, level, path, config: SamplingConfig, rng: np.random.Generator):
    """goThrough's goal image point and candidate headings (:attr:`SamplingConfig.gothrough_image`)."""
    if config.gothrough_image == "door":
        return door_view(region_ctx, level, path)
    middle, travel_yaw = point_at_arc_length(path, 0.5)
    return middle, jittered_yaws(rng, travel_yaw, config.gothrough_yaw_jitter_deg, config.view_attempts)


PROPOSERS = {
    "goTo": propose_goto,
    "goPast": propose_gopast,
    "goInto": propose_gointo,
    "goThrough": propose_gothrough,
    "exit": propose_exit,
}
assert tuple(PROPOSERS) == ACTIONS


def check_action(action: str) -> str:
    """The action name, or an error listing the valid ones."""
    if action not in PROPOSERS:
        raise InputError(f"unknown action {action!r}; expected one of {', '.join(ACTIONS)}")
    return action


def eligibility_problem(context: SceneContext, action: str) -> str | None:
    """Why a scene cannot give episodes of ``action`` at all (skip it), or None."""
    if not context.levels:
        return "no navigable floor"
    if action not in REGION_ACTIONS:
        return None
    if not context.scene.regions:
        return f"no regions ({action} needs regions with entrances)"
    need = 2 if action == "goThrough" else 1
    if not context.regions_with(need):
        return f"no region with {need} or more entrances ({action} needs them)"
    return None


def sample_episodes(
    context: SceneContext,
    action: str,
    count: int,
    first_episode_id: int,
    seed: int,
    config: SamplingConfig = SamplingConfig(),
    expert_config: ExpertConfig = ExpertConfig(),
    progress=None,
) -> tuple[list, Counter]:
    """``count`` episodes of ``action`` with ids from ``first_episode_id``, all randomness
    from ``seed``. Returns (records, rejection counts). ``progress(n)`` is called per
    accepted episode when given. Raises :class:`SamplingError` past the proposal budget."""
    propose = PROPOSERS[check_action(action)]
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    stats: Counter = Counter()
    records = []
    budget = count * config.max_proposals_per_episode
    proposals = 0
    while len(records) < count:
        if proposals >= budget:
            top = ", ".join(f"{k} {v}" for k, v in stats.most_common(4))
            raise SamplingError(
                f"scene {context.scene.scene_id}: only {len(records)} of {count} {action} episodes after "
                f"{proposals} proposals (rejections: {top})"
            )
        proposals += 1
        try:
            proposal = propose(context, config, rng)
            record = complete(
                context, proposal, config, expert_config, rng, stats, first_episode_id + len(records), action, seed
            )
        except Rejected as rejection:
            stats[rejection.reason] += 1
            continue
        records.append(record)
        if progress is not None:
            progress(1)
    return records, stats
