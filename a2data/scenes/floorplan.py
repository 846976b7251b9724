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
3. **Real-home additions** (``layout=real`` only, :func:`_real_plan`) — a branch off
   the hallway (an L or a T, narrower than the hallway), then small rooms carved out
   of room corners (:func:`_carve_annexes`): WCs off the hallway with their door beside
   the door of the room they were taken from, en-suite bathrooms opening onto their
   bedroom and the room beside it, closets and walk-in wardrobes off bedrooms, pantries
   off kitchens, linen closets that narrow the hallway; doors may stand in a corner.
   Rooms are unions of rectangles (:func:`union_outline`). Classic plans draw nothing
   of this, so their seeds keep their plans.

Rectangles are ``[x0, z0, x1, z1]``; room outlines (:attr:`Room.polygon`) have
positive signed area in x-z and rooms sharing a wall share the polygon edge. Every
random draw comes from the generator passed in, in a fixed order, so a seed gives
the same plan in every process.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from ..polygons import signed_area
from .houseconfig import ProceduralConfig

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
    real = config.real if config.layout == "real" else None
    min_rooms, probability, widths = ((real.hallway_min_rooms, real.hallway_probability, real.hallway_width) if real
                                      else (config.hallway_min_rooms, config.hallway_probability, config.hallway_width))
    if target >= min_rooms + len(cells) - 1 and rng.random() < probability:
        index = int(np.argmax([(c[2] - c[0]) * (c[3] - c[1]) for c in cells]))
        x0, z0, x1, z1 = cells[index]
        short_axis = 1 if (x1 - x0) >= (z1 - z0) else 0  # the strip runs along the long side
        lo, hi = (z0, z1) if short_axis else (x0, x1)
        width = snap(rng.uniform(*widths), config.grid)
        if hi - lo - width >= 2 * side - EPS:
            a = snap(np.clip(lo + rng.uniform(*config.split_fraction) * (hi - lo - width), lo + side, hi - side - width), config.grid)
            b = a + width
            spans = ((lo, a), (a, b), (b, hi))
            pieces = [[x0, s, x1, e] if short_axis else [s, z0, e, z1] for s, e in spans]
            cells[index : index + 1] = pieces
            hallway[index : index + 1] = [False, True, False]
            if real is not None and rng.random() < real.branch_probability:
                branched = _branch(rng, pieces, short_axis, target - len(cells), config)
                if branched is not None:
                    cells[index : index + 3], hallway[index : index + 3] = branched
                    target += 1  # the branch joins the hallway: one more cell, not one more room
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


def _branch(rng, pieces, short_axis: int, spare: int, config: ProceduralConfig):
    """A hallway branch (``layout=real``) running from the hallway strip ``pieces[1]`` into
    one of the side pieces, splitting it into the branch and up to three rooms around it
    (left, right and beyond its end); (cells, hallway flags) replacing ``pieces``, or None
    where the side is too small or the plan has too few rooms left (``spare``)."""
    real, side = config.real, config.min_room_side
    pick = int(rng.integers(2))
    width = snap(rng.uniform(*real.branch_width), config.grid)
    reach = rng.uniform(*real.branch_reach)
    at_end = rng.random() < real.branch_end_probability
    mirror = rng.random() < 0.5
    where = rng.random()
    # Local frame: u along the hallway, v across it; (u0, v0, u1, v1) <-> world rectangles.
    to_local = (lambda r: [r[0], r[1], r[2], r[3]]) if short_axis else (lambda r: [r[1], r[0], r[3], r[2]])
    u0, v0, u1, v1 = to_local(pieces[2 * pick])
    hall = to_local(pieces[1])
    depth = v1 - v0
    length = snap(reach * depth, config.grid)
    if depth - length < side - EPS:
        length = depth
    if length < side - EPS:
        return None
    if at_end:
        s = u1 - width if mirror else u0
    else:
        room = (u1 - u0) - width - 2 * side
        if room < -EPS:
            return None
        s = snap(u0 + side + where * room, config.grid)
    # The branch starts at the hallway's edge and runs away from it.
    high = abs(v0 - hall[3]) < EPS
    b0, b1 = (v0, v0 + length) if high else (v1 - length, v1)
    parts = [([s, b0, s + width, b1], True)]
    if s - u0 > EPS:
        parts.append(([u0, b0, s, b1], False))
    if u1 - (s + width) > EPS:
        parts.append(([s + width, b0, u1, b1], False))
    if length < depth - EPS:
        parts.append(([u0, b1, u1, v1] if high else [u0, v0, u1, b0], False))
    rooms = [r for r, flag in parts if not flag]
    if len(rooms) - 1 > spare or any(min(r[2] - r[0], r[3] - r[1]) < side - EPS for r in rooms):
        return None
    new = [to_local(r) for r, _ in parts]  # the swap is its own inverse
    flags = [flag for _, flag in parts]
    if pick == 0:
        return new + pieces[1:], flags + [True, False]
    return pieces[:2] + new, [False, True] + flags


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


