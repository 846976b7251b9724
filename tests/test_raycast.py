"""First-hit ray queries: metric distance, misses, shared directions, empty meshes,
and bad ray arrays reported as bugs (ValueError)."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
import trimesh

import a2data.raycast as raycast_module
from a2data.raycast import MISS, RayCaster


def box_caster() -> tuple[RayCaster, trimesh.Trimesh]:
    """Closed 4×3×4 box, floor at y = 0, centred on x = z = 0."""
    box = trimesh.creation.box((4.0, 3.0, 4.0))
    box.apply_translation((0, 1.5, 0))
    return RayCaster(box.vertices, box.faces), box


def test_module_doctests():
    assert doctest.testmod(raycast_module).failed == 0


def test_cast_gives_metric_distance_and_misses():
    caster, box = box_caster()
    origins = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.5, 0.5], [0.0, 10.0, 0.0]])
    directions = np.array([[0.0, 5.0, 0.0], [0.0, -0.1, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    distance, faces = caster.cast(origins, directions)
    np.testing.assert_allclose(distance[:3], [2.0, 1.0, 1.5], rtol=1e-6)
    assert distance.dtype == np.float32 and faces.dtype == np.int32
    assert box.face_normals[faces[0]][1] == pytest.approx(1.0)  # the ceiling
    assert box.face_normals[faces[1]][1] == pytest.approx(-1.0)  # the floor
    assert np.isinf(distance[3]) and faces[3] == MISS
    # One shared direction for every ray.
    down, _ = caster.cast(origins[:3], np.array([[0.0, -1.0, 0.0]]))
    np.testing.assert_allclose(down, [1.0, 1.0, 0.5], rtol=1e-6)


def test_intersect_distance_is_in_units_of_the_direction_length():
    caster, _ = box_caster()
    hits = caster.intersect(np.array([[0.0, 1.0, 0.0]]), np.array([[0.0, 4.0, 0.0]]))
    assert hits.distance[0] == pytest.approx(0.5) and hits.prim_ids[0] != MISS
    assert 0 <= hits.u[0] <= 1 and 0 <= hits.v[0] <= 1 and hits.u[0] + hits.v[0] <= 1


def test_a_mesh_without_faces_misses_every_ray():
    caster = RayCaster(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    distance, faces = caster.cast(np.zeros((2, 3)), np.array([[0.0, 1.0, 0.0]]))
    assert np.isinf(distance).all() and (faces == MISS).all()


def test_bad_ray_arrays_are_bugs_not_user_errors():
    caster, _ = box_caster()
    with pytest.raises(ValueError, match="non-zero"):
        caster.cast(np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="origins"):
        caster.cast(np.zeros((2, 2)), np.ones((2, 3)))
    with pytest.raises(ValueError, match="rows"):
        caster.intersect(np.zeros((3, 3)), np.ones((2, 3)))
    with pytest.raises(ValueError, match="faces"):
        RayCaster(np.zeros((3, 3)), np.zeros((1, 4), np.int64))


def _double_hits(triangles: np.ndarray, origins: np.ndarray, directions: np.ndarray, faces: np.ndarray):
    """Möller–Trumbore in float64 with numpy, the reference for the compiled refinement."""
    p0, p1, p2 = (triangles[faces, k].astype(np.float64) for k in range(3))
    d, o = directions.astype(np.float64), origins.astype(np.float64)
    e1, e2 = p1 - p0, p2 - p0
    p = np.cross(d, e2)
    det = np.sum(e1 * p, axis=1)
    s = o - p0
    q = np.cross(s, e1)
    return (np.sum(e2 * q, axis=1) / det, np.sum(s * p, axis=1) / det, np.sum(d * q, axis=1) / det)


def test_hits_are_the_double_precision_solution_on_the_hit_face():
    """Embree's float32 t, u, v (whose last bits depend on its version and the CPU's vector
    unit) are replaced by the double-precision solution on the face it reports, rounded once."""
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.3)
    mesh.apply_translation((0.2, 1.1, -0.4))
    caster = RayCaster(mesh.vertices, mesh.faces)
    rng = np.random.default_rng(4)
    origins = rng.uniform(-0.3, 0.3, (500, 3)).astype(np.float32) + np.float32([0.2, 1.1, -0.4])
    directions = rng.normal(size=(500, 3)).astype(np.float32)
    hits = caster.intersect(origins, directions)
    assert (hits.prim_ids >= 0).all()  # every ray starts inside the sphere
    t, u, v = _double_hits(caster._triangles, origins, directions, hits.prim_ids)
    for got, want in ((hits.distance, t), (hits.u, u), (hits.v, v)):
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got, want.astype(np.float32))
    # Points on the face: the barycentrics are inside it up to the float32 rounding.
    assert (hits.u >= -1e-6).all() and (hits.v >= -1e-6).all() and (hits.u + hits.v <= 1 + 1e-6).all()


def test_exact_hits_are_exact():
    """An axis-aligned ray onto an axis-aligned face meets it at the exact distance (Embree's
    own float32 answer here was 0.99999994 on some builds and CPUs, 1.0 on others)."""
    caster, _ = box_caster()
    origins = np.array([[0.25, 1.0, -0.5], [0.0, 2.0, 0.0], [1.0, 1.5, 1.0]])
    distance, _ = caster.cast(origins, np.array([[0.0, -1.0, 0.0]]))
    assert distance.tolist() == [1.0, 2.0, 1.5]


def corner_triangles() -> np.ndarray:
    """(4, 3, 3) float32 soup: a floor triangle and a wall triangle meeting along the edge
    z = 1, y = 0 (x from 0 to 2), a rug triangle lying on the floor (coplanar, higher
    index), and a far wall behind the corner."""
    return np.array([
        [[0, 0, 0], [2, 0, 1], [0, 0, 1]],      # 0 floor, up to the edge z = 1
        [[0, 0, 1], [2, 0, 1], [0, 1, 1]],      # 1 wall standing on that edge
        [[0, 0, 0.5], [2, 0, 1], [0, 0, 1]],    # 2 rug on the floor, touching the edge
        [[-5, -5, 3], [5, -5, 3], [0, 5, 3]],   # 3 far wall
    ], dtype=np.float32)


def test_a_ray_on_a_shared_edge_gets_one_face_whichever_embree_reports():
    """Which of the faces meeting along an edge Embree reports depends on its kernel (an
    AVX-512 build answered the floor where an AVX2 build answered the wall): the hit is
    decided again in double precision, the same whichever face came in."""
    from a2data.hitrefine import refine_hits

    triangles = corner_triangles()
    origins = np.array([[0.5, 0.5, 0.5]], np.float32)
    directions = np.array([[0.0, -0.5, 0.5]], np.float32)  # meets y = 0, z = 1 at x = 0.5
    answers = set()
    for reported in (0, 1, 2):
        ids = np.array([reported], np.int32)
        t, u, v = (np.zeros(1, np.float32) for _ in range(3))
        refine_hits(triangles, origins, directions, ids, t, u, v)
        answers.add((int(ids[0]), float(t[0]), float(u[0]), float(v[0])))
    assert len(answers) == 1, answers
    face, t, _, _ = answers.pop()
    assert face == 2 and t == 1.0  # of the faces met at once, the highest index (the rug over the floor)
    caster = RayCaster(triangles.reshape(-1, 3), np.arange(12).reshape(4, 3))
    hits = caster.intersect(origins, directions)
    assert hits.prim_ids.tolist() == [2] and hits.distance.tolist() == [1.0]


def test_hits_off_the_edges_keep_the_face_embree_reports():
    """Only edge hits are decided again: inside a face, Embree's face stands, even where a
    coplanar face overlaps it (whichever it reports there, it is not re-decided)."""
    from a2data.hitrefine import refine_hits

    triangles = corner_triangles()
    origins = np.array([[0.3, 0.5, 0.2], [0.3, 0.5, 0.8], [0.5, 0.5, 0.0]], np.float32)
    directions = np.array([[0.0, -1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]], np.float32)
    ids = np.array([0, 0, 1], np.int32)  # floor, floor under the rug, wall
    t, u, v = (np.zeros(3, np.float32) for _ in range(3))
    refine_hits(triangles, origins, directions, ids, t, u, v)
    assert ids.tolist() == [0, 0, 1]
    assert t.tolist() == [0.5, 0.5, 1.0]
