"""Horizontal cross-sections of a triangle mesh: the segments where the plane ``y = h``
cuts it, for the map builder's zero-thickness walls and room inference's full-height
structure (:func:`a2data.navmap.rasterise_sections`).

The segments are those of ``trimesh.intersections.mesh_plane`` for that plane, to the bit
and in its order (the same numpy operations on the same values; maps are pinned by the
shard digests), without importing trimesh, which costs a build process ~0.5 s before its
first scene. A vertex within ``MERGE_TOLERANCE`` of the plane is on it. A face crossing
the plane gives one segment: two vertices on opposite sides of a third give the two
points on its edges to the lone vertex (the next edge first); one vertex on the plane
and two on opposite sides give that vertex and the point on the opposite edge; an edge
on the plane gives that edge when the third vertex is above (of two faces sharing an
edge on the plane, one counts it). Faces lying in the plane give nothing.
"""

from __future__ import annotations

import numpy as np

MERGE_TOLERANCE = 1e-8
"""Distance from the plane within which a vertex is on it (trimesh's ``tol.merge``)."""
ZERO_TOLERANCE = 1e-13
"""Smallest edge length and direction component counted as non-zero (trimesh's ``tol.zero``)."""

_CROSSING, _THROUGH_VERTEX, _ALONG_EDGE = (4, 12), (8,), (16,)
"""Codes of the sorted vertex signs (−1, 0, 1) of a face, 14 + Σ sign·2^(3−i): one
vertex apart from two (4, 12), a vertex on the plane between the others (8), an edge on
the plane with the third vertex above (16)."""


def plane_sections(vertices: np.ndarray, faces: np.ndarray, y: float) -> np.ndarray:
    """(m, 2, 3) float64 segments where the plane ``y`` cuts the mesh ``vertices`` (n, 3),
    ``faces`` (k, 3): crossing faces first, then those through a vertex, then edges on the
    plane, each group in face order."""
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    origin = np.array([0.0, float(y), 0.0])
    normal = np.array([0.0, 1.0, 0.0])
    dots = np.dot(vertices - origin, normal)
    signs = np.zeros(len(vertices), dtype=np.int8)
    signs[dots < -MERGE_TOLERANCE] = -1
    signs[dots > MERGE_TOLERANCE] = 1
    signs = signs[faces]
    ordered = np.sort(signs, axis=1)
    coded = np.zeros(len(ordered), dtype=np.int8) + 14
    for i in range(3):
        coded += ordered[:, i] << 3 - i
    parts = []
    for codes, segments in ((_CROSSING, _crossing), (_THROUGH_VERTEX, _through_vertex), (_ALONG_EDGE, _along_edge)):
        case = np.isin(coded, codes)
        parts.append(segments(signs[case], faces[case], vertices, origin, normal))
    return np.vstack(parts)


def _crossing(signs, faces, vertices, origin, normal) -> np.ndarray:
    """Faces with one vertex on one side and two on the other: the points on the lone
    vertex's two edges (to the next vertex, then the one after)."""
    lone = np.zeros_like(signs, dtype=bool)
    for value in (-1, 1):
        test = np.equal(signs, value)
        once = test.sum(axis=1) == 1
        lone[once] = test[once]
    edges = np.column_stack((faces[lone], faces[np.roll(lone, 1, axis=1)],
                             faces[lone], faces[np.roll(lone, 2, axis=1)])).reshape((-1, 2))
    points, valid = _edge_points(origin, normal, vertices[edges.T])
    if not valid.all():
        raise ValueError("plane_sections: a crossing edge lies in the plane")
    return points.reshape((-1, 2, 3))


def _through_vertex(signs, faces, vertices, origin, normal) -> np.ndarray:
    """Faces with a vertex on the plane and the others on opposite sides: that vertex and
    the point on the opposite edge."""
    on_plane = faces[signs == 0]
    through = faces[signs != 0].reshape((-1, 2))
    points, valid = _edge_points(origin, normal, vertices[through.T])
    return np.column_stack((vertices[on_plane[valid]], points)).reshape((-1, 2, 3))


def _along_edge(signs, faces, vertices, origin, normal) -> np.ndarray:
    """Faces with an edge on the plane: that edge."""
    return vertices[faces[signs == 0].reshape((-1, 2))]


def _edge_points(origin, normal, endpoints) -> tuple[np.ndarray, np.ndarray]:
    """Where the lines through ``endpoints`` (2, n, 3) meet the plane, along the unit
    direction from the first end, and which lines are not parallel to it."""
    direction = endpoints[1] - endpoints[0]
    norm = np.sqrt(np.dot(direction * direction, [1.0] * direction.shape[1]))
    nonzero = norm > ZERO_TOLERANCE
    norm[nonzero] **= -1
    direction = direction * norm.reshape((-1, 1))
    t = np.dot(normal, (origin - endpoints[0]).T)
    b = np.dot(normal, direction.T)
    valid = np.abs(b) > ZERO_TOLERANCE
    d = np.divide(t[valid], b[valid])
    return endpoints[0][valid] + np.reshape(d, (-1, 1)) * direction[valid], valid
