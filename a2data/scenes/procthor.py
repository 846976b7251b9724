"""ProcTHOR houses (ProcTHOR-10K ``house.json``, schema 1.0.0) built into a :class:`Scene`.

What the JSON gives and what we build from it (manifold3d CSG):

- ``rooms[]`` (``id``, ``roomType``, ``floorPolygon`` [{x, y, z}]) → a floor slab per
  room (top at the polygon's height, y = 0 in ProcTHOR-10K), an optional ceiling
  at the room's wall height, and a :class:`Region` (id = the room's index in
  ``rooms``, label = ``roomType``, polygon = ``floorPolygon`` in x-z, box =
  polygon × [floor, wall top]). One level, at the lowest floor.
- ``walls[]`` (``id``, ``polygon`` = 4 corners, the first two the bottom edge from
  ``p0`` to ``p1``, ``roomId``): ProcTHOR walls are zero-thickness planes and each
  room has its own copy (exterior walls a third). Copies with the same bottom edge
  are built once, as a box ``wall_thickness`` thick centred on the plane and
  lengthened by half a thickness at both ends so corners close.
- ``doors[]`` / ``windows[]`` (``room0``, ``room1``, ``wall0``, ``wall1``,
  ``holePolygon`` = min and max corner in wall coordinates: x along ``wall0``
  from its ``polygon[0]``, y up from its bottom; on ``wall1`` x runs the other way,
  as AI2-THOR places holes) → boxes cut through the walls. Each door is also a
  ground-truth :class:`Door`: centre of the hole on the wall at floor height,
  ``width`` = hole width, ``region_ids`` = the indices of room0 / room1 (one id
  when room1 is missing or equals room0: a door to the outside).
- ``objects[]``: ProcTHOR objects name an asset, not its geometry, so they add no
  mesh. An object (or child) that carries a box — ``boundingBox`` {min, max} or
  ``axisAlignedBoundingBox`` / ``aabb`` {center, size} — becomes a
  :class:`SceneObject` (category = the id's first ``|`` field, region = the room
  whose floor polygon holds its centre); others are skipped and counted in
  ``Scene.metadata["objects_without_box"]``.

Colours are flat per face: a wall's ``material.color``, the ceiling material's
colour, or a colour derived (md5) from a material's name when it has none.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..polygons import points_in_polygon
from .model import Door, Level, Region, Scene, SceneObject
from ..jsontypes import finite_number, parse_json
from .uri import SceneURI, read_text_file


@dataclass(frozen=True)
class ProcTHORConfig:
    """How a ProcTHOR house is built (URI options of the same names)."""

    wall_thickness: float = 0.1
    """Thickness (m) given to ProcTHOR's zero-thickness walls, centred on the wall plane."""
    floor_thickness: float = 0.1
    """Thickness (m) of each room's floor slab (its top is the floor)."""
    ceilings: bool = True
    """Whether to build a ceiling slab over every room."""
    ceiling_thickness: float = 0.05
    """Thickness (m) of the ceiling slabs (their bottom is the wall top)."""
    default_wall_height: float = 2.5
    """Room height (m) where a room has no walls to take it from."""
    hole_depth: float = 3.0
    """Door / window cutting boxes reach this many wall thicknesses through the wall."""
    door_sill_tolerance: float = 0.02
    """A hole whose bottom is within this (m) of the floor is cut down to below the floor."""
    coordinate_decimals: int = 3
    """Wall corners are rounded to this many decimals (mm) to find copies of one wall."""

    def __post_init__(self) -> None:
        for name in ("wall_thickness", "floor_thickness", "ceiling_thickness", "default_wall_height"):
            if getattr(self, name) <= 0:
                raise SceneError(f"procthor option {name}={getattr(self, name)}; expected a positive number (m)")


def config_from_options(options: dict) -> ProcTHORConfig:
    """A :class:`ProcTHORConfig` from URI options (``wall_thickness``, ``ceilings``...)."""
    fields = ProcTHORConfig.__dataclass_fields__
    values = {}
    for key, text in options.items():
        if key not in fields:
            raise SceneError(f"procthor scene: unknown option {key!r}; expected one of {', '.join(fields)}")
        kind = type(fields[key].default)
        if kind is bool:
            if text.lower() not in ("0", "1", "true", "false"):
                raise SceneError(f"procthor option {key}={text!r}; expected 0, 1, true or false")
            values[key] = text.lower() in ("1", "true")
        else:
            try:
                values[key] = kind(text)
            except ValueError:
                raise SceneError(f"procthor option {key}={text!r}; expected {kind.__name__}") from None
    return ProcTHORConfig(**values)


