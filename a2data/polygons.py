"""2-D geometry in the floor plane: polygons and axis-aligned rectangles in x-z.

A polygon is a (k, 2) float array of x-z vertices in order, closed implicitly (the
last vertex joins the first). A rectangle is a (4,) float array ``x0, z0, x1, z1``
with ``x0 <= x1`` and ``z0 <= z1``; a set of them is (r, 4). Scene loaders (room
outlines of MP3D, ProcTHOR and generated houses) and furniture placement measure
with these functions, so every area and containment test in the tree is one rule.
"""

from __future__ import annotations

import numpy as np

OVERLAP_TOLERANCE = 1e-9
"""Rectangles overlapping by less than this (m) only touch."""


def signed_area(polygon: np.ndarray) -> float:
    """Shoelace area of a (k, 2) x-z polygon: positive when its vertices run
    counter-clockwise in x-z (x right, z up), negative when clockwise.

    >>> signed_area(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]]))
    2.0
    >>> signed_area(np.array([[0.0, 0.0], [0.0, 1.0], [2.0, 1.0], [2.0, 0.0]]))
    -2.0
    >>> signed_area(np.zeros((0, 2)))
    0.0
    """
    polygon = np.asarray(polygon, dtype=np.float64)
    x, z = polygon[:, 0], polygon[:, 1]
    return float(0.5 * np.sum(x * np.roll(z, -1) - np.roll(x, -1) * z))


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """(n,) bool: which x-z ``points`` (n, 2) lie inside ``polygon`` (k, 2) (even-odd rule;
    points exactly on an edge may fall either way).

    >>> square = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    >>> points_in_polygon(np.array([[0.5, 0.5], [2.0, 0.5]]), square).tolist()
    [True, False]
    >>> points_in_polygon(np.zeros((0, 2)), square).shape
    (0,)
    """
    points = np.asarray(points, np.float64).reshape(-1, 2)
    a = np.asarray(polygon, np.float64)
    b = np.roll(a, -1, axis=0)
    px, pz = points[:, None, 0], points[:, None, 1]
    crosses = (a[None, :, 1] > pz) != (b[None, :, 1] > pz)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[None, :, 0] + (pz - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (b[None, :, 1] - a[None, :, 1])
    return (crosses & (px < x_at)).sum(axis=1) % 2 == 1


def rects_overlap(rect: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Whether ``rect`` (4,) overlaps each of ``rects`` (r, 4) by more than a touch; (r,) bool.

    >>> rects_overlap(np.array([0, 0, 1, 1.0]), np.array([[0.5, 0.5, 2, 2], [1, 0, 2, 1.0]])).tolist()
    [True, False]
    """
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
    dx = np.minimum(rect[2], rects[:, 2]) - np.maximum(rect[0], rects[:, 0])
    dz = np.minimum(rect[3], rects[:, 3]) - np.maximum(rect[1], rects[:, 1])
    return (dx > OVERLAP_TOLERANCE) & (dz > OVERLAP_TOLERANCE)


def rects_distance(rect: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Euclidean gap (r,) between ``rect`` (4,) and each of ``rects`` (r, 4); 0 where they touch or overlap.

    >>> rects_distance(np.array([0, 0, 1, 1.0]), np.array([[4, 5, 6, 6], [1, 0, 2, 1.0]])).tolist()
    [5.0, 0.0]
    """
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
    dx = np.maximum(0.0, np.maximum(rects[:, 0] - rect[2], rect[0] - rects[:, 2]))
    dz = np.maximum(0.0, np.maximum(rects[:, 1] - rect[3], rect[1] - rects[:, 3]))
    return np.hypot(dx, dz)


def rect_inside_cells(rect: np.ndarray, cells: np.ndarray) -> bool:
    """Whether ``rect`` (4,) lies inside the union of non-overlapping rectangles ``cells`` (c, 4).

    >>> cells = np.array([[0, 0, 1, 1], [1, 0, 2, 1.0]])
    >>> rect_inside_cells(np.array([0.5, 0.2, 1.5, 0.8]), cells), rect_inside_cells(np.array([0.5, 0.2, 2.5, 0.8]), cells)
    (True, False)
    """
    dx = np.clip(np.minimum(rect[2], cells[:, 2]) - np.maximum(rect[0], cells[:, 0]), 0, None)
    dz = np.clip(np.minimum(rect[3], cells[:, 3]) - np.maximum(rect[1], cells[:, 1]), 0, None)
    area = (rect[2] - rect[0]) * (rect[3] - rect[1])
    return bool(np.sum(dx * dz) >= area - OVERLAP_TOLERANCE)
