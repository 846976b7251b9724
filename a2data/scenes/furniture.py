"""Furniture for generated houses: pieces built from primitives and placed per room type.

Every piece is made of boxes, cylinders and spheres. Pieces come in *groups* (a
bed, a dining table with its chairs, a desk with its chair, a TV on its stand)
laid out in a local frame: ``x`` across the group (along the wall), ``y`` up,
``z`` from the back (against the wall, ``z = 0``) to the front (``z = depth``).

Placement rules (the reasons the navigable map stays connected):

- wall groups stand with their back against a wall; free groups (tables) stand
  with ``front_clearance`` free on every side;
- a group's footprint never overlaps another group's footprint or the
  ``front_clearance`` strip in front of it, so every piece can be walked up to;
- no footprint enters a door's approach zone (``keep_out`` rectangles, both
  sides of every doorway);
- a room's furniture covers at most ``max_footprint_fraction`` of its area;
- a footprint is flush with a wall or another footprint or ``min_gap`` away
  from it, so the gaps left can be walked into.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..polygons import OVERLAP_TOLERANCE, rect_inside_cells, rects_distance, rects_overlap, signed_area

CYLINDER_SECTIONS = 16
"""Facets around primitive cylinders."""
SPHERE_SUBDIVISIONS = 1
"""Icosphere subdivision level of primitive spheres."""

CATEGORY_COLOURS = {
    "bed": (200, 190, 220),
    "nightstand": (140, 100, 70),
    "wardrobe": (170, 130, 90),
    "dresser": (150, 110, 80),
    "sofa": (90, 110, 150),
    "armchair": (150, 80, 70),
    "tv stand": (60, 55, 50),
    "tv": (25, 25, 30),
    "shelf": (185, 150, 110),
    "plant": (60, 140, 60),
    "lamp": (230, 210, 160),
    "counter": (200, 200, 195),
    "fridge": (235, 235, 240),
    "stove": (90, 90, 95),
    "table": (160, 115, 75),
    "chair": (120, 85, 55),
    "toilet": (245, 245, 245),
    "sink": (235, 240, 245),
    "bathtub": (240, 240, 235),
    "desk": (175, 140, 100),
    "washing machine": (225, 228, 232),
}
"""Base colour per furniture category (RGB 0-255)."""

ROOM_FURNITURE = {
    "bedroom": ("bed", "wardrobe", "nightstand", "dresser", "nightstand", "plant"),
    "living room": ("sofa", "tv", "armchair", "shelf", "plant", "lamp"),
    "kitchen": ("counter", "fridge", "stove", "counter", ("kitchen table", "wall table")),
    "dining room": (("dining table", "wall table"), "shelf", "plant"),
    "bathroom": ("toilet", "bathtub", "sink"),
    "office": ("desk", "shelf", "armchair", "plant"),
    "hallway": ("plant", "narrow shelf"),
    "closet": ("narrow shelf", "narrow shelf"),
    "laundry": ("washing machine", "washing machine", "sink", "narrow shelf"),
    "pantry": ("narrow shelf", "narrow shelf"),
    "wc": ("toilet", "sink"),
}
"""Groups tried, in order of importance, per room type; a tuple lists alternatives, first that fits wins."""


@dataclass(frozen=True)
class FurnitureConfig:
    """How furniture is placed in generated rooms."""

    max_footprint_fraction: float = 0.35
    """Largest share of a room's floor area that furniture footprints may cover."""
    front_clearance: float = 0.6
    """Free depth (m) kept in front of wall groups and around free-standing groups."""
    wall_gap: float = 0.02
    """Gap (m) between a wall's face and the back of a group standing against it."""
    attempts: int = 24
    """Random poses tried per group before it is left out."""
    min_gap: float = 0.5
    """A group is either flush with a wall or another group or at least this far (m) from it, so
    no narrow unreachable pockets form between furniture and walls."""
    corner_probability: float = 0.5
    """Chance that a wall group is pushed into a corner (to one end of its wall) rather than placed anywhere along it."""

    def __post_init__(self) -> None:
        if not 0 < self.max_footprint_fraction <= 1:
            raise InputError(f"FurnitureConfig.max_footprint_fraction must be in (0, 1], got {self.max_footprint_fraction}")
        if self.front_clearance < 0 or self.wall_gap < 0 or self.min_gap < 0 or self.attempts < 1:
            raise InputError("FurnitureConfig: front_clearance, wall_gap and min_gap must be >= 0, attempts >= 1")
        if not 0 <= self.corner_probability <= 1:
            raise InputError(f"FurnitureConfig.corner_probability must be in [0, 1], got {self.corner_probability}")


