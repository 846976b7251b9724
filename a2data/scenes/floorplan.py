"""The 2-D floor plan of a generated house: footprint, rooms, room types and doorways.

Steps 1 and 2 of :mod:`a2data.scenes.procedural`, all in the x-z plane on wall
centrelines, with no 3-D geometry:

1. **Footprint** (:func:`house_footprint`) — a rectangle or an L, sized from the
   room count.
2. **Layout** per storey (:func:`layout_storey`) — a BSP split of the footprint
   into cells (optionally a hallway strip first), pairs of cells merged into
   L-shaped rooms, room types assigned by size and shape, doorways on a spanning
   tree of the room adjacency plus a few extra doors; doorways between public rooms
   may become wide open-plan openings. Doorways keep ``corner_clearance`` from wall
   corners and T-junctions; there are no doors to the outside.

Rectangles are ``[x0, z0, x1, z1]``; room outlines (:attr:`Room.polygon`) have
positive signed area in x-z and rooms sharing a wall share the polygon edge. Every
random draw comes from the generator passed in, in a fixed order, so a seed gives
the same plan in every process.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import SceneError
from ..polygons import signed_area

if TYPE_CHECKING:  # the config lives with the generator; the plan only reads it
    from .procedural import ProceduralConfig

EPS = 1e-6
"""Coordinate tolerance (m) for collinear edges and touching rectangles."""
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
class Room:
    """A room of the plan: ``cells`` (c, 4) x0, z0, x1, z1; ``polygon`` (k, 2) centreline outline."""

    id: int
    level: int
    label: str
    cells: np.ndarray
    polygon: np.ndarray


@dataclass(frozen=True)
class Doorway:
    """An opening in the wall at ``coord`` running along ``axis`` (0: x, 1: z), centred at
    ``along``, between rooms ``region_ids`` on storey ``level``; sizes in metres."""

    axis: int
    coord: float
    along: float
    width: float
    height: float
    region_ids: tuple[int, int]
    level: int


def snap(value: float, grid: float) -> float:
    """``value`` rounded to the nearest multiple of ``grid``."""
    return float(np.round(value / grid) * grid)


def house_footprint(rng: np.random.Generator, n_cells: int, config: ProceduralConfig) -> list[list[float]]:
    """One rectangle, or two forming an L, centred on the origin; rectangles as [x0, z0, x1, z1]."""
    area = n_cells * rng.uniform(*config.room_area)
    aspect = rng.uniform(*config.footprint_aspect)
    l_shape = rng.random() < config.l_footprint_probability and n_cells >= 2
    cut_x, cut_z = rng.uniform(*config.l_footprint_cut, size=2)
    if l_shape:
        area /= 1.0 - cut_x * cut_z
    width = snap(np.sqrt(area * aspect), config.grid)
    depth = snap(area / width, config.grid)
    if rng.random() < 0.5:
        width, depth = depth, width
    x0, z0 = snap(-width / 2, config.grid), snap(-depth / 2, config.grid)
    x1, z1 = x0 + width, z0 + depth
    if not l_shape:
        return [[x0, z0, x1, z1]]
    # Notch at the (x1, z1) corner, then mirrored at random so every corner occurs.
    nx = snap(x1 - cut_x * width, config.grid)
    nz = snap(z1 - cut_z * depth, config.grid)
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
        width = snap(rng.uniform(*config.hallway_width), config.grid)
        if hi - lo - width >= 2 * side - EPS:
            a = snap(np.clip(lo + rng.uniform(*config.split_fraction) * (hi - lo - width), lo + side, hi - side - width), config.grid)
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
        cut = snap(np.clip(lo + rng.uniform(*config.split_fraction) * (hi - lo), lo + side, hi - side), config.grid)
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


def polygon_edges(polygon: np.ndarray) -> np.ndarray:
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
    edges = [polygon_edges(p) for p in polygons]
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


def _place_doors(rng, labels, shared, level: int, thickness, wall_height, config: ProceduralConfig) -> list[Doorway] | None:
    """Doorways on a spanning tree of the usable shared walls plus extras; None when the
    usable walls do not connect every room."""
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
        doors.append(Doorway(axis, coord, float(along), float(width), float(height), (i, j), level))
    return doors


def layout_storey(rng, footprint, n_rooms: int, level: int, thickness, wall_height, config: ProceduralConfig):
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
        doors = _place_doors(rng, labels, _shared_walls(polygons), level, thickness, wall_height, config)
        if doors is not None:
            rooms = [Room(i, level, labels[i], room_cells[i], polygons[i]) for i in range(len(groups))]
            return rooms, doors
    raise SceneError(f"procedural house: no valid layout for {n_rooms} rooms on storey {level} after {config.layout_attempts} attempts")
