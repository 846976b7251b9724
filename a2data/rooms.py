"""Rooms from geometry, for scenes without room labels.

Each level's navigable map is split into rooms at its doorways, in three steps:

1. **Door headers (mesh).** A door frame is wall above a gap, lower than the ceiling
   around it. An upward ray from every navigable cell gives the overhead height;
   cells whose overhead is at least ``header_drop`` below the highest overhead within
   ``ceiling_window`` (a miss counts as infinitely high, so houses without ceilings
   work too) lie under a header. Removing them cuts the map at every framed doorway.
2. **Narrow passages (clearance).** Within each piece, a watershed of the clearance
   field (distance to the nearest non-navigable cell) floods from its maxima.
   Adjacent basins are merged in decreasing order of their saddle clearance unless
   the passage between them looks like a doorway: its saddle is at most
   ``saddle_ratio`` times the smaller basin's peak clearance, it is at most
   ``max_door_width`` wide, and both of its ends touch full-height structure (a
   cross-section of the mesh at ``jamb_height``), which tells door jambs from
   furniture that narrows a room.
3. **Clean-up.** Rooms below ``min_room_area`` and the header cells are handed to
   the neighbouring room they touch (a breadth-first growth on the navigable map);
   each room's floor polygon is its cells grown into walls and furniture up to the
   middle of the walls, simplified.

:func:`label_rooms_clip` names inferred rooms by zero-shot CLIP classification of a
few rendered views against a room vocabulary (ZSON's use of CLIP).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from .agent import AgentConfig
from .errors import InputError
from .navmap import NavMap, NavMapConfig, build_navmaps, keep_navmaps, rasterise_sections, scene_navmaps
from .raycast import RayCaster
from .scenes.model import Region, Scene
from .scenes.uri import REGION_MODES

INFERRED_LABEL = "room"
"""Label of an inferred room before (or without) classification."""
_CROSS_KERNEL = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


@dataclass(frozen=True)
class RoomConfig:
    """How rooms are inferred from a navigable map and the mesh."""

    header_drop: float = 0.15
    """A cell lies under a door header when its overhead is at least this much (m)
    below the highest overhead nearby."""
    ceiling_window: float = 1.0
    """Side (m) of the square window the nearby highest overhead is taken over."""
    saddle_ratio: float = 0.7
    """A passage can be a doorway when its clearance is at most this fraction of the
    peak clearance of the smaller room it joins."""
    max_door_width: float = 1.3
    """Widest navigable passage (m) taken for a doorway without a header."""
    jamb_height: float = 1.8
    """Height (m) above the floor of the cross-section that shows full-height structure
    (walls, jambs) and not furniture."""
    jamb_distance: float = 0.22
    """Both ends of a doorway without a header must lie within this distance (m) of
    full-height structure: the agent radius and obstacle margin (0.14 m) plus a little,
    so the end touches the jamb itself, not furniture standing in front of a wall."""
    level_step: float = 0.05
    """Clearance step (m) of the watershed's immersion."""
    min_room_area: float = 1.0
    """Rooms of less navigable area (m²) are merged into their neighbour unless a door
    closes them off (closets, pantries, WCs): see ``min_closed_area``."""
    min_closed_area: float = 0.1
    """Least navigable area (m²) of a small room closed off by door headers or narrow
    jamb pairs (every way out is under a header or through a passage no wider than
    ``max_closed_width``); smaller pieces are slivers beside a door frame."""
    max_closed_width: float = 0.6
    """Widest passage (m of navigable width) between full-height jambs that closes off a
    small room: a door's clear width less the agent's margins on both sides; the opening
    of a nook beside a closet is wider."""
    use_headers: bool = True
    """Cut at door headers (step 1); off, only the clearance field splits rooms."""
    use_passages: bool = True
    """Split at narrow passages without a header (step 2)."""
    wall_reach: float = 0.25
    """How far (m) beyond its navigable cells a room's polygon may reach into walls
    when the level shows no wall between two rooms to measure it from."""
    max_wall_reach: float = 0.5
    """Upper bound (m) of the measured reach into walls."""
    furniture_reach: float = 2.5
    """How far (m) a room's polygon may grow from its navigable cells over floor under
    furniture (anything not crossing the ``jamb_height`` cross-section)."""
    fill_radius: float = 0.3
    """Concavities of a room's outline narrower than twice this (m), e.g. furniture
    against a wall, are filled (where no other room is)."""
    polygon_tolerance: float = 0.05
    """Largest distance (m) between a room's simplified polygon and its cells' outline."""
    default_height: float = 2.5
    """Room box height (m) where no ceiling is seen above the room."""

    def __post_init__(self) -> None:
        positive = ("ceiling_window", "max_door_width", "max_closed_width", "level_step", "polygon_tolerance", "default_height")
        bad = [name for name in positive if getattr(self, name) <= 0]
        if bad:
            raise InputError(f"RoomConfig: {', '.join(bad)} must be > 0")
        if not 0 < self.saddle_ratio <= 1:
            raise InputError(f"RoomConfig.saddle_ratio must be in (0, 1], got {self.saddle_ratio}")


