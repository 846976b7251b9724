"""The action-aware executor (A²Nav §3.4): one navigator per action, sub-tasks in order.

Each sub-task is run by the navigator of its action (``fallback``, goTo, when that
action has none); the executor moves to the next sub-task when the navigator says
STOP or after ``max_subtask_steps`` steps (m_s: 100 for R2R, 50 for RxR) and ends the
episode after ``max_steps`` steps (m_e = 500) or when the last sub-task ends. STOP is
a step of its sub-task. ZSON's baseline is the same executor with only a goTo
navigator.

A navigator is anything with ``reset()`` (a new sub-task: fresh memory) and
``act(rgb, goal) -> action id``: :class:`PolicyNavigator` wraps a trained
:class:`~a2train.policy.ZSONPolicy`, :class:`ProbeNavigator` a probe navigator
(:mod:`a2train.probe`) that reads the simulator's map and pose instead of the view; tests
script their own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

import numpy as np

from a2data.agent import STOP

END_STOP, END_SUBTASK_STEPS, END_MAX_STEPS = "stop", "max_subtask_steps", "max_steps"
"""Why a sub-task ended."""


class Navigator(Protocol):
    def reset(self) -> None:
        """A new sub-task starts: forget the last one."""

    def act(self, rgb: np.ndarray | None, goal: np.ndarray) -> int:
        """The next action id for the (H, W, 3) view and the sub-task's goal vector."""


@dataclass
class Trajectory:
    """What one episode did.

    positions : (T + 1, 3) poses' positions, start first.
    yaws : (T + 1,) their headings.
    actions : (T,) action ids.
    subtask_of_step : (T,) index of the sub-task each step belonged to.
    ends : per started sub-task, (last pose index, why it ended).
    stopped : the agent called STOP to end its last sub-task (VLN-CE's success needs it):
        False when m_s cut the last sub-task, when m_e ended the episode, and when there
        were no sub-tasks to run.
    """

    positions: list = field(default_factory=list)
    yaws: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    subtask_of_step: list = field(default_factory=list)
    ends: list = field(default_factory=list)
    stopped: bool = False

    def segments(self) -> list[np.ndarray]:
        """Per started sub-task, (m, 3) positions from where it started to where it ended."""
        out, start = [], 0
        for end, _ in self.ends:
            out.append(np.asarray(self.positions[start:end + 1]))
            start = end
        return out


class ActionAwareAgent:
    """Runs sub-tasks with per-action navigators (see the module docstring)."""

    def __init__(self, navigators: dict[str, Navigator], fallback: str = "goTo", max_subtask_steps: int = 100,
                 max_steps: int = 500):
        if fallback not in navigators:
            raise ValueError(f"ActionAwareAgent: the fallback {fallback!r} needs a navigator "
                             f"(have {', '.join(navigators) or 'none'})")
        if max_subtask_steps < 1 or max_steps < 1:
            raise ValueError("ActionAwareAgent: max_subtask_steps and max_steps must be >= 1")
        self.navigators, self.fallback = dict(navigators), fallback
        self.max_subtask_steps, self.max_steps = max_subtask_steps, max_steps

    def navigator_for(self, action: str) -> Navigator:
        return self.navigators.get(action, self.navigators[self.fallback])

    def run(self, sim, start_position: np.ndarray, start_yaw: float, actions: Sequence[str],
            goals: Sequence[np.ndarray], on_step: Callable[[int, int, object], None] | None = None) -> Trajectory:
        """Play one episode in ``sim`` (an :class:`a2data.sim.Simulator`) from the start
        pose: sub-task ``k`` has action ``actions[k]`` and goal vector ``goals[k]``.
        ``on_step(step, subtask, state)`` is called after every step."""
        observation = sim.reset(start_position, start_yaw)
        trajectory = Trajectory(positions=[sim.state.position.copy()], yaws=[sim.state.yaw])
        if not actions:  # nothing to run: the agent never calls STOP
            return trajectory
        k, sub_steps = 0, 0
        navigator = self.navigator_for(actions[0])
        navigator.reset()
        while True:
            action = int(navigator.act(observation, goals[k]))
            if action != STOP:
                observation = sim.step(action).observation
            trajectory.actions.append(action)
            trajectory.subtask_of_step.append(k)
            trajectory.positions.append(sim.state.position.copy())
            trajectory.yaws.append(sim.state.yaw)
            sub_steps += 1
            if on_step is not None:
                on_step(len(trajectory.actions), k, sim.state)
            ended = END_STOP if action == STOP else END_SUBTASK_STEPS if sub_steps >= self.max_subtask_steps else None
            if ended is None and len(trajectory.actions) >= self.max_steps:
                ended = END_MAX_STEPS
            if ended is not None:
                trajectory.ends.append((len(trajectory.positions) - 1, ended))
                k, sub_steps = k + 1, 0
                if k == len(actions):
                    trajectory.stopped = ended == END_STOP
                    return trajectory
                if ended == END_MAX_STEPS or len(trajectory.actions) >= self.max_steps:
                    return trajectory
                navigator = self.navigator_for(actions[k])
                navigator.reset()


