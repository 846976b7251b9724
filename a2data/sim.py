"""The agent's motion on a navigable map, plus camera and geodesic distance.

The motion model is two pure functions, :func:`forward_step` and :func:`turn`; the
:class:`Simulator` and the expert follower (:mod:`a2data.expert`) both call exactly
these, so expert action lists replay to the same poses bit for bit.

Conventions (DESIGN): yaw 0 looks along −Z; TURN_LEFT increases yaw (counter-clockwise
seen from above, +Y up), so from yaw 0 a left turn faces −X (yaw +90°).
Task logic (reward, success, episode end) lives in ``a2train``, not here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol

import numpy as np

from .agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, AgentConfig, wrap_angle
from .navmap import NavMap
from .paths import PathFinder

#: Turn directions for :func:`turn`.
LEFT, RIGHT = 1, -1


def forward_step(navmap: NavMap, position_xz: np.ndarray, yaw: float, agent: AgentConfig) -> tuple[np.ndarray, bool]:
    """MOVE_FORWARD from ``position_xz`` (2,) facing ``yaw``.

    The move of ``agent.forward_step`` along :func:`heading_vector` is checked at
    ``ceil(forward_step / collision_substep)`` equal sub-steps, both ends included;
    if any sample is off the navigable cells the agent does not move at all (no
    sliding) and ``collided`` is True.
    Returns (new position (2,) float64, collided).
    """
    position = np.asarray(position_xz, dtype=np.float64).reshape(2)
    x, z, collided = forward_xz(navmap, float(position[0]), float(position[1]), float(yaw), agent)
    return np.array([x, z]), collided


def forward_xz(navmap: NavMap, x: float, z: float, yaw: float, agent: AgentConfig) -> tuple[float, float, bool]:
    """:func:`forward_step` on plain floats → (x, z, collided).

    The samples are ``position + (k / substeps) · move``, k = 0 … substeps, tested with
    :meth:`NavMap.clearance_field`'s exact per-point lookup; the compiled step
    (:func:`a2data.lineofsight.forward_xz`) is the one the expert takes."""
    from .lineofsight import forward_xz as step

    field = navmap.clearance_field
    return step(field.radius_cells, field.gap_cells, field.x0, field.z0, field.resolution, float(x), float(z),
                float(yaw), agent.forward_step, substep_fractions(agent.forward_step, agent.collision_substep))


@lru_cache(maxsize=64)
def substep_fractions(forward_step: float, collision_substep: float) -> np.ndarray:
    """(substeps + 1,) read-only ``k / substeps`` for k = 0 … substeps, substeps =
    ``ceil(forward_step / collision_substep)``: where a forward move is tested."""
    substeps = max(int(math.ceil(forward_step / collision_substep)), 1)
    fractions = np.arange(substeps + 1, dtype=np.float64) / substeps
    fractions.setflags(write=False)
    return fractions


def turn(yaw: float, direction: int, agent: AgentConfig) -> float:
    """Yaw after turning by ``agent.turn_deg``: ``direction`` = :data:`LEFT` (+1, yaw increases)
    or :data:`RIGHT` (−1). The result is wrapped to (−π, π]."""
    if direction not in (LEFT, RIGHT):
        raise ValueError(f"turn direction must be LEFT (+1) or RIGHT (-1), got {direction!r}")
    return _turned(float(yaw), direction * math.radians(agent.turn_deg))


@lru_cache(maxsize=4096)
def _turned(yaw: float, angle: float) -> float:
    """``wrap_angle(yaw + angle)`` as a float, kept: turns revisit the same few yaws."""
    return float(wrap_angle(yaw + angle))


def apply_action(navmap: NavMap, position_xz: np.ndarray, yaw: float, action: int, agent: AgentConfig) -> tuple[np.ndarray, float, bool]:
    """One action of the motion model → (position (2,), yaw, collided). STOP changes nothing."""
    position = np.asarray(position_xz, dtype=np.float64).reshape(2)
    if action == MOVE_FORWARD:
        new_position, collided = forward_step(navmap, position, yaw, agent)
        return new_position, float(yaw), collided
    if action == TURN_LEFT:
        return position.copy(), turn(yaw, LEFT, agent), False
    if action == TURN_RIGHT:
        return position.copy(), turn(yaw, RIGHT, agent), False
    if action == STOP:
        return position.copy(), float(yaw), False
    raise ValueError(f"action must be one of STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT (0-3), got {action!r}")


def replay_actions(
    navmap: NavMap, start_xz: np.ndarray, start_yaw: float, actions: np.ndarray, agent: AgentConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses an action list visits from a start pose, with :func:`apply_action`.

    Returns positions (m + 1, 3) float64 (feet, y from the map), yaws (m + 1,) and
    collided (m,) bool for ``m = len(actions)``: row 0 is the start, row i + 1 the pose
    after action i.
    """
    xz = np.empty((len(actions) + 1, 2))
    yaws = np.empty(len(actions) + 1)
    collided = np.zeros(len(actions), bool)
    xz[0], yaws[0] = np.asarray(start_xz, dtype=np.float64)[:2], start_yaw
    for i, action in enumerate(actions):
        xz[i + 1], yaws[i + 1], collided[i] = apply_action(navmap, xz[i], yaws[i], int(action), agent)
    positions = np.stack([xz[:, 0], navmap.height_at(xz), xz[:, 1]], axis=1)
    return positions, yaws, collided