@dataclass(frozen=True)
class Piece:
    """One object of a group: ``parts`` are (kind, lo (3,), hi (3,)) boxes in the group frame."""

    category: str
    parts: tuple


@dataclass(frozen=True)
class Group:
    """Pieces placed together: ``mode`` "wall" or "free", footprint ``width`` x ``depth`` (m)."""

    mode: str
    width: float
    depth: float
    pieces: tuple[Piece, ...]


@dataclass(frozen=True)
class RoomSpace:
    """Where furniture may stand in one room.

    polygon : (k, 2) x-z room outline on the wall centrelines, positive signed area.
    cells : (c, 4) x0, z0, x1, z1 rectangles whose union is the room.
    keep_out : (d, 4) x0, z0, x1, z1 door approach zones of the room's level.
    """

    region_id: int
    label: str
    floor_y: float
    polygon: np.ndarray
    cells: np.ndarray
    wall_half: float
    keep_out: np.ndarray


@dataclass(frozen=True)
class PlacedPiece:
    """One object of a generated house in the world: ``triangles`` (k, 3, 3) float in
    metres, ``colour`` (3,) float RGB 0-255, or None for structure (walls, floors,
    ceilings) that takes its room's textures; ``region_id`` −1 for no room (walls)."""

    category: str
    region_id: int
    triangles: np.ndarray
    colour: np.ndarray | None


# -- primitives --------------------------------------------------------------------
PRIMITIVES = Path(__file__).with_name("primitives.npz")
"""Triangle soups (k, 3, 3) float64 of the primitives filling the unit cube [0, 1]³:
"box" (12 triangles), "sphere" (an icosphere of SPHERE_SUBDIVISIONS = 1, 80), "cylinder_z"
and "cylinder_y" (CYLINDER_SECTIONS = 16 sections, axis z or y, 64). They are trimesh's (5.2)
``creation.box()``, ``icosphere(1, radius=0.5)`` and ``cylinder(0.5, 1.0, sections=16)``
(y-axis: (x, y, z) → (x, z, −y)) shifted by +0.5, stored so that generated houses do not
change with trimesh's version, and a build need not import trimesh (~0.5 s) to furnish
them; ``tests/test_procedural.py`` checks them against trimesh."""


@lru_cache(maxsize=None)
def _unit_soup(kind: str) -> np.ndarray:
    """Triangles (k, 3, 3) of a primitive filling the unit cube [0, 1]^3 (:data:`PRIMITIVES`)."""
    with np.load(PRIMITIVES) as stored:
        soup = np.ascontiguousarray(stored[kind])
    soup.setflags(write=False)
    return soup


