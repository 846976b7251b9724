"""HM3D scenes: ``<id>.glb`` with optional ``<id>.semantic.glb`` + ``<id>.semantic.txt``.

Files (all beside each other, ``<id>`` = the file name up to its first dot):

- ``<id>.glb`` — the textured render mesh (the URI may also name ``<id>.semantic.glb``).
  Habitat's ``<id>.basis.glb`` holds Basis-compressed textures that cannot be
  decoded here: it is refused with a pointer to the plain ``<id>.glb``.
- ``<id>.semantic.txt`` — ``HM3D Semantic Annotations`` then one line per object:
  ``<object_id>,<RRGGBB>,"<category>",<region_id>``.
- ``<id>.semantic.glb`` — the same surfaces painted one flat colour per object
  (vertex colours, face colours or a texture — whichever it carries, read with
  the Scene's colour precedence). An object is the faces whose colour equals its
  hex colour (within ``color_tolerance`` per channel, for float → uint8 rounding).
- ``<id>.region_labels.csv`` (optional, ours) — ``region_id,label`` lines; regions
  are otherwise labelled ``region_<id>``.

Like habitat's defaults for ``.glb`` stages, the files are read Z-up and converted
to +Y up (``?up=y`` for already converted files).

Regions are not shipped, so they are derived from their objects' faces:

- box: the bounding box of all faces of the region's objects;
- floor height: the ``floor_quantile`` (area-weighted) of the heights of the
  region's up-facing faces (robust to a few faces below the floor);
- floor polygon: the largest outer contour of the rasterised x-z footprint of the
  region's faces whose centroid lies within ``floor_band`` of that floor height;
- level: region floor heights sorted and split wherever two neighbours differ by
  more than ``min_level_separation``.

The render mesh and the semantic mesh share surfaces, not triangulations: each
render face takes the object id of the nearest semantic face centroid (within
``transfer_max_distance``, else -1); identical meshes copy the ids directly.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SceneError
from .meshio import MeshArrays, check_not_basis, face_centroids, face_normals, read_mesh_arrays, transfer_face_ids
from .model import Level, Region, Scene, SceneObject
from .uri import SceneURI, read_text_file

SEMANTIC_HEADER = "HM3D Semantic Annotations"
"""First line of an HM3D ``.semantic.txt``."""
HEX_COLOR = re.compile(r"^[0-9A-Fa-f]{6}$")


@dataclass(frozen=True)
class HM3DConfig:
    """How an HM3D scene is read (URI options ``up``, ``color_tolerance``)."""

    up: str = "z"
    """Up axis of the .glb files: ``z`` (HM3D as shipped) or ``y`` (already converted)."""
    color_tolerance: int = 1
    """Largest per-channel difference (0-255) between a face colour and an object's hex colour."""
    transfer_max_distance: float = 0.05
    """Largest distance (m) from a render face to the semantic face that lends its object id."""
    up_normal_min: float = 0.9
    """A face is up-facing (a floor candidate) when its unit normal's y exceeds this."""
    floor_quantile: float = 0.05
    """Area-weighted quantile of up-facing face heights taken as a region's floor height."""
    floor_band: float = 0.3
    """Faces whose centroid is at most this (m) above a region's floor form its footprint."""
    footprint_resolution: float = 0.05
    """Cell size (m) of the raster the floor footprint is traced on."""
    min_level_separation: float = 1.0
    """Region floors farther apart than this (m) in height are on different levels."""

    def __post_init__(self) -> None:
        if self.up not in ("y", "z"):
            raise SceneError(f"hm3d option up={self.up!r}; expected 'y' or 'z'")
        if self.color_tolerance < 0:
            raise SceneError(f"hm3d option color_tolerance={self.color_tolerance}; expected an integer >= 0")


@dataclass(frozen=True)
class SemanticEntry:
    """One line of ``.semantic.txt``: object id, RGB colour, category, region id, line number."""

    object_id: int
    color: tuple[int, int, int]
    category: str
    region_id: int
    line: int


