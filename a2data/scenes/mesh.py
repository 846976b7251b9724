"""Plain meshes (``.glb .gltf .ply .obj``) with an optional regions sidecar.

The sidecar ``<stem>.regions.json`` beside the mesh holds the semantics, always in
the Y-up world frame (after any ``?up=z`` conversion of the mesh), metres::

    {
      "format": "a2data.regions", "version": 1,
      "levels":  [{"index": 0, "floor_y": 0.0}],
      "regions": [{"id": 0, "label": "kitchen", "level": 0,
                   "aabb_min": [x, y, z], "aabb_max": [x, y, z],
                   "floor_polygon": [[x, z], ...]}],          # optional
      "objects": [{"id": 3, "category": "bed", "region_id": 0,
                   "aabb_min": [x, y, z], "aabb_max": [x, y, z]}],
      "doors":   [{"center": [x, y, z], "width": 0.9, "region_ids": [0, 1]}]
    }

Every key but ``regions`` is optional; unknown keys are ignored. Without a sidecar
the scene has no regions and its levels are found from the floors.
:func:`export_scene` writes a scene as such a pair.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import SceneError
from .meshio import read_mesh_arrays
from .model import Door, Level, Region, Scene, SceneObject
from ..jsontypes import finite_number, parse_json
from .uri import SceneURI, read_text_file

SIDECAR_SUFFIX = ".regions.json"
SIDECAR_FORMAT = "a2data.regions"
SIDECAR_VERSION = 1


def sidecar_path(mesh_path: Path) -> Path:
    return mesh_path.with_name(mesh_path.name.split(".")[0] + SIDECAR_SUFFIX)


def load(uri: SceneURI) -> Scene:
    up = uri.options.get("up", "y").lower()
    if up not in ("y", "z"):
        raise SceneError(f"scene {uri.text!r}: option up={up!r}, expected 'y' or 'z'")
    unknown = sorted(set(uri.options) - {"up"})
    if unknown:
        raise SceneError(f"scene {uri.text!r}: unknown option(s) {', '.join(unknown)}; mesh scenes take 'up'")
    arrays = read_mesh_arrays(uri.path, up=up)
    semantics = read_sidecar(sidecar_path(uri.path)) if sidecar_path(uri.path).exists() else {}
    return Scene(
        scene_id=uri.scene_id,
        source="mesh",
        uri=uri.text,
        **arrays.scene_fields(),
        **semantics,
    )


# -- sidecar parsing: every problem reported at once, each with its field path -------------


class _Problems:
    def __init__(self) -> None:
        self.items: list[str] = []

    def add(self, where: str, message: str) -> None:
        self.items.append(f"{where}: {message}")


def _vector(value, size: int, where: str, problems: _Problems):
    ok = isinstance(value, list) and len(value) == size and all(finite_number(v) for v in value)
    if not ok:
        problems.add(where, f"expected a list of {size} finite numbers, got {json.dumps(value)[:60]}")
        return None
    return np.asarray(value, dtype=np.float64)


def _field(item: dict, key: str, kind, where: str, problems: _Problems, default=...):
    if key not in item:
        if default is ...:
            problems.add(f"{where}.{key}", "missing")
        return None if default is ... else default
    value = item[key]
    if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
        problems.add(f"{where}.{key}", f"expected an integer, got {json.dumps(value)[:40]}")
        return None
    if kind is float and not finite_number(value):
        problems.add(f"{where}.{key}", f"expected a finite number, got {json.dumps(value)[:40]}")
        return None
    if kind is str and not isinstance(value, str):
        problems.add(f"{where}.{key}", f"expected a string, got {json.dumps(value)[:40]}")
        return None
    return value


def _read_levels(items: list[dict], problems: _Problems) -> list[Level]:
    """The sidecar's ``levels`` entries that are complete; each bad field goes to ``problems``."""
    levels = []
    for i, item in enumerate(items):
        where = f"levels[{i}]"
        index = _field(item, "index", int, where, problems, default=i)
        floor_y = _field(item, "floor_y", float, where, problems)
        if index is not None and floor_y is not None:
            levels.append(Level(index, float(floor_y)))
    indices = [level.index for level in levels]
    if len(set(indices)) != len(indices):
        problems.add("levels", f"level indices must be unique, got {indices}")
    return levels


