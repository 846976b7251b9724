"""The expert's action from any pose towards a fixed goal: the labels DAgger asks for.

At every state a learner visits, the expert re-plans from the agent's pose to the
episode's goal and takes the follower's next action. Re-running the follower
(:func:`a2data.expert.follow_path` on a fresh :meth:`~a2data.paths.PathFinder.shortest_path`)
costs ≈ 2.7 ms of CPU a query on generated houses (``benchmarks/dagger_speed.py``), more
than rendering the frame. So per goal (per episode) this module caches what makes a query
a handful of vectorised look-ups (≈ 0.15 ms; the field ≈ 11 ms once per episode):

* :class:`GoalField` — the geodesic distance (m) to the goal on every navigable cell:
  a Dijkstra over the cells with 16 neighbours (the 8 of a king and 8 knight moves, each
  only through navigable cells, so at most ≈ 3 % longer than the true geodesic), and the
  exact Euclidean distance on the cells within ``exact_radius`` that see the goal. It
  holds every shortest path to the goal at once: reading it around a pose is the re-plan.
  The cell graph is built once per map (:class:`CellGraph`).
* the episode's recorded expert trajectory (:meth:`ExpertQuery.with_trajectory`): on
  one of its poses, the label is the recorded action, i.e. the follower's own decision.

Elsewhere the follower's rules (:class:`~a2data.expert.ExpertConfig` numbers) on the field:

1. Within ``goal_tolerance`` of the goal: turn towards ``goal_yaw`` while that brings the
   heading closer and it is off by more than ``heading_tolerance_deg``; then STOP.
2. Aim: of ``aim_directions`` points at ``lookahead`` around the agent (and the goal when it
   is nearer), the in-sight one (:meth:`NavMap.segment_free`) with the least distance to go.
3. Of the headings the agent can face (its yaw plus whole turns), those whose forward
   step is free and shortens the distance to go; the one nearest the aim (ties: the one
   that shortens it most). None shortens it: the free one that leaves the least. Facing
   it: MOVE_FORWARD, else turn towards it the short way. The choice depends on the
   position only, so the turns that reach it are not undone by the next query.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import dijkstra

from .agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, AgentConfig, heading_vector, libm, wrap_angle, yaw_from_direction
from .errors import InputError
from .expert import ExpertConfig
from .navmap import NavMap
from .paths import SIXTEEN_NEIGHBOURS, cell_graph
from .sim import replay_actions

@dataclass(frozen=True)
class ExpertQueryConfig:
    """How the distance field and the per-pose decision are made (the follower's own
    numbers come from :class:`~a2data.expert.ExpertConfig`)."""

    exact_radius: float = 1.5
    """Cells within this distance (m) of the goal that see it get the exact Euclidean distance."""
    aim_directions: int = 36
    """Aim candidates on the look-ahead circle (every 10° by default)."""

    def __post_init__(self) -> None:
        if self.exact_radius < 0 or self.aim_directions < 4:
            raise InputError("ExpertQueryConfig: exact_radius must be >= 0 and aim_directions >= 4")


class CellGraph:
    """The navigable cells of a map as a 16-neighbour graph (built once per map)."""

    def __init__(self, navmap: NavMap):
        self.navmap = navmap
        self.graph, self.index, self.cells = cell_graph(navmap.navigable, navmap.resolution, SIXTEEN_NEIGHBOURS)

    def field(self, goal_xz: np.ndarray, exact_radius: float) -> "GoalField":
        """Geodesic distance field to ``goal_xz`` (2,) (inf where unreachable)."""
        navmap = self.navmap
        goal = np.asarray(goal_xz, np.float64).reshape(2)
        distance = np.full(navmap.shape, np.inf)
        row, col = navmap.xz_to_cells(goal[None])[0]
        h, w = navmap.shape
        if 0 <= row < h and 0 <= col < w and self.index[row, col] >= 0:
            source = int(self.index[row, col])
            grid = dijkstra(self.graph, directed=False, indices=source)
            centres = navmap.cells_to_xz(self.cells)
            # the start cell's centre is not the goal: offset by the goal's distance from it
            grid = grid + float(np.linalg.norm(centres[source] - goal))
            euclid = np.linalg.norm(centres - goal, axis=1)
            near = np.nonzero((euclid <= exact_radius) & np.isfinite(grid))[0]
            if len(near):
                seen = navmap.segment_free(np.broadcast_to(goal, (len(near), 2)), centres[near], step=navmap.resolution / 2)
                grid[near[seen]] = np.minimum(grid[near[seen]], euclid[near[seen]])
            distance[self.cells[:, 0], self.cells[:, 1]] = grid
        return GoalField(navmap, goal, distance)


class GoalField:
    """Distance (m) to go from every cell of ``navmap`` to ``goal_xz``: ``distance`` (H, W)
    float64, inf off the goal's island and off the navigable cells."""

    def __init__(self, navmap: NavMap, goal_xz: np.ndarray, distance: np.ndarray):
        self.navmap, self.goal_xz, self.distance = navmap, np.asarray(goal_xz, np.float64).reshape(2), distance
        h, w = navmap.shape
        # padded by one cell (blocked, inf) so that one clipped index serves every look-up
        self._distance = np.full((h + 2, w + 2), np.inf)
        self._distance[1:-1, 1:-1] = distance
        self._navigable = np.zeros((h + 2, w + 2), bool)
        self._navigable[1:-1, 1:-1] = navmap.navigable

    def _flat(self, xz: np.ndarray) -> np.ndarray:
        """(n, 2) x-z → (n,) flat indices into the padded grids (off the map → the border)."""
        h, w = self._distance.shape
        m = self.navmap
        col = np.minimum(np.maximum(np.floor((xz[:, 0] - m.x0) / m.resolution) + 1, 0), w - 1)
        row = np.minimum(np.maximum(np.floor((xz[:, 1] - m.z0) / m.resolution) + 1, 0), h - 1)
        return (row * w + col).astype(np.intp)

    def at(self, xz: np.ndarray) -> np.ndarray:
        """(n, 2) x-z → (n,) distance to go of the containing cells (inf off the map)."""
        return self._distance.ravel()[self._flat(np.asarray(xz, np.float64).reshape(-1, 2))]

    def navigable(self, xz: np.ndarray) -> np.ndarray:
        """(n, 2) x-z → (n,) bool, as :meth:`NavMap.is_navigable`."""
        return self._navigable.ravel()[self._flat(np.asarray(xz, np.float64).reshape(-1, 2))]


