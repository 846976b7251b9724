"""Writers of tiny scene files in the real formats (Matterport3D, HM3D, ProcTHOR).

Each writer builds a small, known layout so tests can check that loaders put
regions, doors, objects and levels where the layout says.

Matterport layout (Z-up, as in ``.house`` files), three regions on two levels:

- level 0 (floor z = 0): region 0 bedroom x∈[0, 4], y∈[0, 3]; region 1 kitchen
  x∈[4, 8], y∈[0, 3]; portal 0 between them in the plane x = 4, y∈[1, 2];
- level 1 (floor z = 3): region 2 hallway x∈[0, 4], y∈[0, 3];
- object 0 "chair" (mpcat40 chair) centred at MP3D (1, 2, 0.5) in region 0,
  object 1 "kitchen counter" centred at (6, 1, 0.45) in region 1.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

MP3D_CHAIR_CENTRE = (1.0, 2.0, 0.5)
MP3D_CHAIR_RADII = (0.3, 0.2, 0.5)
MP3D_COUNTER_CENTRE = (6.0, 1.0, 0.45)
MP3D_COUNTER_RADII = (0.5, 0.3, 0.45)
MP3D_SEGMENTS = {0: 11, 1: 12}
"""Object index → the PLY segment id its faces carry (E records map it back)."""
MP3D_FLOOR_SEGMENT = 99
"""Segment id of the floor faces, which no E record names (structure, id -1)."""


# -- PLY -----------------------------------------------------------------------------


def write_ply(
    path: Path,
    vertices: np.ndarray,
    faces: np.ndarray,
    vertex_colors: np.ndarray | None = None,
    face_properties: dict[str, np.ndarray] | None = None,
) -> Path:
    """An ASCII PLY with optional vertex colours and int face properties (Matterport style)."""
    vertices, faces = np.asarray(vertices, float), np.asarray(faces, int)
    face_properties = face_properties or {}
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}"]
    lines += [f"property float {a}" for a in "xyz"]
    if vertex_colors is not None:
        lines += [f"property uchar {c}" for c in ("red", "green", "blue")]
    lines += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    lines += [f"property int {name}" for name in face_properties]
    lines.append("end_header")
    for i, v in enumerate(vertices):
        extra = [] if vertex_colors is None else [str(int(c)) for c in vertex_colors[i][:3]]
        lines.append(" ".join([f"{x:.6f}" for x in v] + extra))
    for i, f in enumerate(faces):
        lines.append(" ".join(["3", *map(str, f), *(str(int(v[i])) for v in face_properties.values())]))
    path.write_text("\n".join(lines) + "\n")
    return path


def _box_z_up(centre, radii) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=2 * np.asarray(radii, float), transform=trimesh.transformations.translation_matrix(centre))


def _quad_z_up(x0, y0, x1, y1, z) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)
    return vertices, np.array([[0, 1, 2], [0, 2, 3]])  # counter-clockwise seen from +z: faces up


# -- Matterport3D ------------------------------------------------------------------------


def mp3d_house_text(name: str = "scan") -> str:
    """The ``.house`` text of the layout in the module docstring (ASCII 1.1, Z-up)."""
    regions = [  # index, level, label, box
        (0, 0, "b", (0, 0, 0, 4, 3, 2.5)),
        (1, 0, "k", (4, 0, 0, 8, 3, 2.5)),
        (2, 1, "h", (0, 0, 3, 4, 3, 5.5)),
    ]
    rows = ["ASCII 1.1"]
    rows.append(f"H  {name} house  2 1 12 3 2 2 2 3 1 2  0 0 0 0 0  0 0 0 8 3 5.5  0 0 0 0 0")
    rows.append("L  0 2 -  4 1.5 0  0 0 0 8 3 2.5  0 0 0 0 0")
    rows.append("L  1 1 -  2 1.5 3  0 0 3 4 3 5.5  0 0 0 0 0")
    for index, level, label, box in regions:
        centre = ((box[0] + box[3]) / 2, (box[1] + box[4]) / 2, box[2])
        rows.append(f"R  {index} {level} 0 0 {label}  {centre[0]} {centre[1]} {centre[2]}  {' '.join(map(str, box))}  2.5  0 0 0 0")
    rows.append("P  0 0 1 -  3.95 1 0 4.05 2 2  0 0 0 0")
    for index, _, _, box in regions:
        rows.append(f"S  {index} {index} 0 f  {(box[0] + box[3]) / 2} 1.5 {box[2]}  0 0 1  {' '.join(map(str, box[:3]))} {box[3]} {box[4]} {box[2]}  0 0 0 0 0")
    vertex = 0
    for index, _, _, box in regions:
        for x, y in ((box[0], box[1]), (box[3], box[1]), (box[3], box[4]), (box[0], box[4])):
            rows.append(f"V  {vertex} {index} -  {x} {y} {box[2]}  0 0 1  0 0 0")
            vertex += 1
    rows.append("P  pano0 0 0 0  1 1 1.5  0 0 0 0 0")  # a panorama record, not a portal
    rows.append("I  0 0 img0 0 0 " + " ".join(["1"] * 25) + "  0 0 0 0 0")
    rows.append("C  0 3 chair 3 chair  0 0 0 0 0")
    rows.append("C  1 26 kitchen#counter 26 counter  0 0 0 0 0")
    for index, region, category, centre, radii in (
        (0, 0, 0, MP3D_CHAIR_CENTRE, MP3D_CHAIR_RADII),
        (1, 1, 1, MP3D_COUNTER_CENTRE, MP3D_COUNTER_RADII),
    ):
        rows.append(f"O  {index} {region} {category}  {' '.join(map(str, centre))}  1 0 0  0 1 0  {' '.join(map(str, radii))}  0 0 0 0 0 0 0 0")
    for index, segment in MP3D_SEGMENTS.items():
        rows.append(f"E  {index} {index} {segment} 1.0  0 0 0  0 0 0 1 1 1  0 0 0 0 0")
    return "\n".join(rows) + "\n"


def write_mp3d(folder: Path, name: str = "scan", mesh: str | None = "ply", text: str | None = None) -> Path:
    """``<folder>/<name>.house`` plus a Z-up mesh beside it (``mesh``: "ply", "glb" or None)."""
    folder.mkdir(parents=True, exist_ok=True)
    house = folder / f"{name}.house"
    house.write_text(text if text is not None else mp3d_house_text(name))
    if mesh is None:
        return house
    vertices, faces, segments = [], [], []
    offset = 0
    for x0, y0, x1, y1, z in ((0, 0, 4, 3, 0), (4, 0, 8, 3, 0), (0, 0, 4, 3, 3)):
        v, f = _quad_z_up(x0, y0, x1, y1, z)
        vertices.append(v), faces.append(f + offset), segments.append(np.full(len(f), MP3D_FLOOR_SEGMENT))
        offset += len(v)
    for index, (centre, radii) in enumerate(((MP3D_CHAIR_CENTRE, MP3D_CHAIR_RADII), (MP3D_COUNTER_CENTRE, MP3D_COUNTER_RADII))):
        box = _box_z_up(centre, radii)
        vertices.append(box.vertices), faces.append(box.faces + offset), segments.append(np.full(len(box.faces), MP3D_SEGMENTS[index]))
        offset += len(box.vertices)
    vertices, faces, segments = np.concatenate(vertices), np.concatenate(faces), np.concatenate(segments)
    if mesh == "ply":
        colors = np.tile([200, 180, 160], (len(vertices), 1))
        write_ply(folder / f"{name}.ply", vertices, faces, colors, {"material_id": np.zeros(len(faces)), "segment_id": segments, "category_id": np.zeros(len(faces))})
    elif mesh == "glb":
        trimesh.Trimesh(vertices, faces, process=False).export(folder / f"{name}.glb")
    else:
        raise ValueError(mesh)
    return house


# -- HM3D ----------------------------------------------------------------------------------

HM3D_OBJECTS = (
    # object id, colour, category, region, Y-up box (min, max)
    (1, "FF0000", "floor", 0, ((0.0, -0.05, 0.0), (4.0, 0.0, 3.0))),
    (2, "00FF00", "chair", 0, ((1.0, 0.0, 1.0), (1.5, 0.9, 1.5))),
    (3, "0000FF", "floor", 1, ((4.0, -0.05, 0.0), (7.0, 0.0, 3.0))),
    (4, "FFFF00", "table", 1, ((5.0, 0.0, 1.0), (6.0, 0.8, 2.0))),
    (5, "00FFFF", "floor", 2, ((0.0, 2.95, 0.0), (4.0, 3.0, 3.0))),
)
"""The HM3D fixture: two rooms on the ground floor (regions 0, 1) and one above (region 2)."""
HM3D_LABELS = {0: "bedroom", 1: "dining room"}
"""Region labels written to ``<id>.region_labels.csv`` (region 2 has none)."""


def y_up_to_z_up(points: np.ndarray) -> np.ndarray:
    """Inverse of the loaders' Z-up conversion: +Y up ``(x, y, z)`` → Z-up ``(x, −z, y)``."""
    points = np.asarray(points, float)
    return np.stack([points[:, 0], -points[:, 2], points[:, 1]], axis=1)


