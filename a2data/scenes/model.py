"""The :class:`Scene` every loader returns and everything downstream consumes.

World frame: right-handed, metres, +Y up (glTF / habitat). Loaders of Z-up data
convert before they build a ``Scene``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _frozen_array(values, dtype, shape_tail: tuple[int, ...], name: str) -> np.ndarray:
    array = np.ascontiguousarray(np.asarray(values, dtype=dtype))
    if array.ndim != 1 + len(shape_tail) or tuple(array.shape[1:]) != shape_tail:
        raise ValueError(f"{name}: expected shape (n, {', '.join(map(str, shape_tail))}), got {array.shape}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Region:
    """A room or other named area.

    ``aabb_min`` / ``aabb_max`` : (3,) float, world-frame axis-aligned box.
    ``floor_polygon`` : (k, 2) float x-z polygon (counter-clockwise or not), or None.
    ``inferred`` : the region was inferred from geometry (:mod:`a2data.rooms`), not annotated.
    ``score`` : confidence of a classified label (e.g. CLIP's probability), None when not classified.
    """

    id: int
    label: str
    level: int
    aabb_min: np.ndarray
    aabb_max: np.ndarray
    floor_polygon: np.ndarray | None = None
    inferred: bool = False
    score: float | None = None

    def __post_init__(self) -> None:
        lo = np.asarray(self.aabb_min, dtype=np.float64).reshape(3)
        hi = np.asarray(self.aabb_max, dtype=np.float64).reshape(3)
        if np.any(hi < lo):
            raise ValueError(f"region {self.id}: aabb_max {hi.tolist()} below aabb_min {lo.tolist()}")
        object.__setattr__(self, "aabb_min", lo)
        object.__setattr__(self, "aabb_max", hi)
        if self.floor_polygon is not None:
            poly = np.asarray(self.floor_polygon, dtype=np.float64)
            if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
                raise ValueError(f"region {self.id}: floor_polygon must be (k>=3, 2) x-z points, got {poly.shape}")
            object.__setattr__(self, "floor_polygon", poly)


@dataclass(frozen=True)
class SceneObject:
    """A piece of furniture or other annotated object (``id`` matches ``Scene.face_object_ids``)."""

    id: int
    category: str
    aabb_min: np.ndarray
    aabb_max: np.ndarray
    region_id: int = -1

    def __post_init__(self) -> None:
        object.__setattr__(self, "aabb_min", np.asarray(self.aabb_min, dtype=np.float64).reshape(3))
        object.__setattr__(self, "aabb_max", np.asarray(self.aabb_max, dtype=np.float64).reshape(3))


@dataclass(frozen=True)
class Door:
    """Ground-truth opening between regions: doorway, open-plan opening or portal.

    ``center`` : (3,) float at floor height; ``region_ids`` : one or two region ids
    (one for a door to the outside).
    """

    center: np.ndarray
    width: float
    region_ids: tuple[int, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", np.asarray(self.center, dtype=np.float64).reshape(3))
        object.__setattr__(self, "width", float(self.width))
        object.__setattr__(self, "region_ids", tuple(int(r) for r in self.region_ids))


@dataclass(frozen=True)
class Level:
    """A floor of the building: ``floor_y`` is the walking surface height (m)."""

    index: int
    floor_y: float


@dataclass(frozen=True)
class Scene:
    """A triangle mesh with its semantics.

    vertices : (n, 3) float32, world frame.
    faces : (m, 3) int32 indices into ``vertices``.
    face_colors : (m, 3) uint8 or None — flat colour per face.
    vertex_colors : (n, 3) uint8 or None — interpolated over faces.
    uv : (n, 2) float32 or None — texture coordinates (glTF convention: v up).
    face_material : (m,) int16 or None — index into ``textures`` per face (-1: none).
    textures : tuple of (h, w, 3) uint8 images, sampled with wrap-around.
    face_object_ids : (m,) int32 — object instance id per face, -1 for structure.
    Colour precedence when rendering a face: texture, then vertex colours, then
    face colours, then grey.
    """

    scene_id: str
    source: str
    vertices: np.ndarray
    faces: np.ndarray
    face_object_ids: np.ndarray
    face_colors: np.ndarray | None = None
    vertex_colors: np.ndarray | None = None
    uv: np.ndarray | None = None
    face_material: np.ndarray | None = None
    textures: tuple[np.ndarray, ...] = ()
    regions: tuple[Region, ...] = ()
    objects: tuple[SceneObject, ...] = ()
    levels: tuple[Level, ...] = ()
    doors: tuple[Door, ...] = ()
    uri: str = ""
    metadata: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "vertices", _frozen_array(self.vertices, np.float32, (3,), "vertices"))
        faces = _frozen_array(self.faces, np.int32, (3,), "faces")
        if len(faces) and (faces.min() < 0 or faces.max() >= len(self.vertices)):
            raise ValueError("faces: index out of range of vertices")
        set_(self, "faces", faces)
        m, n = len(faces), len(self.vertices)
        ids = np.ascontiguousarray(np.asarray(self.face_object_ids, dtype=np.int32).reshape(-1))
        if len(ids) != m:
            raise ValueError(f"face_object_ids: expected {m} values, got {len(ids)}")
        ids.setflags(write=False)
        set_(self, "face_object_ids", ids)
        if self.face_colors is not None:
            set_(self, "face_colors", _frozen_array(self.face_colors, np.uint8, (3,), "face_colors"))
            if len(self.face_colors) != m:
                raise ValueError("face_colors: one colour per face expected")
        if self.vertex_colors is not None:
            set_(self, "vertex_colors", _frozen_array(self.vertex_colors, np.uint8, (3,), "vertex_colors"))
            if len(self.vertex_colors) != n:
                raise ValueError("vertex_colors: one colour per vertex expected")
        if self.uv is not None:
            set_(self, "uv", _frozen_array(self.uv, np.float32, (2,), "uv"))
            if len(self.uv) != n:
                raise ValueError("uv: one coordinate per vertex expected")
        if self.face_material is not None:
            mat = np.ascontiguousarray(np.asarray(self.face_material, dtype=np.int16).reshape(-1))
            if len(mat) != m:
                raise ValueError("face_material: one index per face expected")
            if len(mat) and mat.max() >= len(self.textures):
                raise ValueError("face_material: index beyond textures")
            mat.setflags(write=False)
            set_(self, "face_material", mat)
        textures = tuple(np.ascontiguousarray(np.asarray(t, dtype=np.uint8)[..., :3]) for t in self.textures)
        set_(self, "textures", textures)
        set_(self, "regions", tuple(self.regions))
        set_(self, "objects", tuple(self.objects))
        set_(self, "levels", tuple(sorted(self.levels, key=lambda lv: lv.floor_y)))
        set_(self, "doors", tuple(self.doors))

    # -- small derived views (cheap, computed on demand) ---------------------------
    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float: min and max corner of all vertices."""
        if len(self.vertices) == 0:
            return np.zeros((2, 3))
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)]).astype(np.float64)

    def region(self, region_id: int) -> Region:
        for region in self.regions:
            if region.id == region_id:
                return region
        raise KeyError(f"scene {self.scene_id}: no region {region_id}")

    def regions_on_level(self, level: int) -> tuple[Region, ...]:
        return tuple(r for r in self.regions if r.level == level)

    def to_trimesh(self):
        """The mesh as a plain ``trimesh.Trimesh`` (geometry only, no copy of colours)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


SEMANTICS_MARGIN = 1.0
"""How far (m) a region box, object box or door may reach past the mesh's bounds."""
MAX_POLYGON_POINTS = 10_000
"""Most points of a floor polygon checked for self-intersection (the test is quadratic)."""
MIN_POLYGON_AREA = 1e-4
"""Smallest floor-polygon area (m²): below it the polygon is a line or a point."""


