"""ZSON SimpleReward, success, angle success and SPL on scripted trajectories,
checked against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from a2data.agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, AgentConfig
from a2train.reward import (
    RewardConfig,
    RewardTracker,
    angle_to_goal,
    is_angle_success,
    is_success,
    soft_spl,
    spl,
    step_reward,
)

CFG = RewardConfig()


def _run(cfg: RewardConfig, start: tuple[float, float], steps: list[tuple[int, float, float, tuple]],
         shortest_path: float | None = None):
    """steps: (action, dtg, atg, position) after each action; one environment."""
    tracker = RewardTracker(1, cfg)
    tracker.reset(np.array([True]), np.array([start[0]]), np.array([start[1]]), np.zeros((1, 3)),
                  None if shortest_path is None else np.array([shortest_path]))
    outs = []
    for action, dtg, atg, pos in steps:
        outs.append(tracker.step(np.array([action]), np.array([dtg]), np.array([atg]), np.array([pos], dtype=float)))
    return outs


def test_success_with_angle_success_hand_computed():
    outs = _run(CFG, start=(3.0, 1.0), steps=[
        (MOVE_FORWARD, 2.75, 1.0, (0, 0, -2.0)),  # 0.25 − 0.01, no angle term beyond 1 m
        (TURN_LEFT, 2.75, 0.5, (0, 0, -2.0)),     # −0.01; atg_prev still becomes 0.5
        (MOVE_FORWARD, 0.9, 0.5, (0, 0, -4.0)),   # 1.85 + (0.5 − 0.5) − 0.01
        (TURN_RIGHT, 0.9, 0.2, (0, 0, -4.0)),     # 0.3 − 0.01
        (STOP, 0.9, 0.2, (0, 0, -4.0)),           # 5 + 5 − 0.01 (0.2 rad = 11.5° < 25°)
    ])
    rewards = [float(o.reward[0]) for o in outs]
    np.testing.assert_allclose(rewards, [0.24, -0.01, 1.84, 0.29, 9.99], atol=1e-12)
    assert [bool(o.done[0]) for o in outs] == [False, False, False, False, True]
    last = outs[-1]
    assert last.success[0] and last.angle_success[0]
    m = {k: float(v[0]) for k, v in last.metrics.items()}
    assert m["success"] == 1.0 and m["angle_success"] == 1.0 and m["num_steps"] == 5
    assert m["path_length"] == pytest.approx(4.0)
    assert m["spl"] == pytest.approx(3.0 / 4.0)              # l / max(l, p)
    assert m["soft_spl"] == pytest.approx((1 - 0.9 / 3.0) * 0.75)
    assert m["distance_to_goal"] == pytest.approx(0.9)
    assert m["return"] == pytest.approx(sum(rewards))


def test_angle_term_counts_only_within_one_metre():
    outs = _run(CFG, start=(1.5, 2.0), steps=[
        (TURN_LEFT, 1.5, 1.5, (0, 0, 0)),      # outside: turning earns nothing
        (TURN_LEFT, 1.5, 1.0, (0, 0, 0)),
        (MOVE_FORWARD, 1.0, 1.0, (0, 0, -0.5)),  # exactly 1 m is inside (≤): 0.5 + 0 − 0.01
        (TURN_LEFT, 1.0, 0.4, (0, 0, -0.5)),     # 0.6 − 0.01
        (TURN_RIGHT, 1.0, 0.9, (0, 0, -0.5)),    # turning away is penalised: −0.5 − 0.01
    ])
    np.testing.assert_allclose([float(o.reward[0]) for o in outs], [-0.01, -0.01, 0.49, 0.59, -0.51], atol=1e-12)
    assert not any(o.done[0] for o in outs)


def test_stop_outside_radius_fails_and_ends():
    outs = _run(CFG, start=(2.0, 0.0), steps=[(MOVE_FORWARD, 1.5, 0.0, (0, 0, -0.5)), (STOP, 1.5, 0.0, (0, 0, -0.5))])
    assert float(outs[1].reward[0]) == pytest.approx(-0.01)
    assert outs[1].done[0] and not outs[1].success[0]
    m = outs[1].metrics
    assert m["spl"][0] == 0.0 and m["soft_spl"][0] == pytest.approx((1 - 1.5 / 2.0) * 1.0)
    # STOP at exactly the success distance is not a success (habitat's strict <)
    assert not _run(CFG, start=(1.2, 0.0), steps=[(STOP, 1.0, 0.0, (0, 0, 0))])[0].success[0]


def test_success_without_angle_success():
    out = _run(CFG, start=(0.5, np.deg2rad(30)), steps=[(STOP, 0.5, np.deg2rad(30), (0, 0, 0))])[0]
    assert out.success[0] and not out.angle_success[0]
    assert float(out.reward[0]) == pytest.approx(5.0 - 0.01)
    assert out.metrics["spl"][0] == 1.0  # start at 0.5 m, no motion: l = 0.5, p = 0


def test_step_limit_ends_episode_without_success():
    cfg = RewardConfig(max_steps=3)
    outs = _run(cfg, start=(5.0, 0.0), steps=[(MOVE_FORWARD, 5.0 - 0.25 * i, 0.0, (0, 0, -0.25 * i)) for i in (1, 2, 3)])
    assert [bool(o.done[0]) for o in outs] == [False, False, True]
    assert not outs[-1].success[0] and outs[-1].metrics["num_steps"][0] == 3


def test_tracker_vectorised_matches_single_env_runs():
    rng = np.random.default_rng(0)
    n, t = 3, 12
    dtg = np.abs(rng.normal(1.5, 0.8, (t, n)))
    atg = rng.uniform(0, np.pi, (t, n))
    actions = rng.integers(1, 4, (t, n))
    actions[5, 1] = STOP
    pos = rng.normal(size=(t, n, 3))
    start_dtg, start_atg = np.array([2.0, 1.0, 1.5]), np.array([0.1, 0.2, 3.0])

    tracker = RewardTracker(n, CFG)
    tracker.reset(np.ones(n, bool), start_dtg, start_atg, np.zeros((n, 3)))
    vec = []
    for i in range(t):
        out = tracker.step(actions[i], dtg[i], atg[i], pos[i])
        vec.append(out.reward)
        if out.done.any():  # env 1 restarts from where it stopped
            tracker.reset(out.done, dtg[i], atg[i], pos[i])
    vec = np.array(vec)
    for e in range(n):
        first = 6 if e == 1 else t
        single = _run(CFG, (start_dtg[e], start_atg[e]),
                      [(actions[i, e], dtg[i, e], atg[i, e], tuple(pos[i, e])) for i in range(first)])
        np.testing.assert_allclose(vec[:first, e], [float(o.reward[0]) for o in single], atol=1e-12)
    # env 1 after its reset: first reward measured from the reset state
    r = step_reward(False, False, dtg[5, 1], dtg[6, 1], atg[5, 1], atg[6, 1], CFG)
    assert vec[6, 1] == pytest.approx(float(r))


def test_pure_functions_edge_cases():
    np.testing.assert_allclose(angle_to_goal(np.array([0.0, np.pi - 0.1, 3 * np.pi]), np.array([0.5, -np.pi + 0.1, 0.0])),
                               [0.5, 0.2, np.pi], atol=1e-12)
    assert angle_to_goal(np.zeros(0), np.zeros(0)).shape == (0,)
    np.testing.assert_array_equal(is_success([True, True, False], [0.99, 1.0, 0.1], CFG), [True, False, False])
    np.testing.assert_array_equal(is_angle_success([True, True, False], np.deg2rad([24.9, 25.0, 0.0]), CFG), [True, False, False])
    # start at the goal: l = p = 0 scores the success; a detour halves SPL
    np.testing.assert_allclose(spl([1, 1, 0], [0.0, 2.0, 2.0], [0.0, 4.0, 1.0]), [1.0, 0.5, 0.0])
    # walking away from the goal: soft SPL clipped at 0; reaching it exactly: 1
    np.testing.assert_allclose(soft_spl([3.0, 0.0], [2.0, 2.0], [2.0, 2.0], [1.0, 2.0]), [0.0, 1.0])
    cfg = RewardConfig(use_dtg_reward=False, use_atg_reward=False, slack_penalty=0.0)
    assert float(step_reward(False, False, 3.0, 1.0, 1.0, 0.0, cfg)) == 0.0


def test_config_from_agent_and_validation():
    agent = AgentConfig(success_distance=0.5, angle_success_deg=15.0, max_steps=200)
    cfg = RewardConfig.from_agent(agent, success_reward=2.5)
    assert (cfg.success_distance, cfg.angle_success_deg, cfg.max_steps, cfg.success_reward) == (0.5, 15.0, 200, 2.5)
    defaults = RewardConfig.from_agent(AgentConfig())
    assert defaults == RewardConfig()
    with pytest.raises(ValueError, match="max_steps"):
        RewardConfig(max_steps=0)