def _hm3d_meshes() -> tuple[list[trimesh.Trimesh], list[str]]:
    meshes, colors = [], []
    for _, color, _, _, (lo, hi) in HM3D_OBJECTS:
        lo, hi = np.array(lo), np.array(hi)
        box = trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))
        box.vertices = y_up_to_z_up(box.vertices)  # HM3D files are Z-up
        meshes.append(box.subdivide())  # scanned meshes have small triangles
        colors.append(color)
    return meshes, colors


def write_hm3d(
    folder: Path,
    stem: str = "abc",
    extra_txt_lines: tuple[str, ...] = (),
    labels: bool = True,
    semantic_colors: str = "vertex",
) -> Path:
    """``<stem>.glb`` (render, finer triangulation), ``.semantic.glb``, ``.semantic.txt`` (+ labels csv).

    ``semantic_colors``: how the semantic mesh carries its colours, ``vertex`` or ``texture``.
    """
    folder.mkdir(parents=True, exist_ok=True)
    meshes, colors = _hm3d_meshes()
    semantic = trimesh.Scene()
    render = trimesh.Scene()
    for index, (mesh, color) in enumerate(zip(meshes, colors)):
        rgb = np.array([int(color[i : i + 2], 16) for i in (0, 2, 4)], np.uint8)
        painted = mesh.copy()
        if semantic_colors == "vertex":
            painted.visual = trimesh.visual.ColorVisuals(painted, vertex_colors=np.tile(np.r_[rgb, 255], (len(painted.vertices), 1)))
        else:
            from PIL import Image

            image = Image.fromarray(np.tile(rgb, (4, 4, 1)))
            painted.visual = trimesh.visual.TextureVisuals(uv=np.full((len(painted.vertices), 2), 0.5), image=image)
        semantic.add_geometry(painted, node_name=f"part{index}", geom_name=f"part{index}")
        fine = mesh.subdivide()  # the render mesh: same surfaces, other triangles
        fine.visual = trimesh.visual.ColorVisuals(fine, vertex_colors=np.tile([150, 140, 130, 255], (len(fine.vertices), 1)))
        render.add_geometry(fine, node_name=f"render{index}", geom_name=f"render{index}")
    render.export(folder / f"{stem}.glb")
    semantic.export(folder / f"{stem}.semantic.glb")
    lines = ["HM3D Semantic Annotations"]
    lines += [f'{oid},{color},"{category}",{region}' for oid, color, category, region, _ in HM3D_OBJECTS]
    lines += list(extra_txt_lines)
    (folder / f"{stem}.semantic.txt").write_text("\n".join(lines) + "\n")
    if labels:
        rows = ["region_id,label"] + [f"{r},{label}" for r, label in HM3D_LABELS.items()]
        (folder / f"{stem}.region_labels.csv").write_text("\n".join(rows) + "\n")
    return folder / f"{stem}.glb"


