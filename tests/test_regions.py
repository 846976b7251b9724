"""Region success (a2train.regions) on hand-made regions: each action's rule, its edge cases
(no STOP, empty trajectory, a door used twice), and the goPast direction of travel."""

from __future__ import annotations

import numpy as np
import pytest

from a2data.errors import InputError
from a2train.regions import RegionConfig, RegionTask, region_success, travel_direction

CONFIG = RegionConfig()


def room(action: str, entrances=((0.0, 1.0), (2.0, 1.0))) -> RegionTask:
    """R = the square x, z in [0, 2) m on a 0.1 m grid from the origin, entrances on its left and right walls."""
    return RegionTask(action, CONFIG, np.ones((20, 20), bool), (0, 0), 0.0, 0.0, 0.1,
                      np.array(entrances, np.float64).reshape(-1, 2))


def test_go_into_needs_the_stop_inside():
    task = room("goInto")
    assert region_success(task, [[-1.0, 1.0], [1.0, 1.0]], stopped=True)
    assert not region_success(task, [[-1.0, 1.0], [1.0, 1.0]], stopped=False)  # ran out of steps
    assert not region_success(task, [[1.0, 1.0], [-1.0, 1.0]], stopped=True)
    assert not region_success(task, np.zeros((0, 2)), stopped=True)


def test_exit_takes_any_entrance_within_the_radius():
    task = room("exit")
    assert region_success(task, [[1.0, 1.0], [-1.0, 1.0]], stopped=True)  # left door, 1 m out
    assert region_success(task, [[1.0, 1.0], [3.2, 1.0]], stopped=True)  # the other door, 1.2 m out
    assert not region_success(task, [[1.0, 1.0], [-2.0, 1.0]], stopped=True)  # 2 m out: too far
    assert not region_success(task, [[1.0, 1.0], [1.5, 1.0]], stopped=True)  # still inside
    assert not region_success(room("exit", entrances=()), [[1.0, 1.0], [-1.0, 1.0]], stopped=True)


def test_go_through_enters_by_one_door_and_leaves_by_another():
    task = room("goThrough")
    through = [[-0.5, 1.0], [0.5, 1.0], [1.5, 1.0], [2.5, 1.0]]
    assert region_success(task, through, stopped=True)
    assert not region_success(task, through, stopped=False)
    back_out = [[-0.5, 1.0], [0.5, 1.0], [-0.5, 1.0]]  # in and out by the same door
    assert not region_success(task, back_out, stopped=True)
    around = [[-0.5, 1.0], [-0.5, 3.0], [2.5, 3.0], [2.5, 1.0]]  # never inside
    assert not region_success(task, around, stopped=True)
    assert not region_success(room("goThrough", entrances=[(0.0, 1.0)]), through, stopped=True)


def test_go_past_comes_near_the_landmark_and_stops_beyond_it():
    task = RegionTask("goPast", CONFIG, landmark_xz=np.array([2.0, 0.0]), travel_xz=np.array([1.0, 0.0]))
    assert region_success(task, [[0.0, 0.0], [2.0, 0.5], [3.5, 0.0]], stopped=True)
    assert not region_success(task, [[0.0, 0.0], [2.0, 0.5], [1.5, 0.0]], stopped=True)  # stopped short
    # stopped at the landmark, a little ahead of it: a goTo success, not going past it
    assert not region_success(task, [[0.0, 0.0], [2.0, 0.5], [2.6, 0.0]], stopped=True)
    loose = RegionTask("goPast", RegionConfig(pass_margin=0.0), landmark_xz=np.array([2.0, 0.0]),
                       travel_xz=np.array([1.0, 0.0]))
    assert region_success(loose, [[0.0, 0.0], [2.0, 0.5], [2.6, 0.0]], stopped=True)
    assert not region_success(task, [[0.0, 3.0], [4.0, 3.0]], stopped=True)  # never within 1 m


def test_travel_direction_follows_a_bend():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    assert np.allclose(travel_direction(path, np.array([0.5, 0.0]), 0.25), [1.0, 0.0])
    assert np.allclose(travel_direction(path, np.array([1.0, 0.6]), 0.25), [0.0, 1.0])
    assert np.allclose(travel_direction(path[:1], np.zeros(2), 0.5), [0.0, 0.0])


def test_region_config_rejects_non_positive_thresholds():
    with pytest.raises(InputError, match="entrance_radius"):
        RegionConfig(entrance_radius=0.0)
    with pytest.raises(InputError, match="pass_margin"):
        RegionConfig(pass_margin=-0.5)
