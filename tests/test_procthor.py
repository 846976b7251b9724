import copy

import numpy as np
import pytest
import trimesh

import formats
from a2data.errors import SceneError
from a2data.scenes import load_scene


@pytest.fixture(scope="module")
def house_path(tmp_path_factory):
    return formats.write_procthor(tmp_path_factory.mktemp("procthor") / "house_7.json")


@pytest.fixture(scope="module")
def scene(house_path):
    return load_scene(str(house_path))


def first_hit(scene, origin, direction) -> float:
    """Distance along a ray to the first face (inf when none)."""
    mesh = trimesh.Trimesh(scene.vertices, scene.faces, process=False)
    locations, _, _ = mesh.ray.intersects_location([origin], [direction])
    if len(locations) == 0:
        return np.inf
    return float(np.min(np.linalg.norm(locations - np.asarray(origin, float), axis=1)))


def test_regions_from_rooms(scene, house_path):
    assert scene.source == "procthor" and scene.scene_id == "house_7" and scene.uri == str(house_path)
    assert [(r.id, r.label, r.level) for r in scene.regions] == [(0, "Kitchen", 0), (1, "Bedroom", 0)]
    assert [(lv.index, lv.floor_y) for lv in scene.levels] == [(0, 0.0)]
    kitchen, bedroom = scene.regions
    np.testing.assert_allclose(kitchen.aabb_min, [0, 0, 0])
    np.testing.assert_allclose(kitchen.aabb_max, [4, formats.PROCTHOR_HEIGHT, 4])
    np.testing.assert_allclose(bedroom.floor_polygon, [[0, 4], [0, 7], [4, 7], [4, 4]])


def test_doors_at_hole_centres_with_region_ids(scene):
    inner, outer = scene.doors
    assert inner.region_ids == (0, 1) and outer.region_ids == (1,)
    np.testing.assert_allclose(inner.center, [np.mean(formats.PROCTHOR_DOOR), 0, 4])
    assert inner.width == pytest.approx(np.diff(formats.PROCTHOR_DOOR)[0])
    # exterior door on the wall x = 0 running z 4 → 7
    np.testing.assert_allclose(outer.center, [0, 0, 4 + np.mean(formats.PROCTHOR_EXTERIOR_DOOR)])


def test_structure_has_floors_walls_ceilings_and_holes(scene):
    mesh = trimesh.Trimesh(scene.vertices, scene.faces, process=False)
    assert mesh.is_watertight
    assert scene.face_colors is not None and (scene.face_object_ids == -1).all()
    # floor top at 0, slab below; ceiling above the 2.5 m walls
    assert first_hit(scene, [2, 1, 2], [0, -1, 0]) == pytest.approx(1.0, abs=1e-6)
    assert first_hit(scene, [2, 1, 2], [0, 1, 0]) == pytest.approx(formats.PROCTHOR_HEIGHT - 1, abs=1e-6)
    half = 0.05  # half the default wall thickness
    # through the doorway in the shared wall z = 4 (x ∈ [1, 2]) nothing is hit before the far wall
    assert first_hit(scene, [1.5, 1.0, 2.0], [0, 0, 1]) == pytest.approx(5 - half, abs=1e-6)
    # beside the doorway the wall stops the ray half a thickness before its plane
    assert first_hit(scene, [3.0, 1.0, 2.0], [0, 0, 1]) == pytest.approx(2 - half, abs=1e-6)
    # above the doorway (hole top 2.1 m) the wall is closed
    assert first_hit(scene, [1.5, 2.3, 2.0], [0, 0, 1]) == pytest.approx(2 - half, abs=1e-6)
    # the window in the east wall x = 4 spans z ∈ [2, 3] (wall runs from z = 4 to 0), y ∈ [1, 1.8]
    assert first_hit(scene, [2.0, 1.4, 2.5], [1, 0, 0]) == np.inf
    assert first_hit(scene, [2.0, 0.5, 2.5], [1, 0, 0]) == pytest.approx(2 - half, abs=1e-6)
    assert first_hit(scene, [2.0, 1.4, 1.5], [1, 0, 0]) == pytest.approx(2 - half, abs=1e-6)


def test_objects_only_where_a_box_is_given(scene):
    assert len(scene.objects) == 1
    fridge = scene.objects[0]
    assert (fridge.category, fridge.region_id) == ("Fridge", 0)
    np.testing.assert_allclose(fridge.aabb_max - fridge.aabb_min, [0.8, 1.8, 0.7])
    assert scene.metadata["objects_without_box"] == 1  # the apple on it


def test_options_and_no_ceilings(house_path):
    scene = load_scene(f"{house_path}?ceilings=0&wall_thickness=0.2")
    assert first_hit(scene, [2, 1, 2], [0, 1, 0]) == np.inf
    assert first_hit(scene, [3.0, 1.0, 2.0], [0, 0, 1]) == pytest.approx(1.9, abs=1e-6)
    with pytest.raises(SceneError, match=r"unknown option 'colour'"):
        load_scene(f"{house_path}?colour=1")


def test_door_with_unknown_room_names_file_door_and_field(tmp_path):
    house = copy.deepcopy(formats.procthor_house())
    house["doors"][0]["room1"] = "room|9"
    path = formats.write_procthor(tmp_path / "bad.json", house)
    with pytest.raises(SceneError) as error:
        load_scene(str(path))
    message = str(error.value)
    assert str(path) in message and "door 'door|2|3'" in message and "'room1'" in message and "room|9" in message


def test_missing_room1_is_an_exterior_door_and_bad_fields_are_named(tmp_path):
    house = copy.deepcopy(formats.procthor_house())
    del house["doors"][1]["room1"]
    scene = load_scene(str(formats.write_procthor(tmp_path / "a.json", house)))
    assert scene.doors[1].region_ids == (1,)
    house["doors"][0]["wall0"] = house["doors"][0]["wall1"] = "wall|nowhere"
    with pytest.raises(SceneError, match=r"door 'door\|2\|3': fields 'wall0' .* name no wall"):
        load_scene(str(formats.write_procthor(tmp_path / "b.json", house)))
    house = copy.deepcopy(formats.procthor_house())
    house["rooms"][1]["floorPolygon"] = house["rooms"][1]["floorPolygon"][:2]
    with pytest.raises(SceneError, match=r"room 'room\|3': field 'floorPolygon' must list at least 3 points"):
        load_scene(str(formats.write_procthor(tmp_path / "c.json", house)))
    (tmp_path / "d.json").write_text('{"rooms": [,]}')
    with pytest.raises(SceneError, match=r"d.json, line 1: not valid JSON"):
        load_scene(str(tmp_path / "d.json"))


def test_hole_on_wall1_runs_the_other_way(tmp_path):
    house = copy.deepcopy(formats.procthor_house())
    door = house["doors"][0]
    door["wall0"] = "wall|missing"  # only wall1 (running x 4 → 0 along z = 4) is known
    scene = load_scene(str(formats.write_procthor(tmp_path / "w1.json", house)))
    np.testing.assert_allclose(scene.doors[0].center, [np.mean(formats.PROCTHOR_DOOR), 0, 4])