def write_basis_glb(path: Path) -> Path:
    """A GLB whose JSON declares KHR_texture_basisu and a KTX2 image (the textures themselves are fake)."""
    box = trimesh.creation.box()
    data = trimesh.exchange.gltf.export_glb(trimesh.Scene(box))
    length = int.from_bytes(data[12:16], "little")
    document = json.loads(data[20 : 20 + length])
    document["extensionsUsed"] = ["KHR_texture_basisu"]
    document["images"] = [{"mimeType": "image/ktx2", "uri": "texture.ktx2"}]
    chunk = json.dumps(document).encode()
    chunk += b" " * (-len(chunk) % 4)
    rest = data[20 + length :]
    body = len(chunk).to_bytes(4, "little") + b"JSON" + chunk + rest
    path.write_bytes(b"glTF" + (2).to_bytes(4, "little") + (12 + len(body)).to_bytes(4, "little") + body)
    return path


# -- ProcTHOR ------------------------------------------------------------------------------

PROCTHOR_HEIGHT = 2.5
PROCTHOR_DOOR = (1.0, 2.0)  # hole x range along the shared wall, from its polygon[0] at z = 0
PROCTHOR_EXTERIOR_DOOR = (1.5, 2.5)  # along the west wall of room 1 (x = 0), from z = 4


def _wall(wall_id: str, room: str, a, b, height: float = PROCTHOR_HEIGHT) -> dict:
    (ax, az), (bx, bz) = a, b
    return {
        "id": wall_id,
        "roomId": room,
        "polygon": [
            {"x": ax, "y": 0, "z": az}, {"x": bx, "y": 0, "z": bz},
            {"x": ax, "y": height, "z": az}, {"x": bx, "y": height, "z": bz},
        ],
        "material": {"name": "PureWhite", "color": {"r": 0.9, "g": 0.9, "b": 0.85}},
    }  # fmt: skip