# --------------------------------------------------------------------------------------
# Mesh cues
# --------------------------------------------------------------------------------------


def overhead_heights(navmap: NavMap, caster) -> np.ndarray:
    """(H, W) float32: height (m) of the first surface straight above each navigable
    cell's walking surface (inf where a ray meets nothing or the cell is not navigable)."""
    cells = np.argwhere(navmap.navigable)
    result = np.full(navmap.shape, np.inf, dtype=np.float32)
    if len(cells) == 0:
        return result
    xz = navmap.cells_to_xz(cells)
    y = navmap.height_at(xz) + 0.02
    origins = np.stack([xz[:, 0], y, xz[:, 1]], axis=1)
    distance, _ = caster.cast(origins, np.array([[0.0, 1.0, 0.0]]))
    result[cells[:, 0], cells[:, 1]] = distance + 0.02
    return result


def header_cells(navmap: NavMap, overhead: np.ndarray, config: RoomConfig) -> np.ndarray:
    """(H, W) bool: navigable cells under a header (overhead well below the ceiling nearby)."""
    big = np.float32(1e6)
    finite = np.where(np.isfinite(overhead), overhead, big)
    size = max(3, int(round(config.ceiling_window / navmap.resolution)) | 1)
    ceiling = ndimage.maximum_filter(np.where(navmap.navigable, finite, 0), size=size, mode="constant")
    return navmap.navigable & np.isfinite(overhead) & (overhead <= ceiling - config.header_drop)


def full_height_cells(navmap: NavMap, mesh, config: RoomConfig) -> np.ndarray:
    """(H, W) bool: cells crossed by the mesh's cross-section ``jamb_height`` above the floor."""
    return rasterise_sections(mesh, [navmap.floor_y + config.jamb_height], navmap.shape, navmap.x0, navmap.z0, navmap.resolution)


# --------------------------------------------------------------------------------------
# Segmentation of one level
# --------------------------------------------------------------------------------------


def _spread(shifted: np.ndarray, todo: np.ndarray, steps: int) -> None:
    """In place: labels + 1 (uint16, 0 = unlabelled) spread by 4-neighbour steps over the
    ``todo`` cells (also updated in place); the larger label wins a tie."""
    spread = np.empty_like(shifted)
    grow = np.empty_like(todo)
    for _ in range(steps):
        cv2.dilate(shifted, _CROSS_KERNEL, dst=spread)
        np.greater(spread, 0, out=grow)
        grow &= todo
        if not grow.any():
            break
        np.copyto(shifted, spread, where=grow)
        todo ^= grow


def _grow_labels(labels: np.ndarray, allowed: np.ndarray, steps: int) -> np.ndarray:
    """Labels (>= 0) spread by 4-neighbour steps into unlabelled ``allowed`` cells, at
    most ``steps`` steps; the larger label wins a tie, so the result does not depend on
    the order of rooms."""
    assert labels.max(initial=-1) < np.iinfo(np.uint16).max - 1
    shifted = (labels + 1).astype(np.uint16)
    _spread(shifted, allowed & (shifted == 0), steps)
    return shifted.astype(np.int32) - 1


