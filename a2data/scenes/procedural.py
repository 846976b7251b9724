"""Procedural houses: the built-in scene source ``procedural:<seed>[?rooms=8&floors=2&layout=real]``.

A house is generated in four steps, all randomness drawn from
``np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stage, index)))``
so the same seed gives bit-identical scenes in every process, and switching
furniture off leaves the layout and textures unchanged:

1. **Footprint** — a rectangle or an L, sized from the room count
   (:mod:`a2data.scenes.floorplan`).
2. **Layout** per storey — rooms, room types and doorways on the footprint, in 2-D
   (:mod:`a2data.scenes.floorplan`); ``layout=real`` adds closets, en-suites,
   pantries, WCs, doors side by side and L/T hallways (:class:`RealLayoutConfig`).
3. **Structure** — wall slabs along the room outlines unioned with manifold3d,
   minus door-opening boxes; a floor slab per room (top at the storey's
   ``floor_y``); a downward-facing ceiling per room. Storey ``k`` stands on
   ``floor_y = k * (wall_height + slab_thickness)``.
4. **Furniture** per room type (:mod:`a2data.scenes.furniture`) and baked-shaded
   procedural textures (:mod:`a2data.scenes.materials`).

Room outlines (``Region.floor_polygon``) run along the wall centrelines, with
positive signed area in (x, z) ("counter-clockwise"); rooms sharing a wall share
the polygon edge. Door centres lie on the centreline at floor height.
"""

from __future__ import annotations

from dataclasses import asdict, replace

import manifold3d
import numpy as np

from ..errors import InputError, SceneError
from .floorplan import EPS, Doorway, Room, house_footprint, layout_storey, polygon_edges, snap
from .furniture import PlacedPiece, RoomSpace, furnish_room
from .houseconfig import LAYOUTS, MAX_FLOORS, MAX_ROOMS, ProceduralConfig, RealLayoutConfig
from .materials import EXTERIOR_COLOUR, box_uv, room_textures, shade_factor, shade_image, triangle_normals
from .model import Door, Level, Region, Scene, SceneObject
from .uri import SceneURI, is_ascii_count

CUT_MARGIN = 0.05
"""How far (m) door-cutting boxes reach past the wall faces and below the floor."""
DIMENSION_SNAP = 0.01
"""Wall thickness and height are drawn to this step (m)."""


# -- URI entry point -------------------------------------------------------------------
def _parse_bool(text: str) -> bool:
    value = {"1": True, "true": True, "yes": True, "on": True, "0": False, "false": False, "no": False, "off": False}
    return value[text.strip().lower()]


def _parse_count(text: str) -> int:
    if not is_ascii_count(text):
        raise ValueError(text)
    return int(text)


def _parse_rooms(text: str) -> tuple[int, int]:
    low, _, high = text.partition("-")
    return (_parse_count(low), _parse_count(high or low))


def _parse_probability(text: str) -> float:
    value = float(text)
    if not 0 <= value <= 1:
        raise ValueError(text)
    return value


URI_OPTIONS = {
    "rooms": ("rooms", _parse_rooms, f"an integer 1-{MAX_ROOMS} or a range like 4-8"),
    "floors": ("floors", _parse_count, f"an integer 1-{MAX_FLOORS}"),
    "furniture": ("furniture", _parse_bool, "0/1, true/false, yes/no or on/off"),
    "ceilings": ("ceilings", _parse_bool, "0/1, true/false, yes/no or on/off"),
    "open_plan": ("open_plan_probability", _parse_probability, "a probability between 0 and 1"),
    "layout": ("layout", str, f"one of {', '.join(LAYOUTS)}"),
}
"""URI option -> (config field, parser, what is expected)."""