def _polygon_problem(poly: np.ndarray) -> str | None:
    """Why an (k, 2) x-z floor polygon is unusable (None: it is fine)."""
    if not np.isfinite(poly).all():
        return "has non-finite points"
    k = len(poly)
    if k > MAX_POLYGON_POINTS:
        return f"has {k} points, more than {MAX_POLYGON_POINTS}"
    a, b = poly, np.roll(poly, -1, axis=0)
    i, j = np.triu_indices(k, 2)
    keep = ~((i == 0) & (j == k - 1))  # the first and last edges share a point
    i, j = i[keep], j[keep]

    def orient(p, q, r):
        with np.errstate(over="ignore", invalid="ignore"):
            return np.sign((q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0]))

    crossing = ((orient(a[i], b[i], a[j]) * orient(a[i], b[i], b[j]) < 0)
                & (orient(a[j], b[j], a[i]) * orient(a[j], b[j], b[i]) < 0))
    if crossing.any():
        first = int(np.flatnonzero(crossing)[0])
        return f"intersects itself (edges {int(i[first])} and {int(j[first])} cross)"
    x, z = poly[:, 0], poly[:, 1]
    with np.errstate(over="ignore", invalid="ignore"):
        area = 0.5 * abs(float(np.dot(x, np.roll(z, -1)) - np.dot(z, np.roll(x, -1))))
    if not (math.isfinite(area) and area >= MIN_POLYGON_AREA):
        return f"has area {area:.3g} m² (a line or a point)"
    return None


