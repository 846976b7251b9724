"""Procedural houses: the built-in scene source ``procedural:<seed>[?rooms=8&floors=2]``.

A house is generated in four steps, all randomness drawn from
``np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stage, index)))``
so the same seed gives bit-identical scenes in every process, and switching
furniture off leaves the layout and textures unchanged:

1. **Footprint** — a rectangle or an L, sized from the room count.
2. **Layout** per storey — a BSP split of the footprint into cells (optionally a
   hallway strip first), pairs of cells merged into L-shaped rooms, room types
   assigned by size and shape, doorways on a spanning tree of the room adjacency
   plus a few extra doors; doorways between public rooms may become wide
   open-plan openings. Doorways keep ``corner_clearance`` from wall corners and
   T-junctions; there are no doors to the outside.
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

from dataclasses import asdict, dataclass, field, replace

import manifold3d
import numpy as np

from ..errors import InputError, SceneError
from ..polygons import signed_area
from .furniture import FurnitureConfig, RoomSpace, furnish_room
from .materials import EXTERIOR_COLOUR, box_uv, room_textures, shade_factor, shade_image, triangle_normals
from .model import Door, Level, Region, Scene, SceneObject
from .uri import SceneURI

MAX_ROOMS = 24
"""Most rooms per storey a config may ask for."""
EPS = 1e-6
"""Coordinate tolerance (m) for collinear edges and touching rectangles."""
CUT_MARGIN = 0.05
"""How far (m) door-cutting boxes reach past the wall faces and below the floor."""
DIMENSION_SNAP = 0.01
"""Wall thickness and height are drawn to this step (m)."""
SPLIT_WEIGHT_JITTER = (0.7, 1.3)
"""Random factor on cell areas when choosing the next cell to split (largest weighted area wins)."""
LEAF_PENALTY = 1.0
"""Spanning-tree weight added per leaf room at a shared wall (leaf rooms end up with one door)."""
HUB_BONUS = 0.5
"""Spanning-tree weight taken off per hub room at a shared wall (doors gather on hallways)."""

ROOM_TYPES = {
    "living room": (12.0, 80.0, "large"),
    "kitchen": (6.0, 25.0, "large"),
    "dining room": (8.0, 30.0, "large"),
    "bedroom": (7.0, 30.0, "large"),
    "office": (5.0, 16.0, "large"),
    "bathroom": (2.5, 9.0, "small"),
    "laundry": (2.5, 7.0, "small"),
    "closet": (0.0, 4.5, "small"),
}
"""Room type -> (least area, largest area (m², on centrelines), which fitting room it takes first)."""
GROUND_ORDER = (
    "living room", "kitchen", "bathroom", "bedroom", "dining room", "bedroom", "office",
    "laundry", "closet", "bedroom", "bathroom", "office", "bedroom", "closet",
)  # fmt: skip
"""Order in which ground-storey rooms are given types."""
UPPER_ORDER = ("bedroom", "bathroom", "bedroom", "office", "bedroom", "closet", "laundry", "bathroom", "bedroom", "closet")
"""Order in which upper-storey rooms are given types."""
FALLBACK_TYPES = ((4.5, "closet"), (9.0, "office"), (np.inf, "bedroom"))
"""Types of rooms left over, by largest area."""
PUBLIC_ROOMS = frozenset({"living room", "kitchen", "dining room", "hallway"})
"""Rooms that may be joined by open-plan openings."""
LEAF_ROOMS = frozenset({"bathroom", "closet", "laundry"})
"""Rooms entered through one door only (they get no extra doors)."""
HUB_ROOMS = frozenset({"hallway", "living room"})
"""Rooms the spanning tree prefers to route through."""


@dataclass(frozen=True)
class ProceduralConfig:
    """How houses are generated. Ranges are ``(low, high)``, drawn uniformly per house."""

    rooms: tuple[int, int] = (3, 12)
    """Rooms per storey (inclusive range); URI option ``rooms=8`` or ``rooms=4-8``."""
    floors: int = 1
    """Storeys stacked on the same footprint; URI option ``floors``."""
    wall_thickness: tuple[float, float] = (0.1, 0.2)
    """Wall thickness (m)."""
    wall_height: tuple[float, float] = (2.4, 3.0)
    """Wall height from the storey's floor (m)."""
    door_width: tuple[float, float] = (0.8, 1.2)
    """Clear width of interior doorways (m)."""
    door_height: tuple[float, float] = (2.0, 2.1)
    """Height of interior doorways (m)."""
    open_plan_probability: float = 0.35
    """Chance that a doorway between two public rooms is a wide opening; URI option ``open_plan``."""
    open_plan_min_width: float = 1.8
    """Narrowest open-plan opening (m); openings take the whole shared wall less corner clearance."""
    opening_header: float = 0.3
    """Wall kept above an open-plan opening (m)."""
    extra_door_probability: float = 0.2
    """Chance of a door on each shared wall off the spanning tree (not for leaf rooms)."""
    corner_clearance: float = 0.3
    """Least distance (m) from a doorway's side to the face of a wall meeting its wall."""
    doorway_clearance: float = 0.9
    """Depth (m) in front of and behind every doorway kept free of furniture."""
    doorway_side_margin: float = 0.1
    """Extra width (m) on both sides of a doorway's furniture-free zone."""
    room_area: tuple[float, float] = (10.0, 16.0)
    """Mean footprint area per room (m²) used to size the house."""
    footprint_aspect: tuple[float, float] = (1.0, 1.7)
    """Long over short side of the footprint's bounding box."""
    l_footprint_probability: float = 0.35
    """Chance that the footprint is an L rather than a rectangle."""
    l_footprint_cut: tuple[float, float] = (0.3, 0.5)
    """Fraction of each side taken by the notch of an L footprint."""
    l_rooms_max: int = 2
    """Most L-shaped rooms (two merged cells) per storey."""
    l_room_probability: float = 0.6
    """Chance of each of the ``l_rooms_max`` L-shaped rooms."""
    l_room_max_area: float = 32.0
    """Largest L-shaped room (m²)."""
    min_room_side: float = 1.6
    """Shortest side of a split cell (m)."""
    split_fraction: tuple[float, float] = (0.35, 0.65)
    """Where along its long side a cell is split."""
    hallway_probability: float = 0.6
    """Chance of carving a hallway strip across the footprint first."""
    hallway_width: tuple[float, float] = (1.2, 1.5)
    """Hallway width on centrelines (m)."""
    hallway_min_rooms: int = 5
    """Fewest rooms per storey for a hallway strip."""
    hallway_aspect: float = 2.5
    """Narrow rooms at least this elongated (and no wider than hallway_width's high end) are hallways."""
    grid: float = 0.05
    """Snap (m) for split positions, so shared edges match exactly."""
    slab_thickness: float = 0.15
    """Floor slab thickness (m)."""
    ceilings: bool = True
    """Build ceilings; URI option ``ceilings``."""
    furniture: bool = True
    """Furnish rooms; URI option ``furniture``."""
    furnishing: FurnitureConfig = field(default_factory=FurnitureConfig)
    """Furniture placement rules."""
    texture_size: int = 64
    """Side of the square procedural textures (px)."""
    texture_tile: float = 1.0
    """World size (m) of one texture repeat."""
    ambient: float = 0.35
    """Baked brightness of a face turned fully away from the light."""
    light_direction: tuple[float, float, float] = (0.5, 0.8, 0.3)
    """Direction towards the baked light (distinct components give each axis its own shade)."""
    probe_offset: float = 0.01
    """Step (m) off a structure face along its normal to find the room it faces."""
    layout_attempts: int = 40
    """Layouts tried per storey before giving up."""

    def __post_init__(self) -> None:
        errors = []
        lo, hi = self.rooms
        if not 1 <= lo <= hi <= MAX_ROOMS:
            errors.append(f"rooms must satisfy 1 <= low <= high <= {MAX_ROOMS}, got {self.rooms}")
        if self.floors < 1:
            errors.append(f"floors must be >= 1, got {self.floors}")
        for name in ("wall_thickness", "wall_height", "door_width", "door_height", "room_area", "footprint_aspect",
                     "l_footprint_cut", "split_fraction", "hallway_width"):  # fmt: skip
            low, high = getattr(self, name)
            if not 0 < low <= high:
                errors.append(f"{name} must satisfy 0 < low <= high, got {(low, high)}")
        for name in ("open_plan_probability", "extra_door_probability", "l_footprint_probability",
                     "l_room_probability", "hallway_probability"):  # fmt: skip
            if not 0 <= getattr(self, name) <= 1:
                errors.append(f"{name} must be a probability in [0, 1], got {getattr(self, name)}")
        if self.door_height[1] >= self.wall_height[0] or self.opening_header >= self.wall_height[0]:
            errors.append(f"door_height {self.door_height} must stay below wall_height {self.wall_height}")
        if errors:
            raise InputError("ProceduralConfig: " + "; ".join(errors))


