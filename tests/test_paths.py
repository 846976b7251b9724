"""Shortest paths on synthetic navigable grids: validity, optimality, reachability."""

from __future__ import annotations

import math

import numpy as np
import pytest

from a2data.paths import PathConfig, PathFinder, Polyline
from navgrids import (
    RES,
    empty_room,
    grid_dijkstra_length,
    islands,
    multi_room,
    navmap_from_grid,
    pillar_room,
    random_free_points,
    two_rooms,
    u_corridor,
)


def cell_xz(row: float, col: float) -> np.ndarray:
    """x-z of a point given in (fractional) cell coordinates: (col·res, row·res)."""
    return np.array([col * RES, row * RES])


def assert_valid(navmap, path: Polyline, start, goal) -> None:
    assert path.points.shape[1] == 2 and len(path.points) >= 2
    np.testing.assert_array_equal(path.points[0], start)
    np.testing.assert_array_equal(path.points[-1], goal)
    for a, b in zip(path.points[:-1], path.points[1:]):
        assert navmap.segment_free(a, b), (a, b)
    # dense sampling, 20 points per cell length
    for a, b in zip(path.points[:-1], path.points[1:]):
        n = max(int(np.ceil(np.linalg.norm(b - a) / (RES / 20))), 2)
        t = np.linspace(0, 1, n)[:, None]
        assert navmap.is_navigable(a + (b - a) * t).all(), (a, b)
    assert path.length == pytest.approx(np.linalg.norm(np.diff(path.points, axis=0), axis=1).sum())


@pytest.mark.parametrize(
    "grid",
    [empty_room(), two_rooms(), pillar_room(), u_corridor(), multi_room(np.random.default_rng(7), 120, 160, 3)],
    ids=["empty", "doorway", "pillar", "u", "house"],
)
def test_paths_stay_on_navigable_cells(grid):
    navmap = navmap_from_grid(grid)
    finder = PathFinder(navmap)
    rng = np.random.default_rng(0)
    points = random_free_points(navmap, rng, 120)
    for start, goal in zip(points[:60], points[60:]):
        path = finder.shortest_path(start, goal)
        assert path is not None
        assert_valid(navmap, path, start, goal)


def test_empty_room_is_the_straight_line():
    navmap = navmap_from_grid(empty_room())
    finder = PathFinder(navmap)
    points = random_free_points(navmap, np.random.default_rng(1), 100)
    for start, goal in zip(points[:50], points[50:]):
        path = finder.shortest_path(start, goal)
        straight = np.linalg.norm(goal - start)
        assert path.length <= straight * 1.01 + 1e-12
        assert len(path.points) == 2


def test_around_a_pillar_matches_the_analytic_length():
    # pillar occupies cells rows 30..49, cols 30..49: its square spans [30, 50] in cell units
    navmap = navmap_from_grid(pillar_room(80, 80, (30, 50, 30, 50)))
    finder = PathFinder(navmap)
    start, goal = cell_xz(40.0, 10.0), cell_xz(40.0, 70.0)
    corners = [cell_xz(30.0, 30.0), cell_xz(30.0, 50.0)]
    analytic = np.linalg.norm(corners[0] - start) + np.linalg.norm(corners[1] - corners[0]) + np.linalg.norm(goal - corners[1])
    path = finder.shortest_path(start, goal)
    assert_valid(navmap, path, start, goal)
    assert analytic - 1e-9 <= path.length <= analytic * 1.02


def test_through_a_doorway_matches_the_analytic_length():
    # wall over cols 49..51, doorway rows 25..34: the jamb corner the path bends at is (row 25, col 49|52)
    navmap = navmap_from_grid(two_rooms(60, 100, 50, (25, 35)))
    finder = PathFinder(navmap)
    start, goal = cell_xz(10.0, 20.0), cell_xz(12.0, 85.0)
    jambs = [cell_xz(25.0, 49.0), cell_xz(25.0, 52.0)]
    analytic = np.linalg.norm(jambs[0] - start) + np.linalg.norm(jambs[1] - jambs[0]) + np.linalg.norm(goal - jambs[1])
    path = finder.shortest_path(start, goal)
    assert_valid(navmap, path, start, goal)
    assert analytic - 1e-9 <= path.length <= analytic * 1.02


def test_u_corridor_is_no_longer_than_a_fine_grid_dijkstra():
    navmap = navmap_from_grid(u_corridor())
    finder = PathFinder(navmap)
    start, goal = cell_xz(5.0, 8.0), cell_xz(5.0, 72.0)
    reference = grid_dijkstra_length(navmap, start, goal, connectivity=16)
    path = finder.shortest_path(start, goal)
    assert_valid(navmap, path, start, goal)
    # 16-connected moves overestimate by at most ~2.7 %; the path must not be longer
    assert reference / 1.03 <= path.length <= reference


