"""The motion model and the Simulator on synthetic navigable grids."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from a2data.agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, AgentConfig, heading_vector
from a2data.navmap import NavMap
from a2data.paths import PathFinder
from a2data.sim import LEFT, RIGHT, Simulator, apply_action, forward_step, turn
from navgrids import empty_room, navmap_from_grid, two_rooms

AGENT = AgentConfig()


def test_forward_moves_one_step_along_the_heading():
    navmap = navmap_from_grid(empty_room(60, 60))
    start = np.array([1.5, 1.5])
    for yaw in (0.0, math.pi / 2, -math.pi / 3, math.pi):
        new, collided = forward_step(navmap, start, yaw, AGENT)
        assert not collided
        np.testing.assert_allclose(new - start, AGENT.forward_step * heading_vector(yaw), atol=1e-12)
    # yaw 0 looks along -Z
    new, _ = forward_step(navmap, start, 0.0, AGENT)
    assert new[1] < start[1] and new[0] == pytest.approx(start[0])


def test_forward_into_a_wall_collides_without_moving():
    navmap = navmap_from_grid(empty_room(60, 60))  # free cells span x, z in [0.05, 2.95)
    start = np.array([1.5, 0.2])  # 0.15 m from the blocked border at z < 0.05, facing -Z
    new, collided = forward_step(navmap, start, 0.0, AGENT)
    assert collided
    np.testing.assert_array_equal(new, start)
    # the other way is free
    new, collided = forward_step(navmap, start, math.pi, AGENT)
    assert not collided and new[1] == pytest.approx(0.45)


def test_substeps_catch_a_thin_wall():
    grid = empty_room(60, 60)
    grid[30, 1:-1] = False  # one-cell (5 cm) wall at z in [1.5, 1.55)
    navmap = navmap_from_grid(grid)
    start = np.array([1.5, 1.62])  # wall lies 0.07-0.12 m ahead when facing -Z
    end = start + AGENT.forward_step * heading_vector(0.0)
    assert navmap.is_navigable(np.stack([start, end])).all()  # both ends free: only sub-steps see it
    new, collided = forward_step(navmap, start, 0.0, AGENT)
    assert collided and np.array_equal(new, start)
    coarse = AgentConfig(collision_substep=AGENT.forward_step)
    new, collided = forward_step(navmap, start, 0.0, coarse)
    assert not collided  # without sub-steps the agent would pass through


def test_turn_conventions():
    assert turn(0.0, LEFT, AGENT) == pytest.approx(math.radians(30))
    assert turn(0.0, RIGHT, AGENT) == pytest.approx(-math.radians(30))
    yaw = 0.0
    for _ in range(3):
        yaw = turn(yaw, LEFT, AGENT)
    # facing -Z, turning left by 90 degrees faces -X
    np.testing.assert_allclose(heading_vector(yaw), [-1.0, 0.0], atol=1e-12)
    assert yaw == pytest.approx(math.pi / 2)
    for _ in range(12):
        yaw = turn(yaw, LEFT, AGENT)
        assert -math.pi < yaw <= math.pi
    assert yaw == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError, match="LEFT"):
        turn(0.0, 2, AGENT)


def test_apply_action_stop_and_bad_action():
    navmap = navmap_from_grid(empty_room())
    position = np.array([1.0, 1.0])
    new, yaw, collided = apply_action(navmap, position, 0.5, STOP, AGENT)
    assert np.array_equal(new, position) and yaw == 0.5 and not collided
    with pytest.raises(ValueError, match="action"):
        apply_action(navmap, position, 0.5, 7, AGENT)


@dataclass
class _Rendered:
    rgb: np.ndarray


class _StubRenderer:
    """Encodes the pose into the image so the test sees which pose was rendered."""

    def __init__(self):
        self.calls = []

    def render_agent(self, positions, yaws):
        self.calls.append((np.array(positions), np.array(yaws)))
        image = np.zeros((len(positions), 4, 4, 3), np.uint8)
        image[:, 0, 0, 0] = len(self.calls)
        return _Rendered(image)


def _raised(navmap: NavMap, height: float) -> NavMap:
    return NavMap(
        navmap.level, height, navmap.x0, navmap.z0, navmap.resolution, navmap.navigable, navmap.islands,
        navmap.island_areas, np.full(navmap.shape, height, np.float32),
    )


def test_simulator_steps_render_and_measure():
    navmap = _raised(navmap_from_grid(two_rooms()), 0.75)
    renderer = _StubRenderer()
    sim = Simulator(navmap, AGENT, renderer=renderer, pathfinder=PathFinder(navmap))
    observation = sim.reset(np.array([1.0, 9.0, 1.0]), 0.0)
    assert observation.shape == (4, 4, 3) and observation[0, 0, 0] == 1
    assert sim.state.position.tolist() == [1.0, 0.75, 1.0]  # y comes from the map
    rendered_positions, rendered_yaws = renderer.calls[0]
    assert rendered_positions.shape == (1, 3) and rendered_yaws.shape == (1,)

    result = sim.step(MOVE_FORWARD)
    assert not result.collided and result.state.position[2] == pytest.approx(0.75)
    assert result.observation[0, 0, 0] == 2
    before = sim.state
    result = sim.step(STOP)
    assert np.array_equal(result.state.position, before.position) and result.state.yaw == before.yaw
    result = sim.step(TURN_LEFT)
    assert result.state.yaw == pytest.approx(math.radians(30))
    sim.step(TURN_RIGHT)
    for _ in range(10):  # walk into the border wall at z = 0.05
        result = sim.step(MOVE_FORWARD)
    assert result.collided and result.state.position[2] >= 0.05

    goal = np.array([4.0, 1.0])
    distance = sim.geodesic_distance(goal)
    assert distance == pytest.approx(sim.pathfinder.shortest_path(sim.state.position_xz, goal).length)
    assert distance > np.linalg.norm(goal - sim.state.position_xz)  # the wall is in the way
    assert math.isinf(sim.geodesic_distance(np.array([-1.0, -1.0])))


def test_simulator_without_renderer_or_pathfinder():
    navmap = navmap_from_grid(empty_room())
    sim = Simulator(navmap)
    with pytest.raises(RuntimeError, match="reset"):
        sim.step(MOVE_FORWARD)
    assert sim.reset(np.array([1.0, 1.0]), 0.0) is None
    assert sim.step(MOVE_FORWARD).observation is None
    assert sim.geodesic_distance(np.array([1.0, 2.0])) == pytest.approx(np.hypot(0.0, 2.0 - 0.75))
    with pytest.raises(ValueError, match="position"):
        sim.reset(np.zeros(4), 0.0)