class PolicyNavigator:
    """A trained navigator as a :class:`Navigator`: LSTM memory and previous action reset per sub-task."""

    def __init__(self, policy, device: str = "cpu", deterministic: bool = False, seed: int = 0):
        import torch

        self.policy, self.device, self.deterministic = policy, torch.device(device), deterministic
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self.image_size = policy.cfg.image_size
        self.reset()

    def reset(self) -> None:
        import torch

        self.hidden = self.policy.initial_hidden(1, self.device)
        self.prev = torch.zeros(1, dtype=torch.long, device=self.device)
        self.first = True

    def act(self, rgb: np.ndarray | None, goal: np.ndarray) -> int:
        goal = np.asarray(goal)
        goal = goal if goal.dtype == np.uint8 else goal.astype(np.float32)  # goal images stay uint8
        return self._act({"rgb": rgb[None], "goal": goal[None]})

    def _act(self, observations: dict[str, np.ndarray]) -> int:
        """One step on a batch of one observation."""
        import torch

        from a2train.policy import to_torch

        observations = to_torch(observations, self.device)
        masks = torch.tensor([not self.first], device=self.device)
        with torch.no_grad():
            result = self.policy.act(observations, self.hidden, self.prev, masks, self.deterministic, self.generator)
        self.hidden, self.prev, self.first = result.hidden, result.actions, False
        return int(result.actions[0])


class ProbeNavigator(PolicyNavigator):
    """A probe navigator (:class:`~a2train.probe.ProbePolicy`) as a :class:`Navigator`: it ignores
    the view and packs its observation from ``sim``'s map and agent pose; the sub-task's goal
    is the goal image camera's pose ``(3,)`` ``[x, z, yaw]`` (oracle perception)."""

    def __init__(self, policy, sim, device: str = "cpu", deterministic: bool = False, seed: int = 0):
        self.sim = sim
        super().__init__(policy, device, deterministic, seed)

    def act(self, rgb: np.ndarray | None, goal: np.ndarray) -> int:
        from a2train.egocentric import probe_observation

        goal = np.asarray(goal, np.float64).reshape(3)
        state = self.sim.state
        packed = probe_observation(self.sim.navmap, state.position_xz, state.yaw, goal[:2], float(goal[2]),
                                   self.policy.cfg.view)
        return self._act({"probe": packed[None], "goal": goal.astype(np.float32)[None]})


class RandomNavigator:
    """Uniform over the four actions (the random row)."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        pass

    def act(self, rgb, goal) -> int:
        return int(self.rng.integers(0, 4))


class ScriptedNavigator:
    """Plays a fixed action list per sub-task (the k-th ``reset`` starts list k); then STOP."""

    def __init__(self, scripts: Sequence[Sequence[int]]):
        self.scripts = [list(s) for s in scripts]
        self.index, self.t = -1, 0

    def reset(self) -> None:
        self.index, self.t = self.index + 1, 0

    def act(self, rgb, goal) -> int:
        script = self.scripts[self.index] if self.index < len(self.scripts) else []
        action = script[self.t] if self.t < len(script) else STOP
        self.t += 1
        return int(action)