# -- reading and checking the JSON ------------------------------------------------------


def _fail(path: Path, where: str, message: str) -> SceneError:
    return SceneError(f"{path}: {where}: {message}")


def _point(path: Path, where: str, value, axes: str = "xyz") -> np.ndarray:
    if not isinstance(value, dict) or any(not finite_number(value.get(a)) for a in axes):
        raise _fail(path, where, f"expected a point {{{', '.join(axes)}}} of finite numbers, got {value!r:.80}")
    return np.array([float(value[a]) for a in axes])


def _items(path: Path, house: dict, key: str, required: bool) -> list:
    items = house.get(key, [] if not required else None)
    if not isinstance(items, list):
        raise _fail(path, f"field '{key}'", f"expected a list, got {type(items).__name__}")
    return items


def _string(path: Path, where: str, item: dict, key: str) -> str:
    value = item.get(key)
    if not isinstance(value, str) or not value:
        raise _fail(path, where, f"field '{key}' must be a non-empty string, got {value!r}")
    return value


@dataclass(frozen=True)
class _Room:
    id: str
    label: str
    xz: np.ndarray  # (k, 2)
    floor_y: float
    material: dict


@dataclass(frozen=True)
class _Wall:
    id: str
    room_id: str
    p0: np.ndarray  # (2,) x-z of polygon[0]
    p1: np.ndarray  # (2,) x-z of polygon[1]
    base_y: float
    height: float
    color: np.ndarray  # (3,) uint8


@dataclass(frozen=True)
class _Hole:
    id: str
    kind: str  # "door" or "window"
    room0: str
    room1: str | None
    wall: _Wall
    x0: float  # along wall.p0 → p1
    x1: float
    y0: float  # above wall.base_y
    y1: float


def material_color(material, fallback_name: str) -> np.ndarray:
    """(3,) uint8 of a ProcTHOR material: its ``color`` {r, g, b} in [0, 1], else from its name.

    >>> material_color({"color": {"r": 1, "g": 0.5, "b": 0}}, "x").tolist()
    [255, 128, 0]
    """
    material = material if isinstance(material, dict) else {}
    color = material.get("color")
    if isinstance(color, dict) and all(finite_number(color.get(c)) for c in "rgb"):
        return np.clip(np.rint([255 * float(color[c]) for c in "rgb"]), 0, 255).astype(np.uint8)
    name = str(material.get("name") or fallback_name)
    digest = hashlib.md5(name.encode("utf-8")).digest()
    # Pale, distinct colours: each channel in [96, 223].
    return (96 + np.frombuffer(digest[:3], dtype=np.uint8) % 128).astype(np.uint8)


def read_house(path: Path) -> dict:
    """The parsed JSON of a ProcTHOR house file (errors name the file)."""
    house = parse_json(read_text_file(path, SceneError), str(path), SceneError)
    if not isinstance(house, dict) or "rooms" not in house or "walls" not in house:
        raise SceneError(f"{path}: expected a ProcTHOR house object with 'rooms' and 'walls' lists")
    return house


def _rooms(path: Path, house: dict) -> list[_Room]:
    rooms = []
    for index, item in enumerate(_items(path, house, "rooms", True)):
        where = f"rooms[{index}]"
        if not isinstance(item, dict):
            raise _fail(path, where, "expected an object")
        room_id = _string(path, where, item, "id")
        where = f"room {room_id!r}"
        polygon = item.get("floorPolygon")
        if not isinstance(polygon, list) or len(polygon) < 3:
            raise _fail(path, where, f"field 'floorPolygon' must list at least 3 points {{x, y, z}}, got {polygon!r:.80}")
        points = np.array([_point(path, f"{where} floorPolygon[{i}]", p, "xz") for i, p in enumerate(polygon)])
        heights = [float(p.get("y", 0.0)) if isinstance(p.get("y", 0.0), (int, float)) else 0.0 for p in polygon]
        label = item.get("roomType") if isinstance(item.get("roomType"), str) else "room"
        rooms.append(_Room(room_id, label, points, float(min(heights)), item.get("floorMaterial") or {}))
    if not rooms:
        raise SceneError(f"{path}: field 'rooms' is empty; expected at least one room")
    ids = [r.id for r in rooms]
    if len(set(ids)) != len(ids):
        raise SceneError(f"{path}: room ids repeat ({sorted({i for i in ids if ids.count(i) > 1})})")
    return rooms


