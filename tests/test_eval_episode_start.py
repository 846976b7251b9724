"""`a2train eval` tells the policy where episodes start: the first step of every
episode (the very first included) comes with ``dones`` True, i.e. mask False, so a
recurrent policy zeroes its state and sees the start token, as in training."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dataset_fixtures import build_dataset

from a2train import evaluate as evaluate_module
from a2train.env import GoalConfig
from a2train.evaluate import EvalConfig, evaluate_action


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("eval-start"), ("procedural:7",), ("goTo",), episodes=3, shard_size=3)


def test_first_step_of_every_episode_is_flagged_as_a_start(dataset, monkeypatch):
    calls = []

    def recording_actor(config, num_envs, goals, policy=None):
        def act(obs, dones, specs, t):
            calls.append((dones.copy(), t.copy(), np.array([s is None for s in specs])))
            return np.array([s.expert_actions[min(ti, len(s.expert_actions) - 1)] if s is not None else 0
                             for s, ti in zip(specs, t)])
        return {"image_size": 32}, act

    monkeypatch.setattr(evaluate_module, "_policy_actor", recording_actor)
    result = evaluate_action(EvalConfig(dataset, policy="random", episodes=3, num_envs=2, goal=GoalConfig("pixels")), "goTo")
    assert result["episodes"] == 3 and result["success"] == 1.0
    dones, steps, exhausted = (np.stack(column) for column in zip(*calls))
    # a start flag exactly where the step counter is 0 (every episode's first action), nowhere else
    # but on an environment whose episode list is used up (it reports done on every step)
    assert dones[0].all() and not exhausted[0].any()
    playing = ~exhausted
    assert np.array_equal(dones[playing], steps[playing] == 0)
    assert (steps[playing] == 0).sum() == 3