def config_from_options(uri: SceneURI) -> ProceduralConfig:
    """The :class:`ProceduralConfig` a URI's options ask for (errors name the URI and option)."""
    values = {}
    for key, text in uri.options.items():
        if key not in URI_OPTIONS:
            raise SceneError(f"scene {uri.text!r}: unknown option {key!r}; expected one of {', '.join(URI_OPTIONS)}")
        name, parse, expected = URI_OPTIONS[key]
        try:
            values[name] = parse(text)
            replace(ProceduralConfig(), **{name: values[name]})
        except (ValueError, KeyError, InputError):
            raise SceneError(f"scene {uri.text!r}: option {key}={text!r} is invalid; expected {expected}") from None
    return replace(ProceduralConfig(), **values)


def load(uri: SceneURI) -> Scene:
    """Generate the house a ``procedural:<seed>[?options]`` URI names."""
    seed = int(uri.target)
    if seed < 0:
        raise SceneError(f"scene {uri.text!r}: procedural seed must be >= 0, got {seed}")
    scene = generate_house(seed, config_from_options(uri))
    return replace(scene, scene_id=uri.scene_id, uri=uri.text)


# -- randomness ------------------------------------------------------------------------------
def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


# -- structure geometry ---------------------------------------------------------------------
def _box_manifold(lo, hi) -> manifold3d.Manifold:
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return manifold3d.Manifold.cube(list(hi - lo)).translate(list(lo))


def _canonical(triangles: np.ndarray) -> np.ndarray:
    """Triangles (m, 3, 3) less degenerate ones, each rotated to start at its smallest corner, sorted.

    Makes the wall mesh independent of the order manifold3d emits triangles in.
    """
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    triangles = triangles[np.linalg.norm(normals, axis=1) > EPS * EPS]
    corners = triangles.reshape(-1, 3)
    rank = np.empty(len(corners), dtype=np.int64)
    rank[np.lexsort(corners.T[::-1])] = np.arange(len(corners))
    start = np.argmin(rank.reshape(-1, 3), axis=1)
    rolled = triangles[np.arange(len(triangles))[:, None], (start[:, None] + np.arange(3)) % 3]
    return rolled[np.lexsort(rolled.reshape(len(rolled), 9).T[::-1])]


def _wall_triangles(polygons, doors: list[Doorway], floor_y: float, thickness: float, height: float) -> np.ndarray:
    """Wall solids of one storey: slabs along every room edge, unioned, minus the door openings; (m, 3, 3)."""
    half = thickness / 2
    edges = np.unique(np.round(np.concatenate([polygon_edges(p) for p in polygons]), 9), axis=0)
    slabs = []
    for axis, coord, lo, hi in edges:
        if axis == 0:
            slabs.append(_box_manifold((lo - half, floor_y, coord - half), (hi + half, floor_y + height, coord + half)))
        else:
            slabs.append(_box_manifold((coord - half, floor_y, lo - half), (coord + half, floor_y + height, hi + half)))
    solid = manifold3d.Manifold.batch_boolean(slabs, manifold3d.OpType.Add)
    cuts = []
    for door in doors:
        a, b = door.along - door.width / 2, door.along + door.width / 2
        c0, c1 = door.coord - half - CUT_MARGIN, door.coord + half + CUT_MARGIN
        y0, y1 = floor_y - CUT_MARGIN, floor_y + door.height
        cuts.append(_box_manifold((a, y0, c0), (b, y1, c1)) if door.axis == 0 else _box_manifold((c0, y0, a), (c1, y1, b)))
    if cuts:
        solid = solid - manifold3d.Manifold.batch_boolean(cuts, manifold3d.OpType.Add)
    mesh = solid.to_mesh()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    return _canonical(vertices[np.asarray(mesh.tri_verts, dtype=np.int64)])