def semantics_problems(scene: Scene) -> list[str]:
    """What in a scene's semantics cannot be true of the mesh it annotates (empty: nothing):
    labels with control characters, boxes or doors that are not finite or lie more than
    :data:`SEMANTICS_MARGIN` outside the mesh, unusable floor polygons, objects naming no
    region, regions on a level the scene does not have."""
    problems = []
    if len(scene.vertices):
        lo = scene.vertices.min(axis=0).astype(np.float64) - SEMANTICS_MARGIN
        hi = scene.vertices.max(axis=0).astype(np.float64) + SEMANTICS_MARGIN
    else:
        lo = hi = None

    def outside(box_min, box_max) -> bool:
        return lo is not None and bool(np.any(box_max < lo) or np.any(box_min > hi))

    levels = {level.index for level in scene.levels}
    region_ids = {r.id for r in scene.regions}
    for r in scene.regions:
        where = f"region {r.id}"
        if not r.label.isprintable():
            problems.append(f"{where}: label {r.label!r} holds control characters")
        if not (np.isfinite(r.aabb_min).all() and np.isfinite(r.aabb_max).all()):
            problems.append(f"{where}: box is not finite")
        elif outside(r.aabb_min, r.aabb_max):
            problems.append(f"{where} ({r.label!r}): box {[round(float(v), 2) for v in r.aabb_min]}.."
                            f"{[round(float(v), 2) for v in r.aabb_max]} lies outside the mesh")
        if r.floor_polygon is not None and lo is not None and np.isfinite(r.floor_polygon).all() and (
                np.any(r.floor_polygon < lo[[0, 2]]) or np.any(r.floor_polygon > hi[[0, 2]])):
            problems.append(f"{where}: floor_polygon reaches outside the mesh")
        elif r.floor_polygon is not None:
            problem = _polygon_problem(r.floor_polygon)
            if problem is not None:
                problems.append(f"{where}: floor_polygon {problem}")
        if levels and r.level not in levels:
            problems.append(f"{where}: level {r.level}, but the scene's levels are {sorted(levels)}")
    for o in scene.objects:
        where = f"object {o.id}"
        if not o.category.isprintable():
            problems.append(f"{where}: category {o.category!r} holds control characters")
        if o.region_id != -1 and o.region_id not in region_ids:
            problems.append(f"{where}: region_id {o.region_id} names no region")
        if not (np.isfinite(o.aabb_min).all() and np.isfinite(o.aabb_max).all()):
            problems.append(f"{where}: box is not finite")
    for k, d in enumerate(scene.doors):
        if not (np.isfinite(d.center).all() and math.isfinite(d.width)):
            problems.append(f"door {k}: centre or width is not finite")
        elif outside(d.center, d.center):
            problems.append(f"door {k}: centre {[round(float(v), 2) for v in d.center]} lies outside the mesh")
    return problems


def scenes_equal(a: Scene, b: Scene) -> bool:
    """Exact equality of geometry, appearance and semantics (used by determinism tests)."""

    def same(x, y) -> bool:
        if x is None or y is None:
            return x is None and y is None
        return np.array_equal(np.asarray(x), np.asarray(y))

    arrays = ("vertices", "faces", "face_object_ids", "face_colors", "vertex_colors", "uv", "face_material")
    if not all(same(getattr(a, k), getattr(b, k)) for k in arrays):
        return False
    if len(a.textures) != len(b.textures) or not all(np.array_equal(x, y) for x, y in zip(a.textures, b.textures)):
        return False

    def region_key(r: Region):
        poly = None if r.floor_polygon is None else r.floor_polygon.tolist()
        return (r.id, r.label, r.level, r.aabb_min.tolist(), r.aabb_max.tolist(), poly)

    return (
        [region_key(r) for r in a.regions] == [region_key(r) for r in b.regions]
        and [(o.id, o.category, o.aabb_min.tolist(), o.aabb_max.tolist(), o.region_id) for o in a.objects]
        == [(o.id, o.category, o.aabb_min.tolist(), o.aabb_max.tolist(), o.region_id) for o in b.objects]
        and a.levels == b.levels
        and [(d.center.tolist(), d.width, d.region_ids) for d in a.doors]
        == [(d.center.tolist(), d.width, d.region_ids) for d in b.doors]
    )