def _walls(path: Path, house: dict) -> dict[str, _Wall]:
    walls = {}
    for index, item in enumerate(_items(path, house, "walls", True)):
        where = f"walls[{index}]"
        if not isinstance(item, dict):
            raise _fail(path, where, "expected an object")
        wall_id = _string(path, where, item, "id")
        where = f"wall {wall_id!r}"
        polygon = item.get("polygon")
        if not isinstance(polygon, list) or len(polygon) < 3:
            raise _fail(path, where, f"field 'polygon' must list the wall's corners {{x, y, z}}, got {polygon!r:.80}")
        corners = np.array([_point(path, f"{where} polygon[{i}]", p) for i, p in enumerate(polygon)])
        base, top = corners[:, 1].min(), corners[:, 1].max()
        if top <= base or np.allclose(corners[0, [0, 2]], corners[1, [0, 2]]):
            raise _fail(path, where, "field 'polygon' must span a wall: polygon[0], polygon[1] its bottom edge, some corner higher")
        room_id = item.get("roomId", "")
        if not isinstance(room_id, str):
            raise _fail(path, where, f"field 'roomId' must be a string (empty for an exterior wall), got {room_id!r:.60}")
        color = material_color(item.get("material"), "wall")
        walls[wall_id] = _Wall(wall_id, room_id, corners[0, [0, 2]], corners[1, [0, 2]],
                               float(base), float(top - base), color)  # fmt: skip
    return walls


def _holes(path: Path, house: dict, walls: dict[str, _Wall], room_ids: set[str]) -> list[_Hole]:
    holes = []
    for key, kind in (("doors", "door"), ("windows", "window")):
        for index, item in enumerate(_items(path, house, key, False)):
            where = f"{key}[{index}]"
            if not isinstance(item, dict):
                raise _fail(path, where, "expected an object")
            hole_id = _string(path, where, item, "id")
            where = f"{kind} {hole_id!r}"
            room0 = _string(path, where, item, "room0")
            room1 = item.get("room1")
            if room1 is not None and not isinstance(room1, str):
                raise _fail(path, where, f"field 'room1' must be a room id (a string), got {room1!r:.60}")
            room1 = room1 or None
            for field, value in (("room0", room0), ("room1", room1)):
                if value is not None and value not in room_ids:
                    raise _fail(path, where, f"field '{field}' names room {value!r}; expected one of {', '.join(sorted(room_ids))}")
            polygon = item.get("holePolygon")
            if not isinstance(polygon, list) or len(polygon) < 2:
                raise _fail(path, where, f"field 'holePolygon' must hold the min and max corner {{x, y}}, got {polygon!r:.80}")
            lo = _point(path, f"{where} holePolygon[0]", polygon[0], "xy")
            hi = _point(path, f"{where} holePolygon[1]", polygon[1], "xy")
            lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
            wall0, wall1 = item.get("wall0"), item.get("wall1")
            for field, value in (("wall0", wall0), ("wall1", wall1)):
                if value is not None and not isinstance(value, str):
                    raise _fail(path, where, f"field '{field}' must be a wall id (a string), got {value!r:.60}")
            if wall0 in walls:
                wall, x0, x1 = walls[wall0], lo[0], hi[0]
            elif wall1 in walls:  # holes run the other way along wall1 (AI2-THOR)
                wall = walls[wall1]
                length = float(np.linalg.norm(wall.p1 - wall.p0))
                x0, x1 = length - hi[0], length - lo[0]
            else:
                raise _fail(path, where, f"fields 'wall0' ({wall0!r}) and 'wall1' ({wall1!r}) name no wall in 'walls'")
            holes.append(_Hole(hole_id, kind, room0, room1, wall, float(x0), float(x1), float(lo[1]), float(hi[1])))
    return holes


# -- geometry ------------------------------------------------------------------------------


def _wall_frame(p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, float]:
    """(3, 3) rotation taking local +X along p0→p1 (x-z), +Y up; and the wall length."""
    direction = np.asarray(p1, np.float64) - np.asarray(p0, np.float64)
    length = float(np.linalg.norm(direction))
    dx, dz = direction / length
    # Columns: local x → (dx, 0, dz), local y → up, local z → x × y = (−dz, 0, dx).
    return np.array([[dx, 0.0, -dz], [0.0, 1.0, 0.0], [dz, 0.0, dx]]), length


def _oriented_box(size: np.ndarray, rotation: np.ndarray, centre: np.ndarray):
    import manifold3d

    box = manifold3d.Manifold.cube(np.asarray(size, np.float64), center=True)
    matrix = np.concatenate([rotation, np.asarray(centre, np.float64).reshape(3, 1)], axis=1)
    return box.transform(matrix)


