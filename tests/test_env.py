"""The image-goal environment on generated houses: rewards against hand-computed values on
scripted trajectories (success, angle success, the angle term only inside 1 m), episode end,
deterministic episode streams, worker processes equal to the in-process variant."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from a2data.sim import LEFT, turn
from a2data.agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, quaternion_to_yaw, wrap_angle
from a2data.cli import main as a2data_main
from a2data.navmap import build_navmaps
from a2data.paths import PathFinder
from a2data.reader import open_dataset
from a2data.scenes import load_scene
from a2data.sim import Simulator
from a2train.env import (GOAL_POSE_SCALE_M, EnvConfig, goal_in_view, GoalConfig, InProcessVecEnv, NavEnv, VecEnv, episode_order,
                         pixel_goal_embedding)
from a2train.reward import RewardConfig

SCENES = ("procedural:5", "procedural:6")
SLACK, SUCCESS, ANGLE = -0.01, 5.0, 5.0  # ZSON SimpleReward, written out independently of RewardConfig


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("env")
    manifest = tmp / "m.txt"
    manifest.write_text("\n".join(SCENES) + "\n")
    out = tmp / "ds"
    assert a2data_main(["build", "--action", "goTo", "--scenes", str(manifest), "--out", str(out),
                        "--episodes-per-scene", "4", "--shard-size", "4", "--workers", "1", "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def config(dataset):
    return EnvConfig(dataset, "goTo", goal=GoalConfig("pixels", pixel_dim=16), image_size=32)


def reference(dataset, key):
    """An independent simulator of one episode (fresh maps, a2data.sim) and its record."""
    ds = open_dataset(dataset)
    record = ds.record(*key)
    navmap = next(m for m in build_navmaps(load_scene(ds.scene_uri(key[0]))) if m.level == record.level)
    sim = Simulator(navmap, ds.agent, pathfinder=PathFinder(navmap))
    sim.reset(record.start_position, float(quaternion_to_yaw(record.start_rotation)))
    return sim, record


def hand_rewards(sim, record, actions):
    """Per-step SimpleReward computed by hand along ``actions`` in the reference simulator."""
    goal_xz, goal_yaw = record.goal_position[[0, 2]], float(quaternion_to_yaw(record.goal_rotation))
    dtg_prev = sim.geodesic_distance(goal_xz)
    atg_prev = abs(float(wrap_angle(sim.state.yaw - goal_yaw)))
    rewards, flags = [], []
    for a in actions:
        sim.step(int(a))
        dtg = sim.geodesic_distance(goal_xz)
        atg = abs(float(wrap_angle(sim.state.yaw - goal_yaw)))
        success = a == STOP and dtg < 1.0
        angle_success = success and math.degrees(atg) < 25.0
        r = SLACK + (dtg_prev - dtg) + (atg_prev - atg if dtg <= 1.0 else 0.0)
        r += SUCCESS * success + ANGLE * angle_success
        rewards.append(r)
        flags.append((success, angle_success, dtg <= 1.0))
        dtg_prev, atg_prev = dtg, atg
    return np.array(rewards), flags


def play(env, actions):
    env.reset()
    rewards, infos = [], []
    for a in actions:
        _, r, done, info = env.step(int(a), auto_reset=False)
        rewards.append(r)
        infos.append(info)
        if done:
            break
    return np.array(rewards), infos


def far_episode(dataset, config):
    ds = open_dataset(dataset)
    return next(k for k in sorted(ds.keys()) if ds.record(*k).geodesic_distance > 2.5)


def test_expert_trajectory_reward_matches_hand_computed_values(dataset, config):
    key = far_episode(dataset, config)
    env = NavEnv(config, episodes=[key])
    sim, record = reference(dataset, key)
    actions = record.expert_actions
    expected, flags = hand_rewards(sim, record, actions)
    rewards, infos = play(env, actions)
    np.testing.assert_allclose(rewards, expected, atol=1e-9)
    assert flags[-1][:2] == (True, True)  # the expert ends in an angle success: +5 +5
    assert expected[-1] > 9.5 and infos[-1]["metrics"]["success"] == 1.0 and infos[-1]["metrics"]["angle_success"] == 1.0
    assert infos[-1]["metrics"]["spl"] > 0.5
    # there are steps outside 1 m (no angle term) and inside it
    assert any(not f[2] for f in flags) and any(f[2] for f in flags[:-1])


def test_turning_far_away_costs_only_the_slack_and_near_the_goal_counts_the_angle(dataset, config):
    key = far_episode(dataset, config)
    env = NavEnv(config, episodes=[key, key])
    # far from the goal: turning changes atg but the reward is the slack alone
    rewards, infos = play(env, [TURN_LEFT, TURN_LEFT, TURN_RIGHT])
    assert all(i["dtg"] > 1.0 for i in infos)
    np.testing.assert_allclose(rewards, SLACK, atol=1e-12)
    # walk the expert path without its STOP, turn away three times, then STOP: success, no angle success
    sim, record = reference(dataset, key)
    actions = [*record.expert_actions[:-1], TURN_LEFT, TURN_LEFT, TURN_LEFT, STOP]
    expected, flags = hand_rewards(sim, record, actions)
    rewards, infos = play(env, actions)
    np.testing.assert_allclose(rewards, expected, atol=1e-9)
    turns = rewards[-4:-1]
    atgs = [infos[-5]["atg"]] + [i["atg"] for i in infos[-4:-1]]
    np.testing.assert_allclose(turns, SLACK + np.array(atgs[:-1]) - np.array(atgs[1:]), atol=1e-9)
    assert flags[-1] == (True, False, True)
    assert abs(rewards[-1] - (SUCCESS + SLACK)) < 1e-9
    assert infos[-1]["metrics"]["success"] == 1.0 and infos[-1]["metrics"]["angle_success"] == 0.0


def test_stop_far_away_and_step_limit_end_the_episode(dataset, config):
    key = far_episode(dataset, config)
    env = NavEnv(config, episodes=[key])
    rewards, infos = play(env, [MOVE_FORWARD, STOP, MOVE_FORWARD])
    assert len(rewards) == 2 and infos[-1]["metrics"]["success"] == 0.0
    assert abs(rewards[-1] - SLACK) < 1e-12
    short = replace(config, reward=RewardConfig(max_steps=5))
    env = NavEnv(short, episodes=[key])
    rewards, infos = play(env, [TURN_LEFT] * 20)
    assert len(rewards) == 5 and infos[-1]["metrics"]["num_steps"] == 5.0
    # an exhausted finite list returns blank observations and done
    obs = env.reset()
    assert env.exhausted and not obs["rgb"].any()
    assert env.step(MOVE_FORWARD)[2] is True


def test_episode_streams_are_deterministic_and_partition_scenes():
    keys = [(s, "goTo", i) for s in ("a", "b", "c", "d") for i in range(3)]
    take = lambda it, n: [next(it) for _ in range(n)]  # noqa: E731
    assert take(episode_order(keys, 3, 1, 2), 12) == take(episode_order(keys, 3, 1, 2), 12)
    assert take(episode_order(keys, 3, 1, 2), 12) != take(episode_order(keys, 4, 1, 2), 12)
    first = take(episode_order(keys, 0, 0, 2), 6)
    second = take(episode_order(keys, 0, 1, 2), 6)
    assert {k[0] for k in first} == {"a", "c"} and {k[0] for k in second} == {"b", "d"}
    assert sorted(first) == sorted(k for k in keys if k[0] in "ac")  # one pass plays each once
    # grouped by scene within a pass
    scenes = [k[0] for k in first]
    assert scenes[:3] == [scenes[0]] * 3
    # fewer scenes than environments: episodes are strided
    many = [set(take(episode_order(keys[:3], 0, g, 3), 1)) for g in range(3)]
    assert set.union(*many) == set(keys[:3])


def test_expert_frames_start_at_the_reset_view_and_pixel_goals_differ(dataset, config):
    key = far_episode(dataset, config)
    env = NavEnv(config, episodes=[key])
    obs = env.reset()
    rgb, goal, actions, pose = env.expert_frames(key)
    assert rgb.shape == (len(actions), 32, 32, 3) and goal.shape == (16,) and pose.shape == (len(actions), 4)
    # the goal-pose targets in the simulator's own frame: a forward step brings the goal one
    # step nearer along the heading and leaves it as far to the side; a turn keeps its distance
    step = env.agent.forward_step / GOAL_POSE_SCALE_M
    for i in np.flatnonzero(actions[:-1] == 1):
        if abs(np.hypot(*pose[i + 1, :2]) - np.hypot(*pose[i, :2])) > 1e-6:  # not a collision
            np.testing.assert_allclose(pose[i + 1, :2], [pose[i, 0] - step, pose[i, 1]], atol=1e-5)
    for i in np.flatnonzero(actions[:-1] >= 2):
        np.testing.assert_allclose(np.hypot(*pose[i + 1, :2]), np.hypot(*pose[i, :2]), atol=1e-5)
    # the expert stops on the goal, turned to its heading
    assert np.hypot(*pose[-1, :2]) * GOAL_POSE_SCALE_M < 0.5 and pose[-1, 3] > np.cos(np.radians(15))
    np.testing.assert_array_equal(rgb[0], obs["rgb"])
    np.testing.assert_array_equal(goal, obs["goal"])
    images = np.random.default_rng(0).integers(0, 255, (3, 64, 64, 3), dtype=np.uint8)
    g = pixel_goal_embedding(images, 16)
    assert g.shape == (3, 16) and g.dtype == np.float32
    np.testing.assert_array_equal(g, pixel_goal_embedding(images, 16))
    assert np.linalg.matrix_rank(g) == 3


def test_scan_demonstrations_look_until_the_goal_is_in_view_then_reach_it(dataset, config):
    """Every episode of the dataset: the scan's leading left turns end at the first heading
    that shows the goal (or one short of a full circle), and the actions, played in the
    environment, succeed with the goal heading."""
    ds = open_dataset(dataset)
    scanned = 0
    for key in sorted(ds.keys()):
        env = NavEnv(config, episodes=[key])
        env.reset()
        actions = env.expert_frames(key, "scan").actions
        navmap, spec = env.sim.navmap, env.episode
        yaws = [spec.start_yaw]
        for _ in range(10):
            yaws.append(turn(yaws[-1], LEFT, env.agent))
        seen = [goal_in_view(navmap, spec.start_position[[0, 2]], y, spec.goal_xz, env.agent) for y in yaws]
        turns = seen.index(True) if True in seen else 11
        assert (actions[:turns] == TURN_LEFT).all() and len(actions) > turns
        scanned += turns > 0
        for a in actions:
            _, _, done, info = env.step(int(a), auto_reset=False)
        assert done and info["metrics"]["success"] == 1.0 and info["metrics"]["angle_success"] == 1.0, key
    assert scanned  # some episode starts facing away from its goal
    with pytest.raises(ValueError, match="demonstration"):
        env.expert_frames(key, "human")


def test_worker_processes_match_the_in_process_variant(config):
    actions = np.random.default_rng(1).integers(0, 4, size=(12, 2))
    local = InProcessVecEnv([NavEnv(config, g, 2) for g in range(2)])
    remote = VecEnv(config, 2)
    try:
        a, b = local.reset(), remote.reset()
        np.testing.assert_array_equal(a["rgb"], b["rgb"])
        episodes = 0
        for step in actions:
            (oa, ra, da, ia), (ob, rb, db, ib) = local.step(step), remote.step(step)
            np.testing.assert_array_equal(oa["rgb"], ob["rgb"])
            np.testing.assert_array_equal(oa["goal"], ob["goal"])
            np.testing.assert_array_equal(ra, rb)
            np.testing.assert_array_equal(da, db)
            assert [i.get("key") for i in ia] == [i.get("key") for i in ib]
            episodes += int(da.sum())
        assert episodes > 0  # random actions STOP now and then: auto-reset was exercised
        assert [s.key for s in local.current_episodes()] == [s.key for s in remote.current_episodes()]
        np.testing.assert_array_equal(local.expert_actions(), remote.expert_actions())  # DAgger's labels
    finally:
        remote.close()


def test_a_step_reply_carries_the_label_a_separate_expert_query_gives(config):
    """DAgger's labels come back with each step (one pipe round trip): the same actions a
    separate expert_actions() call gives after a plain step, through worker processes too."""
    actions = np.random.default_rng(2).integers(0, 4, size=(12, 2))
    plain = InProcessVecEnv([NavEnv(config, g, 2) for g in range(2)])
    labelled = VecEnv(config, 2)
    try:
        plain.reset(), labelled.reset()
        dones = 0
        for step in actions:
            _, _, done, _ = plain.step(step)
            _, _, _, infos = labelled.step(step, expert=True)
            assert [info["expert_action"] for info in infos] == plain.expert_actions().tolist()
            dones += int(done.sum())
        assert dones > 0  # a label of the next episode's first state was among them
        assert "expert_action" not in plain.step(actions[0])[3][0]  # only when asked for
    finally:
        labelled.close()


def test_a_worker_answers_an_unknown_command_with_an_error(config):
    remote = VecEnv(config, 1)
    try:
        with pytest.raises(RuntimeError, match="unknown environment command 'jump'"):
            remote._call("jump")
        assert remote.reset()["rgb"].shape == (1, 32, 32, 3)  # the worker is still serving
    finally:
        remote.close()
