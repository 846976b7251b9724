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
