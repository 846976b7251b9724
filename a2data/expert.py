"""The expert follower: the discrete action list that walks a shortest path.

It drives the agent with exactly the simulator's motion model
(:func:`a2data.sim.forward_xz` and :func:`a2data.sim.turn`, what
:func:`a2data.sim.apply_action` runs), so replaying its actions in a
:class:`~a2data.sim.Simulator` reproduces its poses bit for bit.

Per step (pure pursuit on the path; line of sight and collisions are the navigable
map's point tests, made cheap by its clearance field; the loop runs compiled,
:func:`a2data.pursuit.follow`):

1. Within ``goal_tolerance`` of the path end: turn towards ``goal_yaw`` (when given)
   until within ``heading_tolerance_deg``, then STOP.
2. Project the agent onto the path (arc length ``s``, never going back) and aim at the
   farthest of a few points at ``s + lookahead·(1, …, 1/n)`` that is in sight.
3. Heading off by more than half a turn → turn towards the aim. Otherwise move
   forward; if that collides or does not shorten the remaining path
   ``(L − s) + distance to the path``, take the neighbouring heading (up to
   ``detour_turns`` turns either way) whose forward step is free and leaves the least.
4. No progress along the path for ``stall_steps`` steps, or no free move at all →
   re-plan from the current position with the :class:`~a2data.paths.PathFinder`.

The follower gives up (returns None; the caller rejects the episode) after
``max_replans`` re-plans or when the action list would exceed ``agent.max_steps``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .agent import AgentConfig, wrap_angle
from .errors import InputError
from .navmap import NavMap
from .paths import PathFinder, Polyline
from .sim import substep_fractions


@dataclass(frozen=True)
class ExpertConfig:
    """How the expert follows a path."""

    goal_tolerance: float = 0.2
    """STOP once within this Euclidean distance (m) of the path end; keep it below
    ``AgentConfig.success_distance`` so expert episodes are successes."""
    heading_tolerance_deg: float = 15.0
    """Before STOP, turn until within this angle of the goal yaw (when one is given).
    At least half of ``AgentConfig.turn_deg``, else it may be unreachable."""
    lookahead: float = 0.5
    """Arc length (m) ahead of the agent's projection on the path it aims at."""
    lookahead_samples: int = 4
    """Aim candidates at lookahead·(1, (n−1)/n, …, 1/n); the farthest in sight is used."""
    projection_window: float = 1.0
    """The projection onto the path searches this far (m) beyond the current arc length,
    so a path that doubles back is not short-cut."""
    detour_turns: int = 2
    """When the straight move is blocked, headings up to this many turns either way are tried."""
    stall_steps: int = 16
    """Re-plan after this many steps without ``min_progress`` along the path."""
    min_progress: float = 0.05
    """Decrease (m) of the remaining distance that counts as progress."""
    max_replans: int = 3
    """Give up after this many re-plans."""

    def __post_init__(self) -> None:
        for name in ("goal_tolerance", "heading_tolerance_deg", "lookahead", "projection_window", "min_progress"):
            if getattr(self, name) <= 0:
                raise InputError(f"ExpertConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("lookahead_samples", "stall_steps"):
            if getattr(self, name) < 1:
                raise InputError(f"ExpertConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.detour_turns < 0 or self.max_replans < 0:
            raise InputError("ExpertConfig.detour_turns and max_replans must be >= 0")


@dataclass(frozen=True)
class ExpertResult:
    """The expert's actions and the poses they visit.

    actions : (k,) int8, the last is STOP.
    positions : (k + 1, 3) float64 feet positions before the first and after each action.
    yaws : (k + 1,) float64.
    """

    actions: np.ndarray
    positions: np.ndarray
    yaws: np.ndarray
    final_position: np.ndarray
    final_yaw: float
    replans: int = 0


def follow_path(
    navmap: NavMap,
    pathfinder: PathFinder,
    path: Polyline,
    start_yaw: float,
    goal_yaw: float | None = None,
    agent: AgentConfig = AgentConfig(),
    config: ExpertConfig = ExpertConfig(),
) -> ExpertResult | None:
    """Actions that walk ``path`` from its first point facing ``start_yaw`` to within
    ``config.goal_tolerance`` of its last (then face ``goal_yaw`` if given) and STOP.
    None when that takes more than ``agent.max_steps`` actions or re-planning fails.

    The steps run compiled (:func:`a2data.pursuit.follow`); this function re-plans when the
    loop asks it to."""
    return follow_paths(navmap, pathfinder, [path], start_yaw, goal_yaw, agent, config)


def follow_paths(
    navmap: NavMap,
    pathfinder: PathFinder,
    paths: list[Polyline],
    start_yaw: float,
    goal_yaw: float | None = None,
    agent: AgentConfig = AgentConfig(),
    config: ExpertConfig = ExpertConfig(),
) -> ExpertResult | None:
    """One action list that walks ``paths`` in turn (each starting where the one before
    ends): to within ``goal_tolerance`` of each path's end, with one STOP after the last.

    A VLN chain's reference path may pass close to its own end, or to a later sub-goal,
    before it gets there (go into a room, then back out past where it started): followed
    as one path, the expert would STOP or cut across at the first approach and skip the
    sub-goals in between. Followed sub-path by sub-path, it reaches every sub-goal."""
    from .pursuit import REPLAN, STOPPED, follow

    field = navmap.clearance_field
    # the detour turns and the move of the last step may pass max_steps by detour_turns + 1
    capacity = agent.max_steps + config.detour_turns + 1
    actions = np.empty(capacity, np.int8)
    poses = np.empty((capacity + 1, 3))  # x, z, yaw before the first and after each action
    poses[0] = paths[0].points[0, 0], paths[0].points[0, 1], float(wrap_angle(start_yaw))
    rules = _rules(agent, config)
    count = replans = 0
    for k, path in enumerate(paths):
        last = k == len(paths) - 1
        goal = path.points[-1].copy()
        yaw = goal_yaw if last else None
        while True:
            outcome, count = follow(field.radius_cells, field.gap_cells, field.x0, field.z0, field.resolution,
                                    *path.arc_tables, float(goal[0]), float(goal[1]),
                                    0.0 if yaw is None else float(yaw), yaw is not None, *rules,
                                    actions, poses, count)
            if outcome != REPLAN:
                break
            replans += 1
            if replans > config.max_replans:
                return None
            path = pathfinder.shortest_path(poses[count, :2].copy(), goal)
            if path is None:
                return None
        if outcome != STOPPED:
            return None
        if not last:  # the STOP ends only the last path; its pose is the pose before it
            count -= 1
    poses = poses[:count + 1]
    heights = navmap.height_at(poses[:, :2])
    positions_3d = np.stack([poses[:, 0], heights, poses[:, 1]], axis=1)
    return ExpertResult(
        actions=actions[:count].copy(),
        positions=positions_3d,
        yaws=poses[:, 2].copy(),
        final_position=positions_3d[-1].copy(),
        final_yaw=float(poses[-1, 2]),
        replans=replans,
    )


@lru_cache(maxsize=16)
def _rules(agent: AgentConfig, config: ExpertConfig) -> tuple:
    """The numbers of :func:`a2data.pursuit.follow` after the path and goal, in radians and
    metres: goal tolerance, heading tolerance, half a turn, a turn, the forward step and its
    collision sample fractions (:func:`a2data.sim.substep_fractions`), the look-aheads
    (farthest first), the projection window, the detour headings in the order tried
    (0, +1, −1, +2, −2, …), the stall steps, the least progress and the step limit."""
    turn_angle = math.radians(agent.turn_deg)
    # aim candidates at lookahead·(1, (n−1)/n, …, 1/n), farthest first
    fractions = np.arange(config.lookahead_samples, 0, -1) / config.lookahead_samples
    lookaheads = np.array([config.lookahead * f for f in fractions.tolist()])
    order = np.array(sorted(range(-config.detour_turns, config.detour_turns + 1), key=lambda k: (abs(k), -k)), np.int64)
    for array in (lookaheads, order):
        array.setflags(write=False)
    return (config.goal_tolerance, math.radians(config.heading_tolerance_deg), turn_angle / 2, turn_angle,
            agent.forward_step, substep_fractions(agent.forward_step, agent.collision_substep), lookaheads,
            config.projection_window, order, config.stall_steps, config.min_progress, agent.max_steps)
