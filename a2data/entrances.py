"""Region entrances (A²Nav appendix, fig. 7).

The entrance of a region is where the region's boundary meets the navigable map:
navigable cells inside the region that touch navigable cells outside it, grouped
into connected segments. The paper uses the region's bounding box; a room's box
reaches into its neighbours when the room is not a rectangle (an L-shaped room),
and invents entrances there, so by default the floor polygon is used when the
region has one.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import InputError
from .navmap import NavMap
from .scenes.model import Region, Scene

MODES = ("auto", "polygon", "box")


@dataclass(frozen=True)
class EntranceConfig:
    """How entrances are found."""

    mode: str = "auto"
    """``polygon`` (floor polygon), ``box`` (bounding box, the paper's rule) or ``auto``
    (polygon where the region has one, box otherwise)."""
    min_width: float = 0.25
    """Segments narrower than this (m of navigable width) are dropped as artefacts."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise InputError(f"EntranceConfig.mode must be one of {MODES}, got {self.mode!r}")


@dataclass(frozen=True)
class Entrance:
    """One entrance segment of a region.

    center : (3,) float, world frame, on the walking surface.
    width : navigable width (m) of the segment.
    normal_xz : (2,) unit x-z vector pointing into the region.
    cells : (k, 2) int (row, col) of the segment's inside cells.
    """

    id: int
    region_id: int
    level: int
    center: np.ndarray
    width: float
    normal_xz: np.ndarray
    other_region_id: int
    cells: np.ndarray

    def to_json(self) -> dict:
        return {
            "id": self.id,
            "region_id": self.region_id,
            "center": [round(float(v), 4) for v in self.center],
            "width": round(self.width, 4),
            "normal_xz": [round(float(v), 4) for v in self.normal_xz],
            "other_region_id": self.other_region_id,
        }


def region_mask(region: Region, navmap: NavMap, use_polygon: bool) -> np.ndarray:
    """(H, W) bool: cells whose centre lies in the region's floor polygon or box."""
    h, w = navmap.shape
    if use_polygon and region.floor_polygon is not None:
        shift = 8
        pixel = (region.floor_polygon - [navmap.x0, navmap.z0]) / navmap.resolution - 0.5
        points = np.round(pixel * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
        mask = np.zeros((h, w), dtype=np.uint8)
        cv2.fillPoly(mask, [points], 1, lineType=cv2.LINE_8, shift=shift)
        return mask.astype(bool)
    xs = navmap.x0 + (np.arange(w) + 0.5) * navmap.resolution
    zs = navmap.z0 + (np.arange(h) + 0.5) * navmap.resolution
    in_x = (xs >= region.aabb_min[0]) & (xs <= region.aabb_max[0])
    in_z = (zs >= region.aabb_min[2]) & (zs <= region.aabb_max[2])
    return in_z[:, None] & in_x[None, :]


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def _segment_entrances(
    region: Region,
    navmap: NavMap,
    mask: np.ndarray,
    other_masks: list[tuple[int, np.ndarray]],
    config: EntranceConfig,
) -> list[dict]:
    nav = navmap.navigable
    inside = nav & mask
    outside = nav & ~mask
    touching = cv2.dilate(outside.astype(np.uint8), _CROSS).astype(bool)
    boundary = inside & touching
    count, labels = cv2.connectedComponents(boundary.astype(np.uint8), connectivity=8)
    found = []
    for label in range(1, count):
        segment = labels == label
        cells = np.argwhere(segment)
        xz = navmap.cells_to_xz(cells)
        # Width: extent along the segment's principal direction, plus one cell.
        centred = xz - xz.mean(axis=0)
        if len(cells) > 1:
            _, _, vt = np.linalg.svd(centred, full_matrices=False)
            extent = centred @ vt[0]
            width = float(extent.max() - extent.min()) + navmap.resolution
        else:
            width = navmap.resolution
        if width < config.min_width:
            continue
        beyond = cv2.dilate(segment.astype(np.uint8), _CROSS).astype(bool) & outside
        beyond_xz = navmap.cells_to_xz(np.argwhere(beyond))
        normal = xz.mean(axis=0) - beyond_xz.mean(axis=0)
        normal = normal / max(np.linalg.norm(normal), 1e-9)
        votes = [(int(m[beyond].sum()), rid) for rid, m in other_masks]
        best = max(votes, default=(0, -1))
        other = best[1] if best[0] > 0 else -1
        # The centre is the segment cell nearest the mean, so it lies on the map.
        center_xz = xz[np.argmin(np.linalg.norm(centred, axis=1))]
        y = float(navmap.height_at(center_xz[None])[0])
        found.append(
            dict(
                region_id=region.id,
                level=navmap.level,
                center=np.array([center_xz[0], y, center_xz[1]]),
                width=width,
                normal_xz=normal,
                other_region_id=other,
                cells=cells,
            )
        )
    return found


def find_entrances(
    scene: Scene, navmaps: tuple[NavMap, ...], config: EntranceConfig = EntranceConfig(), regions=None
) -> tuple[Entrance, ...]:
    """All entrances of the scene's regions (or of ``regions`` when given), ids in region order.

    Regions on a level without a navigable map have none.
    """
    regions = scene.regions if regions is None else tuple(regions)
    by_level = {navmap.level: navmap for navmap in navmaps}
    entrances: list[Entrance] = []
    for level, navmap in sorted(by_level.items()):
        on_level = [r for r in regions if r.level == level]
        use_polygon = {r.id: config.mode in ("auto", "polygon") and r.floor_polygon is not None for r in on_level}
        masks = {r.id: region_mask(r, navmap, use_polygon[r.id]) for r in on_level}
        for region in sorted(on_level, key=lambda r: r.id):
            others = [(rid, m) for rid, m in masks.items() if rid != region.id]
            for item in _segment_entrances(region, navmap, masks[region.id], others, config):
                entrances.append(Entrance(id=len(entrances), **item))
    return tuple(entrances)


def match_doors(entrances, doors, max_distance: float = 0.5) -> tuple[int, int, int, int]:
    """Match entrances to ground-truth doors: an entrance of region R matches a door
    joining R when their x-z centres are within ``max_distance``.

    Returns ``(doors_found, doors_total, entrances_matched, entrances_total)`` where a
    door counts once per region it joins (each side is an entrance to find).
    """
    door_sides = [(rid, d.center[[0, 2]]) for d in doors for rid in d.region_ids]
    found = 0
    for rid, center in door_sides:
        if any(e.region_id == rid and np.linalg.norm(e.center[[0, 2]] - center) <= max_distance for e in entrances):
            found += 1
    matched = 0
    for e in entrances:
        if any(e.region_id == rid and np.linalg.norm(e.center[[0, 2]] - c) <= max_distance for rid, c in door_sides):
            matched += 1
    return found, len(door_sides), matched, len(entrances)
