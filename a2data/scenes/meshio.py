"""Mesh files (.glb .gltf .ply .obj) → the arrays a :class:`~a2data.scenes.model.Scene` holds.

:func:`read_mesh_arrays` is the one reader every file-based loader shares (plain
meshes, Matterport3D, HM3D). It flattens a trimesh scene graph (each node's
transform applied, geometries concatenated in graph order) and keeps appearance
in the Scene's terms:

- textures: a geometry with ``TextureVisuals`` whose material carries an image
  (PBR ``baseColorTexture`` or simple ``image``) and per-vertex uv adds one texture;
  its faces get ``face_material`` = that texture's index, other faces -1.
  The material's ``baseColorFactor`` is not multiplied in (exporters often write
  a grey factor beside a texture); it becomes the face colour instead.
- vertex colours: ``ColorVisuals`` of vertex kind, or a glTF ``COLOR_0`` attribute.
- face colours: ``ColorVisuals`` of face kind, or the material's main colour.

When only some geometries carry a kind of appearance the rest are filled so the
arrays stay one per vertex / face: vertex colours from the mean colour of each
vertex's faces, face colours from the mean of their vertices, grey otherwise.

Object ids come from names: a node or geometry called ``obj_<id>`` or
``object_<id>_...`` gives its faces that id; everything else is -1 (structure).
PLY face properties other than the vertex list (Matterport's ``object_id``,
``segment_id``, ``category_id``...) are kept in ``face_attributes``.

Basis-compressed glTF (``<id>.basis.glb``: ``KHR_texture_basisu`` or ``image/ktx2``
images) cannot be decoded here; :func:`read_mesh_arrays` says so and points to
the plain ``<id>.glb``.
"""

from __future__ import annotations

import json
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import SceneError
from .uri import MESH_EXTENSIONS

MESH_SUFFIXES = MESH_EXTENSIONS
"""File extensions :func:`read_mesh_arrays` reads."""
DEFAULT_GREY = (128, 128, 128)
"""Colour (RGB uint8) of faces and vertices that carry none, when others do."""
OBJECT_NAME = re.compile(r"^(?:obj|object)_(\d+)(?:$|[_\-.:])", re.IGNORECASE)
"""Node / geometry names that carry an object instance id."""
_GLB_MAGIC = b"glTF"
_GLB_JSON_CHUNK = 0x4E4F534A


