"""2-D floor-plane geometry: areas, containment and rectangle gaps, including the
empty and degenerate cases."""

from __future__ import annotations

import doctest

import numpy as np

import a2data.polygons as polygons_module
from a2data.polygons import points_in_polygon, rect_inside_cells, rects_distance, rects_overlap, signed_area

L_SHAPE = np.array([[0, 0], [3, 0], [3, 1], [1, 1], [1, 2], [0, 2]], np.float64)  # counter-clockwise, area 4


def test_module_doctests():
    assert doctest.testmod(polygons_module).failed == 0


def test_signed_area_of_an_l_is_its_cell_count_and_flips_with_orientation():
    assert signed_area(L_SHAPE) == 4.0
    assert signed_area(L_SHAPE[::-1]) == -4.0
    assert signed_area(np.roll(L_SHAPE, 2, axis=0)) == 4.0  # whatever vertex comes first
    assert signed_area(np.array([[0.0, 0.0], [1.0, 1.0]])) == 0.0  # degenerate


def test_points_in_an_l_match_its_cells():
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.5, 3.5, (500, 2))
    inside = ((points[:, 0] > 0) & (points[:, 0] < 3) & (points[:, 1] > 0) & (points[:, 1] < 1)) | (
        (points[:, 0] > 0) & (points[:, 0] < 1) & (points[:, 1] > 0) & (points[:, 1] < 2)
    )
    np.testing.assert_array_equal(points_in_polygon(points, L_SHAPE), inside)
    np.testing.assert_array_equal(points_in_polygon(points, L_SHAPE[::-1]), inside)  # orientation-free


def test_rectangles_touching_do_not_overlap_and_have_no_gap():
    rect = np.array([0.0, 0.0, 1.0, 1.0])
    others = np.array([[1.0, 0.0, 2.0, 1.0], [0.9, 0.9, 2.0, 2.0], [1.0, 4.0, 2.0, 5.0]])
    assert rects_overlap(rect, others).tolist() == [False, True, False]
    np.testing.assert_allclose(rects_distance(rect, others), [0.0, 0.0, 3.0])
    assert rects_overlap(rect, np.zeros((0, 4))).shape == (0,)
    cells = np.array([[0.0, 0.0, 3.0, 1.0], [0.0, 1.0, 1.0, 2.0]])  # the L as two cells
    assert rect_inside_cells(np.array([0.2, 0.2, 0.8, 1.8]), cells)
    assert not rect_inside_cells(np.array([0.2, 0.2, 1.8, 1.8]), cells)