def _read_regions(items: list[dict], problems: _Problems, levels: list[Level] | None = None) -> list[Region]:
    """The complete ``regions`` entries (ids must be unique; each on one of ``levels`` when the
    sidecar declares levels); each bad field goes to ``problems``."""
    declared = sorted(level.index for level in levels) if levels else None
    regions = []
    for i, item in enumerate(items):
        where = f"regions[{i}]"
        rid = _field(item, "id", int, where, problems)
        label = _field(item, "label", str, where, problems)
        level = _field(item, "level", int, where, problems, default=0)
        lo = _vector(item.get("aabb_min"), 3, f"{where}.aabb_min", problems)
        hi = _vector(item.get("aabb_max"), 3, f"{where}.aabb_max", problems)
        polygon = item.get("floor_polygon")
        if polygon is not None:
            ok = isinstance(polygon, list) and len(polygon) >= 3
            points = [_vector(p, 2, f"{where}.floor_polygon[{j}]", problems) for j, p in enumerate(polygon)] if ok else []
            if not ok:
                problems.add(f"{where}.floor_polygon", "expected a list of at least 3 [x, z] points")
            polygon = np.stack(points) if ok and all(p is not None for p in points) else None
        if level is not None and declared is not None and level not in declared:
            problems.add(f"{where}.level", f"level {level} is not one of the declared levels {declared}")
        if lo is not None and hi is not None and np.any(hi < lo):
            problems.add(f"{where}.aabb_max", "is below aabb_min on some axis")
        elif all(v is not None for v in (rid, label, level, lo, hi)):
            regions.append(Region(rid, label, level, lo, hi, polygon))
    ids = [r.id for r in regions]
    if len(set(ids)) != len(ids):
        problems.add("regions", "region ids must be unique")
    return regions


def _read_objects(items: list[dict], problems: _Problems) -> list[SceneObject]:
    """The complete ``objects`` entries; each bad field goes to ``problems``."""
    objects = []
    for i, item in enumerate(items):
        where = f"objects[{i}]"
        oid = _field(item, "id", int, where, problems)
        category = _field(item, "category", str, where, problems)
        region_id = _field(item, "region_id", int, where, problems, default=-1)
        lo = _vector(item.get("aabb_min"), 3, f"{where}.aabb_min", problems)
        hi = _vector(item.get("aabb_max"), 3, f"{where}.aabb_max", problems)
        if all(v is not None for v in (oid, category, lo, hi)):
            objects.append(SceneObject(oid, category, lo, hi, region_id))
    return objects


def _read_doors(items: list[dict], region_ids_known: set[int], problems: _Problems) -> list[Door]:
    """The complete ``doors`` entries, joining one or two of ``region_ids_known``; bad fields go to ``problems``."""
    doors = []
    for i, item in enumerate(items):
        where = f"doors[{i}]"
        center = _vector(item.get("center"), 3, f"{where}.center", problems)
        width = _field(item, "width", float, where, problems)
        if width is not None and width <= 0:
            problems.add(f"{where}.width", f"expected a width > 0 m, got {width}")
            width = None
        region_ids = item.get("region_ids")
        if not (isinstance(region_ids, list) and 1 <= len(region_ids) <= 2 and all(type(r) is int for r in region_ids)):
            problems.add(f"{where}.region_ids", "expected a list of one or two region ids")
            region_ids = None
        elif set(region_ids) - region_ids_known:
            problems.add(f"{where}.region_ids", f"names unknown region(s) {sorted(set(region_ids) - region_ids_known)}")
        if all(v is not None for v in (center, width, region_ids)):
            doors.append(Door(center, width, tuple(region_ids)))
    return doors