def parse_semantic_txt(path: Path) -> tuple[SemanticEntry, ...]:
    """Read an HM3D ``.semantic.txt`` (errors name the file, line and field)."""
    path = Path(path)
    lines = read_text_file(path, SceneError).splitlines()
    if not lines or lines[0].strip() != SEMANTIC_HEADER:
        raise SceneError(f"{path}, line 1: expected the header {SEMANTIC_HEADER!r}, got {lines[0][:40] if lines else ''!r}")
    entries = []
    for number, row in enumerate(csv.reader(lines[1:]), start=2):
        if not row or not "".join(row).strip():
            continue
        if len(row) != 4:
            raise SceneError(
                f"{path}, line {number}: expected 4 fields <object_id>,<RRGGBB>,\"<category>\",<region_id>, got {len(row)}"
            )
        object_id, color, category, region = (field.strip() for field in row)
        for name, value in (("object_id", object_id), ("region_id", region)):
            try:
                int(value)
            except ValueError:
                raise SceneError(f"{path}, line {number}: field {name} must be an integer, got {value!r}") from None
        if not HEX_COLOR.match(color):
            raise SceneError(f"{path}, line {number}: field colour must be 6 hex digits RRGGBB, got {color!r}")
        rgb = (int(color[0:2], 16), int(color[2:4], 16), int(color[4:6], 16))
        entries.append(SemanticEntry(int(object_id), rgb, category, int(region), number))
    ids = [e.object_id for e in entries]
    if len(set(ids)) != len(ids):
        repeated = next(e for e in entries if ids.count(e.object_id) > 1)
        raise SceneError(f"{path}, line {repeated.line}: object_id {repeated.object_id} appears more than once")
    return tuple(entries)


def read_region_labels(path: Path) -> dict[int, str]:
    """``region_id,label`` lines (a header line is allowed) → {region id: label}."""
    labels = {}
    for number, row in enumerate(csv.reader(io.StringIO(read_text_file(path, SceneError), newline="")), start=1):
        if not row or not "".join(row).strip():
            continue
        if len(row) != 2:
            raise SceneError(f"{path}, line {number}: expected 2 fields region_id,label, got {len(row)}")
        try:
            labels[int(row[0])] = row[1].strip()
        except ValueError:
            if number == 1:
                continue  # header
            raise SceneError(f"{path}, line {number}: field region_id must be an integer, got {row[0]!r}") from None
    return labels


def match_face_colors(
    face_rgb: np.ndarray, entries: tuple[SemanticEntry, ...], tolerance: int, txt_path: Path
) -> np.ndarray:
    """(m,) int32 object id per face from its colour (-1 when no entry matches).

    Raises :class:`SceneError` naming the txt line of any entry whose colour no face has.
    """
    from scipy.spatial import cKDTree

    face_rgb = np.asarray(face_rgb, np.int64).reshape(-1, 3)
    ids = np.full(len(face_rgb), -1, np.int32)
    if not entries:
        return ids
    packed = (face_rgb[:, 0] << 16) | (face_rgb[:, 1] << 8) | face_rgb[:, 2]  # 1-D unique is much faster
    unique_packed, inverse = np.unique(packed, return_inverse=True)
    unique = np.stack([unique_packed >> 16, (unique_packed >> 8) & 0xFF, unique_packed & 0xFF], axis=1)
    palette = np.array([e.color for e in entries], np.float64)
    distance, nearest = cKDTree(palette).query(unique.astype(np.float64), k=1, p=np.inf)
    matched = distance <= tolerance
    unique_ids = np.where(matched, np.array([e.object_id for e in entries])[np.minimum(nearest, len(entries) - 1)], -1)
    ids[:] = unique_ids[inverse.reshape(-1)]
    present = set(np.unique(nearest[matched]).tolist())
    for index, entry in enumerate(entries):
        if index not in present:
            hex_color = "".join(f"{c:02X}" for c in entry.color)
            raise SceneError(
                f"{txt_path}, line {entry.line}: colour {hex_color} (object {entry.object_id}, {entry.category!r}) "
                f"is on no face of the semantic mesh; expected faces painted that colour"
            )
    return ids