def procthor_house() -> dict:
    """Two rooms: room|2 (Kitchen) x∈[0,4], z∈[0,4]; room|3 (Bedroom) x∈[0,4], z∈[4,7].

    A doorway in the shared wall z = 4, x∈[1, 2]; an exterior door in room|3's west
    wall x = 0, z∈[5.5, 6.5]; a window in room|2's east wall; one object with a box
    and one without.
    """
    rooms = [
        {"id": "room|2", "roomType": "Kitchen", "floorMaterial": {"name": "Wood"},
         "floorPolygon": [{"x": 0, "y": 0, "z": 0}, {"x": 0, "y": 0, "z": 4}, {"x": 4, "y": 0, "z": 4}, {"x": 4, "y": 0, "z": 0}]},
        {"id": "room|3", "roomType": "Bedroom", "floorMaterial": {"name": "Carpet"},
         "floorPolygon": [{"x": 0, "y": 0, "z": 4}, {"x": 0, "y": 0, "z": 7}, {"x": 4, "y": 0, "z": 7}, {"x": 4, "y": 0, "z": 4}]},
    ]  # fmt: skip
    walls = [
        _wall("wall|2|0.00|0.00|0.00|4.00", "room|2", (0, 0), (0, 4)),
        _wall("wall|2|0.00|4.00|4.00|4.00", "room|2", (0, 4), (4, 4)),
        _wall("wall|2|4.00|0.00|4.00|4.00", "room|2", (4, 4), (4, 0)),
        _wall("wall|2|0.00|0.00|4.00|0.00", "room|2", (4, 0), (0, 0)),
        _wall("wall|3|0.00|4.00|0.00|7.00", "room|3", (0, 4), (0, 7)),
        _wall("wall|3|0.00|7.00|4.00|7.00", "room|3", (0, 7), (4, 7)),
        _wall("wall|3|4.00|4.00|4.00|7.00", "room|3", (4, 7), (4, 4)),
        _wall("wall|3|0.00|4.00|4.00|4.00", "room|3", (4, 4), (0, 4)),
        _wall("wall|exterior|0.00|4.00|0.00|7.00", "", (0, 7), (0, 4)),
    ]
    doors = [
        {"id": "door|2|3", "assetId": "Doorway_1", "room0": "room|2", "room1": "room|3",
         "wall0": "wall|2|0.00|4.00|4.00|4.00", "wall1": "wall|3|0.00|4.00|4.00|4.00",
         "holePolygon": [{"x": PROCTHOR_DOOR[0], "y": 0, "z": 0}, {"x": PROCTHOR_DOOR[1], "y": 2.1, "z": 0}],
         "assetPosition": {"x": 1.5, "y": 1.05, "z": 0}},
        {"id": "door|1|3", "assetId": "Doorway_2", "room0": "room|3", "room1": "room|3",
         "wall0": "wall|3|0.00|4.00|0.00|7.00", "wall1": "wall|exterior|0.00|4.00|0.00|7.00",
         "holePolygon": [{"x": PROCTHOR_EXTERIOR_DOOR[0], "y": 0, "z": 0}, {"x": PROCTHOR_EXTERIOR_DOOR[1], "y": 2.1, "z": 0}],
         "assetPosition": {"x": 2.0, "y": 1.05, "z": 0}},
    ]  # fmt: skip
    windows = [
        {"id": "window|2|0", "assetId": "Window_1", "room0": "room|2", "room1": "room|2",
         "wall0": "wall|2|4.00|0.00|4.00|4.00", "wall1": "wall|exterior|4.00|0.00|4.00|4.00",
         "holePolygon": [{"x": 1.0, "y": 1.0, "z": 0}, {"x": 2.0, "y": 1.8, "z": 0}]},
    ]  # fmt: skip
    objects = [
        {"id": "Fridge|2|0", "assetId": "Fridge_1", "position": {"x": 3.5, "y": 0.9, "z": 0.5},
         "axisAlignedBoundingBox": {"center": {"x": 3.5, "y": 0.9, "z": 0.5}, "size": {"x": 0.8, "y": 1.8, "z": 0.7}},
         "children": [{"id": "Apple|2|1", "assetId": "Apple_1", "position": {"x": 3.5, "y": 1.85, "z": 0.5}}]},
    ]  # fmt: skip
    return {"rooms": rooms, "walls": walls, "doors": doors, "windows": windows, "objects": objects,
            "proceduralParameters": {"ceilingMaterial": {"name": "PureWhite", "color": {"r": 1, "g": 1, "b": 1}}},
            "metadata": {"schema": "1.0.0"}}  # fmt: skip


def write_procthor(path: Path, house: dict | None = None) -> Path:
    """A ProcTHOR house JSON (default: :func:`procthor_house`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(procthor_house() if house is None else house, indent=1))
    return path
