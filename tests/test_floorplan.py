"""The 2-D floor plan of generated houses, checked without building any geometry:
rooms tile the footprint, every room is reachable through doorways that lie on the
wall two rooms share, and the same generator state gives the same plan."""

from __future__ import annotations

import numpy as np
import pytest

from a2data.errors import SceneError
from a2data.polygons import signed_area
from a2data.scenes.floorplan import house_footprint, layout_storey
from a2data.scenes.procedural import ProceduralConfig

CONFIG = ProceduralConfig()
THICKNESS, WALL_HEIGHT = 0.15, 2.6


def plan(seed: int, n_rooms: int, level: int = 0, config: ProceduralConfig = CONFIG):
    rng = np.random.default_rng(seed)
    footprint = house_footprint(rng, n_rooms, config)
    rooms, doors = layout_storey(rng, footprint, n_rooms, level, THICKNESS, WALL_HEIGHT, config)
    return footprint, rooms, doors


@pytest.mark.parametrize("seed, n_rooms", [(0, 1), (1, 4), (2, 8), (3, 12)])
def test_rooms_tile_the_footprint_and_doorways_connect_them(seed, n_rooms):
    footprint, rooms, doors = plan(seed, n_rooms)
    assert [r.id for r in rooms] == list(range(n_rooms))
    footprint_area = sum((x1 - x0) * (z1 - z0) for x0, z0, x1, z1 in footprint)
    assert sum(signed_area(r.polygon) for r in rooms) == pytest.approx(footprint_area)
    assert all(signed_area(r.polygon) > 0 for r in rooms)
    # Union-find over the doorways: one component.
    parent = list(range(n_rooms))

    def root(a):
        while parent[a] != a:
            a = parent[a]
        return a

    for door in doors:
        a, b = door.region_ids
        assert door.level == 0 and 0 < door.width and 0 < door.height < WALL_HEIGHT
        # The doorway's centre lies on an edge of both rooms' outlines.
        centre = np.array([door.along, door.coord] if door.axis == 0 else [door.coord, door.along])
        for room in (rooms[a], rooms[b]):
            p, q = room.polygon, np.roll(room.polygon, -1, axis=0)
            t = np.clip(np.einsum("ij,ij->i", centre - p, q - p) / np.einsum("ij,ij->i", q - p, q - p), 0, 1)
            assert np.min(np.linalg.norm(p + t[:, None] * (q - p) - centre, axis=1)) < 1e-9
        parent[root(a)] = root(b)
    assert len({root(i) for i in range(n_rooms)}) == 1


def test_the_same_generator_state_gives_the_same_plan():
    _, rooms_a, doors_a = plan(5, 7, level=1)
    _, rooms_b, doors_b = plan(5, 7, level=1)
    assert [r.label for r in rooms_a] == [r.label for r in rooms_b]
    assert all(np.array_equal(a.polygon, b.polygon) for a, b in zip(rooms_a, rooms_b))
    assert doors_a == doors_b and {d.level for d in doors_a} == {1}


def test_an_impossible_layout_is_a_scene_error():
    tiny = ProceduralConfig(room_area=(1.0, 1.0), layout_attempts=3)
    with pytest.raises(SceneError, match="no valid layout for 12 rooms"):
        plan(0, 12, config=tiny)
