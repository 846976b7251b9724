import numpy as np
import pytest

import formats
from a2data.errors import SceneError
from a2data.scenes import load_scene
from a2data.scenes.mp3d import parse_house


def to_habitat(point):
    x, y, z = point
    return np.array([x, z, -y])


@pytest.fixture
def house(tmp_path):
    return formats.write_mp3d(tmp_path / "scan")


def test_regions_levels_and_labels(house):
    scene = load_scene(str(house))
    assert scene.source == "mp3d" and scene.scene_id == "scan" and scene.uri == str(house)
    assert [(r.id, r.label, r.level) for r in scene.regions] == [(0, "bedroom", 0), (1, "kitchen", 0), (2, "hallway", 1)]
    assert [(lv.index, lv.floor_y) for lv in scene.levels] == [(0, 0.0), (1, 3.0)]
    # MP3D box x∈[0,4], y∈[0,3], z∈[0,2.5] → x∈[0,4], y∈[0,2.5], z∈[−3,0]
    bedroom = scene.region(0)
    np.testing.assert_allclose(bedroom.aabb_min, [0, 0, -3])
    np.testing.assert_allclose(bedroom.aabb_max, [4, 2.5, 0])
    np.testing.assert_allclose(scene.region(2).aabb_min, [0, 3, -3])
    # floor polygon from the S / V records, in x-z = (x_mp, −y_mp)
    poly = scene.region(1).floor_polygon
    np.testing.assert_allclose(sorted(map(tuple, poly)), [(4, -3), (4, 0), (8, -3), (8, 0)], atol=1e-9)
    for region in scene.regions:
        x, z = region.floor_polygon.T
        assert region.aabb_min[0] <= x.min() and x.max() <= region.aabb_max[0]
        assert region.aabb_min[2] <= z.min() and z.max() <= region.aabb_max[2]


def test_portal_becomes_a_door_and_panorama_records_are_not_portals(house):
    scene = load_scene(str(house))
    assert len(scene.doors) == 1  # the file also has a panorama "P" record
    door = scene.doors[0]
    assert door.region_ids == (0, 1)
    # portal box x∈[3.95,4.05], y∈[1,2], z∈[0,2] → centre (4, 0, −1.5) at its bottom
    np.testing.assert_allclose(door.center, [4.0, 0.0, -1.5])
    assert door.width == pytest.approx(np.hypot(0.1, 1.0))


def test_objects_land_at_converted_points(house):
    scene = load_scene(str(house))
    chair, counter = scene.objects
    assert (chair.id, chair.category, chair.region_id) == (0, "chair", 0)
    assert counter.category == "kitchen counter"  # '#' stands for a space in category names
    centre = (chair.aabb_min + chair.aabb_max) / 2
    np.testing.assert_allclose(centre, to_habitat(formats.MP3D_CHAIR_CENTRE))
    rx, ry, rz = formats.MP3D_CHAIR_RADII
    np.testing.assert_allclose(chair.aabb_max - chair.aabb_min, [2 * rx, 2 * rz, 2 * ry])
    mpcat = load_scene(f"{house}?categories=mpcat40")
    assert [o.category for o in mpcat.objects] == ["chair", "counter"]


def test_mesh_is_converted_and_faces_get_object_ids_from_segments(house):
    scene = load_scene(str(house))
    assert scene.vertex_colors is not None
    np.testing.assert_allclose(scene.bounds, [[0, 0, -3], [8, 3, 0]], atol=1e-6)
    for obj in scene.objects:
        faces = np.flatnonzero(scene.face_object_ids == obj.id)
        assert len(faces) == 12
        points = scene.vertices[scene.faces[faces]].reshape(-1, 3)
        np.testing.assert_allclose(points.min(axis=0), obj.aabb_min, atol=1e-5)
        np.testing.assert_allclose(points.max(axis=0), obj.aabb_max, atol=1e-5)
    # floor faces carry a segment no E record names → structure
    floors = scene.faces[scene.face_object_ids == -1]
    assert len(floors) == 6 and np.allclose(np.ptp(scene.vertices[floors][..., 1], axis=1), 0)


def test_glb_mesh_takes_object_ids_from_semantic_ply(tmp_path):
    house = formats.write_mp3d(tmp_path, mesh="glb")
    plain = load_scene(str(house))
    assert (plain.face_object_ids == -1).all()
    # habitat's <scan>_semantic.ply: same surfaces, an object_id per face
    mesh = plain.to_trimesh()
    centres = mesh.triangles_center
    chair = to_habitat(formats.MP3D_CHAIR_CENTRE)
    ids = np.where(np.linalg.norm(centres - chair, axis=1) < 1.0, 0, -1)
    back = np.stack([mesh.vertices[:, 0], -mesh.vertices[:, 2], mesh.vertices[:, 1]], axis=1)  # to Z-up
    formats.write_ply(tmp_path / "scan_semantic.ply", back, mesh.faces, face_properties={"object_id": ids})
    scene = load_scene(str(house))
    np.testing.assert_array_equal(scene.face_object_ids, ids)


def test_short_line_names_file_line_record_and_field(tmp_path):
    lines = formats.mp3d_house_text().splitlines()
    number = next(i for i, line in enumerate(lines) if line.startswith("R  1 "))
    lines[number] = " ".join(lines[number].split()[:10])  # 'R' and 9 fields: cut before 'ylo'
    house = formats.write_mp3d(tmp_path, text="\n".join(lines) + "\n")
    with pytest.raises(SceneError) as error:
        load_scene(str(house))
    message = str(error.value)
    assert str(house) in message and f"line {number + 1}" in message
    assert "R record has 9 fields" in message and "field 10 'ylo'" in message


def test_bad_number_and_bad_label_name_the_field(tmp_path):
    lines = formats.mp3d_house_text().splitlines()
    number = next(i for i, line in enumerate(lines) if line.startswith("O  0 "))
    tokens = lines[number].split()
    tokens[4] = "one"  # px
    lines[number] = " ".join(tokens)
    with pytest.raises(SceneError, match=rf"line {number + 1}: O record field 'px' must be a number, got 'one'"):
        parse_house(formats.write_mp3d(tmp_path / "a", text="\n".join(lines) + "\n", mesh=None))
    lines = formats.mp3d_house_text().replace("R  0 0 0 0 b", "R  0 0 0 0 q").splitlines()
    with pytest.raises(SceneError, match=r"R record field 'label' is 'q'"):
        parse_house(formats.write_mp3d(tmp_path / "b", text="\n".join(lines) + "\n", mesh=None))


def test_not_a_house_file(tmp_path):
    house = formats.write_mp3d(tmp_path, text="PLY 1.0\n", mesh=None)
    with pytest.raises(SceneError, match=r"line 1: expected 'ASCII 1.1'"):
        load_scene(str(house))


def test_missing_mesh_and_basis_only_mesh(tmp_path):
    house = formats.write_mp3d(tmp_path, mesh=None)
    with pytest.raises(SceneError, match=r"no mesh beside the .house file; looked for scan.glb, scan.obj, scan.ply"):
        load_scene(str(house))
    formats.write_basis_glb(tmp_path / "scan.basis.glb")
    with pytest.raises(SceneError, match=r"Basis-compressed .* use the plain scan.glb"):
        load_scene(str(house))