def test_unreachable_gives_none_and_inf():
    navmap = navmap_from_grid(islands())
    finder = PathFinder(navmap)
    left, right = cell_xz(20.0, 20.0), cell_xz(20.0, 70.0)
    assert navmap.island_of(np.stack([left, right])).tolist() in ([0, 1], [1, 0])
    assert finder.shortest_path(left, right) is None
    off_map, blocked = np.array([-5.0, -5.0]), cell_xz(20.0, 45.0)
    assert finder.shortest_path(left, off_map) is None
    assert finder.shortest_path(blocked, left) is None
    distances = finder.geodesic_distance(left, np.stack([right, off_map, blocked, left + 0.1]))
    assert np.isinf(distances[:3]).all()
    assert distances[3] == pytest.approx(np.hypot(0.1, 0.1))
    assert np.isinf(finder.geodesic_distance(blocked, np.stack([left]))).all()
    assert finder.geodesic_distance(left, np.zeros((0, 2))).shape == (0,)


def test_batched_distances_equal_single_queries():
    navmap = navmap_from_grid(multi_room(np.random.default_rng(3), 120, 160, 3))
    finder = PathFinder(navmap)
    rng = np.random.default_rng(4)
    starts = random_free_points(navmap, rng, 5)
    goals = random_free_points(navmap, rng, 40)
    for start in starts:
        batched = finder.geodesic_distance(start, goals)
        single = np.array([finder.shortest_path(start, g).length for g in goals])
        np.testing.assert_allclose(batched, single, rtol=1e-12, atol=1e-12)


def test_narrow_passage_falls_back_to_the_grid():
    # a 2-cell gap disappears under a 2-cell wall margin: the graph cannot pass, the fallback can
    grid = two_rooms(60, 100, 50, (29, 31))
    navmap = navmap_from_grid(grid)
    finder = PathFinder(navmap, PathConfig(wall_margin=0.1))
    start, goal = cell_xz(10.0, 20.0), cell_xz(50.0, 80.0)
    path = finder.shortest_path(start, goal)
    assert path is not None and finder.fallback_count == 1
    assert_valid(navmap, path, start, goal)
    assert path.length <= grid_dijkstra_length(navmap, start, goal, connectivity=8)
    assert finder.geodesic_distance(start, goal[None])[0] == pytest.approx(path.length)


def test_graph_paths_are_close_to_the_grid_reference_in_a_house():
    navmap = navmap_from_grid(multi_room(np.random.default_rng(11), 100, 140, 3))
    finder = PathFinder(navmap)
    rng = np.random.default_rng(5)
    points = random_free_points(navmap, rng, 24)
    ratios = []
    for start, goal in zip(points[:12], points[12:]):
        if np.linalg.norm(goal - start) < 1.0:
            continue
        ratios.append(finder.shortest_path(start, goal).length / grid_dijkstra_length(navmap, start, goal))
    # the 16-connected reference overestimates by up to ~2.7 %; the graph path pays a few cm
    # of wall margin where an end lies close to an obstacle corner
    assert ratios and np.median(ratios) <= 1.0 and max(ratios) <= 1.03 and min(ratios) >= 0.95


def test_polyline_arc_length_queries():
    path = Polyline(np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]), 7.0)
    assert path.arc_lengths.tolist() == [0.0, 3.0, 7.0] and path.segment_lengths.tolist() == [3.0, 4.0]
    assert path.at(1.5) == (1.5, 0.0, 0)
    assert path.at(5.0) == (3.0, 2.0, 1)
    assert path.at(-1.0) == (0.0, 0.0, 0) and path.at(99.0) == (3.0, 4.0, 1)  # clamped to the ends
    # the closest point, searched only within [s_from, s_from + window]
    assert path.project(2.0, 1.0, 0.0, 10.0) == (2.0, 1.0)
    s, d = path.project(2.0, 1.0, 4.0, 1.0)
    assert s == 4.0 and d == pytest.approx(np.hypot(1.0, 0.0))
    s, d = path.project(3.5, 6.0, 0.0, 2.0)  # past the window's end: its end point
    assert s == 2.0 and d == pytest.approx(np.hypot(1.5, 6.0))