def part_triangles(kind: str, lo, hi) -> np.ndarray:
    """Triangles (k, 3, 3) of a primitive ("box", "cylinder_y", "cylinder_z", "sphere") filling box lo..hi."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return _unit_soup(kind) * (hi - lo) + lo


def _box(x0, y0, z0, x1, y1, z1, kind="box"):
    return (kind, (x0, y0, z0), (x1, y1, z1))


def _table_parts(width, depth, height, top=0.04, leg=0.05, z0=0.0):
    """A table top on four legs, x in [-w/2, w/2], z in [z0, z0 + depth]."""
    hw = width / 2
    parts = [_box(-hw, height - top, z0, hw, height, z0 + depth)]
    for x in (-hw, hw - leg):
        for z in (z0, z0 + depth - leg):
            parts.append(_box(x, 0.0, z, x + leg, height - top, z + leg))
    return tuple(parts)


def _chair_parts(cx, z0, size=0.45, seat=0.45, back=0.9, back_far=False, leg=0.04):
    """A chair centred at x = cx spanning z in [z0, z0 + size]; backrest at the far (high-z) side or near side."""
    hs = size / 2
    parts = [_box(cx - hs, seat - 0.04, z0, cx + hs, seat, z0 + size)]
    for x in (cx - hs, cx + hs - leg):
        for z in (z0, z0 + size - leg):
            parts.append(_box(x, 0.0, z, x + leg, seat - 0.04, z + leg))
    zb = z0 + size - 0.05 if back_far else z0
    parts.append(_box(cx - hs, seat, zb, cx + hs, back, zb + 0.05))
    return tuple(parts)


def _solid(category, width, depth, height):
    return Piece(category, (_box(-width / 2, 0.0, 0.0, width / 2, height, depth),))


# -- groups ---------------------------------------------------------------------------
def _bed(rng, area):
    fits = [w for w in (1.6, 1.4) if w * 2.1 <= 0.25 * area]
    width = fits[rng.integers(len(fits))] if fits else 0.9
    hw = width / 2
    parts = (_box(-hw, 0.0, 0.0, hw, 0.5, 2.0), _box(-hw, 0.0, 0.0, hw, 1.0, 0.06))
    return Group("wall", width, 2.0, (Piece("bed", parts),))


def _sofa_piece(category, width, depth, arm=0.15):
    hw = width / 2
    parts = (
        _box(-hw, 0.0, 0.0, hw, 0.42, depth),
        _box(-hw, 0.0, 0.0, hw, 0.85, 0.2),
        _box(-hw, 0.0, 0.0, -hw + arm, 0.6, depth),
        _box(hw - arm, 0.0, 0.0, hw, 0.6, depth),
    )
    return Piece(category, parts)


def _sofa(rng, area):
    width = float(rng.uniform(1.6, 2.2))
    return Group("wall", width, 0.9, (_sofa_piece("sofa", width, 0.9),))


def _armchair(rng, area):
    return Group("wall", 0.85, 0.85, (_sofa_piece("armchair", 0.85, 0.85),))


def _tv(rng, area):
    width = float(rng.uniform(1.0, 1.6))
    screen = 0.8 * width
    stand = _solid("tv stand", width, 0.45, 0.5)
    tv = Piece("tv", (_box(-screen / 2, 0.5, 0.15, screen / 2, 0.5 + 0.5625 * screen, 0.21),))
    return Group("wall", width, 0.45, (stand, tv))


def _shelf_piece(width, depth, height, board=0.03, levels=4):
    hw = width / 2
    parts = [_box(-hw, 0.0, 0.0, -hw + board, height, depth), _box(hw - board, 0.0, 0.0, hw, height, depth)]
    parts.append(_box(-hw, 0.0, 0.0, hw, height, board))
    for y in np.linspace(0.0, height - board, levels + 1):
        parts.append(_box(-hw, float(y), 0.0, hw, float(y) + board, depth))
    return Piece("shelf", tuple(parts))


def _shelf(rng, area):
    width, height = float(rng.uniform(0.6, 1.2)), float(rng.uniform(1.2, 1.9))
    return Group("wall", width, 0.35, (_shelf_piece(width, 0.35, height),))


def _narrow_shelf(rng, area):
    width = float(rng.uniform(0.6, 1.0))
    return Group("wall", width, 0.3, (_shelf_piece(width, 0.3, float(rng.uniform(1.6, 2.0))),))


def _plant(rng, area):
    parts = (_box(-0.15, 0.0, 0.1, 0.15, 0.35, 0.4, "cylinder_y"), _box(-0.25, 0.3, 0.0, 0.25, 0.3 + 0.5 * rng.uniform(1.0, 1.6), 0.5, "sphere"))
    return Group("wall", 0.5, 0.5, (Piece("plant", parts),))


def _lamp(rng, area):
    parts = (
        _box(-0.15, 0.0, 0.05, 0.15, 0.03, 0.35, "cylinder_y"),
        _box(-0.02, 0.03, 0.18, 0.02, 1.4, 0.22, "cylinder_y"),
        _box(-0.2, 1.3, 0.0, 0.2, 1.65, 0.4, "cylinder_y"),
    )
    return Group("wall", 0.4, 0.4, (Piece("lamp", parts),))


def _counter(rng, area):
    width = float(rng.uniform(1.2, 2.4))
    return Group("wall", width, 0.6, (_solid("counter", width, 0.6, 0.9),))


def _fridge(rng, area):
    return Group("wall", 0.7, 0.7, (_solid("fridge", 0.7, 0.7, 1.8),))


def _stove(rng, area):
    parts = [_box(-0.3, 0.0, 0.0, 0.3, 0.9, 0.6)]
    for x in (-0.15, 0.15):
        for z in (0.15, 0.45):
            parts.append(_box(x - 0.08, 0.9, z - 0.08, x + 0.08, 0.92, z + 0.08, "cylinder_y"))
    return Group("wall", 0.6, 0.6, (Piece("stove", tuple(parts)),))


def _table_set(width, depth, chairs_per_side, gap=0.05, chair=0.45):
    """A table centred in x with chairs on both long sides facing it."""
    z_table = chair + gap
    pieces = [Piece("table", _table_parts(width, depth, 0.75, z0=z_table))]
    xs = (np.arange(chairs_per_side) + 0.5) * width / chairs_per_side - width / 2
    for x in xs:
        pieces.append(Piece("chair", _chair_parts(float(x), 0.0, chair, back_far=False)))
        pieces.append(Piece("chair", _chair_parts(float(x), z_table + depth + gap, chair, back_far=True)))
    return Group("free", width, 2 * (chair + gap) + depth, tuple(pieces))


def _wall_table(rng, area, chair=0.45, gap=0.05):
    """A table against the wall with chairs along its free side."""
    width, depth = float(rng.uniform(1.0, 1.4)), 0.8
    pieces = [Piece("table", _table_parts(width, depth, 0.75))]
    for x in (-width / 4, width / 4):
        pieces.append(Piece("chair", _chair_parts(x, depth + gap, chair, back_far=True)))
    return Group("wall", width, depth + gap + chair, tuple(pieces))


def _dining_table(rng, area):
    width = float(rng.uniform(1.4, 2.0))
    return _table_set(width, 0.9, 2)


def _kitchen_table(rng, area):
    return _table_set(0.9, 0.8, 1)


def _toilet(rng, area):
    parts = (_box(-0.2, 0.0, 0.0, 0.2, 0.8, 0.2), _box(-0.19, 0.0, 0.2, 0.19, 0.42, 0.65, "cylinder_y"))
    return Group("wall", 0.4, 0.65, (Piece("toilet", parts),))


def _sink(rng, area):
    parts = (_box(-0.08, 0.0, 0.12, 0.08, 0.72, 0.28, "cylinder_y"), _box(-0.28, 0.72, 0.0, 0.28, 0.88, 0.45))
    return Group("wall", 0.56, 0.45, (Piece("sink", parts),))


def _bathtub(rng, area, rim=0.07, height=0.55, basin=0.12):
    """A tub with a shallow basin: its inside bottom stands well above the floor, so it is no walkable pocket."""
    width, depth = 1.6, 0.75
    hw = width / 2
    parts = (
        _box(-hw, 0.0, 0.0, hw, height - basin, depth),
        _box(-hw, 0.0, 0.0, hw, height, rim),
        _box(-hw, 0.0, depth - rim, hw, height, depth),
        _box(-hw, 0.0, 0.0, -hw + rim, height, depth),
        _box(hw - rim, 0.0, 0.0, hw, height, depth),
    )
    return Group("wall", width, depth, (Piece("bathtub", parts),))


def _desk(rng, area, chair=0.45, gap=0.1):
    width = float(rng.uniform(1.0, 1.4))
    pieces = (Piece("desk", _table_parts(width, 0.6, 0.75)), Piece("chair", _chair_parts(0.0, 0.6 + gap, chair, back_far=True)))
    return Group("wall", width, 0.6 + gap + chair, pieces)


def _washing_machine(rng, area):
    parts = (_box(-0.3, 0.0, 0.0, 0.3, 0.85, 0.6), _box(-0.17, 0.3, 0.6, 0.17, 0.64, 0.63, "cylinder_z"))
    return Group("wall", 0.6, 0.63, (Piece("washing machine", parts),))


def _wardrobe(rng, area):
    width = float(rng.uniform(0.9, 1.5))
    return Group("wall", width, 0.6, (_solid("wardrobe", width, 0.6, 2.0),))


def _nightstand(rng, area):
    return Group("wall", 0.45, 0.4, (_solid("nightstand", 0.45, 0.4, 0.55),))


def _dresser(rng, area):
    width = float(rng.uniform(0.8, 1.2))
    return Group("wall", width, 0.45, (_solid("dresser", width, 0.45, 0.8),))


GROUP_BUILDERS = {
    "bed": _bed,
    "wardrobe": _wardrobe,
    "nightstand": _nightstand,
    "dresser": _dresser,
    "sofa": _sofa,
    "armchair": _armchair,
    "tv": _tv,
    "shelf": _shelf,
    "narrow shelf": _narrow_shelf,
    "plant": _plant,
    "lamp": _lamp,
    "counter": _counter,
    "fridge": _fridge,
    "stove": _stove,
    "dining table": _dining_table,
    "kitchen table": _kitchen_table,
    "wall table": _wall_table,
    "toilet": _toilet,
    "sink": _sink,
    "bathtub": _bathtub,
    "desk": _desk,
    "washing machine": _washing_machine,
}


# -- walls and gaps -------------------------------------------------------------------
def _narrow_gap(rect: np.ndarray, rects: np.ndarray, min_gap: float) -> bool:
    """Whether ``rect`` leaves a gap to any of ``rects`` that is open but narrower than ``min_gap``."""
    gap = rects_distance(rect, rects)
    return bool(np.any((gap > OVERLAP_TOLERANCE) & (gap < min_gap)))


def wall_rects(polygon: np.ndarray, half: float) -> np.ndarray:
    """(k, 4) rectangles of the walls along each edge of an axis-aligned polygon, ``half`` each side."""
    p, q = polygon, np.roll(polygon, -1, axis=0)
    lo, hi = np.minimum(p, q) - half, np.maximum(p, q) + half
    return np.concatenate([lo, hi], axis=1)


# -- placement ---------------------------------------------------------------------------
def _frame_rect(anchor, d, n, x0, z0, x1, z1) -> np.ndarray:
    """World x-z rectangle of the local rectangle [x0, x1] x [z0, z1] under the frame (anchor, d, n)."""
    corners = np.array([[x0, z0], [x1, z0], [x1, z1], [x0, z1]])
    world = anchor + corners[:, :1] * d + corners[:, 1:] * n
    return np.concatenate([world.min(axis=0), world.max(axis=0)])


def _pose(rng: np.random.Generator, group: Group, space: RoomSpace, config: FurnitureConfig):
    """A random (anchor (2,), d (2,), n (2,)) for the group, or None when the drawn wall is too short."""
    if group.mode == "wall":
        p, q = space.polygon, np.roll(space.polygon, -1, axis=0)
        lengths = np.linalg.norm(q - p, axis=1)
        edge = int(rng.choice(len(p), p=lengths / lengths.sum()))
        d = (q[edge] - p[edge]) / lengths[edge]
        n = np.array([-d[1], d[0]])  # inward for a counter-clockwise polygon
        inset = space.wall_half + config.wall_gap
        lo, hi = inset + group.width / 2, lengths[edge] - inset - group.width / 2
        if hi < lo:
            return None
        pick = rng.random()
        if pick < config.corner_probability:
            s = lo if pick < config.corner_probability / 2 else hi
        else:
            s = rng.uniform(lo, hi)
        return p[edge] + s * d + inset * n, d, n
    turns = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    d = turns[rng.integers(4)]
    n = np.array([-d[1], d[0]])
    # Centre drawn where the group and its clearance fit inside one cell.
    half = np.abs(d) * group.width / 2 + np.abs(n) * group.depth / 2 + config.front_clearance + space.wall_half
    cell = space.cells[rng.integers(len(space.cells))]
    lo, hi = cell[:2] + half, cell[2:] - half
    if np.any(hi < lo):
        return None
    centre = rng.uniform(lo, hi)
    return centre - group.depth / 2 * n, d, n


def furnish_room(rng: np.random.Generator, space: RoomSpace, config: FurnitureConfig) -> list[PlacedPiece]:
    """Place the room type's groups (see module docstring) and return their pieces in the world."""
    area = signed_area(space.polygon)
    budget = config.max_footprint_fraction * area
    walls = wall_rects(space.polygon, space.wall_half + config.wall_gap)
    footprints: list[np.ndarray] = []
    reserved: list[np.ndarray] = []
    placed: list[PlacedPiece] = []
    for entry in ROOM_FURNITURE.get(space.label, ()):
        for name in (entry,) if isinstance(entry, str) else entry:
            group = GROUP_BUILDERS[name](rng, area)
            used = sum((f[2] - f[0]) * (f[3] - f[1]) for f in footprints)
            if used + group.width * group.depth > budget:
                continue
            pose = _fit(rng, group, space, walls, footprints, reserved, config)
            if pose is not None:
                foot, keep, anchor, d, n = pose
                footprints.append(foot)
                reserved.append(keep)
                placed.extend(_place_pieces(rng, group, space, anchor, d, n))
                break
    return placed