def _place_doors(rng, labels, shared, level: int, thickness, wall_height, config: ProceduralConfig,
                 corner_clearance: float | None = None) -> list[Doorway] | None:
    """Doorways on a spanning tree of the usable shared walls plus extras; None when the
    usable walls do not connect every room. ``corner_clearance`` defaults to the config's."""
    margin = thickness / 2 + (config.corner_clearance if corner_clearance is None else corner_clearance)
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


def union_outline(cells: np.ndarray) -> np.ndarray | None:
    """Centreline outline (k, 2) of a union of axis-aligned rectangles ``cells`` (c, 4),
    positive signed area in x-z, no collinear vertices; None when the union is not one
    simple polygon (apart, with a hole, or two parts meeting at a single corner)."""
    xs, zs = np.unique(np.round(cells[:, [0, 2]], 9)), np.unique(np.round(cells[:, [1, 3]], 9))
    cx, cz = (xs[:-1] + xs[1:]) / 2, (zs[:-1] + zs[1:]) / 2
    inside = np.zeros((len(cx), len(cz)), bool)
    for x0, z0, x1, z1 in cells:
        inside |= ((cx > x0) & (cx < x1))[:, None] & ((cz > z0) & (cz < z1))[None, :]
    occupied = np.pad(inside, 1)
    # Each boundary edge of an occupied grid square, directed with the inside on its left.
    step: dict[tuple[int, int], tuple[int, int]] = {}
    count = 0
    for i, j in np.argwhere(inside):
        a, b = i + 1, j + 1
        sides = ((occupied[a, b - 1], (i, j), (i + 1, j)), (occupied[a + 1, b], (i + 1, j), (i + 1, j + 1)),
                 (occupied[a, b + 1], (i + 1, j + 1), (i, j + 1)), (occupied[a - 1, b], (i, j + 1), (i, j)))
        for neighbour, start, end in sides:
            if not neighbour:
                if start in step:
                    return None  # two parts meet at this corner
                step[start] = end
                count += 1
    if not step:
        return None
    first = min(step)
    ring = [first]
    while True:
        nxt = step[ring[-1]]
        if nxt == first:
            break
        ring.append(nxt)
    if len(ring) != count:
        return None  # more than one boundary: apart or with a hole
    points = np.array([[xs[i], zs[j]] for i, j in ring], dtype=np.float64)
    before, after = np.roll(points, 1, axis=0), np.roll(points, -1, axis=0)
    turn = (points - before)[:, 0] * (after - points)[:, 1] - (points - before)[:, 1] * (after - points)[:, 0]
    return points[np.abs(turn) > EPS * EPS]


@dataclass(frozen=True)
class _Annex:
    """A room carved out of a corner of room ``parent`` (``layout=real``): ``opens`` are the
    rooms it has a door to (``parent`` first unless it opens elsewhere only); ``beside``:
    the room whose door to ``opens[0]`` stands next to the annex's (-1: none)."""

    index: int
    parent: int
    opens: tuple[int, ...]
    beside: int = -1


