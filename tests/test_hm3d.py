import numpy as np
import pytest
import trimesh

import formats
from a2data.errors import SceneError
from a2data.scenes import load_scene, parse_uri
from a2data.scenes.meshio import read_mesh_arrays, transfer_face_ids, z_up_to_y_up


@pytest.fixture(scope="module")
def hm3d_glb(tmp_path_factory):
    return formats.write_hm3d(tmp_path_factory.mktemp("hm3d") / "00800-abc")


def test_uri_picks_hm3d_and_objects_match_their_colours(hm3d_glb):
    assert parse_uri(str(hm3d_glb)).scheme == "hm3d"
    scene = load_scene(str(hm3d_glb))
    assert scene.source == "hm3d" and scene.scene_id == "abc" and scene.uri == str(hm3d_glb)
    expected = {oid: (category, region, box) for oid, _, category, region, box in formats.HM3D_OBJECTS}
    assert sorted(o.id for o in scene.objects) == sorted(expected)
    for obj in scene.objects:
        category, region, (lo, hi) = expected[obj.id]
        assert (obj.category, obj.region_id) == (category, region)
        # the files are Z-up; boxes come back in the +Y-up layout they were made from
        np.testing.assert_allclose(obj.aabb_min, lo, atol=1e-5)
        np.testing.assert_allclose(obj.aabb_max, hi, atol=1e-5)


def test_regions_labels_polygons_and_levels(hm3d_glb):
    scene = load_scene(str(hm3d_glb))
    assert [(r.id, r.label, r.level) for r in scene.regions] == [(0, "bedroom", 0), (1, "dining room", 0), (2, "region_2", 1)]
    assert [(lv.index, lv.floor_y) for lv in scene.levels] == [(0, pytest.approx(0.0)), (1, pytest.approx(3.0))]
    footprints = {0: (0, 4, 0, 3), 1: (4, 7, 0, 3), 2: (0, 4, 0, 3)}
    for region in scene.regions:
        x0, x1, z0, z1 = footprints[region.id]
        poly = region.floor_polygon
        assert poly is not None
        np.testing.assert_allclose([poly[:, 0].min(), poly[:, 0].max(), poly[:, 1].min(), poly[:, 1].max()],
                                   [x0, x1, z0, z1], atol=0.051)  # fmt: skip
        area = 0.5 * abs(np.dot(poly[:, 0], np.roll(poly[:, 1], -1)) - np.dot(poly[:, 1], np.roll(poly[:, 0], -1)))
        assert area == pytest.approx((x1 - x0) * (z1 - z0), rel=0.05)
        np.testing.assert_allclose(region.aabb_min[[0, 2]], [x0, z0], atol=1e-5)
        np.testing.assert_allclose(region.aabb_max[[0, 2]], [x1, z1], atol=1e-5)
    assert scene.region(0).aabb_max[1] == pytest.approx(0.9)  # the chair is the tallest object in it


def test_render_faces_take_ids_of_the_semantic_surface_they_lie_on(hm3d_glb):
    scene = load_scene(str(hm3d_glb))
    arrays = read_mesh_arrays(hm3d_glb, up="z")
    part = np.array([int(name.removeprefix("render")) for name in arrays.geometry_names])[arrays.face_geometry]
    expected = np.array([row[0] for row in formats.HM3D_OBJECTS])[part]
    # faces on surfaces two objects share (a chair standing on the floor) may go either way
    assert (scene.face_object_ids == expected).mean() > 0.9
    assert scene.vertex_colors is not None and (scene.vertex_colors == [150, 140, 130]).all()


def test_textured_semantic_mesh_reads_the_same(tmp_path, hm3d_glb):
    glb = formats.write_hm3d(tmp_path, semantic_colors="texture")
    textured, painted = load_scene(str(glb)), load_scene(str(hm3d_glb))
    assert [(o.id, o.category) for o in textured.objects] == [(o.id, o.category) for o in painted.objects]
    for a, b in zip(textured.objects, painted.objects):
        np.testing.assert_allclose(a.aabb_min, b.aabb_min, atol=1e-6)


