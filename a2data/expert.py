"""The expert follower: the discrete action list that walks a shortest path.

It drives the agent with exactly the simulator's motion model
(:func:`a2data.sim.apply_action`), so replaying its actions in a
:class:`~a2data.sim.Simulator` reproduces its poses bit for bit.

Per step (pure pursuit on the path, no distance fields):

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

import bisect
import math
from dataclasses import dataclass

import numpy as np

from .agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, AgentConfig, wrap_angle, yaw_from_direction
from .errors import InputError
from .navmap import NavMap
from .paths import Path, PathFinder
from .sim import LEFT, RIGHT, apply_action, forward_step, turn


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


class _Track:
    """A path with cumulative arc lengths, for projection and look-ahead points.

    Paths have a handful of segments, so plain Python floats beat numpy's per-call cost here.
    """

    def __init__(self, path: Path):
        points = np.asarray(path.points, np.float64)
        self.xs, self.zs = points[:, 0].tolist(), points[:, 1].tolist()
        self.seg_len = np.linalg.norm(np.diff(points, axis=0), axis=1).tolist()
        self.arc = [0.0] + np.cumsum(self.seg_len).tolist()
        self.length = self.arc[-1]

    def project(self, xz: np.ndarray, s_from: float, window: float) -> tuple[float, float]:
        """Arc length in [s_from, s_from + window] of the closest path point, and its distance."""
        px, pz = float(xz[0]), float(xz[1])
        s_to = min(s_from + window, self.length)
        best_s, best_d = s_from, math.inf
        for i, length in enumerate(self.seg_len):
            a0, a1 = self.arc[i], self.arc[i + 1]
            if a1 < s_from or a0 > s_to:
                continue
            dx, dz = self.xs[i + 1] - self.xs[i], self.zs[i + 1] - self.zs[i]
            t = ((px - self.xs[i]) * dx + (pz - self.zs[i]) * dz) / (length * length) if length > 0 else 0.0
            s = min(max(a0 + min(max(t, 0.0), 1.0) * length, s_from), s_to)
            x, z = self.at(s)
            d = math.hypot(px - x, pz - z)
            if d < best_d:
                best_s, best_d = s, d
        return best_s, best_d

    def at(self, s: float) -> tuple[float, float]:
        """Point (x, z) at arc length ``s`` (clamped to the path)."""
        s = min(max(s, 0.0), self.length)
        i = min(max(bisect.bisect_right(self.arc, s) - 1, 0), len(self.seg_len) - 1)
        t = (s - self.arc[i]) / self.seg_len[i] if self.seg_len[i] > 0 else 0.0
        t = min(max(t, 0.0), 1.0)
        return (self.xs[i] + t * (self.xs[i + 1] - self.xs[i]), self.zs[i] + t * (self.zs[i + 1] - self.zs[i]))


def follow_path(
    navmap: NavMap,
    pathfinder: PathFinder,
    path: Path,
    start_yaw: float,
    goal_yaw: float | None = None,
    agent: AgentConfig = AgentConfig(),
    config: ExpertConfig = ExpertConfig(),
) -> ExpertResult | None:
    """Actions that walk ``path`` from its first point facing ``start_yaw`` to within
    ``config.goal_tolerance`` of its last (then face ``goal_yaw`` if given) and STOP.
    None when that takes more than ``agent.max_steps`` actions or re-planning fails."""
    half_turn = math.radians(agent.turn_deg) / 2
    heading_tolerance = math.radians(config.heading_tolerance_deg)
    goal = np.asarray(path.points[-1], np.float64)
    position = np.asarray(path.points[0], np.float64).copy()
    yaw = float(wrap_angle(start_yaw))
    track = _Track(path)
    s, replans = 0.0, 0
    best_remaining, stalled = math.inf, 0
    actions: list[int] = []
    positions, yaws = [position], [yaw]

    def act(action: int) -> None:
        nonlocal position, yaw
        position, yaw, _ = apply_action(navmap, position, yaw, action, agent)
        actions.append(action)
        positions.append(position)
        yaws.append(yaw)

    def replan() -> bool:
        nonlocal track, s, replans, best_remaining, stalled
        replans += 1
        if replans > config.max_replans:
            return False
        new_path = pathfinder.shortest_path(position, goal)
        if new_path is None:
            return False
        track, s, best_remaining, stalled = _Track(new_path), 0.0, math.inf, 0
        return True

    while len(actions) < agent.max_steps:
        if math.hypot(goal[0] - position[0], goal[1] - position[1]) <= config.goal_tolerance:
            if goal_yaw is not None:
                error = float(wrap_angle(goal_yaw - yaw))
                direction = TURN_LEFT if error > 0 else TURN_RIGHT
                if abs(error) > heading_tolerance and abs(wrap_angle(error - math.copysign(2 * half_turn, error))) < abs(error):
                    act(direction)
                    continue
                if abs(error) > heading_tolerance:
                    return None
            act(STOP)
            break

        s, off_path = track.project(position, s, config.projection_window)
        remaining = track.length - s + off_path
        if remaining < best_remaining - config.min_progress:
            best_remaining, stalled = remaining, 0
        else:
            stalled += 1
            if stalled > config.stall_steps:
                if not replan():
                    return None
                continue

        aim = _aim(navmap, track, position, s, config)
        if aim is None:
            if not replan():
                return None
            continue
        desired = float(yaw_from_direction(aim[0] - position[0], aim[1] - position[1]))
        error = float(wrap_angle(desired - yaw))
        if abs(error) > half_turn:
            act(TURN_LEFT if error > 0 else TURN_RIGHT)
            continue

        turns = _best_heading(navmap, track, position, yaw, s, agent, config)
        if turns is None:
            if not replan():
                return None
            continue
        for _ in range(abs(turns)):
            act(TURN_LEFT if turns > 0 else TURN_RIGHT)
        act(MOVE_FORWARD)
    else:
        return None

    if len(actions) > agent.max_steps:
        return None
    positions_xz = np.array(positions)
    heights = navmap.height_at(positions_xz)
    positions_3d = np.stack([positions_xz[:, 0], heights, positions_xz[:, 1]], axis=1)
    return ExpertResult(
        actions=np.array(actions, np.int8),
        positions=positions_3d,
        yaws=np.array(yaws, np.float64),
        final_position=positions_3d[-1].copy(),
        final_yaw=float(yaws[-1]),
        replans=replans,
    )


def _aim(navmap: NavMap, track: _Track, position: np.ndarray, s: float, config: ExpertConfig) -> np.ndarray | None:
    """Farthest in-sight look-ahead point on the path, or None when none is in sight."""
    fractions = np.arange(config.lookahead_samples, 0, -1) / config.lookahead_samples
    candidates = np.array([track.at(s + config.lookahead * f) for f in fractions.tolist()])
    visible = navmap.segment_free(np.broadcast_to(position, candidates.shape), candidates)
    if not visible.any():
        return None
    return candidates[int(np.argmax(visible))]


def _best_heading(
    navmap: NavMap, track: _Track, position: np.ndarray, yaw: float, s: float, agent: AgentConfig, config: ExpertConfig
) -> int | None:
    """Signed number of turns (+ left) before a forward step: 0 when moving straight on is
    free and shortens the remaining path, else the free heading within ``detour_turns``
    turns that leaves the least remaining path (``(L − s') + |p' − P(s')|``), even when
    that is no shorter (the stall counter then triggers a re-plan). None if all are blocked."""
    here = _remaining(track, position, s, config)
    # headings reached by repeated turn() calls, exactly as the executed turns will give
    headings = {0: yaw}
    for k in range(1, config.detour_turns + 1):
        headings[k] = turn(headings[k - 1], LEFT, agent)
        headings[-k] = turn(headings[-k + 1], RIGHT, agent)
    best, best_remaining = None, math.inf
    for turns in sorted(headings, key=lambda k: (abs(k), -k)):
        new_position, collided = forward_step(navmap, position, headings[turns], agent)
        if collided:
            continue
        remaining = _remaining(track, new_position, s, config)
        if turns == 0 and remaining < here:
            return 0
        if remaining < best_remaining:
            best, best_remaining = turns, remaining
    return best


def _remaining(track: _Track, position: np.ndarray, s: float, config: ExpertConfig) -> float:
    """Path length left from ``position``: to its projection on the path, then along it."""
    s_new, off_path = track.project(position, s, config.projection_window)
    return track.length - s_new + off_path
