"""Matterport3D scenes: a ``.house`` file (ASCII 1.1) and the mesh beside it.

The ``.house`` file gives levels (L), regions (R), portals (P), floor surfaces (S)
and their vertices (V), categories (C), objects (O) and segments (E); image (I)
and panorama records and unknown record types are skipped. ``P`` is both a
portal and a panorama record in the format: the first ``#portals`` (from the
``H`` header) ``P`` records are portals, the rest panoramas.

Everything in the file is Z-up; it is converted to +Y up with
``(x, y, z) → (x, z, −y)`` (DESIGN), boxes through their centre and size.

Mesh: the first of ``<stem>.glb``, ``<stem>.obj``, ``<stem>.ply``,
``<stem>_semantic.ply`` beside the ``.house`` (or ``?mesh=<file>``), read Z-up
(``?up=y`` for a mesh already converted). Object ids per face come from a PLY
``object_id`` face property (habitat's ``_semantic.ply``), else from
``segment_id`` through the ``E`` records (``house_segmentations/<scan>.ply``), else
from ``<stem>_semantic.ply`` by nearest face, else -1.

Decisions where the format leaves a choice:

- ``Level.floor_y`` is the lowest bottom of the region boxes on that level (the
  walking surface the regions stand on); a level without regions uses its L box bottom.
- A region's ``floor_polygon`` is its largest surface labelled ``f`` (else its
  largest surface), as x-z points.
- A portal becomes a :class:`Door` at its box centre in x-z, at its box bottom,
  ``width`` = the horizontal diagonal of its box (a portal box is a thin vertical
  slab, so this is its length along the wall).
- Object boxes are the axis-aligned boxes of Matterport's oriented boxes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..polygons import signed_area
from .meshio import (
    MeshArrays,
    check_not_basis,
    read_mesh_arrays,
    transfer_face_ids,
    z_up_box_to_y_up,
    z_up_to_y_up,
)
from .model import Door, Level, Region, Scene, SceneObject
from .uri import SceneURI, read_text_file

REGION_LABELS = {
    "a": "bathroom", "b": "bedroom", "c": "closet", "d": "dining room", "e": "entryway",
    "f": "family room", "g": "garage", "h": "hallway", "i": "library", "j": "laundry",
    "k": "kitchen", "l": "living room", "m": "meeting room", "n": "lounge", "o": "office",
    "p": "porch", "r": "rec room", "s": "stairs", "t": "toilet", "u": "utility",
    "v": "tv room", "w": "gym", "x": "outdoor", "y": "balcony", "z": "other", "B": "bar",
    "C": "classroom", "D": "dining booth", "S": "spa", "Z": "junk", "-": "none",
}  # fmt: skip
"""Matterport region label codes → names."""

FLOOR_SURFACE_LABEL = "f"
"""Label of the floor surfaces (S records) of a region."""

# Field names after the record letter; "_" marks the reserved zeros. Only the
# fields up to the last named one must be present.
RECORD_FIELDS = {
    "H": ("name", "label", "num_images", "num_panoramas", "num_vertices", "num_surfaces", "num_segments",
          "num_objects", "num_categories", "num_regions", "num_portals", "num_levels", "_", "_", "_", "_", "_",
          "xlo", "ylo", "zlo", "xhi", "yhi", "zhi"),
    "L": ("level_index", "num_regions", "label", "px", "py", "pz", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi"),
    "R": ("region_index", "level_index", "_", "_", "label", "px", "py", "pz", "xlo", "ylo", "zlo",
          "xhi", "yhi", "zhi", "height"),
    "P": ("portal_index", "region0_index", "region1_index", "label", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi"),
    "S": ("surface_index", "region_index", "_", "label", "px", "py", "pz", "nx", "ny", "nz",
          "xlo", "ylo", "zlo", "xhi", "yhi", "zhi"),
    "V": ("vertex_index", "surface_index", "label", "px", "py", "pz", "nx", "ny", "nz"),
    "C": ("category_index", "category_mapping_index", "category_mapping_name", "mpcat40_index", "mpcat40_name"),
    "O": ("object_index", "region_index", "category_index", "px", "py", "pz", "a0x", "a0y", "a0z",
          "a1x", "a1y", "a1z", "r0", "r1", "r2"),
    "E": ("segment_index", "object_index", "id", "area", "px", "py", "pz", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi"),
}  # fmt: skip
"""Fields of the record types this loader reads (Matterport3D data organisation)."""

MESH_CANDIDATES = ("{stem}.glb", "{stem}.obj", "{stem}.ply", "{stem}_semantic.ply")
"""Mesh files looked for beside ``<stem>.house``, in order."""
SEMANTIC_MESH = "{stem}_semantic.ply"
"""Annotated mesh whose ``object_id`` face property labels the render mesh by nearest face."""


@dataclass(frozen=True)
class MP3DConfig:
    """How a Matterport3D scene is read (URI options of the same names)."""

    up: str = "z"
    """Up axis of the mesh file: ``z`` (Matterport's own files) or ``y`` (already converted)."""
    categories: str = "raw"
    """Object category names: ``raw`` (category_mapping_name) or ``mpcat40`` (the 40 classes)."""
    transfer_max_distance: float = 0.05
    """Largest distance (m) from a render face to the nearest ``_semantic.ply`` face that lends its object id."""

    def __post_init__(self) -> None:
        if self.up not in ("y", "z"):
            raise SceneError(f"mp3d option up={self.up!r}; expected 'y' or 'z'")
        if self.categories not in ("raw", "mpcat40"):
            raise SceneError(f"mp3d option categories={self.categories!r}; expected 'raw' or 'mpcat40'")


@dataclass(frozen=True)
class Record:
    """One parsed line: record ``kind`` (letter), its 1-based ``line`` and raw ``tokens``."""

    kind: str
    line: int
    tokens: tuple[str, ...]


@dataclass(frozen=True)
class House:
    """The records of a ``.house`` file, grouped by type (Z-up, as in the file)."""

    path: Path
    header: Record
    levels: tuple[Record, ...]
    regions: tuple[Record, ...]
    portals: tuple[Record, ...]
    surfaces: tuple[Record, ...]
    vertices: tuple[Record, ...]
    categories: tuple[Record, ...]
    objects: tuple[Record, ...]
    segments: tuple[Record, ...]

    def field(self, record: Record, name: str, kind=float):
        """The value of field ``name`` of ``record`` converted by ``kind`` (errors name file, line, field)."""
        names = RECORD_FIELDS[record.kind]
        index = names.index(name)
        if index >= len(record.tokens):
            raise SceneError(
                f"{self.path}, line {record.line}: {record.kind} record has {len(record.tokens)} fields; "
                f"expected field {index + 1} '{name}' ({' '.join(n for n in names if n != '_')})"
            )
        token = record.tokens[index]
        try:
            if kind is int and not (token.removeprefix("-").isascii() and token.removeprefix("-").isdigit()):
                raise ValueError(token)  # int() takes "1_0" and non-ASCII digits
            value = kind(token)
            if kind is float and not math.isfinite(value):
                raise ValueError(token)
            if kind is int and name.startswith("num_") and value < 0:
                raise ValueError(token)
            return value
        except ValueError:
            what = ("a count >= 0" if name.startswith("num_") else "an integer") if kind is int else \
                "a number" if kind is float else kind.__name__
            raise SceneError(
                f"{self.path}, line {record.line}: {record.kind} record field '{name}' must be {what}, got {token!r}"
            ) from None

    def floats(self, record: Record, *names: str) -> np.ndarray:
        return np.array([self.field(record, n, float) for n in names], dtype=np.float64)


def parse_house(path: Path) -> House:
    """Read and validate the records of a ``.house`` file (see the module docstring)."""
    path = Path(path)
    lines = read_text_file(path, SceneError).splitlines()
    if not lines or lines[0].split()[:2] != ["ASCII", "1.1"]:
        first = lines[0][:40] if lines else ""
        raise SceneError(f"{path}, line 1: expected 'ASCII 1.1' (a Matterport .house file), got {first!r}")
    groups: dict[str, list[Record]] = {k: [] for k in RECORD_FIELDS}
    for number, line in enumerate(lines[1:], start=2):
        tokens = line.split()
        if tokens and tokens[0] in groups:
            groups[tokens[0]].append(Record(tokens[0], number, tuple(tokens[1:])))
    if len(groups["H"]) != 1:
        raise SceneError(f"{path}: expected one H (house) record after 'ASCII 1.1', found {len(groups['H'])}")
    header = groups["H"][0]
    house = House(path, header, (), (), (), (), (), (), (), ())
    num_portals = house.field(header, "num_portals", int)
    portals = groups["P"][:num_portals]  # the rest are panorama records
    for kind, count in (("L", "num_levels"), ("R", "num_regions"), ("P", "num_portals"), ("S", "num_surfaces"),
                        ("V", "num_vertices"), ("C", "num_categories"), ("O", "num_objects"), ("E", "num_segments")):
        declared = house.field(header, count, int)
        if len(groups[kind]) < declared:
            raise SceneError(f"{path}: the H record (line {header.line}) declares {declared} {kind} records ({count}), "
                             f"the file holds {len(groups[kind])}: it is cut short or damaged")
    house = House(
        path=path,
        header=header,
        levels=tuple(groups["L"]),
        regions=tuple(groups["R"]),
        portals=tuple(portals),
        surfaces=tuple(groups["S"]),
        vertices=tuple(groups["V"]),
        categories=tuple(groups["C"]),
        objects=tuple(groups["O"]),
        segments=tuple(groups["E"]),
    )
    _validate(house)
    return house


def _validate(house: House) -> None:
    """Check every field this loader reads, so errors come with a line number up front."""
    for kind, records in (
        ("H", (house.header,)), ("L", house.levels), ("R", house.regions), ("P", house.portals),
        ("S", house.surfaces), ("V", house.vertices), ("C", house.categories), ("O", house.objects),
        ("E", house.segments),
    ):  # fmt: skip
        names = [n for n in RECORD_FIELDS[kind] if n != "_"]
        for record in records:
            for name in names:
                house.field(record, name, str if name in ("name", "label") or name.endswith("_name") else float)
    for record in house.regions:
        label = house.field(record, "label", str)
        if label not in REGION_LABELS:
            raise SceneError(
                f"{house.path}, line {record.line}: R record field 'label' is {label!r}; "
                f"expected one of the region codes {''.join(REGION_LABELS)}"
            )


def _box(house: House, record: Record) -> tuple[np.ndarray, np.ndarray]:
    """The record's xlo..zhi box converted to +Y up (min, max)."""
    lo = house.floats(record, "xlo", "ylo", "zlo")
    hi = house.floats(record, "xhi", "yhi", "zhi")
    return z_up_box_to_y_up(np.minimum(lo, hi), np.maximum(lo, hi))


def house_regions(house: House) -> tuple[Region, ...]:
    """One :class:`Region` per R record, floor polygons from its S / V records."""
    polygons = _floor_polygons(house)
    regions = []
    for record in house.regions:
        index = house.field(record, "region_index", int)
        lo, hi = _box(house, record)
        regions.append(
            Region(
                id=index,
                label=REGION_LABELS[house.field(record, "label", str)],
                level=house.field(record, "level_index", int),
                aabb_min=lo,
                aabb_max=hi,
                floor_polygon=polygons.get(index),
            )
        )
    return tuple(regions)


def _floor_polygons(house: House) -> dict[int, np.ndarray]:
    """region index → (k, 2) x-z polygon (largest floor surface of the region)."""
    corners: dict[int, list[tuple[int, np.ndarray]]] = {}
    for record in house.vertices:
        surface = house.field(record, "surface_index", int)
        point = z_up_to_y_up(house.floats(record, "px", "py", "pz"))
        corners.setdefault(surface, []).append((house.field(record, "vertex_index", int), point[[0, 2]]))
    candidates: dict[int, list[tuple[bool, float, np.ndarray]]] = {}
    for record in house.surfaces:
        surface = house.field(record, "surface_index", int)
        points = [p for _, p in sorted(corners.get(surface, []), key=lambda item: item[0])]
        if len(points) < 3:
            continue
        xz = np.array(points)
        floor = house.field(record, "label", str) == FLOOR_SURFACE_LABEL
        candidates.setdefault(house.field(record, "region_index", int), []).append((floor, abs(signed_area(xz)), xz))
    # Prefer floor-labelled surfaces, then the largest.
    return {r: max(c, key=lambda item: (item[0], item[1]))[2] for r, c in candidates.items()}


def house_levels(house: House, regions: tuple[Region, ...]) -> tuple[Level, ...]:
    """One :class:`Level` per L record (floor height: lowest region bottom on it)."""
    levels = []
    for record in house.levels:
        index = house.field(record, "level_index", int)
        bottoms = [r.aabb_min[1] for r in regions if r.level == index]
        floor_y = min(bottoms) if bottoms else float(_box(house, record)[0][1])
        levels.append(Level(index=index, floor_y=float(floor_y)))
    if not levels:  # files without L records: one level per distinct region level
        for index in sorted({r.level for r in regions}):
            levels.append(Level(index, float(min(r.aabb_min[1] for r in regions if r.level == index))))
    return tuple(levels)


def house_doors(house: House, regions: tuple[Region, ...]) -> tuple[Door, ...]:
    """One :class:`Door` per portal record."""
    known = {r.id for r in regions}
    doors = []
    for record in house.portals:
        lo, hi = _box(house, record)
        ids = []
        for name in ("region0_index", "region1_index"):
            region = house.field(record, name, int)
            if region >= 0 and region not in known:
                raise SceneError(
                    f"{house.path}, line {record.line}: P record field '{name}' is {region}; "
                    f"expected the index of an R record ({len(known)} regions)"
                )
            if region >= 0 and region not in ids:
                ids.append(region)
        if not ids:
            continue
        centre = np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
        width = float(np.hypot(hi[0] - lo[0], hi[2] - lo[2]))
        doors.append(Door(center=centre, width=width, region_ids=tuple(ids)))
    return tuple(doors)


def house_objects(house: House, config: MP3DConfig) -> tuple[SceneObject, ...]:
    """One :class:`SceneObject` per O record, its box the AABB of the oriented box."""
    names = {}
    for record in house.categories:
        key = "category_mapping_name" if config.categories == "raw" else "mpcat40_name"
        names[house.field(record, "category_index", int)] = house.field(record, key, str).replace("#", " ")
    objects = []
    for record in house.objects:
        centre = house.floats(record, "px", "py", "pz")
        a0 = house.floats(record, "a0x", "a0y", "a0z")
        a1 = house.floats(record, "a1x", "a1y", "a1z")
        radii = house.floats(record, "r0", "r1", "r2")
        a2 = np.cross(a0, a1)
        axes = np.stack([a0, a1, a2])
        norms = np.linalg.norm(axes, axis=1, keepdims=True)
        axes = np.divide(axes, norms, out=np.zeros_like(axes), where=norms > 0)
        half = np.abs(axes * radii[:, None]).sum(axis=0)  # AABB half extents of the oriented box
        lo, hi = z_up_box_to_y_up(centre - half, centre + half)
        objects.append(
            SceneObject(
                id=house.field(record, "object_index", int),
                category=names.get(house.field(record, "category_index", int), "unknown"),
                aabb_min=lo,
                aabb_max=hi,
                region_id=house.field(record, "region_index", int),
            )
        )
    return tuple(objects)


def find_mesh(house_path: Path, options: dict) -> Path:
    """The mesh file of a ``.house``: ``?mesh=`` or the first existing candidate beside it."""
    folder, stem = house_path.parent, house_path.stem
    if "mesh" in options:
        mesh = Path(options["mesh"])
        mesh = mesh if mesh.is_absolute() else folder / mesh
        if not mesh.is_file():
            raise SceneError(f"{house_path}: option mesh={options['mesh']!r}: no such file {mesh}")
        return mesh
    tried = [folder / pattern.format(stem=stem) for pattern in MESH_CANDIDATES]
    for candidate in tried:
        if candidate.is_file():
            return candidate
    basis = folder / f"{stem}.basis.glb"
    if basis.is_file():
        check_not_basis(basis)
    raise SceneError(
        f"{house_path}: no mesh beside the .house file; looked for {', '.join(p.name for p in tried)} "
        f"in {folder} (or pass ?mesh=<file>)"
    )


def mesh_object_ids(house: House, mesh_path: Path, arrays: MeshArrays, config: MP3DConfig) -> np.ndarray:
    """(m,) int32 object id per face of the render mesh (see the module docstring)."""
    attributes = arrays.face_attributes
    if "object_id" in attributes:
        return attributes["object_id"].astype(np.int32)
    if "segment_id" in attributes and house.segments:
        segment_ids = np.array([house.field(r, "id", int) for r in house.segments], np.int64)
        object_ids = np.array([house.field(r, "object_index", int) for r in house.segments], np.int64)
        order = np.argsort(segment_ids, kind="stable")
        faces = attributes["segment_id"]
        slot = np.clip(np.searchsorted(segment_ids[order], faces), 0, len(order) - 1)
        hit = segment_ids[order][slot] == faces
        return np.where(hit, object_ids[order][slot], -1).astype(np.int32)
    semantic = mesh_path.with_name(SEMANTIC_MESH.format(stem=house.path.stem))
    if semantic.is_file() and semantic != mesh_path:
        labelled = read_mesh_arrays(semantic, up=config.up)
        if "object_id" in labelled.face_attributes:
            return transfer_face_ids(
                labelled.vertices,
                labelled.faces,
                labelled.face_attributes["object_id"],
                arrays.vertices,
                arrays.faces,
                config.transfer_max_distance,
            )
    return arrays.face_object_ids


def config_from_options(options: dict) -> MP3DConfig:
    """An :class:`MP3DConfig` from URI options (``up``, ``categories``; ``mesh`` is read elsewhere)."""
    known = {"up", "categories", "mesh"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise SceneError(f"mp3d scene: unknown option(s) {', '.join(unknown)}; expected {', '.join(sorted(known))}")
    return MP3DConfig(up=options.get("up", "z"), categories=options.get("categories", "raw"))


def load(uri: SceneURI) -> Scene:
    """Load a Matterport3D ``.house`` scene (URI options: ``up``, ``categories``, ``mesh``)."""
    config = config_from_options(uri.options)
    house = parse_house(uri.path)
    mesh_path = find_mesh(uri.path, uri.options)
    arrays = read_mesh_arrays(mesh_path, up=config.up)
    regions = house_regions(house)
    fields = arrays.scene_fields()
    fields["face_object_ids"] = mesh_object_ids(house, mesh_path, arrays, config)
    return Scene(
        scene_id=uri.scene_id,
        source="mp3d",
        **fields,
        regions=regions,
        objects=house_objects(house, config),
        levels=house_levels(house, regions),
        doors=house_doors(house, regions),
        uri=uri.text,
        metadata={"house": str(uri.path), "mesh": str(mesh_path), "name": house.field(house.header, "name", str)},
    )