def _fan(polygon: np.ndarray, y: float) -> np.ndarray:
    """Fan triangulation (k-2, 3, 3) at height y, facing down (-y); the fan starts at the reflex vertex if any."""
    edge_in = polygon - np.roll(polygon, 1, axis=0)
    edge_out = np.roll(polygon, -1, axis=0) - polygon
    turn = edge_in[:, 0] * edge_out[:, 1] - edge_in[:, 1] * edge_out[:, 0]
    start = int(np.argmin(turn)) if turn.min() < 0 else 0
    ring = np.roll(polygon, -start, axis=0)
    points = np.stack([ring[:, 0], np.full(len(ring), y), ring[:, 1]], axis=1)
    k = len(ring)
    return np.stack([np.repeat(points[:1], k - 2, axis=0), points[1:-1], points[2:]], axis=1)


def _cover(polygon: np.ndarray, cells: np.ndarray | None, y: float) -> np.ndarray:
    """Triangles (m, 3, 3) covering a room at height y, facing down: a fan of its outline, or
    two per rectangle of ``cells`` (outlines with several reflex corners have no valid fan)."""
    if cells is None:
        return _fan(polygon, y)
    return np.concatenate([_fan(np.array([[x0, z0], [x1, z0], [x1, z1], [x0, z1]]), y) for x0, z0, x1, z1 in cells])


def _slab(polygon: np.ndarray, y0: float, y1: float, bottom: bool, cells: np.ndarray | None = None) -> np.ndarray:
    """Closed prism (or one open at the bottom) over a polygon between heights y0 < y1; (m, 3, 3).
    ``cells``: rectangles tiling the polygon, for its top and bottom (see :func:`_cover`)."""
    top = _cover(polygon, cells, y1)[:, ::-1]
    p = np.stack([polygon[:, 0], np.full(len(polygon), y0), polygon[:, 1]], axis=1)
    q = np.roll(p, -1, axis=0)
    up = np.array([0.0, y1 - y0, 0.0])
    sides = np.concatenate([np.stack([p, q + up, q], axis=1), np.stack([p, p + up, q + up], axis=1)])
    parts = [top, sides] + ([_cover(polygon, cells, y0)] if bottom else [])
    return np.concatenate(parts)