@dataclass(frozen=True)
class AgentState:
    """Pose of the agent: position (3,) float64 of its feet (y = ``navmap.height_at``), yaw (rad)."""

    position: np.ndarray
    yaw: float

    def __post_init__(self) -> None:
        self.position.setflags(write=False)

    @property
    def position_xz(self) -> np.ndarray:
        """(2,) x-z of the position."""
        return self.position[[0, 2]]


class AgentRenderer(Protocol):
    """Anything that renders agent views: ``render_agent(positions (n, 3), yaws (n,))``
    returning an object whose ``rgb`` is (n, H, W, 3) uint8."""

    def render_agent(self, positions: np.ndarray, yaws: np.ndarray): ...


#: What a step observes: the (H, W, 3) uint8 RGB view, or None without a renderer.
Observation = np.ndarray | None


@dataclass(frozen=True)
class StepResult:
    """Outcome of :meth:`Simulator.step`."""

    state: AgentState
    collided: bool
    observation: Observation


class Simulator:
    """One agent on one navigable map; renders its view when given a renderer.

    ``pathfinder`` answers :meth:`geodesic_distance`; one is built on first use when
    not given (building one per level and sharing it is cheaper).
    """

    def __init__(
        self,
        navmap: NavMap,
        agent: AgentConfig = AgentConfig(),
        renderer: AgentRenderer | None = None,
        pathfinder: PathFinder | None = None,
    ):
        self.navmap = navmap
        self.agent = agent
        self.renderer = renderer
        self._pathfinder = pathfinder
        self._state: AgentState | None = None

    @property
    def pathfinder(self) -> PathFinder:
        if self._pathfinder is None:
            self._pathfinder = PathFinder(self.navmap)
        return self._pathfinder

    @property
    def state(self) -> AgentState:
        if self._state is None:
            raise RuntimeError("Simulator.reset must be called before the agent has a state")
        return self._state

    def _make_state(self, position_xz: np.ndarray, yaw: float) -> AgentState:
        y = float(self.navmap.height_at(position_xz[None])[0])
        return AgentState(np.array([position_xz[0], y, position_xz[1]], dtype=np.float64), float(yaw))

    def _observe(self) -> Observation:
        if self.renderer is None:
            return None
        state = self.state
        rendered = self.renderer.render_agent(state.position[None], np.array([state.yaw]))
        return rendered.rgb[0]

    def reset(self, position: np.ndarray, yaw: float) -> Observation:
        """Place the agent at ``position`` ((3,) world x-y-z or (2,) x-z; y is taken from
        the map) facing ``yaw``; returns its observation."""
        position = np.asarray(position, dtype=np.float64).reshape(-1)
        if position.shape == (3,):
            position_xz = position[[0, 2]]
        elif position.shape == (2,):
            position_xz = position
        else:
            raise ValueError(f"Simulator.reset: position must be (3,) x-y-z or (2,) x-z, got shape {position.shape}")
        self._state = self._make_state(position_xz.copy(), float(wrap_angle(yaw)))
        return self._observe()

    def step(self, action: int) -> StepResult:
        """Apply one action (ids of :mod:`a2data.agent`) with :func:`apply_action`."""
        state = self.state
        position_xz, yaw, collided = apply_action(self.navmap, state.position_xz, state.yaw, int(action), self.agent)
        self._state = self._make_state(position_xz, yaw)
        return StepResult(self._state, collided, self._observe())

    def geodesic_distance(self, goal_xz: np.ndarray) -> float:
        """Geodesic distance (m) from the agent to ``goal_xz`` (2,); inf where unreachable."""
        goal = np.asarray(goal_xz, dtype=np.float64).reshape(1, 2)
        return float(self.pathfinder.geodesic_distance(self.state.position_xz, goal)[0])