# -- URI entry point -------------------------------------------------------------------
def _parse_bool(text: str) -> bool:
    value = {"1": True, "true": True, "yes": True, "on": True, "0": False, "false": False, "no": False, "off": False}
    return value[text.strip().lower()]


def _parse_rooms(text: str) -> tuple[int, int]:
    low, _, high = text.partition("-")
    return (int(low), int(high or low))


def _parse_probability(text: str) -> float:
    value = float(text)
    if not 0 <= value <= 1:
        raise ValueError(text)
    return value


URI_OPTIONS = {
    "rooms": ("rooms", _parse_rooms, f"an integer 1-{MAX_ROOMS} or a range like 4-8"),
    "floors": ("floors", int, "an integer >= 1"),
    "furniture": ("furniture", _parse_bool, "0/1, true/false, yes/no or on/off"),
    "ceilings": ("ceilings", _parse_bool, "0/1, true/false, yes/no or on/off"),
    "open_plan": ("open_plan_probability", _parse_probability, "a probability between 0 and 1"),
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


# -- layout --------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Room:
    """A room of the layout: ``cells`` (c, 4) x0, z0, x1, z1; ``polygon`` (k, 2) centreline outline."""

    id: int
    level: int
    label: str
    cells: np.ndarray
    polygon: np.ndarray


@dataclass(frozen=True)
class _Doorway:
    """An opening in the wall at ``coord`` running along ``axis`` (0: x, 1: z), centred at ``along``."""

    axis: int
    coord: float
    along: float
    width: float
    height: float
    region_ids: tuple[int, int]


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def _snap(value: float, grid: float) -> float:
    return float(np.round(value / grid) * grid)


def _footprint(rng: np.random.Generator, n_cells: int, config: ProceduralConfig) -> list[list[float]]:
    """One rectangle, or two forming an L, centred on the origin; rectangles as [x0, z0, x1, z1]."""
    area = n_cells * rng.uniform(*config.room_area)
    aspect = rng.uniform(*config.footprint_aspect)
    l_shape = rng.random() < config.l_footprint_probability and n_cells >= 2
    cut_x, cut_z = rng.uniform(*config.l_footprint_cut, size=2)
    if l_shape:
        area /= 1.0 - cut_x * cut_z
    width = _snap(np.sqrt(area * aspect), config.grid)
    depth = _snap(area / width, config.grid)
    if rng.random() < 0.5:
        width, depth = depth, width
    x0, z0 = _snap(-width / 2, config.grid), _snap(-depth / 2, config.grid)
    x1, z1 = x0 + width, z0 + depth
    if not l_shape:
        return [[x0, z0, x1, z1]]
    # Notch at the (x1, z1) corner, then mirrored at random so every corner occurs.
    nx = _snap(x1 - cut_x * width, config.grid)
    nz = _snap(z1 - cut_z * depth, config.grid)
    rects = [[x0, z0, x1, nz], [x0, nz, nx, z1]]
    if rng.random() < 0.5:
        rects = [[x0 + x1 - r[2], r[1], x0 + x1 - r[0], r[3]] for r in rects]
    if rng.random() < 0.5:
        rects = [[r[0], z0 + z1 - r[3], r[2], z0 + z1 - r[1]] for r in rects]
    return rects


def _split_cells(rng, footprint, target: int, config: ProceduralConfig):
    """BSP split of the footprint rectangles into ``target`` cells; (cells, hallway flags) or None."""
    cells = [list(r) for r in footprint]
    hallway = [False] * len(cells)
    side = config.min_room_side
    if target >= config.hallway_min_rooms + len(cells) - 1 and rng.random() < config.hallway_probability:
        index = int(np.argmax([(c[2] - c[0]) * (c[3] - c[1]) for c in cells]))
        x0, z0, x1, z1 = cells[index]
        short_axis = 1 if (x1 - x0) >= (z1 - z0) else 0  # the strip runs along the long side
        lo, hi = (z0, z1) if short_axis else (x0, x1)
        width = _snap(rng.uniform(*config.hallway_width), config.grid)
        if hi - lo - width >= 2 * side - EPS:
            a = _snap(np.clip(lo + rng.uniform(*config.split_fraction) * (hi - lo - width), lo + side, hi - side - width), config.grid)
            b = a + width
            spans = ((lo, a), (a, b), (b, hi))
            pieces = [[x0, s, x1, e] if short_axis else [s, z0, e, z1] for s, e in spans]
            cells[index : index + 1] = pieces
            hallway[index : index + 1] = [False, True, False]
    while len(cells) < target:
        sides = np.array([[c[2] - c[0], c[3] - c[1]] for c in cells])
        splittable = (sides.max(axis=1) >= 2 * side - EPS) & ~np.array(hallway)
        if not splittable.any():
            return None
        weight = sides.prod(axis=1) * rng.uniform(*SPLIT_WEIGHT_JITTER, len(cells)) * splittable
        index = int(np.argmax(weight))
        x0, z0, x1, z1 = cells[index]
        axis = 0 if sides[index, 0] >= sides[index, 1] else 1  # split across the long side
        lo, hi = (x0, x1) if axis == 0 else (z0, z1)
        cut = _snap(np.clip(lo + rng.uniform(*config.split_fraction) * (hi - lo), lo + side, hi - side), config.grid)
        first, second = ([x0, z0, cut, z1], [cut, z0, x1, z1]) if axis == 0 else ([x0, z0, x1, cut], [x0, cut, x1, z1])
        cells[index : index + 1] = [first, second]
        hallway[index : index + 1] = [False, False]
    return np.array(cells, dtype=np.float64), hallway


def _shared_edge(a: np.ndarray, b: np.ndarray):
    """(axis, coord, lo, hi) of the edge two touching rectangles share, or None."""
    for axis, (lo_i, hi_i, c_lo, c_hi) in enumerate(((0, 2, 1, 3), (1, 3, 0, 2))):
        # axis 0: a wall along x at constant z; axis 1: along z at constant x.
        for coord_a, coord_b in ((a[c_hi], b[c_lo]), (a[c_lo], b[c_hi])):
            if abs(coord_a - coord_b) < EPS:
                lo, hi = max(a[lo_i], b[lo_i]), min(a[hi_i], b[hi_i])
                if hi - lo > EPS:
                    return axis, coord_a, lo, hi
    return None


def _l_pairs(cells: np.ndarray, hallway, config: ProceduralConfig) -> list[tuple[int, int]]:
    """Pairs of touching cells whose union is an L (exactly one end of the shared edge aligned)."""
    pairs = []
    for i in range(len(cells)):
        for j in range(i + 1, len(cells)):
            if hallway[i] or hallway[j]:
                continue
            edge = _shared_edge(cells[i], cells[j])
            if edge is None:
                continue
            axis = edge[0]
            lo_i, hi_i = (0, 2) if axis == 0 else (1, 3)
            aligned = [abs(cells[i][lo_i] - cells[j][lo_i]) < EPS, abs(cells[i][hi_i] - cells[j][hi_i]) < EPS]
            area = sum((c[2] - c[0]) * (c[3] - c[1]) for c in (cells[i], cells[j]))
            if sum(aligned) == 1 and area <= config.l_room_max_area:
                pairs.append((i, j))
    return pairs


def _room_polygon(cells: np.ndarray) -> np.ndarray:
    """Centreline outline (k, 2) of one rectangle or an L of two, positive signed area in x-z."""
    xs, zs = np.unique(cells[:, [0, 2]]), np.unique(cells[:, [1, 3]])
    box = np.array([[xs[0], zs[0]], [xs[-1], zs[0]], [xs[-1], zs[-1]], [xs[0], zs[-1]]])
    if len(cells) == 1:
        return box
    # The L is its bounding box less one corner quadrant of the 3x3 coordinate grid.
    for corner in range(4):
        cx, cz = box[corner]
        inner = np.array([xs[1], zs[1]])
        probe = (box[corner] + inner) / 2
        inside = (cells[:, 0] < probe[0]) & (probe[0] < cells[:, 2]) & (cells[:, 1] < probe[1]) & (probe[1] < cells[:, 3])
        if not inside.any():
            previous = box[corner - 1]
            if abs(previous[1] - cz) < EPS:  # the edge into the corner runs along x
                notch = [[inner[0], cz], inner, [cx, inner[1]]]
            else:
                notch = [[cx, inner[1]], inner, [inner[0], cz]]
            return np.concatenate([box[:corner], np.array(notch), box[corner + 1 :]])
    raise AssertionError("two cells merged into a room do not form an L")


def _assign_labels(polygons: list[np.ndarray], hallway: list[bool], level: int, config: ProceduralConfig) -> list[str]:
    """Room types by size and shape: hallways first, then ``GROUND_ORDER`` / ``UPPER_ORDER``."""
    areas = np.array([signed_area(p) for p in polygons])
    labels: list[str | None] = [None] * len(polygons)
    for index, polygon in enumerate(polygons):
        sides = np.sort(polygon.max(axis=0) - polygon.min(axis=0))
        narrow = len(polygon) == 4 and sides[0] <= config.hallway_width[1] + EPS and sides[1] >= config.hallway_aspect * sides[0]
        if hallway[index] or narrow:
            labels[index] = "hallway"
    for label in GROUND_ORDER if level == 0 else UPPER_ORDER:
        low, high, prefer = ROOM_TYPES[label]
        free = [i for i in range(len(labels)) if labels[i] is None and low <= areas[i] <= high]
        if free:
            pick = max(free, key=lambda i: areas[i]) if prefer == "large" else min(free, key=lambda i: areas[i])
            labels[pick] = label
    for i in range(len(labels)):
        if labels[i] is None:
            labels[i] = next(name for limit, name in FALLBACK_TYPES if areas[i] <= limit)
    return labels


def _polygon_edges(polygon: np.ndarray) -> np.ndarray:
    """(k, 4) axis, coord, lo, hi of each edge of an axis-aligned polygon."""
    p, q = polygon, np.roll(polygon, -1, axis=0)
    along_x = np.abs(p[:, 1] - q[:, 1]) < EPS
    axis = np.where(along_x, 0, 1)
    coord = np.where(along_x, p[:, 1], p[:, 0])
    lo = np.where(along_x, np.minimum(p[:, 0], q[:, 0]), np.minimum(p[:, 1], q[:, 1]))
    hi = np.where(along_x, np.maximum(p[:, 0], q[:, 0]), np.maximum(p[:, 1], q[:, 1]))
    return np.stack([axis, coord, lo, hi], axis=1)


def _shared_walls(polygons: list[np.ndarray]) -> dict[tuple[int, int], tuple]:
    """Longest shared centreline segment (axis, coord, lo, hi) per pair of touching rooms."""
    edges = [_polygon_edges(p) for p in polygons]
    owner = np.concatenate([np.full(len(e), i) for i, e in enumerate(edges)])
    e = np.concatenate(edges)
    same = (e[:, None, 0] == e[None, :, 0]) & (np.abs(e[:, None, 1] - e[None, :, 1]) < EPS)
    lo = np.maximum(e[:, None, 2], e[None, :, 2])
    hi = np.minimum(e[:, None, 3], e[None, :, 3])
    hits = np.argwhere(same & (hi - lo > EPS) & (owner[:, None] < owner[None, :]))
    shared: dict[tuple[int, int], tuple] = {}
    for i, j in hits:
        key = (int(owner[i]), int(owner[j]))
        segment = (int(e[i, 0]), float(e[i, 1]), float(lo[i, j]), float(hi[i, j]))
        if key not in shared or segment[3] - segment[2] > shared[key][3] - shared[key][2]:
            shared[key] = segment
    return shared


def _place_doors(rng, labels, shared, thickness, wall_height, config: ProceduralConfig):
    """Doorways on a spanning tree of the usable shared walls plus extras; list of (i, j, doorway) or None."""
    margin = thickness / 2 + config.corner_clearance
    usable = sorted(k for k, s in shared.items() if s[3] - s[2] - 2 * margin >= config.door_width[0])
    weight = rng.random(len(usable))
    for index, (i, j) in enumerate(usable):
        kinds = {labels[i], labels[j]}
        both_leaves = labels[i] in LEAF_ROOMS and labels[j] in LEAF_ROOMS
        weight[index] += LEAF_PENALTY * (len(kinds & LEAF_ROOMS) + both_leaves) - HUB_BONUS * len(kinds & HUB_ROOMS)
    parent = list(range(len(labels)))

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    chosen = []
    for index in np.argsort(weight, kind="stable"):
        i, j = usable[index]
        if root(i) != root(j):
            parent[root(i)] = root(j)
            chosen.append((i, j))
    if len(chosen) != len(labels) - 1:
        return None
    tree = set(chosen)
    for i, j in usable:
        if (i, j) not in tree and not {labels[i], labels[j]} & LEAF_ROOMS and rng.random() < config.extra_door_probability:
            chosen.append((i, j))
    doors = []
    for i, j in sorted(chosen):
        axis, coord, lo, hi = shared[(i, j)]
        fit = hi - lo - 2 * margin
        public = labels[i] in PUBLIC_ROOMS and labels[j] in PUBLIC_ROOMS
        if public and fit >= config.open_plan_min_width and rng.random() < config.open_plan_probability:
            width, along, height = fit, (lo + hi) / 2, wall_height - config.opening_header
        else:
            width = min(rng.uniform(*config.door_width), fit)
            along = lo + margin + width / 2 + rng.random() * max(fit - width, 0.0)
            height = rng.uniform(*config.door_height)
        doors.append((i, j, _Doorway(axis, coord, float(along), float(width), float(height), (i, j))))
    return doors


def _layout_storey(rng, footprint, n_rooms: int, level: int, thickness, wall_height, config: ProceduralConfig):
    """Rooms (ids from 0) and doorways of one storey; raises SceneError when no layout works."""
    for attempt in range(config.layout_attempts):
        wanted_l = int(rng.binomial(config.l_rooms_max, config.l_room_probability)) if attempt < config.layout_attempts // 2 else 0
        split = _split_cells(rng, footprint, n_rooms + wanted_l, config)
        if split is None:
            continue
        cells, hallway = split
        groups = [[i] for i in range(len(cells))]
        pairs = _l_pairs(cells, hallway, config)
        merged: set[int] = set()
        for _ in range(wanted_l):
            pairs = [p for p in pairs if not set(p) & merged]
            if not pairs:
                break
            i, j = pairs[rng.integers(len(pairs))]
            merged |= {i, j}
            groups[i], groups[j] = [i, j], []
        groups = [g for g in groups if g]
        if len(groups) != n_rooms:
            continue
        room_cells = [cells[g] for g in groups]
        polygons = [_room_polygon(c) for c in room_cells]
        labels = _assign_labels(polygons, [any(hallway[k] for k in g) for g in groups], level, config)
        doors = _place_doors(rng, labels, _shared_walls(polygons), thickness, wall_height, config)
        if doors is not None:
            rooms = [_Room(i, level, labels[i], room_cells[i], polygons[i]) for i in range(len(groups))]
            return rooms, [d for _, _, d in doors]
    raise SceneError(f"procedural house: no valid layout for {n_rooms} rooms on storey {level} after {config.layout_attempts} attempts")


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


def _wall_triangles(polygons, doors: list[_Doorway], floor_y: float, thickness: float, height: float) -> np.ndarray:
    """Wall solids of one storey: slabs along every room edge, unioned, minus the door openings; (m, 3, 3)."""
    half = thickness / 2
    edges = np.unique(np.round(np.concatenate([_polygon_edges(p) for p in polygons]), 9), axis=0)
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


def _slab(polygon: np.ndarray, y0: float, y1: float, bottom: bool) -> np.ndarray:
    """Closed prism (or one open at the bottom) over a polygon between heights y0 < y1; (m, 3, 3)."""
    top = _fan(polygon, y1)[:, ::-1]
    p = np.stack([polygon[:, 0], np.full(len(polygon), y0), polygon[:, 1]], axis=1)
    q = np.roll(p, -1, axis=0)
    up = np.array([0.0, y1 - y0, 0.0])
    sides = np.concatenate([np.stack([p, q + up, q], axis=1), np.stack([p, p + up, q + up], axis=1)])
    parts = [top, sides] + ([_fan(polygon, y0)] if bottom else [])
    return np.concatenate(parts)


# -- assembly -------------------------------------------------------------------------------
SURFACE_NORMALS = np.array([[0, 1, 0], [0, -1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
"""Surface classes of a room's textures: floor, ceiling, walls facing +x, -x, +z, -z."""


def _surface_class(normals: np.ndarray) -> np.ndarray:
    """(m,) index into ``SURFACE_NORMALS`` of the closest class per normal."""
    return np.argmax(normals @ SURFACE_NORMALS.T, axis=1)


def _facing_room(triangles, normals, rooms: list[_Room], level_bases: np.ndarray, offset: float) -> np.ndarray:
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


def _door_zone(door: _Doorway, config: ProceduralConfig) -> np.ndarray:
    """(4,) x0, z0, x1, z1 furniture-free zone on both sides of a doorway."""
    half = door.width / 2 + config.doorway_side_margin
    a, b = door.along - half, door.along + half
    c0, c1 = door.coord - config.doorway_clearance, door.coord + config.doorway_clearance
    return np.array([a, c0, b, c1] if door.axis == 0 else [c0, a, c1, b])


def generate_house(seed: int, config: ProceduralConfig = ProceduralConfig()) -> Scene:
    """Generate a furnished, textured house (see the module docstring) from a non-negative seed."""
    house = _rng(seed, 0)
    n_rooms = int(house.integers(config.rooms[0], config.rooms[1] + 1))
    thickness = _snap(house.uniform(*config.wall_thickness), DIMENSION_SNAP)
    wall_height = _snap(house.uniform(*config.wall_height), DIMENSION_SNAP)
    footprint = _footprint(house, n_rooms, config)
    storey = wall_height + config.slab_thickness

    rooms: list[_Room] = []
    doors: list[_Doorway] = []
    door_levels: list[int] = []
    for level in range(config.floors):
        level_rooms, level_doors = _layout_storey(_rng(seed, 1, level), footprint, n_rooms, level, thickness, wall_height, config)
        base = len(rooms)
        rooms += [replace(r, id=r.id + base) for r in level_rooms]
        doors += [replace(d, region_ids=(d.region_ids[0] + base, d.region_ids[1] + base)) for d in level_doors]
        door_levels += [level] * len(level_doors)

    # Structure: per storey a wall object, then per room a floor and a ceiling object.
    pieces: list[tuple] = []  # (category, region id, triangles (k, 3, 3), flat colour (3,) or None)
    for level in range(config.floors):
        floor_y = level * storey
        level_rooms = [r for r in rooms if r.level == level]
        level_doors = [d for d, lv in zip(doors, door_levels) if lv == level]
        walls = _wall_triangles([r.polygon for r in level_rooms], level_doors, floor_y, thickness, wall_height)
        pieces.append(("wall", -1, walls, None))
        for room in level_rooms:
            open_bottom = level > 0 and config.ceilings  # the ceiling below closes the slab
            slab = _slab(room.polygon, floor_y - config.slab_thickness, floor_y, not open_bottom)
            pieces.append(("floor", room.id, slab, None))
            if config.ceilings:
                pieces.append(("ceiling", room.id, _fan(room.polygon, floor_y + wall_height), None))
    n_structure = len(pieces)
    if config.furniture:
        for room in rooms:
            zones = np.array([_door_zone(d, config) for d, lv in zip(doors, door_levels) if lv == room.level]).reshape(-1, 4)
            space = RoomSpace(room.id, room.label, room.level * storey, room.polygon, room.cells, thickness / 2, zones)
            for placed in furnish_room(_rng(seed, 2, room.id), space, config.furnishing):
                pieces.append((placed.category, placed.region_id, placed.triangles, placed.colour))

    triangles = np.concatenate([p[2] for p in pieces])
    counts = np.array([len(p[2]) for p in pieces])
    face_object_ids = np.repeat(np.arange(len(pieces)), counts)
    normals = triangle_normals(triangles)
    shade = shade_factor(normals, config.light_direction, config.ambient)
    n_struct_faces = int(counts[:n_structure].sum())

    # Textures: per room, 6 baked-shaded variants (floor, ceiling, 4 wall orientations).
    class_shade = shade_factor(SURFACE_NORMALS, config.light_direction, config.ambient)
    textures: list[np.ndarray] = []
    for room in rooms:
        floor, wall, ceiling = room_textures(_rng(seed, 3, room.id), room.label, config.texture_size)
        for cls, factor in enumerate(class_shade):
            textures.append(shade_image((floor, ceiling)[cls] if cls < 2 else wall, factor))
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
        if piece[3] is not None:
            colours[start : start + count] = piece[3] * shade[start : start + count, None]
    uv = box_uv(triangles, normals, config.texture_tile)

    objects = []
    for index, piece in enumerate(pieces):
        lo, hi = _aabb(piece[2])
        objects.append(SceneObject(index, piece[0], lo, hi, piece[1]))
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
            np.array([d.along, lv * storey, d.coord] if d.axis == 0 else [d.coord, lv * storey, d.along]),
            d.width,
            d.region_ids,
        )
        for d, lv in zip(doors, door_levels)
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
        objects=tuple(objects),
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
