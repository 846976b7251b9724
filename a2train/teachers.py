"""Teachers for imitation: who says which action to take at a pose of an episode.

A teacher answers :meth:`action` at each pose the agent is at, in order (it may keep a
memory of the episode). Three of them, :data:`DEMONSTRATIONS`:

``recorded``
    The omniscient expert (:class:`a2data.expert_query.ExpertQuery`): the episode's
    recorded shortest path, re-planned on the full map from any other pose.
``scan`` (:class:`ScanTeacher`)
    Turns on the spot until :func:`goal_in_view` (at most one turn short of a full
    circle), then the expert.
``search`` (:class:`SearchTeacher`)
    Knows only what its own camera has shown it: an observed-map memory
    (:class:`ObservedMap`) filled by casting the camera's field of view over the
    top-down map at every pose. Until the goal image's camera position has come into its
    view it explores: first it looks around on the spot (as ``scan``), then it heads for
    the nearest *frontier* (an observed navigable cell next to one never observed),
    planning on the observed navigable cells only. Once the goal has been seen it is the
    expert (shortest path, turn to the goal heading, STOP).

Seeing on the map: a ray leaves the agent's position every fraction of a degree across
the horizontal field of view, up to ``view_range`` metres, and observes every cell it
crosses up to and including the first that is not navigable (a wall, furniture, or the
agent-radius margin along them); a not-navigable cell next to an observed floor cell is
observed too (whoever sees the floor up to a wall sees the wall, which the rays, spaced
apart, may pass between). That is what the camera shows of the floor, short of the floor
behind low furniture; the teacher never knows more than the student could.

:func:`teach` rolls a teacher out from a start pose (the demonstration of behaviour
cloning); DAgger asks the same teacher at every pose the learner visits, so its
memory travels with the episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from a2data.agent import STOP, TURN_LEFT, AgentConfig, heading_vector, wrap_angle, yaw_from_direction
from a2data.errors import InputError
from a2data.expert import ExpertConfig
from a2data.expert_query import ExpertQuery, GoalField
from a2data.navmap import NavMap
from a2data.paths import SIXTEEN_NEIGHBOURS, cell_graph
from a2data.sim import apply_action
from scipy.sparse.csgraph import dijkstra

#: Where imitation's expert actions come from.
DEMONSTRATIONS = ("recorded", "scan", "search")
#: The four neighbours whose being unobserved makes an observed navigable cell a frontier.
FOUR_NEIGHBOURS = ((-1, 0), (1, 0), (0, -1), (0, 1))


class Teacher(Protocol):
    def action(self, position_xz: np.ndarray, yaw: float) -> int: ...


def goal_in_view(navmap: NavMap, position_xz: np.ndarray, yaw: float, goal_xz: np.ndarray, agent: AgentConfig,
                 max_distance: float = 6.0, margin_deg: float = 10.0) -> bool:
    """True when the goal point is inside the camera's horizontal field of view (less
    ``margin_deg`` each side), at most ``max_distance`` metres away, with navigable floor
    all along the line to it (so no wall, and no furniture, in between)."""
    d = np.asarray(goal_xz, np.float64) - np.asarray(position_xz, np.float64)
    distance = float(np.hypot(*d))
    if distance > max_distance:
        return False
    if distance > 1e-9:
        off = abs(float(wrap_angle(yaw_from_direction(d[0], d[1]) - yaw)))
        if off > np.radians(agent.hfov_deg / 2 - margin_deg):
            return False
    return bool(navmap.segment_free(np.asarray(position_xz, np.float64)[None], np.asarray(goal_xz, np.float64)[None])[0])


def teach(teacher: Teacher, navmap: NavMap, start_xz: np.ndarray, start_yaw: float, agent: AgentConfig) -> np.ndarray:
    """(m,) int64: ``teacher``'s actions from the start pose, each applied with the motion
    model, until STOP or ``agent.max_steps`` actions."""
    position, yaw = np.asarray(start_xz, np.float64)[:2].copy(), float(start_yaw)
    actions: list[int] = []
    while len(actions) < agent.max_steps:
        action = teacher.action(position, yaw)
        actions.append(action)
        if action == STOP:
            break
        position, yaw, _ = apply_action(navmap, position, yaw, action, agent)
    return np.array(actions, np.int64)


class ScanTeacher:
    """TURN_LEFT while the goal is not in view (:func:`goal_in_view` of ``query``'s goal), at
    most one turn short of a full circle, then ``query``'s expert."""

    def __init__(self, query: ExpertQuery, agent: AgentConfig):
        self.query, self.agent = query, agent
        self.turns_left = int(round(360.0 / agent.turn_deg)) - 1
        self.scanning = True

    def action(self, position_xz: np.ndarray, yaw: float) -> int:
        if self.scanning and self.turns_left > 0 and not goal_in_view(self.query.navmap, position_xz, yaw,
                                                                      self.query.goal, self.agent):
            self.turns_left -= 1
            return TURN_LEFT
        self.scanning = False
        return self.query.action(position_xz, yaw)


def scan_demonstration(query: ExpertQuery, start_xz: np.ndarray, start_yaw: float, agent: AgentConfig) -> np.ndarray:
    """(m,) int64 actions of :class:`ScanTeacher` from the start pose (at most ``agent.max_steps``).

    A shortest path turns at once towards a goal the first view may not show; this
    demonstration looks first, the way a navigator without the map has to."""
    return teach(ScanTeacher(query, agent), query.navmap, start_xz, start_yaw, agent)


@dataclass(frozen=True)
class SearchConfig:
    """What the searching teacher sees and when it counts the goal as seen."""

    view_range: float = 6.0
    """Metres a view ray reaches (so the farthest the goal can be seen from, as :func:`goal_in_view`)."""
    ray_spacing: float = 0.5
    """Rays are spaced so that neighbours are at most this many cells apart at ``view_range``."""
    frontier_reach: float = 0.3
    """Metres from its target frontier at which the teacher turns instead: a frontier it stands on
    and still has not resolved is given up (cells next to it are then left alone)."""

    def __post_init__(self) -> None:
        if not (self.view_range > 0 and self.ray_spacing > 0 and self.frontier_reach > 0):
            raise InputError(f"SearchConfig: view_range, ray_spacing and frontier_reach must be > 0, got "
                             f"{self.view_range}, {self.ray_spacing} and {self.frontier_reach}")


class ObservedMap:
    """The cells of ``navmap`` an agent's camera has shown it so far, ``observed`` (H, W) bool.

    :meth:`observe` casts the field of view from a pose: each ray observes the cells it
    samples (every half cell) up to and including the first not-navigable one, out to
    ``config.view_range``; then the not-navigable 4-neighbours of the observed floor cells.
    ``known_free`` are the observed navigable cells; the map is never read anywhere else.
    """

    def __init__(self, navmap: NavMap, agent: AgentConfig, config: SearchConfig = SearchConfig()):
        self.navmap, self.agent, self.config = navmap, agent, config
        self.observed = np.zeros(navmap.shape, bool)
        fov = math.radians(agent.hfov_deg)
        rays = int(math.ceil(fov * config.view_range / (config.ray_spacing * navmap.resolution))) + 1
        self._offsets = np.linspace(-fov / 2, fov / 2, rays)
        self._t = np.arange(0.0, config.view_range + 1e-9, navmap.resolution / 2)

    @property
    def known_free(self) -> np.ndarray:
        """(H, W) bool: observed and navigable."""
        return self.observed & self.navmap.navigable

    def cast(self, position_xz: np.ndarray, yaws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rays from a position along ``yaws`` (r,) → (the (k, 2) cells they observe, (r,) the
        distance each travels before its first blocked sample, ``view_range`` when none)."""
        m = self.navmap
        h, w = m.shape
        p = np.asarray(position_xz, np.float64)
        steps = (self._t / m.resolution)[None, :]  # sample distances in cells
        direction = heading_vector(np.asarray(yaws, np.float64))
        cols = np.floor((p[0] - m.x0) / m.resolution + steps * direction[:, :1]).astype(np.intp)
        rows = np.floor((p[1] - m.z0) / m.resolution + steps * direction[:, 1:]).astype(np.intp)
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        rows, cols = np.where(inside, rows, 0), np.where(inside, cols, 0)
        blocked = ~(m.navigable[rows, cols] & inside)  # off the grid blocks
        first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), len(self._t))
        seen = (np.arange(len(self._t))[None] <= first[:, None]) & inside
        reach = np.where(first < len(self._t), self._t[np.minimum(first, len(self._t) - 1)], self.config.view_range)
        return np.stack([rows[seen], cols[seen]], axis=1), reach

    def observe(self, position_xz: np.ndarray, yaw: float, goal_xz: np.ndarray | None = None) -> bool:
        """Add the view from a pose; returns whether ``goal_xz`` is in it: within the field of
        view and ``view_range``, the ray straight at it unblocked up to it."""
        cells, _ = self.cast(position_xz, yaw + self._offsets)
        seen = False
        if goal_xz is not None:
            d = np.asarray(goal_xz, np.float64) - np.asarray(position_xz, np.float64)
            distance = float(np.hypot(*d))
            bearing = float(yaw_from_direction(d[0], d[1])) if distance > 1e-9 else float(yaw)
            if distance <= self.config.view_range and \
                    abs(float(wrap_angle(bearing - yaw))) <= math.radians(self.agent.hfov_deg / 2):
                straight, reach = self.cast(position_xz, np.array([bearing]))
                cells, seen = np.concatenate([cells, straight]), bool(reach[0] >= distance)
        fresh = np.zeros(self.observed.shape, bool)
        fresh[cells[:, 0], cells[:, 1]] = True
        self.observed |= fresh | (_four_neighbours(fresh & self.navmap.navigable) & ~self.navmap.navigable)
        return seen

    def frontiers(self) -> np.ndarray:
        """(H, W) bool: observed navigable cells with an unobserved 4-neighbour on the grid."""
        return self.known_free & _four_neighbours(~self.observed)


def _four_neighbours(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: cells with a 4-neighbour in ``mask`` (off the grid counts as outside it)."""
    h, w = mask.shape
    padded = np.zeros((h + 2, w + 2), bool)
    padded[1:-1, 1:-1] = mask
    out = np.zeros((h, w), bool)
    for dr, dc in FOUR_NEIGHBOURS:
        out |= padded[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
    return out


class SearchTeacher:
    """Explore the observed map's frontiers until the goal image's camera position is in view,
    then ``query``'s expert (see the module docstring).

    ``goal_image_xz`` (2,): where the goal image was taken, what the teacher looks for.
    :attr:`memory` is the observed map; :attr:`goal_seen` turns True at the first pose whose
    view holds the goal and stays so.
    """

    def __init__(self, query: ExpertQuery, goal_image_xz: np.ndarray, agent: AgentConfig,
                 config: SearchConfig = SearchConfig(), expert: ExpertConfig = ExpertConfig()):
        self.query, self.agent, self.config, self.expert = query, agent, config, expert
        self.goal_image_xz = np.asarray(goal_image_xz, np.float64).reshape(2)
        self.memory = ObservedMap(query.navmap, agent, config)
        self.given_up = np.zeros(query.navmap.shape, bool)
        self.goal_seen = False
        self.explored_steps = 0
        self.look_around = int(round(360.0 / agent.turn_deg)) - 1  # turns left of the first look around
        self._plan: _FrontierPlan | None = None

    def action(self, position_xz: np.ndarray, yaw: float) -> int:
        p = np.asarray(position_xz, np.float64).reshape(2)
        in_view = self.memory.observe(p, yaw, self.goal_image_xz)
        self.goal_seen = self.goal_seen or in_view
        if self.goal_seen:
            return self.query.action(p, yaw)
        self.explored_steps += 1
        if self.look_around > 0:
            self.look_around -= 1
            return TURN_LEFT
        action = self._explore(p, float(yaw))
        if action is None:  # nothing left to explore: every reachable cell has been seen, the map is known
            self.goal_seen = True
            return self.query.action(p, yaw)
        return action

    def _explore(self, p: np.ndarray, yaw: float) -> int | None:
        """The action towards the nearest frontier on the observed navigable cells; None when
        none is reachable. The distance field to the frontiers is planned anew when the
        frontier it leads to from here has been resolved or given up (a field planned on fewer
        observed cells still leads over observed cells only)."""
        navmap = self.query.navmap
        frontier = self.memory.frontiers() & ~self.given_up
        if not frontier.any():
            return None
        row, col = navmap.xz_to_cells(p[None])[0]
        target = self._plan.nearest[row, col] if self._plan is not None else -1
        if target < 0 or not frontier.flat[target]:
            self._plan = _FrontierPlan.make(replace(navmap, navigable=self.memory.known_free), frontier)
            target = self._plan.nearest[row, col]
            if target < 0:
                return None
        target_xz = navmap.cells_to_xz(np.array(np.unravel_index(target, navmap.shape)))
        if float(np.linalg.norm(target_xz - p)) <= self.config.frontier_reach:
            # standing at a frontier that is still one: look around, and do not come back for it
            cells = np.argwhere(frontier)
            given = cells[np.linalg.norm(navmap.cells_to_xz(cells) - p, axis=1) <= self.config.frontier_reach]
            self.given_up[given[:, 0], given[:, 1]] = True
            return TURN_LEFT
        field = GoalField(self._plan.known, target_xz, self._plan.distance)
        action = ExpertQuery(field, None, self.agent, self.expert).action(p, yaw)
        return TURN_LEFT if action == STOP else action


@dataclass(frozen=True)
class _FrontierPlan:
    """Distances (H, W) to the nearest of a set of frontier cells over the observed navigable
    cells (``known``, 16 neighbours), and which frontier (flat cell index, −1: none reachable)."""

    known: NavMap
    distance: np.ndarray
    nearest: np.ndarray

    @classmethod
    def make(cls, known: NavMap, frontier: np.ndarray) -> "_FrontierPlan":
        graph, index, cells = cell_graph(known.navigable, known.resolution, SIXTEEN_NEIGHBOURS)
        distance, _, source = dijkstra(graph, directed=False, indices=index[frontier], min_only=True,
                                       return_predecessors=True)
        grid = np.full(known.shape, np.inf)
        grid[cells[:, 0], cells[:, 1]] = distance
        nearest = np.full(known.shape, -1, np.int64)
        reached = source >= 0
        nearest[cells[reached, 0], cells[reached, 1]] = np.ravel_multi_index(tuple(cells[source[reached]].T), known.shape)
        return cls(known, grid, nearest)