def _face_geometry(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroids (m, 3), areas (m,) and unit normal y components (m,) of triangles."""
    normals, areas = face_normals(vertices, faces)
    return face_centroids(vertices, faces), areas, normals[:, 1]


def _weighted_quantile(values: np.ndarray, weights: np.ndarray, q: float) -> float:
    order = np.argsort(values, kind="stable")
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, q * cumulative[-1])])


def footprint_polygon(corners_xz: np.ndarray, resolution: float) -> np.ndarray | None:
    """(k, 2) x-z outline of the union of triangles ``corners_xz`` (t, 3, 2), or None.

    Triangles are filled on a grid of ``resolution`` cells, closed by one cell, and
    the largest outer contour is simplified to within one cell.
    """
    import cv2

    if len(corners_xz) == 0:
        return None
    lo = corners_xz.reshape(-1, 2).min(axis=0) - 2 * resolution
    hi = corners_xz.reshape(-1, 2).max(axis=0) + 2 * resolution
    width, height = (np.ceil((hi - lo) / resolution).astype(int) + 1).tolist()
    raster = np.zeros((height, width), np.uint8)
    cells = np.rint((corners_xz - lo) / resolution).astype(np.int32)  # (t, 3, 2) as (col, row)
    cv2.fillPoly(raster, list(cells), 1)
    raster = cv2.morphologyEx(raster, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    contours, _ = cv2.findContours(raster, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    outline = cv2.approxPolyDP(max(contours, key=cv2.contourArea), resolution, True).reshape(-1, 2)
    if len(outline) < 3:
        return None
    return lo + outline.astype(np.float64) * resolution


def cluster_levels(floor_heights: np.ndarray, separation: float) -> tuple[np.ndarray, np.ndarray]:
    """Level index per height (k,) and each level's floor (lowest height in it).

    >>> cluster_levels(np.array([0.0, 3.1, 0.2]), 1.0)
    (array([0, 1, 0]), array([0. , 3.1]))
    """
    heights = np.asarray(floor_heights, np.float64)
    if len(heights) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    order = np.argsort(heights, kind="stable")
    breaks = np.concatenate([[0], np.cumsum(np.diff(heights[order]) > separation)])
    levels = np.empty(len(heights), np.int64)
    levels[order] = breaks
    return levels, np.array([heights[levels == i].min() for i in range(breaks[-1] + 1)])


def semantic_objects_and_regions(
    semantic: MeshArrays,
    face_ids: np.ndarray,
    entries: tuple[SemanticEntry, ...],
    labels: dict[int, str],
    config: HM3DConfig,
) -> tuple[tuple[SceneObject, ...], tuple[Region, ...], tuple[Level, ...]]:
    """Objects (boxes of their faces), derived regions and levels (see the module docstring)."""
    centroids, areas, normal_y = _face_geometry(semantic.vertices, semantic.faces)
    corners = semantic.vertices.astype(np.float64)[semantic.faces]
    # Faces grouped by object id once (sorted), instead of one full scan per object.
    order = np.argsort(face_ids, kind="stable")
    sorted_ids = face_ids[order]

    def faces_of(object_id: int) -> np.ndarray:
        return order[np.searchsorted(sorted_ids, object_id, "left") : np.searchsorted(sorted_ids, object_id, "right")]

    objects = []
    by_region: dict[int, list[int]] = {}
    for entry in entries:
        faces = faces_of(entry.object_id)
        points = corners[faces].reshape(-1, 3)
        objects.append(SceneObject(entry.object_id, entry.category, points.min(axis=0), points.max(axis=0), entry.region_id))
        if entry.region_id >= 0:
            by_region.setdefault(entry.region_id, []).append(entry.object_id)
    region_ids = sorted(by_region)
    boxes, floors, polygons = [], [], []
    for region in region_ids:
        faces = np.sort(np.concatenate([faces_of(object_id) for object_id in by_region[region]]))
        points = corners[faces].reshape(-1, 3)
        boxes.append((points.min(axis=0), points.max(axis=0)))
        up = faces[(normal_y[faces] > config.up_normal_min) & (areas[faces] > 0)]
        floor = _weighted_quantile(centroids[up, 1], areas[up], config.floor_quantile) if len(up) else points[:, 1].min()
        floors.append(floor)
        low = faces[centroids[faces, 1] <= floor + config.floor_band]
        polygons.append(footprint_polygon(corners[low][:, :, [0, 2]], config.footprint_resolution))
    level_of, level_floors = cluster_levels(np.array(floors), config.min_level_separation)
    regions = tuple(
        Region(
            id=region,
            label=labels.get(region, f"region_{region}"),
            level=int(level_of[i]),
            aabb_min=boxes[i][0],
            aabb_max=boxes[i][1],
            floor_polygon=polygons[i],
        )
        for i, region in enumerate(region_ids)
    )
    levels = tuple(Level(i, float(y)) for i, y in enumerate(level_floors))
    return tuple(objects), regions, levels


def config_from_options(options: dict) -> HM3DConfig:
    """An :class:`HM3DConfig` from URI options (``up``, ``color_tolerance``)."""
    unknown = sorted(set(options) - {"up", "color_tolerance"})
    if unknown:
        raise SceneError(f"hm3d scene: unknown option(s) {', '.join(unknown)}; expected up, color_tolerance")
    try:
        tolerance = int(options.get("color_tolerance", HM3DConfig.color_tolerance))
    except ValueError:
        raise SceneError(f"hm3d option color_tolerance={options['color_tolerance']!r}; expected an integer") from None
    return HM3DConfig(up=options.get("up", HM3DConfig.up), color_tolerance=tolerance)


def scene_files(path: Path) -> dict[str, Path]:
    """The files of the HM3D scene a path names: ``render``, ``semantic``, ``txt``, ``labels``."""
    path = Path(path)
    check_not_basis(path)
    stem = path.name.split(".")[0]
    folder = path.parent
    render = folder / f"{stem}.glb"
    if not render.is_file():
        basis = folder / f"{stem}.basis.glb"
        if basis.is_file():
            check_not_basis(basis)
        raise SceneError(f"{path}: no render mesh {render.name} in {folder} (expected the plain <id>.glb)")
    return {
        "render": render,
        "semantic": folder / f"{stem}.semantic.glb",
        "txt": folder / f"{stem}.semantic.txt",
        "labels": folder / f"{stem}.region_labels.csv",
    }


def load(uri: SceneURI) -> Scene:
    """Load an HM3D scene (URI options: ``up``, ``color_tolerance``)."""
    config = config_from_options(uri.options)
    files = scene_files(uri.path)
    render = read_mesh_arrays(files["render"], up=config.up)
    objects, regions, levels = (), (), ()
    face_object_ids = render.face_object_ids
    if files["txt"].is_file():
        entries = parse_semantic_txt(files["txt"])
        if not files["semantic"].is_file():
            raise SceneError(f"{files['txt']}: its semantic mesh {files['semantic'].name} is missing in {files['txt'].parent}")
        semantic = read_mesh_arrays(files["semantic"], up=config.up)
        semantic_ids = match_face_colors(semantic.face_rgb(), entries, config.color_tolerance, files["txt"])
        labels = read_region_labels(files["labels"]) if files["labels"].is_file() else {}
        objects, regions, levels = semantic_objects_and_regions(semantic, semantic_ids, entries, labels, config)
        face_object_ids = transfer_face_ids(
            semantic.vertices, semantic.faces, semantic_ids, render.vertices, render.faces, config.transfer_max_distance
        )
    fields = render.scene_fields()
    fields["face_object_ids"] = face_object_ids
    return Scene(
        scene_id=uri.scene_id,
        source="hm3d",
        **fields,
        regions=regions,
        objects=objects,
        levels=levels,
        uri=uri.text,
        metadata={k: str(v) for k, v in files.items() if v.is_file()},
    )