def _slab(xz: np.ndarray, bottom_y: float, thickness: float):
    """A horizontal slab over the x-z polygon, from ``bottom_y`` up by ``thickness``."""
    import manifold3d

    # Cross-section (X, Y) = (x, −z), extruded along +Z, then (X, Y, Z) → (X, Z + bottom, −Y):
    # a proper rotation about +X, so the solid keeps its outward normals.
    contours = [np.stack([xz[:, 0], -xz[:, 1]], axis=1)]
    if hasattr(manifold3d.CrossSection, "even_odd"):  # manifold3d >= 4: a constructor per fill rule
        section = manifold3d.CrossSection.even_odd(contours)
    else:  # manifold3d 3: the rule is an argument
        section = manifold3d.CrossSection(contours, manifold3d.FillRule.EvenOdd)
    solid = section.extrude(thickness)
    matrix = np.array([[1.0, 0, 0, 0], [0, 0, 1, bottom_y], [0, -1, 0, 0]])
    return solid.transform(matrix)


def _room_heights(rooms: list[_Room], walls: dict[str, _Wall], config: ProcTHORConfig) -> dict[str, float]:
    heights = {}
    for room in rooms:
        tops = [w.base_y + w.height for w in walls.values() if w.room_id == room.id]
        heights[room.id] = (max(tops) - room.floor_y) if tops else config.default_wall_height
    return heights


def build_structure(
    rooms: list[_Room], walls: dict[str, _Wall], holes: list[_Hole], ceiling_color: np.ndarray, config: ProcTHORConfig,
    heights: dict[str, float],
):
    """Floors, walls with holes cut, ceilings at ``heights`` (per room id, above its floor)
    → (vertices (n, 3), faces (m, 3), face_colors (m, 3) uint8)."""
    import manifold3d

    t = config.wall_thickness
    colors: dict[int, np.ndarray] = {}

    def tag(solid, color):
        solid = solid.as_original()
        colors[solid.original_id()] = np.asarray(color, np.uint8)
        return solid

    unique: dict[tuple, _Wall] = {}
    for wall in walls.values():
        a, b = (tuple(np.round(p, config.coordinate_decimals)) for p in (wall.p0, wall.p1))
        key = (min(a, b), max(a, b), round(wall.base_y, config.coordinate_decimals), round(wall.height, config.coordinate_decimals))
        unique.setdefault(key, wall)
    wall_solids = []
    for wall in unique.values():
        rotation, length = _wall_frame(wall.p0, wall.p1)
        mid = (wall.p0 + wall.p1) / 2
        centre = np.array([mid[0], wall.base_y + wall.height / 2, mid[1]])
        wall_solids.append(tag(_oriented_box([length + t, wall.height, t], rotation, centre), wall.color))
    cutters = []
    for hole in holes:
        rotation, _ = _wall_frame(hole.wall.p0, hole.wall.p1)
        direction = rotation[:, 0]
        y0 = hole.y0 - (t if hole.y0 <= config.door_sill_tolerance else 0.0)
        along = (hole.x0 + hole.x1) / 2
        centre = np.array([hole.wall.p0[0], hole.wall.base_y + (y0 + hole.y1) / 2, hole.wall.p0[1]]) + along * direction
        size = [hole.x1 - hole.x0, hole.y1 - y0, t * config.hole_depth]
        cutters.append(tag(_oriented_box(size, rotation, centre), hole.wall.color))
    structure = manifold3d.Manifold.batch_boolean(wall_solids, manifold3d.OpType.Add) if wall_solids else None
    if structure is not None and cutters:
        structure = structure - manifold3d.Manifold.batch_boolean(cutters, manifold3d.OpType.Add)
    slabs = []
    for room in rooms:
        floor = tag(_slab(room.xz, room.floor_y - config.floor_thickness, config.floor_thickness),
                    material_color(room.material, f"floor {room.label}"))  # fmt: skip
        slabs.append(floor)
        if config.ceilings:
            slabs.append(tag(_slab(room.xz, room.floor_y + heights[room.id], config.ceiling_thickness), ceiling_color))
    parts = ([structure] if structure is not None else []) + slabs
    mesh = manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add).to_mesh()
    vertices = np.asarray(mesh.vert_properties, np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, np.int64)
    face_colors = np.empty((len(faces), 3), np.uint8)
    bounds = np.asarray(mesh.run_index, np.int64) // 3
    for run, original in enumerate(np.asarray(mesh.run_original_id)):
        face_colors[bounds[run] : bounds[run + 1]] = colors.get(int(original), ceiling_color)
    return vertices, faces, face_colors