def _pose_key(xz: np.ndarray, yaw: float) -> bytes:
    return np.array([xz[0], xz[1], yaw], np.float64).tobytes()


class ExpertQuery:
    """The expert of one episode: :meth:`action` from any pose of the goal's map."""

    def __init__(self, field: GoalField, goal_yaw: float | None, agent: AgentConfig = AgentConfig(),
                 expert: ExpertConfig = ExpertConfig(), config: ExpertQueryConfig = ExpertQueryConfig()):
        self.field, self.goal_yaw, self.agent, self.expert, self.config = field, goal_yaw, agent, expert, config
        self.navmap = field.navmap
        self.goal = field.goal_xz
        self._recorded: dict[bytes, int] = {}
        self.queries = 0
        self._half_turn = math.radians(agent.turn_deg) / 2
        # aim candidates: look-ahead circle points, each sampled as NavMap.segment_free does
        angles = np.arange(config.aim_directions) * (2 * math.pi / config.aim_directions)
        self._circle = expert.lookahead * np.stack([libm(math.cos, angles), libm(math.sin, angles)], axis=1)
        samples = int(np.ceil(expert.lookahead / (self.navmap.resolution / 4))) + 1
        self._aim_t = np.linspace(0.0, 1.0, samples)
        # headings yaw + k·turn, k = 0, 1, -1, 2, -2, ...; forward steps sampled as sim.forward_step does
        per_circle = int(round(360.0 / agent.turn_deg))
        self._ks = np.array(sorted(range(-(per_circle // 2) + 1, per_circle // 2 + 1), key=lambda k: (abs(k), -k)))
        substeps = max(int(math.ceil(agent.forward_step / agent.collision_substep)), 1)
        self._step_t = np.arange(substeps + 1) / substeps

    @classmethod
    def build(cls, graph: CellGraph, goal_xz: np.ndarray, goal_yaw: float | None, agent: AgentConfig = AgentConfig(),
              expert: ExpertConfig = ExpertConfig(), config: ExpertQueryConfig = ExpertQueryConfig()) -> "ExpertQuery":
        return cls(graph.field(goal_xz, config.exact_radius), goal_yaw, agent, expert, config)

    def with_trajectory(self, start_xz: np.ndarray, start_yaw: float, actions: np.ndarray) -> "ExpertQuery":
        """Remember the recorded expert trajectory: on its poses :meth:`action` returns its actions."""
        positions, yaws, _ = replay_actions(self.navmap, np.asarray(start_xz, np.float64)[:2], start_yaw,
                                            np.asarray(actions), self.agent)
        for i, action in enumerate(np.asarray(actions).tolist()):
            self._recorded.setdefault(_pose_key(positions[i, [0, 2]], float(yaws[i])), int(action))
        return self

    def action(self, position_xz: np.ndarray, yaw: float) -> int:
        """The expert's action at pose (x-z (2,), yaw rad)."""
        self.queries += 1
        p = np.asarray(position_xz, np.float64).reshape(2)
        yaw = float(yaw)
        recorded = self._recorded.get(_pose_key(p, yaw))
        if recorded is not None:
            return recorded
        if math.hypot(self.goal[0] - p[0], self.goal[1] - p[1]) <= self.expert.goal_tolerance:
            return self._final_action(yaw)
        field = self.field
        here = float(field.at(p[None])[0])
        if not np.isfinite(here):  # off the goal's island: nothing leads there
            return STOP
        aim = self._aim(p)
        headings = wrap_angle(yaw + self._ks * math.radians(self.agent.turn_deg))
        moves = self.agent.forward_step * heading_vector(headings)
        samples = p[None, None, :] + self._step_t[None, :, None] * moves[:, None, :]
        free = field.navigable(samples.reshape(-1, 2)).reshape(len(headings), -1).all(axis=1)
        left = np.where(free, field.at(p[None] + moves), np.inf)
        progress = left < here
        if progress.any():
            # nearest the aim in whole turns, then the most progress
            off_aim = np.round(np.abs(wrap_angle(headings - aim)) / (2 * self._half_turn))
            k = int(self._ks[int(np.argmin(np.where(progress, off_aim * 1e6 + left, np.inf)))])
        elif np.isfinite(left).any():
            k = int(self._ks[int(np.argmin(left))])
        else:
            return TURN_LEFT
        if k == 0:
            return MOVE_FORWARD
        return TURN_LEFT if k > 0 else TURN_RIGHT

    def _aim(self, p: np.ndarray) -> float:
        """Yaw towards the in-sight look-ahead point with the least distance to go."""
        points = p[None] + self._circle
        if math.hypot(self.goal[0] - p[0], self.goal[1] - p[1]) < self.expert.lookahead:
            points = np.concatenate([self.goal[None], points])
        samples = p[None, None, :] + self._aim_t[None, :, None] * (points - p)[:, None, :]
        seen = self.field.navigable(samples.reshape(-1, 2)).reshape(len(points), -1).all(axis=1)
        left = self.field.at(points)
        if seen.any():
            left = np.where(seen, left, np.inf)  # nothing in sight (a pinch): the least distance anyway
        target = points[int(np.argmin(left))]
        return float(yaw_from_direction(target[0] - p[0], target[1] - p[1]))

    def _final_action(self, yaw: float) -> int:
        """Within the goal tolerance: the follower's turns towards the goal heading, then STOP."""
        if self.goal_yaw is None:
            return STOP
        error = float(wrap_angle(self.goal_yaw - yaw))
        tolerance = math.radians(self.expert.heading_tolerance_deg)
        if abs(error) > tolerance and abs(wrap_angle(error - math.copysign(2 * self._half_turn, error))) < abs(error):
            return TURN_LEFT if error > 0 else TURN_RIGHT
        return STOP
