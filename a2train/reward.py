"""The image-goal navigation task: ZSON's ``SimpleReward``, success, angle success,
episode end and the habitat metrics (SPL, soft SPL), as vectorised numpy functions
over N environments plus a small stateful :class:`RewardTracker`.

Reward of one step, with dtg the geodesic distance to the goal and atg the angle
between the agent's and the goal's heading (yaw difference wrapped to [0, π])::

    r = 5·success + 5·angle_success + (dtg_prev − dtg) + [dtg ≤ 1 m]·(atg_prev − atg) − 0.01

``atg_prev`` is updated every step, also while the agent is farther than 1 m (ZSON
without ``USE_ATG_FIX``). An episode ends on STOP, which is a success when
``dtg < success_distance`` (habitat's strict ``<``), or after ``max_steps`` actions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from a2data.agent import STOP, AgentConfig, wrap_angle


@dataclass(frozen=True)
class RewardConfig:
    """Reward terms and success thresholds (ZSON ``SIMPLE_REWARD`` as A²Nav trains it)."""

    success_reward: float = 5.0
    """Added on the step that ends in a success."""
    angle_success_reward: float = 5.0
    """Added on the step that ends in an angle success (on top of the success reward)."""
    slack_penalty: float = -0.01
    """Added on every step (negative: a time cost)."""
    use_dtg_reward: bool = True
    """Add the decrease of the geodesic distance to the goal."""
    use_atg_reward: bool = True
    """Add the decrease of the angle to the goal heading while within ``atg_reward_distance``."""
    atg_reward_distance: float = 1.0
    """The angle term counts only when ``dtg <= atg_reward_distance`` (m)."""
    success_distance: float = 1.0
    """STOP with ``dtg < success_distance`` (m) is a success."""
    angle_success_deg: float = 25.0
    """Angle success: success and ``atg < angle_success_deg`` (degrees)."""
    max_steps: int = 500
    """The episode ends after this many actions."""

    def __post_init__(self) -> None:
        if self.success_distance <= 0 or self.atg_reward_distance < 0:
            raise ValueError("RewardConfig distances must be positive")
        if not 0 < self.angle_success_deg <= 180:
            raise ValueError(f"RewardConfig.angle_success_deg must be in (0, 180], got {self.angle_success_deg}")
        if self.max_steps < 1:
            raise ValueError(f"RewardConfig.max_steps must be >= 1, got {self.max_steps}")

    @classmethod
    def from_agent(cls, agent: AgentConfig, **overrides) -> "RewardConfig":
        """Thresholds and step limit taken from the agent config, so they are set once."""
        return cls(success_distance=agent.success_distance, angle_success_deg=agent.angle_success_deg,
                   max_steps=agent.max_steps, **overrides)



# --------------------------------------------------------------------------- pure functions


def angle_to_goal(agent_yaw: np.ndarray, goal_yaw: np.ndarray) -> np.ndarray:
    """(n,) yaws (rad) → (n,) angle between agent and goal heading in [0, π].

    For yaw-only rotations this equals habitat's ``angle_between_quaternions``.

    >>> float(angle_to_goal(np.pi - 0.1, -np.pi + 0.1).round(6))
    0.2
    """
    return np.abs(wrap_angle(np.asarray(agent_yaw, dtype=np.float64) - np.asarray(goal_yaw, dtype=np.float64)))


def is_success(stopped: np.ndarray, dtg: np.ndarray, cfg: RewardConfig) -> np.ndarray:
    """(n,) bool: called STOP strictly within ``success_distance`` of the goal."""
    return np.asarray(stopped, dtype=bool) & (np.asarray(dtg) < cfg.success_distance)


def is_angle_success(success: np.ndarray, atg: np.ndarray, cfg: RewardConfig) -> np.ndarray:
    """(n,) bool: success and heading strictly within ``angle_success_deg`` of the goal's."""
    return np.asarray(success, dtype=bool) & (np.rad2deg(np.asarray(atg)) < cfg.angle_success_deg)


def step_reward(success: np.ndarray, angle_success: np.ndarray, dtg_prev: np.ndarray, dtg: np.ndarray,
                atg_prev: np.ndarray, atg: np.ndarray, cfg: RewardConfig) -> np.ndarray:
    """(n,) ZSON ``SimpleReward`` of one step (see the module docstring)."""
    dtg = np.asarray(dtg, dtype=np.float64)
    r = np.full(dtg.shape, cfg.slack_penalty)
    r += cfg.success_reward * np.asarray(success, dtype=np.float64)
    r += cfg.angle_success_reward * np.asarray(angle_success, dtype=np.float64)
    if cfg.use_dtg_reward:
        r += np.asarray(dtg_prev) - dtg
    if cfg.use_atg_reward:
        r += np.where(dtg <= cfg.atg_reward_distance, np.asarray(atg_prev) - np.asarray(atg), 0.0)
    return r


def spl(success: np.ndarray, shortest_path: np.ndarray, path_length: np.ndarray) -> np.ndarray:
    """(n,) success weighted by path length: ``success · l / max(l, p)``.

    ``l`` is the start's geodesic distance to the goal, ``p`` the length walked.
    An episode starting at the goal (l = p = 0) scores its success.
    """
    l, p = np.asarray(shortest_path, dtype=np.float64), np.asarray(path_length, dtype=np.float64)
    ratio = np.divide(l, np.maximum(l, p), out=np.ones_like(l), where=np.maximum(l, p) > 0)
    return np.asarray(success, dtype=np.float64) * ratio