def read_sidecar(path: Path) -> dict:
    """Parse a regions sidecar into Scene keyword arguments (regions, objects, levels, doors).

    Raises :class:`SceneError` naming the file and every bad field.
    """
    data = parse_json(read_text_file(path, SceneError, "regions file "), f"regions file {path}", SceneError)
    if not isinstance(data, dict):
        raise SceneError(f"regions file {path}: expected a JSON object at the top level")
    problems = _Problems()
    if data.get("format", SIDECAR_FORMAT) != SIDECAR_FORMAT:
        problems.add("format", f"expected {SIDECAR_FORMAT!r}")
    version = data.get("version", SIDECAR_VERSION)
    if version != SIDECAR_VERSION:
        problems.add("version", f"expected {SIDECAR_VERSION}, got {version!r}")
    lists = {}
    for key in ("levels", "regions", "objects", "doors"):
        value = data.get(key, [] if key != "regions" else None)
        if value is None:
            problems.add(key, "missing (a list of regions is required)")
            value = []
        elif not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            problems.add(key, "expected a list of objects")
            value = []
        lists[key] = value

    levels = _read_levels(lists["levels"], problems)
    regions = _read_regions(lists["regions"], problems, levels)
    objects = _read_objects(lists["objects"], problems)
    doors = _read_doors(lists["doors"], {r.id for r in regions}, problems)

    if problems.items:
        raise SceneError(f"regions file {path}: " + "; ".join(problems.items))
    return {"regions": tuple(regions), "objects": tuple(objects), "levels": tuple(levels), "doors": tuple(doors)}


def sidecar_dict(scene: Scene) -> dict:
    """The sidecar JSON content of a scene's semantics."""
    return {
        "format": SIDECAR_FORMAT,
        "version": SIDECAR_VERSION,
        "scene_id": scene.scene_id,
        "levels": [{"index": lv.index, "floor_y": lv.floor_y} for lv in scene.levels],
        "regions": [
            {
                "id": r.id,
                "label": r.label,
                "level": r.level,
                "aabb_min": r.aabb_min.tolist(),
                "aabb_max": r.aabb_max.tolist(),
                **({"floor_polygon": r.floor_polygon.tolist()} if r.floor_polygon is not None else {}),
            }
            for r in scene.regions
        ],
        "objects": [
            {
                "id": o.id,
                "category": o.category,
                "region_id": o.region_id,
                "aabb_min": o.aabb_min.tolist(),
                "aabb_max": o.aabb_max.tolist(),
            }
            for o in scene.objects
        ],
        "doors": [{"center": d.center.tolist(), "width": d.width, "region_ids": list(d.region_ids)} for d in scene.doors],
    }


def export_scene(scene: Scene, out_dir: Path) -> tuple[Path, Path]:
    """Write ``<out_dir>/<scene_id>.glb`` and its regions sidecar; returns both paths.

    Faces are grouped into one glTF node per (object, texture) named ``obj_<id>`` so
    object ids survive; textured groups carry their texture and uv, the others their
    face colours (vertex colours when the scene has them).
    """
    import trimesh
    from PIL import Image

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    glb_path = out_dir / f"{scene.scene_id}.glb"
    material = scene.face_material if scene.face_material is not None else np.full(len(scene.faces), -1)
    keys = np.stack([scene.face_object_ids.astype(np.int64), material.astype(np.int64)], axis=1)
    groups, inverse = np.unique(keys, axis=0, return_inverse=True)
    export = trimesh.Scene()
    for g, (object_id, texture_index) in enumerate(groups):
        face_index = np.flatnonzero(inverse.ravel() == g)
        used, local = np.unique(scene.faces[face_index], return_inverse=True)
        faces = local.reshape(-1, 3)
        vertices = scene.vertices[used]
        if texture_index >= 0 and scene.uv is not None:
            image = Image.fromarray(scene.textures[texture_index])
            pbr = trimesh.visual.material.PBRMaterial(baseColorTexture=image, metallicFactor=0.0, roughnessFactor=1.0)
            visual = trimesh.visual.TextureVisuals(uv=scene.uv[used], material=pbr)
        elif scene.vertex_colors is not None:
            visual = trimesh.visual.ColorVisuals(vertex_colors=scene.vertex_colors[used])
        elif scene.face_colors is not None:
            visual = trimesh.visual.ColorVisuals(face_colors=scene.face_colors[face_index])
        else:
            visual = None
        mesh = trimesh.Trimesh(vertices, faces, visual=visual, process=False)
        name = f"obj_{object_id}" if object_id >= 0 else f"structure_{g}"
        export.add_geometry(mesh, node_name=f"{name}_{g}" if object_id < 0 else f"obj_{object_id}_{g}", geom_name=f"{name}_{g}")
    glb_path.write_bytes(export.export(file_type="glb"))
    side = sidecar_path(glb_path)
    side.write_text(json.dumps(sidecar_dict(scene), indent=1), encoding="utf-8")
    return glb_path, side