def _outer_contacts(rect, room_cells, index: int):
    """Per other room, the longest edge (axis, coord, lo, hi) ``rect`` shares with one of its
    cells; None when ``rect`` touches another cell of room ``index`` itself."""
    contacts: dict[int, tuple] = {}
    for room, cells in enumerate(room_cells):
        for cell in cells:
            edge = _shared_edge(rect, cell)
            if edge is None:
                continue
            if room == index:
                return None
            if room not in contacts or edge[3] - edge[2] > contacts[room][3] - contacts[room][2]:
                contacts[room] = edge
    return contacts


def _carve(rng, room_cells, index: int, size, min_left, config: ProceduralConfig, accept=None, across_short: bool = False):
    """A (depth, width) rectangle carved out of a random corner of one of room ``index``'s
    cells, depth along either axis (or the cell's short one), leaving the cell ``min_left``
    (in front, beside); ``accept(rect, depth_axis, contacts)`` refuses a candidate (None) or
    names what it opens onto. Returns (cell index, rect, accepted value) or None."""
    drawn = [snap(rng.uniform(*r), config.grid) for r in size]
    options = []
    for c, (x0, z0, x1, z1) in enumerate(room_cells[index]):
        for corner_x, corner_z in ((x0, z0), (x1, z0), (x0, z1), (x1, z1)):
            short = 0 if x1 - x0 <= z1 - z0 else 1
            for axis in (short,) if across_short else (0, 1):
                # As drawn, or smaller (down to the size's low end) where the cell is short.
                room = ((x1 - x0, z1 - z0) if axis == 0 else (z1 - z0, x1 - x0))
                depth, width = (snap(min(d, room[k] - min_left[k]) - config.grid / 2, config.grid) if d > room[k] - min_left[k]
                                else d for k, d in enumerate(drawn))
                if depth < size[0][0] - EPS or width < size[1][0] - EPS:
                    continue
                ex, ez = (depth, width) if axis == 0 else (width, depth)
                rx0 = x0 if corner_x == x0 else x1 - ex
                rz0 = z0 if corner_z == z0 else z1 - ez
                rect = np.array([rx0, rz0, rx0 + ex, rz0 + ez])
                contacts = _outer_contacts(rect, room_cells, index)
                if contacts is None:
                    continue
                value = accept(rect, axis, contacts) if accept is not None else index
                if value is not None:
                    options.append((c, rect, value))
    return options[int(rng.integers(len(options)))] if options else None


def _take(room_cells, index: int, c: int, rect: np.ndarray) -> None:
    """In place: room ``index`` loses ``rect`` (a corner of its cell ``c``); the rest of the cell
    is kept as two rectangles, one across the cell's whole width."""
    x0, z0, x1, z1 = room_cells[index][c]
    full = [x0, z0, x1, rect[1]] if abs(rect[3] - z1) < EPS else [x0, rect[3], x1, z1]
    part = [x0, rect[1], rect[0], rect[3]] if abs(rect[2] - x1) < EPS else [rect[2], rect[1], x1, rect[3]]
    kept = [cell for k, cell in enumerate(room_cells[index]) if k != c]
    room_cells[index] = np.array(kept + [full, part], dtype=np.float64)