def _watershed_basins(pieces: np.ndarray, clearance: np.ndarray, config: RoomConfig) -> np.ndarray:
    """(H, W) int32 basin label (0, 1, ...) per cell of ``pieces``, -1 elsewhere.

    Watershed by immersion of the clearance field, from its maxima down in steps of
    ``level_step``: at each level the basins grow (breadth first) over the cells that
    came above water, and what they cannot reach starts new basins (new maxima).
    """
    shifted = np.zeros(pieces.shape, np.uint16)  # basin + 1, 0: none yet
    count = 0
    top = float(clearance[pieces].max()) if pieces.any() else 0.0
    for level in np.arange(top, 0.0, -config.level_step):
        band = pieces & (clearance >= level)
        todo = band & (shifted == 0)
        _spread(shifted, todo, shifted.size)
        if todo.any():
            n, components = cv2.connectedComponents(todo.astype(np.uint8), connectivity=4)
            shifted[todo] = (components[todo] + count).astype(np.uint16)
            count += n - 1
    _spread(shifted, pieces & (shifted == 0), shifted.size)
    return shifted.astype(np.int32) - 1


def _basin_pairs(basins: np.ndarray, clearance: np.ndarray):
    """Adjacent basin pairs (k, 2), their saddle clearance (k,) and, per pair, the
    boundary cells (row, col) of both sides."""
    pairs, saddles, cells = [], [], []
    h, w = basins.shape
    for da, db in ((0, 1), (1, 0)):
        a = basins[: h - db, : w - da]
        b = basins[db:, da:]
        edge = (a >= 0) & (b >= 0) & (a != b)
        if not edge.any():
            continue
        rows, cols = np.nonzero(edge)
        la, lb = a[rows, cols], b[rows, cols]
        lo, hi = np.minimum(la, lb), np.maximum(la, lb)
        c = np.minimum(clearance[rows, cols], clearance[rows + db, cols + da])
        pairs.append(np.stack([lo, hi], axis=1))
        saddles.append(c)
        cells.append(np.stack([rows, cols, rows + db, cols + da], axis=1))
    if not pairs:
        return np.zeros((0, 2), np.int64), np.zeros(0), []
    pairs_all, saddle_all, cells_all = np.concatenate(pairs), np.concatenate(saddles), np.concatenate(cells)
    width = int(pairs_all.max()) + 1
    codes, inverse = np.unique(pairs_all[:, 0].astype(np.int64) * width + pairs_all[:, 1], return_inverse=True)
    keys = np.stack([codes // width, codes % width], axis=1)
    inverse = inverse.reshape(-1)
    saddle = np.full(len(keys), -np.inf)
    np.maximum.at(saddle, inverse, saddle_all)
    order = np.argsort(inverse, kind="stable")
    splits = np.searchsorted(inverse[order], np.arange(1, len(keys)))
    groups = np.split(cells_all[order], splits)
    boundary = []
    for g in groups:
        both = np.concatenate([g[:, :2], g[:, 2:]])
        code = np.unique(both[:, 0].astype(np.int64) * basins.shape[1] + both[:, 1])
        boundary.append(np.stack([code // basins.shape[1], code % basins.shape[1]], axis=1))
    return keys, saddle, boundary


def _passage_doorway_width(boundary: np.ndarray, jamb_distance_cells: np.ndarray, resolution: float,
                           config: RoomConfig) -> float | None:
    """Width (m) of a narrow passage between two basins when it counts as a doorway (not
    wider than a door, full-height structure at both ends), else None."""
    xz = boundary.astype(np.float64) * resolution
    centred = xz - xz.mean(axis=0)
    if len(xz) > 1:
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        along = centred @ vt[0]
    else:
        along = np.zeros(1)
    width = float(along.max() - along.min()) + resolution
    if width > config.max_door_width:
        return None
    ends = boundary[[int(np.argmin(along)), int(np.argmax(along))]]
    reach = jamb_distance_cells[ends[:, 0], ends[:, 1]] * resolution
    return width if bool(np.all(reach <= config.jamb_distance)) else None


def segment_level(navmap: NavMap, overhead: np.ndarray | None, full_height: np.ndarray | None,
                  config: RoomConfig = RoomConfig()) -> np.ndarray:
    """(H, W) int32 room label per navigable cell (0, 1, ... by first cell in row-major
    order), -1 for cells in no room (islands too small to be one).

    overhead : (H, W) from :func:`overhead_heights` (None: no header cue).
    full_height : (H, W) from :func:`full_height_cells` (None: every passage end counts
    as touching structure).
    """
    nav = navmap.navigable
    res = navmap.resolution
    headers = header_cells(navmap, overhead, config) if (config.use_headers and overhead is not None) else np.zeros_like(nav)
    pieces = nav & ~headers
    # Clearance within the pieces: a header is a room's edge, so a doorway does not
    # widen the room it opens from (a hallway with doors is one wide basin, not many).
    clearance = cv2.distanceTransform(pieces.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * res
    if config.use_passages:
        basins = _watershed_basins(pieces, clearance, config)
    else:
        basins, _ = ndimage.label(pieces, structure=np.ones((3, 3), bool))
        basins = (basins - 1).astype(np.int32)
    count = int(basins.max()) + 1
    if count <= 0:
        return np.full(nav.shape, -1, np.int32)
    # Union-find over basins; pairs in decreasing saddle order (a persistence merge).
    parent = np.arange(count)
    peak = ndimage.maximum(clearance, basins + 1, index=np.arange(1, count + 1))
    peak = np.asarray(peak, dtype=np.float64)

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    doorways = []  # (basin, basin, width) of the passages kept as doorways
    if config.use_passages and count > 1:
        keys, saddle, boundary = _basin_pairs(basins, clearance)
        if full_height is not None and full_height.any():
            jamb = cv2.distanceTransform((~full_height).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        else:
            jamb = np.zeros(nav.shape, np.float32)
        for index in np.argsort(-saddle, kind="stable"):
            ra, rb = root(int(keys[index, 0])), root(int(keys[index, 1]))
            if ra == rb:
                continue
            narrow = saddle[index] <= config.saddle_ratio * min(peak[ra], peak[rb])
            width = _passage_doorway_width(boundary[index], jamb, res, config) if narrow else None
            if width is not None:
                doorways.append((int(keys[index, 0]), int(keys[index, 1]), width))
                continue
            keep, drop = (ra, rb) if ra < rb else (rb, ra)
            parent[drop] = keep
            peak[keep] = max(peak[keep], peak[drop])
    roots = np.array([root(a) for a in range(count)])
    labels = np.where(basins >= 0, roots[np.maximum(basins, 0)], -1).astype(np.int32)
    # Rooms too small to be one are dissolved and, with the header cells, handed to
    # the room they touch, unless a door closes them off: every way out of them is
    # under a header or through a jamb pair no wider than a door (a closet, a WC).
    area = np.bincount(labels[labels >= 0], minlength=count) * res**2
    small = area < config.min_room_area
    exits = np.zeros(count, bool)
    wide = np.zeros(count, bool)
    for a, b, width in doorways:
        for room in (roots[a], roots[b]):
            exits[room] = True
            wide[room] |= width > config.max_closed_width
    near_header = cv2.dilate(headers.astype(np.uint8), _CROSS_KERNEL).astype(bool) & (labels >= 0)
    exits[np.unique(labels[near_header])] = True
    closed = exits & ~wide & (area >= config.min_closed_area)
    labels[(labels >= 0) & (small & ~closed)[np.maximum(labels, 0)]] = -1
    labels = _grow_labels(labels, nav, steps=int(np.ceil(2 * max(config.max_door_width, 1.0) / res)) * 4)
    # Renumber by first cell in row-major order (deterministic and compact).
    flat = labels.ravel()
    present, first = np.unique(flat[flat >= 0], return_index=True)
    order = present[np.argsort(np.flatnonzero(flat >= 0)[first])]
    remap = np.full(count, -1, np.int32)
    remap[order] = np.arange(len(order), dtype=np.int32)
    return np.where(labels >= 0, remap[np.maximum(labels, 0)], -1).astype(np.int32)


# --------------------------------------------------------------------------------------
# Polygons and regions
# --------------------------------------------------------------------------------------


def _wall_reach(labels: np.ndarray, distance: np.ndarray, nearest: np.ndarray, config: RoomConfig, res: float) -> float:
    """Distance (m) from rooms to the middle of the walls between them: the median
    distance along the lines where the nearest room changes, off the navigable map."""
    h, w = labels.shape
    samples = []
    for da, db in ((0, 1), (1, 0)):
        a, b = nearest[: h - db, : w - da], nearest[db:, da:]
        da_ = distance[: h - db, : w - da]
        change = (a != b) & (labels[: h - db, : w - da] < 0) & (da_ * res <= config.max_wall_reach)
        samples.append(da_[change])
    values = np.concatenate(samples) * res
    return float(np.median(values)) if len(values) >= 10 else config.wall_reach


def room_outlines(labels: np.ndarray, navmap: NavMap, full_height: np.ndarray | None = None,
                  config: RoomConfig = RoomConfig()) -> np.ndarray:
    """(H, W) int32: each room's cells grown over the floor its furniture stands on (up to
    full-height structure, ``full_height``), then into the walls up to their middle
    between rooms and as far beyond the outer walls; -1 outside every room."""
    res = navmap.resolution
    if not (labels >= 0).any():
        return labels.copy()
    if full_height is not None:
        labels = _grow_labels(labels, ~full_height, steps=int(np.ceil(config.furniture_reach / res)))
    distance, (rows, cols) = ndimage.distance_transform_edt(labels < 0, return_indices=True)
    nearest = labels[rows, cols]
    reach = _wall_reach(labels, distance, nearest, config, res)
    grown = np.where(distance * res <= reach + 1e-9, nearest, -1).astype(np.int32)
    # Fill notches (furniture against a wall) where no other room is.
    radius = max(1, int(round(config.fill_radius / res)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    filled = grown.copy()
    for room in range(int(labels.max()) + 1):
        mask = (grown == room).astype(np.uint8)
        closed = cv2.morphologyEx(cv2.copyMakeBorder(mask, radius, radius, radius, radius, cv2.BORDER_CONSTANT, 0),
                                  cv2.MORPH_CLOSE, kernel)[radius:-radius, radius:-radius].astype(bool)
        filled[closed & (filled < 0)] = room
    return filled


def _polygon_of(mask: np.ndarray, navmap: NavMap, tolerance: float) -> np.ndarray | None:
    """(k, 2) x-z outline of the largest connected part of ``mask`` (cell edges, simplified)."""
    # Contours on a 2× upsampled mask run along cell edges, not through cell centres.
    big = cv2.resize(mask.astype(np.uint8), None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    contours, _ = cv2.findContours(big, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    contour = max(contours, key=cv2.contourArea)
    simple = cv2.approxPolyDP(contour, tolerance / navmap.resolution * 2, True).reshape(-1, 2).astype(np.float64)
    if len(simple) < 3:
        return None
    # Upsampled pixel p covers cell p/2; its edge-side corner sits at (p + 0.5)/2 cells
    # from the grid origin, so outline vertices land on cell edges.
    x = navmap.x0 + (simple[:, 0] + 0.5) / 2 * navmap.resolution
    z = navmap.z0 + (simple[:, 1] + 0.5) / 2 * navmap.resolution
    return np.stack([x, z], axis=1)


def regions_from_labels(labels: np.ndarray, navmap: NavMap, overhead: np.ndarray | None,
                        full_height: np.ndarray | None, first_id: int, config: RoomConfig = RoomConfig()) -> list[Region]:
    """One inferred :class:`Region` per room label of a level, ids from ``first_id``."""
    outlines = room_outlines(labels, navmap, full_height, config)
    regions = []
    for room in range(int(labels.max()) + 1 if (labels >= 0).any() else 0):
        polygon = _polygon_of(outlines == room, navmap, config.polygon_tolerance)
        if polygon is None:
            continue
        height = config.default_height
        if overhead is not None:
            above = overhead[labels == room]
            above = above[np.isfinite(above)]
            if len(above):
                height = float(np.median(above))
        lo = np.array([polygon[:, 0].min(), navmap.floor_y, polygon[:, 1].min()])
        hi = np.array([polygon[:, 0].max(), navmap.floor_y + height, polygon[:, 1].max()])
        regions.append(Region(first_id + len(regions), INFERRED_LABEL, navmap.level, lo, hi, polygon, inferred=True))
    return regions


def infer_rooms(scene: Scene, navmaps: tuple[NavMap, ...] | None = None, config: RoomConfig = RoomConfig(),
                raycaster=None) -> tuple[Region, ...]:
    """Rooms of every level of a scene, inferred from its navigable maps and mesh.

    ``navmaps`` default to :func:`~a2data.navmap.build_navmaps` of the scene;
    ``raycaster``: a :class:`~a2data.raycast.RayCaster` of the scene's mesh to reuse.
    """
    navmaps = build_navmaps(scene) if navmaps is None else navmaps
    caster = raycaster if raycaster is not None else RayCaster(scene.vertices, scene.faces)
    mesh = scene  # cross-sections of its vertices and faces
    regions: list[Region] = []
    for navmap in sorted(navmaps, key=lambda m: m.level):
        overhead = overhead_heights(navmap, caster) if config.use_headers else None
        full_height = full_height_cells(navmap, mesh, config)
        labels = segment_level(navmap, overhead, full_height, config)
        regions += regions_from_labels(labels, navmap, overhead, full_height, len(regions), config)
    return tuple(regions)


def with_inferred_rooms(scene: Scene, mode: str, agent: AgentConfig = AgentConfig(),
                        navmap_config: NavMapConfig = NavMapConfig(), config: RoomConfig = RoomConfig()) -> Scene:
    """The scene with inferred rooms as its regions (``mode="infer"``), or only when it
    has none (``"auto"``). References to the regions it replaces (doors, objects'
    ``region_id``) are cleared; ``metadata["regions_inferred"]`` says what was done.

    Rooms are inferred on maps of ``navmap_config`` (the defaults when a URI asks): their
    polygons are in metres, so maps of another resolution use them as well. The maps are
    kept with the returned scene: :func:`~a2data.navmap.scene_navmaps` (a build's
    :func:`~a2data.sampling.prepare_scene`) hands them back for the same settings."""
    if mode not in REGION_MODES:
        raise InputError(f"scene {scene.uri or scene.scene_id}: regions={mode!r}, expected one of {', '.join(REGION_MODES)}")
    if mode == "auto" and scene.regions:
        return replace(scene, metadata={**scene.metadata, "regions_inferred": False})
    caster = RayCaster(scene.vertices, scene.faces)  # one Embree scene for the maps and the headers
    navmaps = build_navmaps(scene, agent, navmap_config, raycaster=caster)
    regions = infer_rooms(scene, navmaps, config, raycaster=caster)
    objects = tuple(replace(o, region_id=-1) for o in scene.objects)
    inferred = replace(scene, regions=regions, doors=(), objects=objects, metadata={**scene.metadata, "regions_inferred": True})
    keep_navmaps(inferred, agent, navmap_config, navmaps)  # regions do not change the maps
    return inferred


# --------------------------------------------------------------------------------------
# Zero-shot room labels (CLIP)
# --------------------------------------------------------------------------------------

ROOM_VOCABULARY = (
    "bedroom", "bathroom", "kitchen", "living room", "dining room", "office", "hallway",
    "closet", "laundry room", "garage", "staircase", "balcony",
)  # fmt: skip


@dataclass(frozen=True)
class RoomLabelConfig:
    """How ``--room-labels clip`` names inferred rooms."""

    clip_model: str = "RN50"
    """open_clip model name (ZSON uses RN50)."""
    weights: Path | None = None
    """Local weights file (nothing is downloaded)."""
    pretrained: str | None = None
    """open_clip pretrained tag already in its cache, or ``none`` for random weights (tests)."""
    vocabulary: tuple[str, ...] = ROOM_VOCABULARY
    """Room types to choose from."""
    prompt: str = "a photo of a {}."
    """Text prompt per room type."""
    views: int = 4
    """Rendered views per room, at evenly spaced headings from its most open cell."""
    temperature: float = 100.0
    """CLIP's logit scale used for the softmax score."""
    agent: AgentConfig = field(default_factory=AgentConfig)
    """Camera the views are rendered with."""

    def __post_init__(self) -> None:
        if self.views < 1:
            raise InputError(f"room labels: views must be >= 1, got {self.views}")
        if not self.vocabulary:
            raise InputError("room labels: the vocabulary is empty")


def room_viewpoints(scene: Scene, navmaps: tuple[NavMap, ...]) -> dict[int, np.ndarray]:
    """Per inferred region, the (3,) world point of its navigable cell farthest from obstacles."""
    from .entrances import region_mask

    by_level = {m.level: m for m in navmaps}
    points = {}
    for region in scene.regions:
        navmap = by_level.get(region.level)
        if navmap is None:
            continue
        mask = region_mask(region, navmap, True) & navmap.navigable
        if not mask.any():
            continue
        clearance = navmap.clearance
        cell = np.unravel_index(int(np.argmax(np.where(mask, clearance, -1))), mask.shape)
        xz = navmap.cells_to_xz(np.array([cell]))
        points[region.id] = np.array([xz[0, 0], navmap.height_at(xz)[0], xz[0, 1]])
    return points


def label_rooms_clip(scene: Scene, config: RoomLabelConfig, navmaps: tuple[NavMap, ...] | None = None) -> Scene:
    """The scene with each inferred region labelled by CLIP zero-shot classification of
    ``views`` rendered views against ``vocabulary``; ``Region.score`` keeps the softmax
    probability of the chosen label. Regions not inferred are kept as they are."""
    import open_clip
    import torch
    from PIL import Image

    from .embed import load_clip
    from .render import RenderConfig, Renderer

    model, preprocess, _ = load_clip(config.clip_model, config.weights, config.pretrained)
    tokenizer = open_clip.get_tokenizer(config.clip_model)
    navmaps = scene_navmaps(scene, config.agent) if navmaps is None else navmaps
    points = room_viewpoints(scene, navmaps)
    renderer = Renderer(scene, config.agent, RenderConfig())
    yaws = np.arange(config.views) * (2 * np.pi / config.views)
    with torch.no_grad():
        text = model.encode_text(tokenizer([config.prompt.format(v) for v in config.vocabulary]))
        text = text / text.norm(dim=-1, keepdim=True)
        regions = []
        for region in scene.regions:
            if not region.inferred or region.id not in points:
                regions.append(region)
                continue
            rgb = renderer.render_agent(np.repeat(points[region.id][None], config.views, axis=0), yaws).rgb
            batch = torch.stack([preprocess(Image.fromarray(image)) for image in rgb])
            image = model.encode_image(batch)
            image = image / image.norm(dim=-1, keepdim=True)
            mean = image.mean(dim=0)
            mean = mean / mean.norm()
            probabilities = torch.softmax(config.temperature * (text @ mean), dim=0).numpy()
            best = int(np.argmax(probabilities))
            regions.append(replace(region, label=config.vocabulary[best], score=float(probabilities[best])))
    return replace(scene, regions=tuple(regions))
