"""Teachers (`--demonstration`): the searching teacher reaches the goal on generated houses,
never plans on a cell its camera has not shown it before it has seen the goal, is
deterministic, and labels DAgger's states with the memory of the episode it is in."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from a2data.agent import MOVE_FORWARD, STOP
from a2data.expert_query import CellGraph, ExpertQuery
from a2data.sim import apply_action
from a2train.cli import main
from a2train.env import EnvConfig, GoalConfig, NavEnv
from a2train.teachers import ObservedMap, SearchTeacher, teach
from dataset_fixtures import build_dataset

SCENES = ("procedural:7", "procedural:8")
#: Metres from the trajectory beyond which a changed map cannot change a collision test.
COLLISION_REACH = 0.5


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("teachers"), SCENES, ["goTo"], episodes=3)


@pytest.fixture(scope="module")
def env(dataset) -> NavEnv:
    return NavEnv(EnvConfig(dataset, "goTo", goal=GoalConfig(source="learned"), image_size=32))


def episode(env: NavEnv, key):
    spec = env._spec(key)
    return spec, env._scenes[key[0]].levels[spec.level][0]


def search_teacher(env: NavEnv, spec, navmap) -> SearchTeacher:
    query = ExpertQuery.build(CellGraph(navmap), spec.goal_xz, spec.goal_yaw, env.agent)
    return SearchTeacher(query, spec.goal_image_xz, env.agent)


def walk(teacher: SearchTeacher, navmap, spec, agent):
    """Roll the teacher out → (actions, per step: known-free cells before the action, goal seen after it)."""
    p, yaw = spec.start_position[[0, 2]].copy(), spec.start_yaw
    actions, known, seen = [], [], []
    while len(actions) < agent.max_steps:
        was_seen = teacher.goal_seen
        action = teacher.action(p, yaw)
        actions.append(action)
        known.append(None if was_seen or teacher.goal_seen else teacher.memory.known_free.copy())
        seen.append(teacher.goal_seen)
        if action == STOP:
            break
        p, yaw, _ = apply_action(navmap, p, yaw, action, agent)
    return np.array(actions), known, seen


def test_the_searching_teacher_reaches_the_goal(env):
    keys = sorted(env.dataset.keys())
    reached = 0
    for key in keys:
        frames = env.expert_frames(key, "search")
        spec, navmap = episode(env, key)
        p, yaw = spec.start_position[[0, 2]].copy(), spec.start_yaw
        for action in frames.actions[:-1]:
            p, yaw, _ = apply_action(navmap, p, yaw, int(action), env.agent)
        reached += frames.actions[-1] == STOP and np.linalg.norm(p - spec.goal_xz) <= env.agent.success_distance
        assert len(frames.rgb) == len(frames.actions) and frames.actions.dtype == np.int64
    assert reached >= len(keys) - 1, f"{reached} of {len(keys)} reached"


def test_before_it_sees_the_goal_it_moves_and_decides_on_observed_cells_only(env):
    for key in sorted(env.dataset.keys())[:3]:
        spec, navmap = episode(env, key)
        actions, known, seen = walk(search_teacher(env, spec, navmap), navmap, spec, env.agent)
        assert any(seen), "the goal never came into view"
        first_seen = seen.index(True)
        # every forward step while searching starts and ends on floor it has observed
        p, yaw = spec.start_position[[0, 2]].copy(), spec.start_yaw
        for i, action in enumerate(actions[:first_seen]):
            new_p, yaw, _ = apply_action(navmap, p, yaw, int(action), env.agent)
            if action == MOVE_FORWARD:
                for point in (p, new_p):
                    row, col = navmap.xz_to_cells(point[None])[0]
                    assert known[i][row, col], f"{key} step {i}: a move through an unobserved cell"
            p = new_p
        # a map that differs only where it has not looked gives the same search
        memory = ObservedMap(navmap, env.agent)
        p, yaw = spec.start_position[[0, 2]].copy(), spec.start_yaw
        trajectory = [p]
        for action in actions[:first_seen + 1]:
            memory.observe(p, yaw, spec.goal_image_xz)
            p, yaw, _ = apply_action(navmap, p, yaw, int(action), env.agent)
            trajectory.append(p)
        centres = navmap.cells_to_xz(np.indices(navmap.shape).reshape(2, -1).T).reshape(*navmap.shape, 2)
        near = np.min([np.linalg.norm(centres - q, axis=-1) for q in trajectory], axis=0) <= COLLISION_REACH
        floor = memory.observed & navmap.navigable
        touching = np.zeros_like(floor)
        touching[1:] |= floor[:-1]
        touching[:-1] |= floor[1:]
        touching[:, 1:] |= floor[:, :-1]
        touching[:, :-1] |= floor[:, 1:]
        unseen = ~memory.observed & ~touching & ~near
        assert unseen.sum() > 100  # the test would prove nothing on a map it had fully seen
        other = replace(navmap, navigable=np.where(unseen, ~navmap.navigable, navmap.navigable))
        other_actions, _, other_seen = walk(search_teacher(env, spec, other), other, spec, env.agent)
        assert other_seen.index(True) == first_seen
        assert np.array_equal(other_actions[:first_seen], actions[:first_seen])  # then the expert takes over


def test_the_searching_teacher_is_deterministic(env):
    key = sorted(env.dataset.keys())[1]
    a, b = env.expert_frames(key, "search"), env.expert_frames(key, "search")
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.rgb, b.rgb)
    spec, navmap = episode(env, key)
    assert np.array_equal(teach(search_teacher(env, spec, navmap), navmap, spec.start_position[[0, 2]],
                                spec.start_yaw, env.agent), a.actions)


@pytest.mark.parametrize("teacher", ["scan", "search"])
def test_dagger_labels_come_from_the_same_teacher_with_the_episodes_memory(dataset, env, teacher):
    key = sorted(env.dataset.keys())[2]
    labelled = NavEnv(EnvConfig(dataset, "goTo", goal=GoalConfig(source="learned"), image_size=32, teacher=teacher),
                      episodes=[key])
    labelled.reset()
    actions = []
    while True:
        actions.append(labelled.expert_action())
        _, _, done, _ = labelled.step(actions[-1])
        if done:
            break
    assert np.array_equal(actions, env.expert_frames(key, teacher).actions)


def test_bc_and_dagger_train_on_the_searching_teacher(dataset, tmp_path, capsys):
    base = ["finetune", "--data", str(dataset), "--action", "goTo", "--goal-source", "learned", "--no-augment",
            "--no-progress", "--demonstration", "search", "--bc-batch-episodes", "2"]
    assert main([*base, "--algo", "bc", "--total-steps", "60", "--out", str(tmp_path / "bc")]) == 0
    assert main([*base, "--algo", "dagger", "--total-steps", "40", "--num-envs", "2", "--in-process-envs",
                 "--dagger-episodes", "2", "--out", str(tmp_path / "dagger")]) == 0
    capsys.readouterr()
    assert main([*base, "--algo", "ppo", "--out", str(tmp_path / "ppo")]) == 2
    assert "--demonstration search is for --algo bc or dagger" in capsys.readouterr().err
