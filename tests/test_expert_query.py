"""The per-pose expert of DAgger (a2data.expert_query) on a generated house: from random
poses it reaches the goal and ends facing the goal heading; on a recorded follower
trajectory it gives the follower's own actions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from a2data.agent import STOP, AgentConfig, wrap_angle
from a2data.expert import ExpertConfig, follow_path
from a2data.expert_query import CellGraph, ExpertQuery
from a2data.navmap import build_navmaps
from a2data.paths import PathFinder
from a2data.scenes import load_scene
from a2data.sim import replay_actions
from a2train.teachers import teach

AGENT = AgentConfig()


@pytest.fixture(scope="module")
def navmap():
    maps = build_navmaps(load_scene("procedural:7"), AGENT)
    return max(maps, key=lambda m: m.navigable.sum())


def island_points(navmap, rng, count):
    cells = np.argwhere(navmap.islands == 0)
    return navmap.cells_to_xz(cells[rng.choice(len(cells), count, replace=False)])


def roll_out(query, navmap, position, yaw):
    """Follow the query's actions until STOP → (position, yaw, path length, actions)."""
    actions = teach(query, navmap, position, yaw, AGENT)
    positions, yaws, _ = replay_actions(navmap, position, yaw, actions, AGENT)
    xz = positions[:, [0, 2]]
    return xz[-1], float(yaws[-1]), float(np.linalg.norm(np.diff(xz, axis=0), axis=1).sum()), actions.tolist()


def test_from_20_random_poses_the_expert_reaches_the_goal_facing_its_heading(navmap):
    rng = np.random.default_rng(3)
    goal, goal_yaw = island_points(navmap, rng, 1)[0], 1.0
    query = ExpertQuery.build(CellGraph(navmap), goal, goal_yaw, AGENT)
    starts = island_points(navmap, rng, 20)
    assert np.isfinite(query.field.at(starts)).all()
    for start, yaw in zip(starts, rng.uniform(-math.pi, math.pi, 20)):
        end, end_yaw, length, actions = roll_out(query, navmap, start, yaw)
        assert actions[-1] == STOP, f"no STOP within {AGENT.max_steps} actions from {start}"
        assert np.linalg.norm(end - goal) <= ExpertConfig().goal_tolerance
        assert abs(math.degrees(wrap_angle(end_yaw - goal_yaw))) <= 15.0
        # close to the shortest path: the field's distance is within 3 % of the geodesic
        assert length <= 1.2 * float(query.field.at(start[None])[0]) + AGENT.forward_step


def test_the_field_is_the_geodesic_distance_up_to_a_few_percent(navmap):
    rng = np.random.default_rng(4)
    goal = island_points(navmap, rng, 1)[0]
    field = CellGraph(navmap).field(goal, exact_radius=1.5)
    points = navmap.cells_to_xz(navmap.xz_to_cells(island_points(navmap, rng, 40)))  # cell centres
    geodesic = PathFinder(navmap).geodesic_distance(goal, points)
    ratio = field.at(points) / geodesic
    assert np.all(ratio > 0.97) and np.all(ratio < 1.05), ratio
    assert field.at(goal[None])[0] < navmap.resolution
    assert not np.isfinite(field.at(np.array([[1e6, 1e6]]))[0])


def test_on_the_recorded_trajectory_the_labels_are_the_followers_actions(navmap):
    rng = np.random.default_rng(5)
    start, goal = island_points(navmap, rng, 2)
    path = PathFinder(navmap).shortest_path(start, goal)
    result = follow_path(navmap, PathFinder(navmap), path, 0.3, -2.0, AGENT)
    query = ExpertQuery.build(CellGraph(navmap), goal, -2.0, AGENT).with_trajectory(start, 0.3, result.actions)
    _, _, _, actions = roll_out(query, navmap, start, 0.3)
    np.testing.assert_array_equal(actions, result.actions)