# -- semantics -----------------------------------------------------------------------------


def _object_box(item: dict) -> tuple[np.ndarray, np.ndarray] | None:
    def vec(value):
        if isinstance(value, dict) and all(finite_number(value.get(a)) for a in "xyz"):
            return np.array([float(value[a]) for a in "xyz"])
        return None

    box = item.get("boundingBox")
    if isinstance(box, dict) and vec(box.get("min")) is not None and vec(box.get("max")) is not None:
        lo, hi = vec(box["min"]), vec(box["max"])
        return np.minimum(lo, hi), np.maximum(lo, hi)
    for key in ("axisAlignedBoundingBox", "aabb"):
        box = item.get(key)
        if isinstance(box, dict) and vec(box.get("center")) is not None and vec(box.get("size")) is not None:
            centre, half = vec(box["center"]), np.abs(vec(box["size"])) / 2
            return centre - half, centre + half
    return None


def _list(value) -> list:
    """A list field of an object (anything else counts as none: objects are optional detail)."""
    return value if isinstance(value, list) else []


def house_objects(house: dict, rooms: list[_Room]) -> tuple[tuple[SceneObject, ...], int]:
    """Objects with boxes (children included) and the number skipped for having none."""
    objects, skipped = [], 0
    stack = [item for item in reversed(_list(house.get("objects"))) if isinstance(item, dict)]
    while stack:
        item = stack.pop()
        stack.extend(child for child in reversed(_list(item.get("children"))) if isinstance(child, dict))
        box = _object_box(item)
        if box is None:
            skipped += 1
            continue
        lo, hi = box
        centre = (lo + hi) / 2
        region = next((i for i, r in enumerate(rooms) if points_in_polygon(centre[[0, 2]], r.xz)[0]), -1)
        name = str(item.get("id") or item.get("assetId") or "object").split("|")[0]
        objects.append(SceneObject(id=len(objects), category=name, aabb_min=lo, aabb_max=hi, region_id=region))
    return tuple(objects), skipped


def load(uri: SceneURI) -> Scene:
    """Load a ProcTHOR house JSON (URI options: the :class:`ProcTHORConfig` fields)."""
    config = config_from_options(uri.options)
    path = uri.path
    house = read_house(path)
    rooms = _rooms(path, house)
    index = {room.id: i for i, room in enumerate(rooms)}
    walls = _walls(path, house)
    holes = _holes(path, house, walls, set(index))
    parameters = house.get("proceduralParameters") if isinstance(house.get("proceduralParameters"), dict) else {}
    ceiling_color = material_color(parameters.get("ceilingMaterial"), "ceiling")
    heights = _room_heights(rooms, walls, config)
    vertices, faces, face_colors = build_structure(rooms, walls, holes, ceiling_color, config, heights)
    regions = tuple(
        Region(
            id=i,
            label=room.label,
            level=0,
            aabb_min=[room.xz[:, 0].min(), room.floor_y, room.xz[:, 1].min()],
            aabb_max=[room.xz[:, 0].max(), room.floor_y + heights[room.id], room.xz[:, 1].max()],
            floor_polygon=room.xz,
        )
        for i, room in enumerate(rooms)
    )
    doors = []
    for hole in holes:
        if hole.kind != "door":
            continue
        rotation, _ = _wall_frame(hole.wall.p0, hole.wall.p1)
        along = (hole.x0 + hole.x1) / 2
        centre_xz = hole.wall.p0 + along * rotation[[0, 2], 0]
        floor_y = rooms[index[hole.room0]].floor_y
        ids = tuple(dict.fromkeys(index[r] for r in (hole.room0, hole.room1) if r is not None))
        doors.append(Door(center=[centre_xz[0], floor_y, centre_xz[1]], width=hole.x1 - hole.x0, region_ids=ids))
    objects, skipped = house_objects(house, rooms)
    return Scene(
        scene_id=uri.scene_id,
        source="procthor",
        vertices=vertices,
        faces=faces,
        face_object_ids=np.full(len(faces), -1, np.int32),
        face_colors=face_colors,
        regions=regions,
        objects=objects,
        levels=(Level(0, float(min(room.floor_y for room in rooms))),),
        doors=tuple(doors),
        uri=uri.text,
        metadata={"rooms": [room.id for room in rooms], "objects_without_box": skipped},
    )