def _carve_annexes(rng, room_cells: list, labels: list, thickness: float, config: ProceduralConfig) -> list[_Annex]:
    """In place: small rooms carved out of room corners, appended to ``room_cells`` and ``labels``."""
    real = config.real
    n = len(labels)
    annexes: list[_Annex] = []
    door_room = real.door_width[0] + thickness + 2 * real.corner_clearance
    hallways = [i for i in range(n) if labels[i] == "hallway"]

    def add(parent: int, label: str, carved, opens=None, beside: int = -1):
        c, rect, _ = carved
        _take(room_cells, parent, c, rect)
        room_cells.append(np.array([rect], dtype=np.float64))
        labels.append(label)
        annexes.append(_Annex(len(labels) - 1, parent, opens or (parent,), beside))

    if hallways and rng.random() < real.wc_probability:
        hall = hallways[0]
        # The WC's back wall lies on the hallway, whole; its door opens there, beside its room's.
        def on_hallway(rect, axis, contacts):
            edge = contacts.get(hall)
            whole = edge is not None and edge[0] != axis and edge[3] - edge[2] >= (rect[3 - axis] - rect[1 - axis]) - EPS
            return hall if whole else None
        touching = _shared_walls([union_outline(c) for c in room_cells])
        hosts = [i for i in range(n) if labels[i] not in LEAF_ROOMS and i != hall and (min(i, hall), max(i, hall)) in touching]
        for host in rng.permutation(hosts):
            carved = _carve(rng, room_cells, int(host), real.wc_size, real.min_left, config, on_hallway)
            if carved is not None:
                add(int(host), "wc", carved, (hall,), beside=int(host))
                break
    bedrooms = [i for i in range(n) if labels[i] == "bedroom"]
    if bedrooms and rng.random() < real.ensuite_probability:
        def second_room(rect, axis, contacts):
            rooms = [r for r, e in contacts.items() if r < n and labels[r] not in LEAF_ROOMS and e[3] - e[2] >= door_room]
            return rooms[int(rng.integers(len(rooms)))] if rooms else None
        for bedroom in rng.permutation(bedrooms):
            carved = _carve(rng, room_cells, int(bedroom), real.ensuite_size, real.min_left, config, second_room)
            if carved is not None:
                add(int(bedroom), "bathroom", carved, (int(bedroom), carved[2]))
                break
    for bedroom in bedrooms:
        if rng.random() < real.closet_probability:
            size = real.walk_in_size if rng.random() < real.walk_in_probability else real.closet_size
            carved = _carve(rng, room_cells, bedroom, size, real.min_left, config)
            if carved is not None:
                add(bedroom, "closet", carved)
    for kitchen in (i for i in range(n) if labels[i] == "kitchen"):
        if rng.random() < real.pantry_probability:
            carved = _carve(rng, room_cells, kitchen, real.pantry_size, real.min_left, config)
            if carved is not None:
                add(kitchen, "pantry", carved)
    for hall in hallways:
        if rng.random() < real.linen_probability:
            carved = _carve(rng, room_cells, hall, real.linen_size, (real.min_hallway_left, real.min_left[1]), config,
                            across_short=True)
            if carved is not None:
                add(hall, "closet", carved)
    return annexes


def _door_on(rng, segment, width: float, margin: float, end: int | None = None):
    """(along, width) of a door on a shared wall ``segment``, ``margin`` clear of its ends, at a
    random place or pushed to one ``end`` (0: low, 1: high); None when no door fits."""
    _, _, lo, hi = segment
    fit = hi - lo - 2 * margin
    if fit < width - EPS:
        return None
    if end is None:
        end = int(rng.integers(2)) if rng.random() < 0.6 else -1
    if end == 0:
        return lo + margin + width / 2, width
    if end == 1:
        return hi - margin - width / 2, width
    return lo + margin + width / 2 + rng.random() * (fit - width), width


def _annex_doors(rng, annexes: list[_Annex], doors: list[Doorway], shared, level: int, thickness: float,
                 config: ProceduralConfig) -> list[Doorway] | None:
    """Doors of the carved rooms (doors of the others as ``doors``, a door next to a WC's moved
    beside it); None when a carved room cannot get its first door."""
    real = config.real
    margin = thickness / 2 + real.corner_clearance
    doors = list(doors)
    for annex in annexes:
        for k, other in enumerate(annex.opens):
            key = (min(annex.index, other), max(annex.index, other))
            width = snap(rng.uniform(*real.door_width), config.grid)
            height = float(rng.uniform(*config.door_height))
            segment = shared.get(key)
            placed = _door_on(rng, segment, width, margin) if segment is not None else None
            if annex.beside >= 0 and k == 0 and segment is not None:
                key_beside = (min(annex.beside, other), max(annex.beside, other))
                widths = (width, snap(rng.uniform(*config.door_width), config.grid))
                pair = _side_by_side(rng, segment, shared.get(key_beside), widths, margin, thickness, real.side_gap)
                if pair is not None:
                    placed = pair[0]
                    doors = [d for d in doors if d.region_ids != key_beside]
                    doors.append(Doorway(segment[0], segment[1], float(pair[1][0]), float(pair[1][1]), height, key_beside, level))
            if placed is None:
                if k == 0:
                    return None
                continue
            doors.append(Doorway(segment[0], segment[1], float(placed[0]), float(placed[1]), height, key, level))
    return sorted(doors, key=lambda d: d.region_ids)


