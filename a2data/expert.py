"""The expert follower: the discrete action list that walks a shortest path.

It drives the agent with exactly the simulator's motion model
(:func:`a2data.sim.forward_xz` and :func:`a2data.sim.turn`, what
:func:`a2data.sim.apply_action` runs), so replaying its actions in a
:class:`~a2data.sim.Simulator` reproduces its poses bit for bit.

Per step (pure pursuit on the path; line of sight and collisions are the navigable
map's point tests, made cheap by its clearance field):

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

from .agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, AgentConfig, wrap_angle, wrap_angle_float, yaw_from_direction
from .errors import InputError
from .navmap import NavMap
from .paths import PathFinder, Polyline
from .sim import LEFT, RIGHT, forward_xz, turn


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
    None when that takes more than ``agent.max_steps`` actions or re-planning fails."""
    return _Follower(navmap, pathfinder, path, float(wrap_angle(start_yaw)), agent, config).run(goal_yaw)


class _Follower:
    """One run of :func:`follow_path`: the pose as plain floats, stepped with
    :func:`a2data.sim.forward_xz` and :func:`a2data.sim.turn` (the simulator's motion
    model), and the look-ahead aim kept while the agent turns on the spot."""

    def __init__(self, navmap: NavMap, pathfinder: PathFinder, path: Polyline, yaw: float, agent: AgentConfig,
                 config: ExpertConfig):
        self.navmap, self.pathfinder, self.agent, self.config = navmap, pathfinder, agent, config
        self.goal = (float(path.points[-1, 0]), float(path.points[-1, 1]))
        self.x, self.z, self.yaw = float(path.points[0, 0]), float(path.points[0, 1]), yaw
        self.actions: list[int] = []
        self.poses = [(self.x, self.z, yaw)]
        self.replans = 0
        # aim candidates at lookahead·(1, (n−1)/n, …, 1/n), farthest first
        fractions = np.arange(config.lookahead_samples, 0, -1) / config.lookahead_samples
        self.lookaheads = [config.lookahead * f for f in fractions.tolist()]
        # detour headings in the order they are tried: 0, +1, −1, +2, −2, …
        self.heading_order = sorted(range(-config.detour_turns, config.detour_turns + 1), key=lambda k: (abs(k), -k))
        # the forward step the heading choice tested, reused by the MOVE_FORWARD that follows it
        self._planned_move: tuple[float, float, float] | None = None
        self._follow(path)

    def _follow(self, path: Polyline) -> None:
        self.path, self.s, self.best_remaining, self.stalled = path, 0.0, math.inf, 0
        self._aim_key: tuple[float, float, float] | None = None  # (x, z, s) the kept aim was found at
        self._aim_yaw: float | None = None

    def act(self, action: int) -> None:
        if action == MOVE_FORWARD:
            planned = self._planned_move
            if planned is not None and planned[2] == self.yaw:
                self.x, self.z = planned[0], planned[1]
            else:
                self.x, self.z, _ = forward_xz(self.navmap, self.x, self.z, self.yaw, self.agent)
        elif action == TURN_LEFT:
            self.yaw = turn(self.yaw, LEFT, self.agent)
        elif action == TURN_RIGHT:
            self.yaw = turn(self.yaw, RIGHT, self.agent)
        self._planned_move = None
        self.actions.append(action)
        self.poses.append((self.x, self.z, self.yaw))

    def replan(self) -> bool:
        self.replans += 1
        if self.replans > self.config.max_replans:
            return False
        new_path = self.pathfinder.shortest_path(np.array([self.x, self.z]), np.array(self.goal))
        if new_path is None:
            return False
        self._follow(new_path)
        return True

    def run(self, goal_yaw: float | None) -> ExpertResult | None:
        agent, config = self.agent, self.config
        half_turn = math.radians(agent.turn_deg) / 2
        heading_tolerance = math.radians(config.heading_tolerance_deg)
        gx, gz = self.goal
        while len(self.actions) < agent.max_steps:
            if math.hypot(gx - self.x, gz - self.z) <= config.goal_tolerance:
                if goal_yaw is not None:
                    error = wrap_angle_float(goal_yaw - self.yaw)
                    direction = TURN_LEFT if error > 0 else TURN_RIGHT
                    if abs(error) > heading_tolerance and abs(wrap_angle_float(error - math.copysign(2 * half_turn, error))) < abs(error):
                        self.act(direction)
                        continue
                    if abs(error) > heading_tolerance:
                        return None
                self.act(STOP)
                break

            self.s, off_path = self.path.project(self.x, self.z, self.s, config.projection_window)
            remaining = self.path.arc_lengths[-1] - self.s + off_path
            if remaining < self.best_remaining - config.min_progress:
                self.best_remaining, self.stalled = remaining, 0
            else:
                self.stalled += 1
                if self.stalled > config.stall_steps:
                    if not self.replan():
                        return None
                    continue

            desired = self.aim_yaw()
            if desired is None:
                if not self.replan():
                    return None
                continue
            error = wrap_angle_float(desired - self.yaw)
            if abs(error) > half_turn:
                self.act(TURN_LEFT if error > 0 else TURN_RIGHT)
                continue

            turns = self.best_heading()
            if turns is None:
                if not self.replan():
                    return None
                continue
            move = self._planned_move
            for _ in range(abs(turns)):
                self.act(TURN_LEFT if turns > 0 else TURN_RIGHT)
                self._planned_move = move
            self.act(MOVE_FORWARD)
        else:
            return None
        return self.result()

    def result(self) -> ExpertResult | None:
        if len(self.actions) > self.agent.max_steps:
            return None
        poses = np.array(self.poses)
        positions_xz = poses[:, :2]
        heights = self.navmap.height_at(positions_xz)
        positions_3d = np.stack([positions_xz[:, 0], heights, positions_xz[:, 1]], axis=1)
        return ExpertResult(
            actions=np.array(self.actions, np.int8),
            positions=positions_3d,
            yaws=poses[:, 2].copy(),
            final_position=positions_3d[-1].copy(),
            final_yaw=float(poses[-1, 2]),
            replans=self.replans,
        )

    def aim_yaw(self) -> float | None:
        """Yaw towards the farthest in-sight look-ahead point on the path, or None when none
        is in sight. The same pose and arc length give the same aim: turning on the spot
        does not look again."""
        key = (self.x, self.z, self.s)
        if key != self._aim_key:
            aim = self._aim()
            self._aim_key = key
            self._aim_yaw = None if aim is None else float(yaw_from_direction(aim[0] - self.x, aim[1] - self.z))
        return self._aim_yaw

    def _aim(self) -> tuple[float, float] | None:
        """The farthest look-ahead point in sight: ``NavMap.segment_free`` from the agent to
        each candidate, sampled as it samples them all at once (one count of points, set by
        the longest), tested farthest first."""
        x, z, s, path = self.x, self.z, self.s, self.path
        candidates = [path.at(s + ahead)[:2] for ahead in self.lookaheads]
        deltas = [(cx - x, cz - z) for cx, cz in candidates]
        longest = max(math.sqrt(dx * dx + dz * dz) for dx, dz in deltas)
        fractions = _segment_fractions(max(int(math.ceil(longest / (self.navmap.resolution / 4))) + 1, 2))
        field = self.navmap.clearance_field
        for candidate, (dx, dz) in zip(candidates, deltas):
            if field.samples_free(x, z, dx, dz, fractions):
                return candidate
        return None

    def best_heading(self) -> int | None:
        """Signed number of turns (+ left) before a forward step: 0 when moving straight on is
        free and shortens the remaining path, else the free heading within ``detour_turns``
        turns that leaves the least remaining path (``(L − s') + |p' − P(s')|``), even when
        that is no shorter (the stall counter then triggers a re-plan). None if all are blocked.
        The chosen heading's step is kept in ``_planned_move``."""
        here = self._remaining(self.x, self.z)
        yaws = {0: self.yaw}  # headings reached by repeated turn() calls, as the executed turns give
        best, best_remaining = None, math.inf
        for turns in self.heading_order:
            if turns not in yaws:
                step = LEFT if turns > 0 else RIGHT
                yaws[turns] = turn(yaws[turns - step], step, self.agent)
            x, z, collided = forward_xz(self.navmap, self.x, self.z, yaws[turns], self.agent)
            if collided:
                continue
            remaining = self._remaining(x, z)
            if turns == 0 and remaining < here:
                self._planned_move = (x, z, yaws[turns])
                return 0
            if remaining < best_remaining:
                best, best_remaining = turns, remaining
                self._planned_move = (x, z, yaws[turns])
        return best

    def _remaining(self, x: float, z: float) -> float:
        """Path length left from ``(x, z)``: to its projection on the path, then along it."""
        s_new, off_path = self.path.project(x, z, self.s, self.config.projection_window)
        return self.path.arc_lengths[-1] - s_new + off_path


@lru_cache(maxsize=256)
def _segment_fractions(samples: int) -> tuple[float, ...]:
    """``np.linspace(0, 1, samples)``: the sample fractions of ``NavMap.segment_free``."""
    return tuple(np.linspace(0.0, 1.0, samples).tolist())