def test_projection_is_the_closest_path_point_within_the_window():
    rng = np.random.default_rng(3)
    for _ in range(300):
        points = np.cumsum(rng.normal(0, 1.0, (int(rng.integers(2, 7)), 2)), axis=0)
        points[rng.integers(len(points))] = points[0] if rng.random() < 0.2 else points[rng.integers(len(points))]
        path = Polyline(points, float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()))
        end = path.arc_lengths[-1]
        x, z = rng.normal(0, 2.0, 2).tolist()
        s_from, window = float(rng.uniform(0.0, end)), float(rng.uniform(0.1, 3.0))
        s, d = path.project(x, z, s_from, window)
        px, pz, _ = path.at(s)
        assert d == math.hypot(x - px, z - pz) and s_from <= s <= max(min(s_from + window, end), s_from)
        # no point of the window is closer (dense samples)
        samples = np.linspace(s_from, max(min(s_from + window, end), s_from), 2001)
        dense = np.array([path.at(t)[:2] for t in samples.tolist()])
        assert d <= np.hypot(*(dense - [x, z]).T).min() + 1e-9


def _supercover_reference(navmap, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) bool: every cell the segment a[i] → b[i] passes through is navigable; the cells
    beside each grid-line crossing, vectorised (the compiled test's reference)."""
    ua = (a - [navmap.x0, navmap.z0]) / navmap.resolution  # col, row in cells
    ub = (b - [navmap.x0, navmap.z0]) / navmap.resolution
    free = navmap.is_navigable(navmap.cells_to_xz(np.floor(ua[:, ::-1]))) & navmap.is_navigable(navmap.cells_to_xz(np.floor(ub[:, ::-1])))
    for axis in (0, 1):
        lo, hi = np.floor(np.minimum(ua[:, axis], ub[:, axis])), np.floor(np.maximum(ua[:, axis], ub[:, axis]))
        counts = (hi - lo).astype(np.int64)
        seg = np.repeat(np.arange(len(a)), counts)
        line = lo[seg] + 1 + (np.arange(len(seg)) - (np.cumsum(counts) - counts)[seg])
        t = (line - ua[seg, axis]) / (ub[seg, axis] - ua[seg, axis])
        across = np.floor(ua[seg, 1 - axis] + t * (ub[seg, 1 - axis] - ua[seg, 1 - axis]))
        for side in (line - 1, line):
            cells = np.stack([across, side] if axis == 0 else [side, across], axis=1)
            blocked = ~navmap.is_navigable(navmap.cells_to_xz(cells))
            free[np.unique(seg[blocked])] = False
    return free


@pytest.mark.parametrize("batch", [1, 40])
def test_line_of_sight_is_the_three_sampled_tests(batch):
    """The compiled clearance trace only skips work: the answer is the one-cell samples, the
    exact cell traversal and the quarter-cell samples (NavMap.segment_free, a numpy reference)."""
    from a2data.paths import _exact_free, _Grid

    navmap = navmap_from_grid(multi_room(np.random.default_rng(4), 90, 120, 3), x0=0.3, z0=-0.2)
    grid = _Grid.of(navmap, navmap.navigable, navmap.clearance_field)
    config = PathConfig()
    rng = np.random.default_rng(batch)
    answers = []
    for _ in range(max(1, 1200 // batch)):
        a = random_free_points(navmap, rng, batch)
        b = np.where(rng.random((batch, 1)) < 0.5, random_free_points(navmap, rng, batch),
                     a + rng.normal(0, 0.4, (batch, 2)))
        sampled = np.array([navmap.segment_free(p, q, navmap.resolution) and navmap.segment_free(p, q)
                            for p, q in zip(a, b)])
        expected = sampled & _supercover_reference(navmap, a, b)
        np.testing.assert_array_equal(_exact_free(grid, a, b, config), expected)
        np.testing.assert_array_equal(_exact_free(grid, a[0], b, config), [
            navmap.segment_free(a[0], q, navmap.resolution) and navmap.segment_free(a[0], q)
            and _supercover_reference(navmap, a[:1], q[None])[0] for q in b])  # one start, broadcast
        answers.append(expected)
    assert 0.1 < np.mean(np.concatenate(answers)) < 0.9
    assert _exact_free(grid, a[0], b[:0], config).shape == (0,)  # one start, no ends
    with pytest.raises(ValueError, match="segment starts"):
        _exact_free(grid, np.zeros((2, 2)), np.zeros((3, 2)), config)


def test_compiled_hypot_is_math_hypot_to_the_bit():
    from a2data.lineofsight import hypot

    rng = np.random.default_rng(5)
    for scale in (1e-310, 1e-3, 0.05, 1.0, 30.0, 1e300):
        x = rng.normal(size=20000) * scale
        y = x * rng.choice([1.0, 0.1, 1e-3, 1e-20], 20000) * rng.normal(size=20000)
        for a, b in zip(x.tolist(), y.tolist()):
            assert hypot(a, b) == math.hypot(a, b), (a, b)
    for a, b in [(0.0, -0.0), (3.0, 4.0), (5e-324, 5e-324), (1.7e308, 1.7e308), (math.inf, math.nan), (-math.inf, 1.0)]:
        assert hypot(a, b) == math.hypot(a, b)
    assert math.isnan(hypot(math.nan, 1.0))