def soft_spl(dtg: np.ndarray, start_dtg: np.ndarray, shortest_path: np.ndarray, path_length: np.ndarray) -> np.ndarray:
    """(n,) habitat's soft SPL: ``(1 − dtg/d0) · l / max(l, p)`` clipped to [0, 1].

    ``d0`` is the geodesic distance at the start (= ``l`` for our episodes).
    """
    d0 = np.asarray(start_dtg, dtype=np.float64)
    progress = 1.0 - np.divide(np.asarray(dtg, dtype=np.float64), d0, out=np.zeros_like(d0), where=d0 > 0)
    return np.clip(spl(np.clip(progress, 0.0, 1.0), shortest_path, path_length), 0.0, 1.0)


# --------------------------------------------------------------------------- tracker


@dataclass(frozen=True)
class StepOutcome:
    """What :meth:`RewardTracker.step` reports for N environments."""

    reward: np.ndarray
    """(n,) float reward of this step."""
    done: np.ndarray
    """(n,) bool: the episode ended with this step (STOP or step limit)."""
    success: np.ndarray
    """(n,) bool success at this step (only possible when ``done``)."""
    angle_success: np.ndarray
    """(n,) bool angle success at this step."""
    metrics: dict[str, np.ndarray]
    """Per-environment episode metrics, meaningful where ``done``: ``success``,
    ``angle_success``, ``spl``, ``soft_spl``, ``distance_to_goal``, ``path_length``,
    ``num_steps``, ``return``."""


class RewardTracker:
    """Per-episode reward state for N environments (previous dtg/atg, path length,
    steps, return). Vectorised; environments are reset independently by mask.

    >>> t = RewardTracker(1, RewardConfig())
    >>> t.reset(np.array([True]), dtg=np.array([2.0]), atg=np.array([0.5]), position=np.zeros((1, 3)))
    >>> out = t.step(np.array([1]), dtg=np.array([1.75]), atg=np.array([0.5]), position=np.array([[0, 0, -0.25]]))
    >>> float(out.reward[0].round(6)), bool(out.done[0])
    (0.24, False)
    """

    def __init__(self, num_envs: int, cfg: RewardConfig):
        self.cfg = cfg
        self.num_envs = num_envs
        zeros = np.zeros(num_envs)
        self.dtg_prev, self.atg_prev = zeros.copy(), zeros.copy()
        self.start_dtg, self.shortest_path = zeros.copy(), zeros.copy()
        self.path_length, self.episode_return = zeros.copy(), zeros.copy()
        self.position = np.zeros((num_envs, 3))
        self.num_steps = np.zeros(num_envs, dtype=np.int64)

    def reset(self, which: np.ndarray, dtg: np.ndarray, atg: np.ndarray, position: np.ndarray,
              shortest_path: np.ndarray | None = None) -> None:
        """Start new episodes where ``which`` (n,) bool; dtg, atg (n,), position (n, 3)
        are read for those rows only. ``shortest_path`` (n,) defaults to the start dtg."""
        w = np.asarray(which, dtype=bool)
        self.dtg_prev[w] = np.asarray(dtg)[w]
        self.atg_prev[w] = np.asarray(atg)[w]
        self.start_dtg[w] = np.asarray(dtg)[w]
        self.shortest_path[w] = np.asarray(dtg if shortest_path is None else shortest_path)[w]
        self.position[w] = np.asarray(position)[w]
        self.path_length[w] = 0.0
        self.episode_return[w] = 0.0
        self.num_steps[w] = 0

    def step(self, actions: np.ndarray, dtg: np.ndarray, atg: np.ndarray, position: np.ndarray) -> StepOutcome:
        """Account one action per environment; dtg, atg (n,) and position (n, 3) are
        measured *after* the action. Environments whose episode is ``done`` must be
        :meth:`reset` before their next step."""
        cfg = self.cfg
        dtg, atg = np.asarray(dtg, dtype=np.float64), np.asarray(atg, dtype=np.float64)
        position = np.asarray(position, dtype=np.float64)
        stopped = np.asarray(actions) == STOP
        self.num_steps += 1
        self.path_length += np.linalg.norm(position - self.position, axis=1)
        self.position = position.copy()

        success = is_success(stopped, dtg, cfg)
        angle_success = is_angle_success(success, atg, cfg)
        reward = step_reward(success, angle_success, self.dtg_prev, dtg, self.atg_prev, atg, cfg)
        self.dtg_prev, self.atg_prev = dtg.copy(), atg.copy()
        self.episode_return += reward
        done = stopped | (self.num_steps >= cfg.max_steps)

        metrics = {
            "success": success.astype(np.float64),
            "angle_success": angle_success.astype(np.float64),
            "spl": spl(success, self.shortest_path, self.path_length),
            "soft_spl": soft_spl(dtg, self.start_dtg, self.shortest_path, self.path_length),
            "distance_to_goal": dtg.copy(),
            "path_length": self.path_length.copy(),
            "num_steps": self.num_steps.astype(np.float64),
            "return": self.episode_return.copy(),
        }
        return StepOutcome(reward, done, success, angle_success, metrics)