def _side_by_side(rng, segment, neighbour, widths: tuple[float, float], margin: float, thickness: float, gaps):
    """Doors side by side on two collinear walls meeting end to end, ``segment`` and
    ``neighbour``, each ``gap`` (drawn from ``gaps``) off the face of the wall between them:
    ((along, width), (along, width)), or None where the walls do not meet so or the doors do not fit."""
    if neighbour is None or neighbour[0] != segment[0] or abs(neighbour[1] - segment[1]) > EPS:
        return None
    gap = thickness / 2 + float(rng.uniform(*gaps))
    first, second = widths
    if abs(segment[3] - neighbour[2]) < EPS:
        c, sign = segment[3], 1.0
    elif abs(segment[2] - neighbour[3]) < EPS:
        c, sign = segment[2], -1.0
    else:
        return None
    along_first = c - sign * (gap + first / 2)
    along_second = c + sign * (gap + second / 2)
    if not (segment[2] + margin + first / 2 - EPS <= along_first <= segment[3] - margin - first / 2 + EPS):
        return None
    if not (neighbour[2] + margin + second / 2 - EPS <= along_second <= neighbour[3] - margin - second / 2 + EPS):
        return None
    return (along_first, first), (along_second, second)


def _real_plan(rng, room_cells: list, hallway: list[bool], level: int, thickness, wall_height, config: ProceduralConfig):
    """Rooms and doorways of a ``layout=real`` storey from its rooms' cells, or None."""
    polygons = [union_outline(c) for c in room_cells]
    if any(p is None for p in polygons):
        return None
    labels = _assign_labels(polygons, hallway, level, config)
    n = len(labels)
    annexes = _carve_annexes(rng, room_cells, labels, thickness, config)
    polygons = [union_outline(c) for c in room_cells]
    if any(p is None for p in polygons):
        return None
    shared = _shared_walls(polygons)
    doors = _place_doors(rng, labels[:n], {k: v for k, v in shared.items() if k[1] < n}, level, thickness, wall_height,
                         config, config.real.corner_clearance)
    if doors is None:
        return None
    doors = _annex_doors(rng, annexes, doors, shared, level, thickness, config)
    if doors is None:
        return None
    return [Room(i, level, labels[i], room_cells[i], polygons[i]) for i in range(len(labels))], doors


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
        if config.layout == "real":  # a hallway and its branch are one room
            halls = [i for i in range(len(cells)) if hallway[i]]
            for i in halls[1:]:
                groups[halls[0]], groups[i] = groups[halls[0]] + groups[i], []
        groups = [g for g in groups if g]
        if len(groups) != n_rooms:
            continue
        room_cells = [cells[g] for g in groups]
        if config.layout == "real":
            plan = _real_plan(rng, room_cells, [any(hallway[k] for k in g) for g in groups], level, thickness,
                              wall_height, config)
            if plan is not None:
                return plan
            continue
        polygons = [_room_polygon(c) for c in room_cells]
        labels = _assign_labels(polygons, [any(hallway[k] for k in g) for g in groups], level, config)
        doors = _place_doors(rng, labels, _shared_walls(polygons), level, thickness, wall_height, config)
        if doors is not None:
            rooms = [Room(i, level, labels[i], room_cells[i], polygons[i]) for i in range(len(groups))]
            return rooms, doors
    raise SceneError(f"procedural house: no valid layout for {n_rooms} rooms on storey {level} after {config.layout_attempts} attempts")