@dataclass(frozen=True)
class MeshArrays:
    """One mesh file read into Scene arrays (world frame, +Y up).

    vertices : (n, 3) float32.
    faces : (m, 3) int32.
    face_object_ids : (m,) int32, -1 where no object name applies.
    face_colors : (m, 3) uint8 or None.
    vertex_colors : (n, 3) uint8 or None.
    uv : (n, 2) float32 or None (zeros on vertices of untextured geometry).
    face_material : (m,) int16 or None — index into ``textures``, -1 for none.
    textures : tuple of (h, w, 3) uint8.
    face_attributes : name → (m,) int64 — extra PLY face properties (empty otherwise).
    geometry_names : tuple of str — node (or geometry) name of each concatenated part.
    face_geometry : (m,) int32 — index into ``geometry_names`` per face.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_object_ids: np.ndarray
    face_colors: np.ndarray | None = None
    vertex_colors: np.ndarray | None = None
    uv: np.ndarray | None = None
    face_material: np.ndarray | None = None
    textures: tuple[np.ndarray, ...] = ()
    face_attributes: dict = field(default_factory=dict)
    geometry_names: tuple[str, ...] = ()
    face_geometry: np.ndarray | None = None

    def scene_fields(self) -> dict:
        """Keyword arguments for :class:`Scene` (geometry and appearance only)."""
        return {
            "vertices": self.vertices,
            "faces": self.faces,
            "face_object_ids": self.face_object_ids,
            "face_colors": self.face_colors,
            "vertex_colors": self.vertex_colors,
            "uv": self.uv,
            "face_material": self.face_material,
            "textures": self.textures,
        }

    def face_rgb(self) -> np.ndarray:
        """(m, 3) uint8: the colour a face shows, with the Scene's precedence.

        Texture (sampled at the face's uv centroid, nearest texel, wrap-around),
        then vertex colours (mean of the three corners), then face colours, then grey.
        """
        m = len(self.faces)
        rgb = np.broadcast_to(np.asarray(DEFAULT_GREY, np.uint8), (m, 3)).copy()
        if self.face_colors is not None:
            rgb[:] = self.face_colors
        if self.vertex_colors is not None:
            rgb[:] = np.rint(self.vertex_colors[self.faces].astype(np.float64).mean(axis=1)).astype(np.uint8)
        if self.face_material is not None and self.uv is not None:
            for index, texture in enumerate(self.textures):
                chosen = np.flatnonzero(self.face_material == index)
                if len(chosen):
                    rgb[chosen] = sample_texture(texture, self.uv[self.faces[chosen]].mean(axis=1))
        return rgb


def sample_texture(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Nearest-texel colours of ``texture`` (h, w, 3) at ``uv`` (k, 2), glTF v-up, wrapping.

    >>> sample_texture(np.zeros((2, 2, 3), np.uint8), np.zeros((0, 2))).shape
    (0, 3)
    """
    h, w = texture.shape[:2]
    u = np.mod(np.asarray(uv, np.float64)[:, 0], 1.0)
    v = np.mod(np.asarray(uv, np.float64)[:, 1], 1.0)
    cols = np.minimum((u * w).astype(np.int64), w - 1)
    rows = np.minimum(((1.0 - v) * h).astype(np.int64), h - 1)
    return texture[rows, cols, :3]


def z_up_to_y_up(points: np.ndarray) -> np.ndarray:
    """(k, 3) Z-up points (Matterport, HM3D raw) → +Y up: ``(x, y, z) → (x, z, −y)``.

    A proper rotation (−90° about +X), so triangle winding is kept.

    >>> z_up_to_y_up(np.array([[1.0, 2.0, 3.0]])).tolist()
    [[1.0, 3.0, -2.0]]
    """
    points = np.asarray(points)
    return np.stack([points[..., 0], points[..., 2], -points[..., 1]], axis=-1)


def z_up_box_to_y_up(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A Z-up axis-aligned box (min, max corners) → the same box in +Y up.

    The converted box keeps its centre and size; min and max swap on the new z
    axis (``z_new = −y_old``).
    """
    a, b = z_up_to_y_up(np.asarray(lo, np.float64)), z_up_to_y_up(np.asarray(hi, np.float64))
    return np.minimum(a, b), np.maximum(a, b)


def basis_compressed(path: Path) -> bool:
    """Whether a glTF file uses Basis Universal / KTX2 textures (which we cannot decode)."""
    path = Path(path)
    if path.name.lower().endswith(".basis.glb"):
        return True
    suffix = path.suffix.lower()
    if suffix not in (".glb", ".gltf"):
        return False
    document = _gltf_json(path)
    if document is None:
        return False
    extensions = set(document.get("extensionsUsed", [])) | set(document.get("extensionsRequired", []))
    if "KHR_texture_basisu" in extensions:
        return True
    return any(isinstance(image, dict) and image.get("mimeType") == "image/ktx2" for image in document.get("images", []))


def _gltf_json(path: Path) -> dict | None:
    """The JSON document of a .gltf / .glb file, or None when it is not one we can parse."""
    try:
        if path.suffix.lower() == ".gltf":
            return json.loads(path.read_text(encoding="utf-8"))
        with open(path, "rb") as handle:
            header = handle.read(20)
            if len(header) < 20 or header[:4] != _GLB_MAGIC:
                return None
            chunk_length, chunk_type = struct.unpack("<II", header[12:20])
            if chunk_type != _GLB_JSON_CHUNK:
                return None
            return json.loads(handle.read(chunk_length).decode("utf-8"))
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return None


def check_not_basis(path: Path) -> None:
    """Raise :class:`SceneError` for Basis-compressed glTF, naming the plain file to use."""
    path = Path(path)
    if basis_compressed(path):
        stem = path.name.split(".")[0]
        raise SceneError(
            f"{path}: Basis-compressed textures (KHR_texture_basisu / KTX2, habitat's .basis.glb) "
            f"cannot be decoded; use the plain {stem}.glb instead"
        )


def object_id_from_name(name: str | None) -> int:
    """The instance id a name like ``obj_12`` / ``object_12_chair`` carries, else -1.

    >>> object_id_from_name("object_12_chair"), object_id_from_name("wall"), object_id_from_name(None)
    (12, -1, -1)
    """
    if not name:
        return -1
    match = OBJECT_NAME.match(str(name))
    return int(match.group(1)) if match else -1


def read_mesh_arrays(path: Path, up: str = "y") -> MeshArrays:
    """Read a .glb / .gltf / .ply / .obj file into :class:`MeshArrays`.

    ``up``: ``"y"`` (the file is +Y up, glTF convention) or ``"z"`` (Z-up, converted
    with ``(x, y, z) → (x, z, −y)``). Raises :class:`SceneError` for a missing,
    unreadable, Basis-compressed or empty file.
    """
    import trimesh

    path = Path(path)
    if up not in ("y", "z"):
        raise SceneError(f"{path}: option up={up!r}; expected 'y' or 'z'")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise SceneError(f"{path}: cannot read meshes of type {path.suffix!r}; expected one of {', '.join(MESH_SUFFIXES)}")
    if not path.is_file():
        raise SceneError(f"{path}: no such mesh file")
    check_not_basis(path)
    try:
        loaded = trimesh.load(path, force=None, process=False)
    except Exception as error:  # trimesh raises many types for malformed files
        raise SceneError(f"{path}: cannot read mesh ({type(error).__name__}: {error})") from None
    parts = list(_flatten(loaded))
    if not parts:
        raise SceneError(f"{path}: no triangles (expected at least one triangle mesh)")
    arrays = _concatenate(parts)
    bad = ~np.isfinite(arrays.vertices).all(axis=1)
    if bad.any():
        raise SceneError(f"{path}: {int(bad.sum())} of {len(bad)} vertices are not finite (NaN or infinite), e.g. vertex "
                         f"{int(np.flatnonzero(bad)[0])}; expected finite coordinates in metres")
    if up == "z":
        arrays = _replace_vertices(arrays, z_up_to_y_up(arrays.vertices).astype(np.float32))
    return arrays


@dataclass(frozen=True)
class _Part:
    name: str
    object_id: int
    vertices: np.ndarray
    faces: np.ndarray
    vertex_colors: np.ndarray | None
    face_colors: np.ndarray | None
    uv: np.ndarray | None
    texture: np.ndarray | None
    face_attributes: dict


def _flatten(loaded):
    """Yield one :class:`_Part` per triangle geometry, node transforms applied."""
    import trimesh

    if isinstance(loaded, trimesh.Trimesh):
        if len(loaded.faces):
            yield _part(loaded, np.eye(4), str(loaded.metadata.get("name", "")), "")
        return
    if not isinstance(loaded, trimesh.Scene):
        return
    for node in loaded.graph.nodes_geometry:
        transform, geometry_name = loaded.graph[node]
        geometry = loaded.geometry.get(geometry_name)
        if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
            yield _part(geometry, transform, str(node), str(geometry_name))


def _rgb(colors) -> np.ndarray:
    return np.asarray(colors, dtype=np.uint8).reshape(len(colors), -1)[:, :3]


def _part(mesh, transform: np.ndarray, node_name: str, geometry_name: str) -> _Part:
    import trimesh

    vertices = np.asarray(mesh.vertices, np.float64)
    if not np.allclose(transform, np.eye(4)):
        vertices = trimesh.transform_points(vertices, transform)
    faces = np.asarray(mesh.faces, np.int64)
    m, n = len(faces), len(vertices)
    vertex_colors = face_colors = uv = texture = None
    visual = mesh.visual
    if isinstance(visual, trimesh.visual.ColorVisuals):
        if visual.kind == "vertex":
            vertex_colors = _rgb(visual.vertex_colors)
        elif visual.kind == "face":
            face_colors = _rgb(visual.face_colors)
    elif isinstance(visual, trimesh.visual.TextureVisuals):
        material = visual.material
        image = getattr(material, "baseColorTexture", None) or getattr(material, "image", None)
        if image is not None and visual.uv is not None and len(visual.uv) == n:
            texture = np.asarray(image.convert("RGB"), dtype=np.uint8)
            uv = np.asarray(visual.uv, np.float32)
        main = getattr(material, "baseColorFactor", None)
        if main is None:
            main = getattr(material, "main_color", None)
        if main is not None:
            face_colors = np.broadcast_to(_rgb(np.asarray(main).reshape(1, -1)), (m, 3)).copy()
        color_attribute = visual.vertex_attributes.get("color") if hasattr(visual, "vertex_attributes") else None
        if color_attribute is not None and len(color_attribute) == n:
            colors = np.asarray(color_attribute)
            vertex_colors = _rgb(np.rint(colors * 255) if colors.dtype.kind == "f" else colors)
    object_id = object_id_from_name(node_name)
    if object_id < 0:
        object_id = object_id_from_name(geometry_name)
    return _Part(
        name=node_name or geometry_name,
        object_id=object_id,
        vertices=vertices,
        faces=faces,
        vertex_colors=vertex_colors,
        face_colors=face_colors,
        uv=uv,
        texture=texture,
        face_attributes=_ply_face_attributes(mesh, m),
    )


def _ply_face_attributes(mesh, m: int) -> dict:
    """Scalar PLY face properties (not the vertex list) as (m,) int64 arrays."""
    raw = mesh.metadata.get("_ply_raw", {}) if isinstance(mesh.metadata, dict) else {}
    data = raw.get("face", {}).get("data", {}) if isinstance(raw, dict) else {}
    attributes = {}
    for name, values in data.items() if isinstance(data, dict) else ():
        if name in ("vertex_indices", "vertex_index"):
            continue
        values = np.asarray(values)
        if values.dtype.kind in "iuf" and values.size == m:
            attributes[name] = values.reshape(m).astype(np.int64)
    return attributes


def _mean_face_to_vertex(faces: np.ndarray, face_values: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) uint8: mean of the colours of each vertex's faces (grey for unused vertices)."""
    sums = np.zeros((n, 3))
    counts = np.zeros(n)
    for corner in range(3):
        np.add.at(sums, faces[:, corner], face_values.astype(np.float64))
        np.add.at(counts, faces[:, corner], 1.0)
    out = np.broadcast_to(np.asarray(DEFAULT_GREY, np.float64), (n, 3)).copy()
    used = counts > 0
    out[used] = sums[used] / counts[used, None]
    return np.rint(out).astype(np.uint8)


def _concatenate(parts: list[_Part]) -> MeshArrays:
    grey = np.asarray(DEFAULT_GREY, np.uint8)
    any_vertex = any(p.vertex_colors is not None for p in parts)
    any_face = any(p.face_colors is not None or p.vertex_colors is not None for p in parts)
    any_texture = any(p.texture is not None for p in parts)
    vertices, faces, ids, vcols, fcols, uvs, materials, textures, geometry = [], [], [], [], [], [], [], [], []
    offset = 0
    for index, p in enumerate(parts):
        m, n = len(p.faces), len(p.vertices)
        vertices.append(p.vertices)
        faces.append(p.faces + offset)
        offset += n
        ids.append(np.full(m, p.object_id, np.int32))
        geometry.append(np.full(m, index, np.int32))
        face_colors = p.face_colors
        if face_colors is None and p.vertex_colors is not None:
            face_colors = np.rint(p.vertex_colors[p.faces].astype(np.float64).mean(axis=1)).astype(np.uint8)
        if any_face:
            fcols.append(face_colors if face_colors is not None else np.broadcast_to(grey, (m, 3)))
        if any_vertex:
            if p.vertex_colors is not None:
                vcols.append(p.vertex_colors)
            elif face_colors is not None:
                vcols.append(_mean_face_to_vertex(p.faces, face_colors, n))
            else:
                vcols.append(np.broadcast_to(grey, (n, 3)))
        if any_texture:
            if p.texture is not None:
                uvs.append(p.uv)
                materials.append(np.full(m, len(textures), np.int16))
                textures.append(p.texture)
            else:
                uvs.append(np.zeros((n, 2), np.float32))
                materials.append(np.full(m, -1, np.int16))
    names = [set(p.face_attributes) for p in parts]
    shared = set.intersection(*names) if names else set()
    face_attributes = {k: np.concatenate([p.face_attributes[k] for p in parts]) for k in sorted(shared)}
    return MeshArrays(
        vertices=np.concatenate(vertices).astype(np.float32),
        faces=np.concatenate(faces).astype(np.int32),
        face_object_ids=np.concatenate(ids),
        face_colors=np.concatenate(fcols).astype(np.uint8) if any_face else None,
        vertex_colors=np.concatenate(vcols).astype(np.uint8) if any_vertex else None,
        uv=np.concatenate(uvs).astype(np.float32) if any_texture else None,
        face_material=np.concatenate(materials) if any_texture else None,
        textures=tuple(textures),
        face_attributes=face_attributes,
        geometry_names=tuple(p.name for p in parts),
        face_geometry=np.concatenate(geometry),
    )


def _replace_vertices(arrays: MeshArrays, vertices: np.ndarray) -> MeshArrays:
    from dataclasses import replace

    return replace(arrays, vertices=vertices)


def triangle_normals_and_areas(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(m, 3, 3) triangles → unit normals (m, 3) by right-hand winding (zero for degenerate
    triangles) and areas (m,), float64."""
    triangles = np.asarray(triangles, np.float64)
    cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    return cross / np.maximum(norm, 1e-12)[:, None], 0.5 * norm


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (m, 3) and areas (m,) of a mesh's faces (see :func:`triangle_normals_and_areas`)."""
    return triangle_normals_and_areas(np.asarray(vertices)[np.asarray(faces)])


def face_centroids(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) float64 centroid of each triangle."""
    return np.asarray(vertices, np.float64)[np.asarray(faces)].mean(axis=1)


def transfer_face_ids(
    source_vertices: np.ndarray,
    source_faces: np.ndarray,
    source_ids: np.ndarray,
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    max_distance: float,
    candidates: int = 8,
) -> np.ndarray:
    """Per-face ids (k,) for the target mesh from the nearest source triangle.

    Used when an annotated mesh (HM3D ``.semantic.glb``, Matterport ``_semantic.ply``)
    shares the surfaces, not the triangulation, of the render mesh. Each target face
    centroid looks at the ``candidates`` source faces with the nearest centroids
    and takes the id of the one whose triangle is closest (exact point-triangle
    distance); farther than ``max_distance`` gives -1. Identical meshes copy the ids.
    """
    from scipy.spatial import cKDTree
    from trimesh.triangles import closest_point

    source_ids = np.asarray(source_ids, np.int32)
    if len(target_faces) == 0:
        return np.zeros(0, np.int32)
    if len(source_faces) == 0:
        return np.full(len(target_faces), -1, np.int32)
    same_faces = np.shape(source_faces) == np.shape(target_faces) and np.array_equal(source_faces, target_faces)
    if same_faces and np.shape(source_vertices) == np.shape(target_vertices):
        if np.allclose(source_vertices, target_vertices):
            return source_ids.copy()
    triangles = np.asarray(source_vertices, np.float64)[np.asarray(source_faces)]
    queries = face_centroids(target_vertices, target_faces)
    k = min(candidates, len(source_faces))
    _, nearest = cKDTree(triangles.mean(axis=1)).query(queries, k=k)
    nearest = nearest.reshape(len(queries), k)
    distance = np.empty(nearest.shape)
    for j in range(k):
        points = closest_point(triangles[nearest[:, j]], queries)
        distance[:, j] = np.linalg.norm(points - queries, axis=1)
    best = np.argmin(distance, axis=1)
    rows = np.arange(len(queries))
    return np.where(distance[rows, best] <= max_distance, source_ids[nearest[rows, best]], -1).astype(np.int32)