def test_missing_colour_names_txt_line_and_colour(tmp_path):
    glb = formats.write_hm3d(tmp_path, extra_txt_lines=('9,123456,"lamp",0',))
    with pytest.raises(SceneError) as error:
        load_scene(str(glb))
    message = str(error.value)
    line = len(formats.HM3D_OBJECTS) + 2
    assert "abc.semantic.txt" in message and f"line {line}" in message and "123456" in message


def test_malformed_txt_lines(tmp_path):
    glb = formats.write_hm3d(tmp_path / "a", extra_txt_lines=('9,12345G,"lamp",0',))
    with pytest.raises(SceneError, match=r"line 7: field colour must be 6 hex digits"):
        load_scene(str(glb))
    glb = formats.write_hm3d(tmp_path / "b", extra_txt_lines=('9,123456,"lamp"',))
    with pytest.raises(SceneError, match=r"line 7: expected 4 fields"):
        load_scene(str(glb))


def test_basis_glb_is_refused_with_the_plain_file_named(tmp_path):
    glb = formats.write_hm3d(tmp_path)
    basis = formats.write_basis_glb(tmp_path / "abc.basis.glb")
    with pytest.raises(SceneError, match=r"Basis-compressed textures .* use the plain abc.glb instead"):
        load_scene(str(basis))
    # the same file under a plain name is caught by its glTF extensions
    disguised = formats.write_basis_glb(tmp_path / "other.glb")
    with pytest.raises(SceneError, match=r"KHR_texture_basisu"):
        read_mesh_arrays(disguised)
    glb.unlink()
    with pytest.raises(SceneError, match=r"use the plain abc.glb"):
        load_scene(f"hm3d:{tmp_path / 'abc.semantic.glb'}")


def test_mesh_arrays_from_a_scene_graph(tmp_path):
    from PIL import Image

    textured = trimesh.creation.box()
    image = Image.fromarray(np.full((2, 2, 3), 77, np.uint8))
    textured.visual = trimesh.visual.TextureVisuals(uv=np.full((len(textured.vertices), 2), 0.5), image=image)
    painted = trimesh.creation.box()
    painted.visual.vertex_colors = [255, 0, 0, 255]
    graph = trimesh.Scene()
    graph.add_geometry(textured, node_name="object_7_chair", transform=trimesh.transformations.translation_matrix([0, 0, 3]))
    graph.add_geometry(painted, node_name="wall")
    path = tmp_path / "graph.glb"
    graph.export(path)
    arrays = read_mesh_arrays(path, up="z")
    by_name = dict(zip(arrays.geometry_names, range(len(arrays.geometry_names))))
    chair = arrays.face_geometry == by_name["object_7_chair"]
    assert (arrays.face_object_ids[chair] == 7).all() and (arrays.face_object_ids[~chair] == -1).all()
    assert len(arrays.textures) == 1 and (arrays.face_material[chair] == 0).all() and (arrays.face_material[~chair] == -1).all()
    rgb = arrays.face_rgb()
    assert (rgb[chair] == 77).all() and (rgb[~chair] == [255, 0, 0]).all()
    # the node's +3 z translation, then Z-up → Y-up: the chair box centre lands at (0, 3, 0)
    centre = arrays.vertices[arrays.faces[chair]].reshape(-1, 3).mean(axis=0)
    np.testing.assert_allclose(centre, z_up_to_y_up(np.array([0.0, 0.0, 3.0])), atol=1e-6)


def test_transfer_face_ids_copies_identical_meshes_and_gates_by_distance():
    box = trimesh.creation.box()
    ids = np.arange(len(box.faces))
    np.testing.assert_array_equal(transfer_face_ids(box.vertices, box.faces, ids, box.vertices, box.faces, 0.01), ids)
    far = box.vertices + [10, 0, 0]
    assert (transfer_face_ids(box.vertices, box.faces, ids, far, box.faces, 0.01) == -1).all()