def _fit(rng, group: Group, space: RoomSpace, walls, footprints, reserved, config: FurnitureConfig):
    """A pose meeting the placement rules: (footprint, kept-free rect, anchor, d, n), or None."""
    clear = config.front_clearance
    hw = group.width / 2
    for _ in range(config.attempts):
        pose = _pose(rng, group, space, config)
        if pose is None:
            continue
        anchor, d, n = pose
        foot = _frame_rect(anchor, d, n, -hw, 0.0, hw, group.depth)
        if group.mode == "wall":
            keep = _frame_rect(anchor, d, n, -hw, 0.0, hw, group.depth + clear)
        else:
            keep = _frame_rect(anchor, d, n, -hw - clear, -clear, hw + clear, group.depth + clear)
        if not rect_inside_cells(keep, space.cells) or rects_overlap(keep, walls).any():
            continue
        if rects_overlap(foot, space.keep_out).any() or _narrow_gap(foot, walls, config.min_gap):
            continue
        if footprints and _narrow_gap(foot, np.array(footprints), config.min_gap):
            continue
        if footprints and (rects_overlap(foot, np.array(reserved)).any() or rects_overlap(keep, np.array(footprints)).any()):
            continue
        return foot, keep, anchor, d, n
    return None


def _place_pieces(rng, group: Group, space: RoomSpace, anchor, d, n) -> list[PlacedPiece]:
    # Local (x, y, z) -> world: x along d, z along n, y up; det = 1, so windings stay outward.
    rotation = np.array([[d[0], 0.0, n[0]], [0.0, 1.0, 0.0], [d[1], 0.0, n[1]]])
    offset = np.array([anchor[0], space.floor_y, anchor[1]])
    pieces = []
    for piece in group.pieces:
        local = np.concatenate([part_triangles(kind, lo, hi) for kind, lo, hi in piece.parts])
        world = local @ rotation.T + offset
        colour = np.asarray(CATEGORY_COLOURS[piece.category], dtype=np.float64) * rng.uniform(0.9, 1.1)
        pieces.append(PlacedPiece(piece.category, space.region_id, world, np.clip(colour, 0, 255)))
    return pieces
