"""The expert follower: reaches the goal, replays exactly in the Simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from a2data.agent import STOP, TURN_LEFT, TURN_RIGHT, AgentConfig, wrap_angle
from a2data.expert import ExpertConfig, follow_path
from a2data.paths import PathFinder
from a2data.sim import Simulator
from navgrids import empty_room, multi_room, navmap_from_grid, random_free_points, u_corridor

AGENT = AgentConfig()
CONFIG = ExpertConfig()


def replay(navmap, result):
    sim = Simulator(navmap, AGENT)
    sim.reset(result.positions[0], result.yaws[0])
    for k, action in enumerate(result.actions):
        state = sim.step(int(action)).state
        assert np.array_equal(state.position, result.positions[k + 1])
        assert state.yaw == result.yaws[k + 1]
    return sim.state


@pytest.mark.parametrize("seed", [0, 1])
def test_expert_reaches_random_goals_and_replays_exactly(seed):
    navmap = navmap_from_grid(multi_room(np.random.default_rng(seed), 120, 160, 3))
    finder = PathFinder(navmap)
    rng = np.random.default_rng(100 + seed)
    points = random_free_points(navmap, rng, 80)
    results = 0
    for k, (start, goal) in enumerate(zip(points[:40], points[40:])):
        path = finder.shortest_path(start, goal)
        goal_yaw = float(rng.uniform(-math.pi, math.pi)) if k % 2 else None
        result = follow_path(navmap, finder, path, float(rng.uniform(-math.pi, math.pi)), goal_yaw, AGENT, CONFIG)
        if result is None:
            continue
        results += 1
        assert result.actions.dtype == np.int8 and result.actions[-1] == STOP
        assert (result.actions[:-1] != STOP).all()
        assert len(result.actions) <= AGENT.max_steps
        assert result.positions.shape == (len(result.actions) + 1, 3) and result.yaws.shape == (len(result.actions) + 1,)
        np.testing.assert_array_equal(result.positions[0, [0, 2]], start)
        assert navmap.is_navigable(result.positions[:, [0, 2]]).all()
        final = replay(navmap, result)
        assert np.array_equal(final.position, result.final_position) and final.yaw == result.final_yaw
        assert np.linalg.norm(result.final_position[[0, 2]] - goal) <= CONFIG.goal_tolerance
        if goal_yaw is not None:
            assert abs(wrap_angle(goal_yaw - result.final_yaw)) <= math.radians(CONFIG.heading_tolerance_deg) + 1e-9
    assert results >= 38  # the follower may give up on a rare pinch, the caller rejects those


def test_expert_in_a_u_corridor_follows_the_bend():
    navmap = navmap_from_grid(u_corridor())
    finder = PathFinder(navmap)
    start, goal = np.array([0.4, 0.3]), np.array([3.6, 0.3])
    path = finder.shortest_path(start, goal)
    result = follow_path(navmap, finder, path, 0.0, None, AGENT, CONFIG)
    assert result is not None
    # it walks about the path length, not much more
    forward_moves = int((result.actions == 1).sum())
    assert forward_moves * AGENT.forward_step <= path.length * 1.3 + AGENT.forward_step
    replay(navmap, result)


def test_already_at_the_goal_only_turns_then_stops():
    navmap = navmap_from_grid(empty_room())
    finder = PathFinder(navmap)
    point = np.array([1.0, 1.0])
    path = finder.shortest_path(point, point + 0.05)
    result = follow_path(navmap, finder, path, 0.0, math.pi / 2, AGENT, CONFIG)
    assert result.actions.tolist() == [TURN_LEFT, TURN_LEFT, TURN_LEFT, STOP]
    result = follow_path(navmap, finder, path, 0.0, -math.pi / 2 + 0.1, AGENT, CONFIG)
    assert result.actions.tolist() == [TURN_RIGHT, TURN_RIGHT, TURN_RIGHT, STOP]
    assert follow_path(navmap, finder, path, 0.0, None, AGENT, CONFIG).actions.tolist() == [STOP]


def test_gives_up_beyond_max_steps():
    navmap = navmap_from_grid(empty_room())
    finder = PathFinder(navmap)
    path = finder.shortest_path(np.array([0.5, 0.5]), np.array([3.5, 2.5]))
    assert follow_path(navmap, finder, path, 0.0, None, AgentConfig(max_steps=5), CONFIG) is None
    assert follow_path(navmap, finder, path, 0.0, None, AGENT, CONFIG) is not None


def test_compiled_wrap_is_wrap_angle_to_the_bit():
    from a2data.pursuit import _wrap

    rng = np.random.default_rng(0)
    angles = np.concatenate([rng.uniform(-20, 20, 20000), rng.uniform(-1e-6, 1e-6, 1000),
                             [0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -3 * math.pi, np.nextafter(math.pi, 4)]])
    for angle in angles.tolist():
        expected = float(wrap_angle(angle))
        got = _wrap(angle)
        assert got == expected and math.copysign(1, got) == math.copysign(1, expected), angle


def test_aim_heading_is_numpys_wherever_it_decides_a_turn():
    """libm's atan2 gives the aim heading; within AIM_BAND of a decision threshold (half a
    turn, π) it is recomputed with numpy's arctan2 (yaw_from_direction), so no turn depends
    on a last-bit difference between the two."""
    from a2data.agent import yaw_from_direction
    from a2data.pursuit import AIM_BAND, _aim_error

    half_turn = math.radians(AGENT.turn_deg) / 2
    rng = np.random.default_rng(1)
    directions = rng.normal(size=(20000, 2)) * rng.choice([1e-3, 1.0, 30.0], size=(20000, 1))
    numpy_yaws = yaw_from_direction(directions[:, 0], directions[:, 1])
    libm_yaws = np.array([math.atan2(-dx, -dz) for dx, dz in directions.tolist()])
    assert np.abs(numpy_yaws - libm_yaws).max() < AIM_BAND / 1000  # at most a last-bit difference
    for (dx, dz), libm, exact in zip(directions[:200].tolist(), libm_yaws[:200].tolist(), numpy_yaws[:200].tolist()):
        yaw = float(rng.uniform(-math.pi, math.pi))
        error, aim, recomputed = _aim_error(libm, False, dx, dz, yaw, half_turn)  # away from the thresholds
        assert (error, aim, recomputed) == (float(wrap_angle(libm - yaw)), libm, False) or abs(abs(error) - half_turn) < AIM_BAND
        for threshold in (half_turn, -half_turn, math.pi):  # the error lands on a threshold: numpy's heading
            yaw = float(wrap_angle(libm - threshold))
            error, aim, recomputed = _aim_error(libm, False, dx, dz, yaw, half_turn)
            assert recomputed and aim == exact and error == float(wrap_angle(exact - yaw))
            assert _aim_error(aim, True, dx, dz, yaw, half_turn) == (error, aim, True)  # kept, not asked again


def test_a_chain_is_walked_sub_path_by_sub_path_through_every_sub_goal():
    """A VLN chain may pass its own end before a spur (A → B, out to C and back to D next to
    B): followed as one path the expert STOPs at B and never goes to C; sub-path by
    sub-path it comes within goal_tolerance of B, C and D in that order, with one STOP."""
    from a2data.expert import follow_paths
    from a2data.paths import Polyline, polyline_length
    from a2data.sim import replay_actions

    navmap = navmap_from_grid(empty_room(200, 200))
    pathfinder = PathFinder(navmap)
    a, b, c, d = (np.array(p) for p in ([2.0, 5.0], [4.0, 5.0], [4.0, 7.0], [4.0, 5.1]))
    pieces = [np.array([a, b]), np.array([b, c]), np.array([c, d])]
    paths = [Polyline(p, polyline_length(p)) for p in pieces]
    joined = np.vstack([pieces[0], pieces[1][1:], pieces[2][1:]])
    config = ExpertConfig()
    whole = follow_path(navmap, pathfinder, Polyline(joined, polyline_length(joined)), 0.0, None, AgentConfig(), config)
    assert np.linalg.norm(whole.positions[:, [0, 2]] - c, axis=1).min() > 1.0  # the old chain expert skipped C
    chain = follow_paths(navmap, pathfinder, paths, 0.0, None, AgentConfig(), config)
    xz = chain.positions[:, [0, 2]]
    start = 0
    for goal in (b, c, d):
        within = np.flatnonzero(np.linalg.norm(xz[start:] - goal, axis=1) <= config.goal_tolerance)
        assert len(within), goal
        start += int(within[0])
    assert list(chain.actions).count(STOP) == 1 and chain.actions[-1] == STOP
    replayed, _, _ = replay_actions(navmap, a, 0.0, chain.actions, AgentConfig())
    assert np.array_equal(replayed[:, [0, 2]], xz)
