"""Small synthetic scenes built in the real model (fixtures for tests)."""

from __future__ import annotations

import numpy as np
import trimesh

from a2data.scenes.model import Door, Level, Region, Scene, SceneObject


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def box_room(
    width: float = 4.0,
    depth: float = 3.0,
    wall: float = 0.15,
    height: float = 2.5,
    boxes: tuple = (),
    zero_thickness_wall_x: float | None = None,
) -> Scene:
    """An empty rectangular room [0, width] × [0, depth] (inner faces of the walls),
    floor top at y = 0, optional furniture ``boxes`` ((lo, hi) pairs, each an object)
    and an optional zero-thickness wall (a single quad) at x = ``zero_thickness_wall_x``."""
    floor = _box([-wall, -0.1, -wall], [width + wall, 0.0, depth + wall])
    walls = [
        _box([-wall, -0.1, -wall], [0.0, height, depth + wall]),
        _box([width, -0.1, -wall], [width + wall, height, depth + wall]),
        _box([-wall, -0.1, -wall], [width + wall, height, 0.0]),
        _box([-wall, -0.1, depth], [width + wall, height, depth + wall]),
    ]
    shell = trimesh.boolean.union([floor, *walls], engine="manifold")
    parts = [shell]
    ids = [np.full(len(shell.faces), -1)]
    objects = []
    for i, (lo, hi) in enumerate(boxes):
        part = _box(lo, hi)
        parts.append(part)
        ids.append(np.full(len(part.faces), i))
        objects.append(SceneObject(i, "box", lo, hi, 0))
    if zero_thickness_wall_x is not None:
        x = zero_thickness_wall_x
        quad = trimesh.Trimesh([[x, 0, 0], [x, height, 0], [x, height, depth], [x, 0, depth]], [[0, 1, 2], [0, 2, 3]])
        parts.append(quad)
        ids.append(np.full(2, -1))
    mesh = trimesh.util.concatenate(parts)
    region = Region(0, "room", 0, [0, 0, 0], [width, height, depth], [[0, 0], [width, 0], [width, depth], [0, depth]])
    return Scene(
        "box-room",
        "test",
        mesh.vertices,
        mesh.faces,
        np.concatenate(ids),
        face_colors=np.full((len(mesh.faces), 3), 180),
        regions=(region,),
        objects=tuple(objects),
        levels=(Level(0, 0.0),),
    )


def two_rooms(door_width: float = 1.0, wall: float = 0.15, height: float = 2.5) -> Scene:
    """Rooms A = [0, 4] × [0, 3] and B = [4, 7] × [0, 3] (wall centreline x = 4)
    joined by one doorway centred at z = 1.5."""
    half = wall / 2
    shell = [
        _box([-wall, -0.1, -wall], [7 + wall, 0.0, 3 + wall]),
        _box([-wall, -0.1, -wall], [0.0, height, 3 + wall]),
        _box([7, -0.1, -wall], [7 + wall, height, 3 + wall]),
        _box([-wall, -0.1, -wall], [7 + wall, height, 0.0]),
        _box([-wall, -0.1, 3], [7 + wall, height, 3 + wall]),
        _box([4 - half, -0.1, 0], [4 + half, height, 1.5 - door_width / 2]),
        _box([4 - half, -0.1, 1.5 + door_width / 2], [4 + half, height, 3]),
    ]
    mesh = trimesh.boolean.union(shell, engine="manifold")
    regions = (
        Region(0, "kitchen", 0, [0, 0, 0], [4, height, 3], [[0, 0], [4, 0], [4, 3], [0, 3]]),
        Region(1, "bedroom", 0, [4, 0, 0], [7, height, 3], [[4, 0], [7, 0], [7, 3], [4, 3]]),
    )
    return Scene(
        "two-rooms",
        "test",
        mesh.vertices,
        mesh.faces,
        np.full(len(mesh.faces), -1),
        face_colors=np.full((len(mesh.faces), 3), 160),
        regions=regions,
        levels=(Level(0, 0.0),),
        doors=(Door([4.0, 0.0, 1.5], door_width, (0, 1)),),
    )