# -- assembly -------------------------------------------------------------------------------
SURFACE_NORMALS = np.array([[0, 1, 0], [0, -1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
"""Surface classes of a room's textures: floor, ceiling, walls facing +x, -x, +z, -z."""


def _surface_class(normals: np.ndarray) -> np.ndarray:
    """(m,) index into ``SURFACE_NORMALS`` of the closest class per normal."""
    return np.argmax(normals @ SURFACE_NORMALS.T, axis=1)


def _facing_room(triangles, normals, rooms: list[Room], level_bases: np.ndarray, offset: float) -> np.ndarray:
    """(m,) index into ``rooms`` of the room each face looks into, -1 for faces looking outside."""
    probe = triangles.mean(axis=1) + offset * normals
    level = np.searchsorted(level_bases, probe[:, 1], side="right") - 1
    cells = np.concatenate([r.cells for r in rooms])
    cell_room = np.concatenate([np.full(len(r.cells), i) for i, r in enumerate(rooms)])
    cell_level = np.array([rooms[i].level for i in cell_room])
    px, pz = probe[:, :1], probe[:, 2:]
    inside = (px >= cells[:, 0]) & (px < cells[:, 2]) & (pz >= cells[:, 1]) & (pz < cells[:, 3]) & (level[:, None] == cell_level)
    return np.where(inside.any(axis=1), cell_room[np.argmax(inside, axis=1)], -1)


def _aabb(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    points = triangles.reshape(-1, 3)
    return points.min(axis=0), points.max(axis=0)


def _door_zone(door: Doorway, config: ProceduralConfig) -> np.ndarray:
    """(4,) x0, z0, x1, z1 furniture-free zone on both sides of a doorway."""
    half = door.width / 2 + config.doorway_side_margin
    a, b = door.along - half, door.along + half
    c0, c1 = door.coord - config.doorway_clearance, door.coord + config.doorway_clearance
    return np.array([a, c0, b, c1] if door.axis == 0 else [c0, a, c1, b])


def _plan(seed: int, footprint, n_rooms: int, thickness: float, wall_height: float, config: ProceduralConfig):
    """Rooms and doorways of every storey, room ids running on across storeys."""
    rooms: list[Room] = []
    doors: list[Doorway] = []
    for level in range(config.floors):
        level_rooms, level_doors = layout_storey(_rng(seed, 1, level), footprint, n_rooms, level, thickness, wall_height, config)
        base = len(rooms)
        rooms += [replace(r, id=r.id + base) for r in level_rooms]
        doors += [replace(d, region_ids=(d.region_ids[0] + base, d.region_ids[1] + base)) for d in level_doors]
    return rooms, doors


def _structure(rooms: list[Room], doors: list[Doorway], storey: float, thickness: float, wall_height: float,
               config: ProceduralConfig) -> list[PlacedPiece]:
    """Per storey a wall piece, then per room a floor slab and a ceiling (textured: no colour)."""
    pieces = []
    for level in range(config.floors):
        floor_y = level * storey
        level_rooms = [r for r in rooms if r.level == level]
        level_doors = [d for d in doors if d.level == level]
        walls = _wall_triangles([r.polygon for r in level_rooms], level_doors, floor_y, thickness, wall_height)
        pieces.append(PlacedPiece("wall", -1, walls, None))
        for room in level_rooms:
            open_bottom = level > 0 and config.ceilings  # the ceiling below closes the slab
            cells = room.cells if config.layout == "real" else None
            slab = _slab(room.polygon, floor_y - config.slab_thickness, floor_y, not open_bottom, cells)
            pieces.append(PlacedPiece("floor", room.id, slab, None))
            if config.ceilings:
                pieces.append(PlacedPiece("ceiling", room.id, _cover(room.polygon, cells, floor_y + wall_height), None))
    return pieces


def _furniture(seed: int, rooms: list[Room], doors: list[Doorway], storey: float, thickness: float,
               config: ProceduralConfig) -> list[PlacedPiece]:
    """Furniture of every room, kept out of the approach zones of its storey's doorways."""
    pieces = []
    for room in rooms:
        zones = np.array([_door_zone(d, config) for d in doors if d.level == room.level]).reshape(-1, 4)
        space = RoomSpace(room.id, room.label, room.level * storey, room.polygon, room.cells, thickness / 2, zones)
        pieces += furnish_room(_rng(seed, 2, room.id), space, config.furnishing)
    return pieces


def _textures(seed: int, rooms: list[Room], config: ProceduralConfig) -> list[np.ndarray]:
    """Per room, 6 baked-shaded variants, in ``SURFACE_NORMALS`` order (floor, ceiling, 4 wall orientations)."""
    class_shade = shade_factor(SURFACE_NORMALS, config.light_direction, config.ambient)
    textures: list[np.ndarray] = []
    for room in rooms:
        floor, wall, ceiling = room_textures(_rng(seed, 3, room.id), room.label, config.texture_size)
        for cls, factor in enumerate(class_shade):
            textures.append(shade_image((floor, ceiling)[cls] if cls < 2 else wall, factor))
    return textures


def _appearance(pieces: list[PlacedPiece], n_structure: int, triangles: np.ndarray, normals: np.ndarray,
                rooms: list[Room], textures: list[np.ndarray], storey: float, config: ProceduralConfig):
    """Per face: texture index (m,) int16 (−1: none) and flat colour (m, 3) float.

    Structure faces take the texture of the room they face (the exterior colour when
    they face outside); furniture takes its piece colour; all baked-shaded.
    """
    counts = np.array([len(p.triangles) for p in pieces])
    n_struct_faces = int(counts[:n_structure].sum())
    shade = shade_factor(normals, config.light_direction, config.ambient)
    mean_colours = np.array([t.reshape(-1, 3).mean(axis=0) for t in textures])
    struct_tri, struct_n = triangles[:n_struct_faces], normals[:n_struct_faces]
    level_bases = np.array([-np.inf] + [lv * storey - config.slab_thickness for lv in range(1, config.floors)])
    room_index = _facing_room(struct_tri, struct_n, rooms, level_bases, config.probe_offset)
    material = np.full(len(triangles), -1, dtype=np.int16)
    material[:n_struct_faces] = np.where(room_index >= 0, room_index * len(SURFACE_NORMALS) + _surface_class(struct_n), -1)
    colours = np.empty((len(triangles), 3), dtype=np.float64)
    colours[:n_struct_faces] = np.asarray(EXTERIOR_COLOUR, dtype=np.float64) * shade[:n_struct_faces, None]
    textured = material >= 0
    colours[textured] = mean_colours[material[textured]]
    for start, count, piece in zip(np.cumsum(counts) - counts, counts, pieces):
        if piece.colour is not None:
            colours[start : start + count] = piece.colour * shade[start : start + count, None]
    return material, colours


def generate_house(seed: int, config: ProceduralConfig = ProceduralConfig()) -> Scene:
    """Generate a furnished, textured house (see the module docstring) from a non-negative seed."""
    house = _rng(seed, 0)
    n_rooms = int(house.integers(config.rooms[0], config.rooms[1] + 1))
    thickness = snap(house.uniform(*config.wall_thickness), DIMENSION_SNAP)
    wall_height = snap(house.uniform(*config.wall_height), DIMENSION_SNAP)
    footprint = house_footprint(house, n_rooms, config)
    storey = wall_height + config.slab_thickness
    rooms, doors = _plan(seed, footprint, n_rooms, thickness, wall_height, config)

    pieces = _structure(rooms, doors, storey, thickness, wall_height, config)
    n_structure = len(pieces)
    if config.furniture:
        pieces += _furniture(seed, rooms, doors, storey, thickness, config)
    triangles = np.concatenate([p.triangles for p in pieces])
    face_object_ids = np.repeat(np.arange(len(pieces)), [len(p.triangles) for p in pieces])
    normals = triangle_normals(triangles)
    textures = _textures(seed, rooms, config)
    material, colours = _appearance(pieces, n_structure, triangles, normals, rooms, textures, storey, config)
    uv = box_uv(triangles, normals, config.texture_tile)

    objects = tuple(SceneObject(index, p.category, *_aabb(p.triangles), p.region_id) for index, p in enumerate(pieces))
    regions = tuple(
        Region(
            r.id, r.label, r.level,
            np.array([r.polygon[:, 0].min(), r.level * storey, r.polygon[:, 1].min()]),
            np.array([r.polygon[:, 0].max(), r.level * storey + wall_height, r.polygon[:, 1].max()]),
            r.polygon,
        )
        for r in rooms
    )  # fmt: skip
    scene_doors = tuple(
        Door(
            np.array([d.along, d.level * storey, d.coord] if d.axis == 0 else [d.coord, d.level * storey, d.along]),
            d.width,
            d.region_ids,
        )
        for d in doors
    )
    return Scene(
        scene_id=f"procedural-{seed}",
        source="procedural",
        vertices=triangles.reshape(-1, 3),
        faces=np.arange(3 * len(triangles)).reshape(-1, 3),
        face_object_ids=face_object_ids,
        face_colors=np.clip(np.round(colours), 0, 255).astype(np.uint8),
        uv=uv.reshape(-1, 2),
        face_material=material,
        textures=tuple(textures),
        regions=regions,
        objects=objects,
        levels=tuple(Level(lv, lv * storey) for lv in range(config.floors)),
        doors=scene_doors,
        uri=f"procedural:{seed}",
        metadata={
            "generator": "procedural",
            "seed": seed,
            "config": asdict(config),
            "wall_thickness": thickness,
            "wall_height": wall_height,
            "slab_thickness": config.slab_thickness,
        },
    )
