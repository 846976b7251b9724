"""Properties of generated houses (a2data.scenes.procedural), checked on real houses."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from collections import deque
from dataclasses import replace

import cv2
import numpy as np
import pytest

from a2data.errors import InputError, SceneError
from a2data.scenes import load_scene, parse_uri, scenes_equal
from a2data.polygons import signed_area
from a2data.scenes.furniture import CATEGORY_COLOURS
from a2data.scenes.materials import triangle_normals
from a2data.scenes.procedural import ProceduralConfig, RealLayoutConfig, generate_house, load

SEEDS = range(10)
CONFIG = ProceduralConfig()
STRUCTURE = {"wall", "floor", "ceiling"}
TOL = 1e-4  # float32 vertices


@pytest.fixture(scope="module")
def houses():
    return {seed: generate_house(seed) for seed in SEEDS}


@pytest.fixture(scope="module")
def two_storey():
    return load(parse_uri("procedural:4?floors=2"))


def furniture(scene):
    return [o for o in scene.objects if o.category not in STRUCTURE]


def door_axis(scene, door) -> int:
    """0 when the door's wall runs along x, 1 along z (from the edge of the room outline it lies on)."""
    poly = scene.region(door.region_ids[0]).floor_polygon
    p, q = poly, np.roll(poly, -1, axis=0)
    c = door.center[[0, 2]]
    for a, b in zip(p, q):
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        if np.all(c >= lo - TOL) and np.all(c <= hi + TOL):
            return 0 if abs(a[1] - b[1]) < TOL else 1
    raise AssertionError(f"door at {door.center} is on no edge of region {door.region_ids[0]}")


def test_room_counts_and_region_ids(houses):
    for scene in houses.values():
        assert CONFIG.rooms[0] <= len(scene.regions) <= CONFIG.rooms[1]
        assert [r.id for r in scene.regions] == list(range(len(scene.regions)))
        assert {r.label for r in scene.regions} <= {"living room", "kitchen", "dining room", "bedroom", "office",
                                                    "bathroom", "laundry", "closet", "hallway"}  # fmt: skip
    labels = {r.label for s in houses.values() for r in s.regions}
    assert {"living room", "kitchen", "bedroom", "bathroom", "hallway"} <= labels


def test_polygons_on_centrelines_ccw_and_tiling_the_footprint(houses):
    for scene in houses.values():
        total = 0.0
        for region in scene.regions:
            poly = region.floor_polygon
            assert len(poly) in (4, 6)
            step = np.roll(poly, -1, axis=0) - poly
            assert np.all(np.min(np.abs(step), axis=1) < 1e-9), "edges are axis-aligned"
            area = signed_area(poly)
            assert area > 0, "counter-clockwise in x-z"
            np.testing.assert_allclose(region.aabb_min[[0, 2]], poly.min(axis=0))
            np.testing.assert_allclose(region.aabb_max[[0, 2]], poly.max(axis=0))
            assert region.aabb_max[1] - region.aabb_min[1] == pytest.approx(scene.metadata["wall_height"])
            total += area
        # Rooms tile the footprint: their areas add up to the floor slabs' top area.
        tri = scene.vertices[scene.faces].astype(np.float64)
        floors = np.isin(scene.face_object_ids, [o.id for o in scene.objects if o.category == "floor"])
        up = triangle_normals(tri)[:, 1] > 0.9
        top_area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)[floors & up].sum()
        assert top_area == pytest.approx(total, rel=1e-4)


def test_some_rooms_are_l_shaped(houses):
    ratios = [
        signed_area(r.floor_polygon) / np.prod(r.floor_polygon.max(axis=0) - r.floor_polygon.min(axis=0))
        for s in houses.values()
        for r in s.regions
    ]
    assert min(ratios) < 0.9
    assert sum(ratio < 0.9 for ratio in ratios) >= 3


def test_doors_join_two_rooms_with_valid_widths(houses):
    open_plan = 0
    for scene in houses.values():
        ids = {r.id for r in scene.regions}
        assert scene.doors
        for door in scene.doors:
            a, b = door.region_ids
            assert len(door.region_ids) == 2 and a != b and {a, b} <= ids
            assert scene.region(a).level == scene.region(b).level
            assert door.center[1] == scene.levels[scene.region(a).level].floor_y
            lo, hi = CONFIG.door_width
            assert lo - 1e-9 <= door.width <= hi + 1e-9 or door.width >= CONFIG.open_plan_min_width
            open_plan += door.width >= CONFIG.open_plan_min_width
            door_axis(scene, door)  # on an edge of room a ...
            door_axis(scene, replace(door, region_ids=(b, a)))  # ... and of room b
    assert open_plan >= 1


def test_every_room_reachable_through_doors(houses, two_storey):
    assert_rooms_reachable_through_doors([*houses.values(), two_storey])


def assert_rooms_reachable_through_doors(scenes):
    for scene in scenes:
        for level in scene.levels:
            ids = {r.id for r in scene.regions_on_level(level.index)}
            neighbours = {i: set() for i in ids}
            for door in scene.doors:
                a, b = door.region_ids
                if a in ids:
                    neighbours[a].add(b)
                    neighbours[b].add(a)
            start = min(ids)
            seen, queue = {start}, deque([start])
            while queue:
                for n in neighbours[queue.popleft()] - seen:
                    seen.add(n)
                    queue.append(n)
            assert seen == ids


def test_doors_keep_clear_of_corners_and_junctions(houses):
    for scene in houses.values():
        half = scene.metadata["wall_thickness"] / 2
        for door in scene.doors:
            axis = door_axis(scene, door)
            coord, along = (door.center[2], door.center[0]) if axis == 0 else (door.center[0], door.center[2])
            level = scene.region(door.region_ids[0]).level
            vertices = np.concatenate([r.floor_polygon for r in scene.regions_on_level(level)])
            on_line = np.abs(vertices[:, 1 - axis] - coord) < TOL
            gaps = np.abs(vertices[on_line, axis] - along) - door.width / 2
            assert gaps.min() >= half + CONFIG.corner_clearance - TOL


def test_door_openings_are_cut_through_the_walls(houses):
    scene = houses[0]
    mesh = scene.to_trimesh()
    origins, directions = [], []
    for door in scene.doors:
        axis = door_axis(scene, door)
        normal = np.array([0.0, 0.0, 1.0]) if axis == 0 else np.array([1.0, 0.0, 0.0])
        along = np.array([1.0, 0.0, 0.0]) if axis == 0 else np.array([0.0, 0.0, 1.0])
        for height in (0.3, 1.0, 1.9):
            for offset in (-0.3, 0.0, 0.3):
                origins.append(door.center + [0, height, 0] + offset * door.width * along - 0.5 * normal)
                directions.append(normal)
    hits, rays, _ = mesh.ray.intersects_location(np.array(origins), np.array(directions))
    distance = np.linalg.norm(hits - np.array(origins)[rays], axis=1)
    assert not np.any(distance < 1.0), "a doorway is blocked within 0.5 m of its wall"
    # Control: the same rays shifted to a solid stretch of wall do hit it.
    region = scene.regions[0]
    p, q = region.floor_polygon[0], region.floor_polygon[1]
    mid = (p + q) / 2
    inward = np.array([-(q - p)[1], (q - p)[0]]) / np.linalg.norm(q - p)
    origin = np.array([mid[0] + inward[0], 1.0, mid[1] + inward[1]])
    assert len(mesh.ray.intersects_location([origin], [[-inward[0], 0.0, -inward[1]]])[0]) > 0


def test_walls_thickness_and_height(houses):
    for scene in houses.values():
        t, h = scene.metadata["wall_thickness"], scene.metadata["wall_height"]
        assert CONFIG.wall_thickness[0] <= t <= CONFIG.wall_thickness[1]
        assert CONFIG.wall_height[0] <= h <= CONFIG.wall_height[1]
        (wall,) = [o for o in scene.objects if o.category == "wall"]
        assert wall.aabb_max[1] - wall.aabb_min[1] == pytest.approx(h, abs=TOL)
        outline = np.concatenate([r.floor_polygon for r in scene.regions])
        # Exterior walls reach half a thickness past the centreline outline on every side.
        np.testing.assert_allclose(wall.aabb_max[[0, 2]] - wall.aabb_min[[0, 2]],
                                   outline.max(axis=0) - outline.min(axis=0) + t, atol=TOL)  # fmt: skip


def test_objects_and_face_ids_are_consistent(houses):
    for scene in houses.values():
        assert [o.id for o in scene.objects] == list(range(len(scene.objects)))
        ids = scene.face_object_ids
        assert ids.min() >= 0 and ids.max() < len(scene.objects)
        assert set(np.unique(ids)) == set(range(len(scene.objects))), "every object has faces"
        points = scene.vertices[scene.faces]
        for obj in scene.objects:
            mine = points[ids == obj.id].reshape(-1, 3)
            np.testing.assert_allclose(mine.min(axis=0), obj.aabb_min, atol=TOL)
            np.testing.assert_allclose(mine.max(axis=0), obj.aabb_max, atol=TOL)
        categories = [o.category for o in scene.objects]
        assert categories.count("wall") == len(scene.levels)
        assert categories.count("floor") == categories.count("ceiling") == len(scene.regions)
        for obj in scene.objects:
            if obj.category != "wall":
                assert 0 <= obj.region_id < len(scene.regions)


def test_furniture_stays_in_its_room_and_apart(houses):
    categories = set()
    for scene in houses.values():
        pieces = furniture(scene)
        assert pieces
        for obj in pieces:
            categories.add(obj.category)
            region = scene.region(obj.region_id)
            assert np.all(obj.aabb_min >= region.aabb_min - TOL) and np.all(obj.aabb_max <= region.aabb_max + TOL)
            centre = (obj.aabb_min + obj.aabb_max)[[0, 2]] / 2
            assert cv2.pointPolygonTest(region.floor_polygon.astype(np.float32), tuple(map(float, centre)), False) > 0
        lo = np.array([o.aabb_min for o in pieces])
        hi = np.array([o.aabb_max for o in pieces])
        overlap = np.all(np.minimum(hi[:, None], hi[None]) - np.maximum(lo[:, None], lo[None]) > TOL, axis=2)
        np.fill_diagonal(overlap, False)
        assert not overlap.any(), "furniture boxes intersect"
        for region in scene.regions:
            mine = [o for o in pieces if o.region_id == region.id]
            footprint = sum(np.prod((o.aabb_max - o.aabb_min)[[0, 2]]) for o in mine)
            assert footprint <= CONFIG.furnishing.max_footprint_fraction * signed_area(region.floor_polygon) + TOL
    assert len(categories) >= 12
    assert categories <= set(CATEGORY_COLOURS)


def test_furniture_keeps_doorway_approaches_free(houses):
    depth = CONFIG.doorway_clearance
    for scene in houses.values():
        pieces = furniture(scene)
        lo = np.array([o.aabb_min for o in pieces])[:, [0, 2]]
        hi = np.array([o.aabb_max for o in pieces])[:, [0, 2]]
        for door in scene.doors:
            axis = door_axis(scene, door)
            half = np.array([door.width / 2, depth]) if axis == 0 else np.array([depth, door.width / 2])
            zone_lo, zone_hi = door.center[[0, 2]] - half, door.center[[0, 2]] + half
            same_level = np.abs(np.array([o.aabb_min[1] for o in pieces]) - door.center[1]) < 0.5
            inside = np.all((np.minimum(hi, zone_hi) - np.maximum(lo, zone_lo)) > TOL, axis=1) & same_level
            assert not inside.any(), [pieces[i].category for i in np.flatnonzero(inside)]


def clip_to_band(polygon: np.ndarray, low: float, high: float) -> np.ndarray:
    """The part (k, 3) of a convex 3-D polygon between heights low and high (Sutherland-Hodgman)."""
    for sign, limit in ((1.0, low), (-1.0, high)):
        out = []
        for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
            da, db = sign * (a[1] - limit), sign * (b[1] - limit)
            if da >= 0:
                out.append(a)
            if da * db < 0:
                out.append(a + da / (da - db) * (b - a))
        polygon = np.array(out)
        if len(polygon) == 0:
            return np.zeros((0, 3))
    return polygon


def walkable_grid(scene, level, res=0.05, radius=0.1, body=(0.05, 1.5)):
    """Free cells of a storey from the mesh: inside rooms, away from anything in the agent's body height."""
    floor_y = scene.levels[level].floor_y
    lo = scene.bounds[0, [0, 2]] - 0.5
    shape = np.ceil((scene.bounds[1, [0, 2]] + 0.5 - lo) / res).astype(int)[::-1]
    to_px = lambda xz: np.round((xz - lo) / res * 16).astype(np.int32)  # noqa: E731  (4 fractional bits)
    inside = np.zeros(shape, np.uint8)
    for region in scene.regions_on_level(level):
        cv2.fillPoly(inside, [to_px(region.floor_polygon)], 1, shift=4)
    tri = scene.vertices[scene.faces].astype(np.float64)
    y = tri[:, :, 1]
    low, high = floor_y + body[0], floor_y + body[1]
    body_faces = tri[(y.max(axis=1) > low) & (y.min(axis=1) < high)]
    blocked = np.zeros(shape, np.uint8)
    polys = [to_px(clip_to_band(t, low, high)[:, [0, 2]]) for t in body_faces]
    cv2.fillPoly(blocked, polys, 1, shift=4)
    cv2.polylines(blocked, polys, True, 1, shift=4)
    grow = int(np.ceil(radius / res))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1))
    free = (inside > 0) & (cv2.dilate(blocked, kernel) == 0)
    return free, lo, res


@pytest.mark.parametrize("seed", [0, 3, 8])
def test_furnished_rooms_stay_walkable_and_connected(houses, seed):
    assert_walkable_and_connected(houses[seed])


def assert_walkable_and_connected(scene):
    free, lo, res = walkable_grid(scene, 0)
    _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
    door_cells = [tuple(np.floor((d.center[[2, 0]] - lo[::-1]) / res).astype(int)) for d in scene.doors]
    door_labels = {labels[c] for c in door_cells}
    assert 0 not in door_labels and len(door_labels) == 1, "every doorway is free and joined to every other"
    main = labels == door_labels.pop()
    for region in scene.regions:
        mask = np.zeros(free.shape, np.uint8)
        cv2.fillPoly(mask, [np.round((region.floor_polygon - lo) / res).astype(np.int32)], 1)
        share = (main & (mask > 0)).sum() / (mask > 0).sum()
        assert share > 0.3, f"room {region.id} ({region.label}) is mostly blocked: {share:.2f} walkable"


def test_appearance_textures_uvs_and_colours(houses):
    scene = houses[2]
    m = len(scene.faces)
    assert scene.face_colors.shape == (m, 3) and scene.face_material.shape == (m,)
    assert all(t.shape == (CONFIG.texture_size, CONFIG.texture_size, 3) and t.dtype == np.uint8 for t in scene.textures)
    categories = np.array([o.category for o in scene.objects])[scene.face_object_ids]
    textured = scene.face_material >= 0
    up = triangle_normals(scene.vertices[scene.faces].astype(np.float64))[:, 1] > 0.9
    assert textured[(categories == "floor") & up].all() and textured[categories == "ceiling"].all()
    assert textured[categories == "wall"].mean() > 0.5, "inner wall faces are textured"
    assert not textured[~np.isin(categories, list(STRUCTURE))].any(), "furniture uses flat colours"
    # Box mapping: uv are the two world coordinates orthogonal to the dominant normal axis.
    tri = scene.vertices[scene.faces].astype(np.float64)
    normals = triangle_normals(tri)
    uv = scene.uv[scene.faces]
    up = np.abs(normals[:, 1]) > 0.9
    np.testing.assert_allclose(uv[up], tri[up][:, :, [0, 2]] / CONFIG.texture_tile, atol=1e-5)
    x_facing = np.abs(normals[:, 0]) > 0.9
    np.testing.assert_allclose(uv[x_facing], tri[x_facing][:, :, [2, 1]] / CONFIG.texture_tile, atol=1e-5)
    # Baked shading: floors brighter than walls, walls brighter than ceilings; orientations differ.
    shade = {}
    for cls, name in enumerate(("floor", "ceiling", "+x", "-x", "+z", "-z")):
        shade[name] = scene.textures[cls].mean()
    assert shade["floor"] > max(shade["+x"], shade["+z"]) * 0.9 and shade["ceiling"] < shade["floor"]
    wall_means = [scene.textures[k].mean() for k in range(2, 6)]
    assert len(set(np.round(wall_means, 3))) == 4
    # Textured faces carry the texture's mean colour, so colour-only consumers see the same.
    k = np.flatnonzero(textured)[0]
    np.testing.assert_allclose(scene.face_colors[k], scene.textures[scene.face_material[k]].reshape(-1, 3).mean(axis=0), atol=0.51)


def scene_digest(scene) -> str:
    h = hashlib.sha256()
    for array in (scene.vertices, scene.faces, scene.face_object_ids, scene.face_colors, scene.uv, scene.face_material, *scene.textures):
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()


def test_same_seed_same_house_also_in_another_process(houses):
    assert scenes_equal(generate_house(3), houses[3])
    assert not scenes_equal(houses[3], houses[4])
    code = "from a2data.scenes.procedural import generate_house; import tests.test_procedural as t; print(t.scene_digest(generate_house(3)))"
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert other == scene_digest(houses[3])


def test_furniture_off_keeps_layout_and_textures(houses):
    bare = generate_house(0, replace(CONFIG, furniture=False))
    assert not furniture(bare)
    house = houses[0]
    assert [r.floor_polygon.tolist() for r in bare.regions] == [r.floor_polygon.tolist() for r in house.regions]
    assert [d.center.tolist() for d in bare.doors] == [d.center.tolist() for d in house.doors]
    assert all(np.array_equal(a, b) for a, b in zip(bare.textures, house.textures))


def test_two_storeys(two_storey):
    scene = two_storey
    h, slab = scene.metadata["wall_height"], scene.metadata["slab_thickness"]
    assert [lv.index for lv in scene.levels] == [0, 1]
    assert scene.levels[0].floor_y == 0.0 and scene.levels[1].floor_y == pytest.approx(h + slab)
    for level in scene.levels:
        regions = scene.regions_on_level(level.index)
        assert CONFIG.rooms[0] <= len(regions) <= CONFIG.rooms[1]
        assert all(r.aabb_min[1] == pytest.approx(level.floor_y) for r in regions)
        assert any(scene.region(d.region_ids[0]).level == level.index for d in scene.doors)
        floors = [o for o in scene.objects if o.category == "floor" and scene.region(o.region_id).level == level.index]
        assert all(o.aabb_max[1] == pytest.approx(level.floor_y, abs=TOL) for o in floors)
    free, _, _ = walkable_grid(scene, 1)
    assert free.sum() * 0.05**2 > 10.0


def test_uri_options_and_identity():
    uri = parse_uri("procedural:5?rooms=8&furniture=0&ceilings=no")
    scene = load_scene(uri)
    assert len(scene.regions) == 8 and not furniture(scene)
    assert "ceiling" not in {o.category for o in scene.objects}
    assert scene.scene_id == uri.scene_id and scene.source == "procedural" and scene.uri == uri.text
    assert scene.metadata["generator"] == "procedural" and scene.metadata["seed"] == 5
    assert scene.metadata["config"]["rooms"] == (8, 8) and scene.metadata["config"]["furniture"] is False


@pytest.mark.parametrize(
    "query, option",
    [("colour=red", "colour"), ("rooms=many", "rooms"), ("rooms=0", "rooms"), ("rooms=9-4", "rooms"),
     ("floors=0", "floors"), ("furniture=maybe", "furniture"), ("open_plan=2", "open_plan"), ("layout=fancy", "layout")],
)  # fmt: skip
def test_bad_options_name_uri_and_option(query, option):
    text = f"procedural:1?{query}"
    with pytest.raises(SceneError) as error:
        load(parse_uri(text))
    message = str(error.value)
    assert text in message and option in message and "expected" in message


@pytest.mark.parametrize("seed", ["-1", "1_0", "\u0663", " 3", "+3"])
def test_seeds_other_than_ascii_digits_are_refused(seed):
    with pytest.raises(InputError, match="ASCII digits"):
        load(parse_uri(f"procedural:{seed}"))


@pytest.mark.parametrize("query", ["floors=1000", "floors=1_0", "rooms=\u0663"])
def test_counts_in_options_are_bounded_ascii_numbers(query):
    with pytest.raises(SceneError, match="expected an integer"):
        load(parse_uri(f"procedural:1?{query}"))


def test_stored_furniture_primitives_are_trimeshs_primitives():
    """The stored unit-cube primitives (a2data/scenes/primitives.npz) are trimesh's own box,
    icosphere and cylinders, vertex for vertex and face for face."""
    import trimesh

    from a2data.scenes.furniture import CYLINDER_SECTIONS, SPHERE_SUBDIVISIONS, _unit_soup

    meshes = {
        "box": trimesh.creation.box(),
        "sphere": trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=0.5),
        "cylinder_z": trimesh.creation.cylinder(radius=0.5, height=1.0, sections=CYLINDER_SECTIONS),
    }
    soups = {kind: np.asarray(m.vertices)[np.asarray(m.faces)] + 0.5 for kind, m in meshes.items()}
    cylinder = meshes["cylinder_z"]
    y_up = cylinder.vertices[:, [0, 2, 1]] * np.array([1.0, 1.0, -1.0])  # axis z -> y
    soups["cylinder_y"] = y_up[np.asarray(cylinder.faces)] + 0.5
    for kind, soup in soups.items():
        stored = _unit_soup(kind)
        assert stored.dtype == np.float64 and not stored.flags.writeable
        assert np.array_equal(stored, soup), kind
        assert stored.min() >= 0.0 and stored.max() <= 1.0


# -- layout=real: closets, en-suites, pantries, WCs, doors side by side, L/T hallways ----------------
REAL_SEEDS = range(12)


@pytest.fixture(scope="module")
def real_houses():
    return {seed: load_scene(f"procedural:{seed}?layout=real&furniture=0") for seed in REAL_SEEDS}


def test_layout_option_names_what_it_expects():
    with pytest.raises(SceneError, match=r"layout='fancy' is invalid; expected one of classic, real"):
        load(parse_uri("procedural:1?layout=fancy"))
    assert scenes_equal(load_scene("procedural:3?layout=classic"), generate_house(3))
    assert CONFIG.layout == "classic"
    with pytest.raises(InputError, match="closet_probability must be a probability"):
        RealLayoutConfig(closet_probability=2.0)
    with pytest.raises(InputError, match="pantry_size must hold ranges"):
        RealLayoutConfig(pantry_size=((1.2, 0.8), (0.9, 1.4)))


def test_real_layouts_tile_the_footprint_and_every_room_is_reachable(real_houses):
    for scene in real_houses.values():
        total = 0.0
        for region in scene.regions:
            poly = region.floor_polygon
            step = np.roll(poly, -1, axis=0) - poly
            assert np.all(np.min(np.abs(step), axis=1) < 1e-9) and signed_area(poly) > 0
            total += signed_area(poly)
        tri = scene.vertices[scene.faces].astype(np.float64)
        floors = np.isin(scene.face_object_ids, [o.id for o in scene.objects if o.category == "floor"])
        up = triangle_normals(tri)[:, 1] > 0.9
        top_area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)[floors & up].sum()
        assert top_area == pytest.approx(total, rel=1e-4)
        for door in scene.doors:
            door_axis(scene, door)
            door_axis(scene, replace(door, region_ids=door.region_ids[::-1]))
    assert_rooms_reachable_through_doors([*real_houses.values(), load_scene("procedural:4?layout=real&floors=2")])


@pytest.mark.parametrize("seed", [0, 3])
def test_real_layouts_stay_walkable_and_connected(seed):
    assert_walkable_and_connected(load_scene(f"procedural:{seed}?layout=real"))


def test_real_layouts_have_what_real_homes_have(real_houses):
    labels = {r.label for s in real_houses.values() for r in s.regions}
    assert {"closet", "pantry", "wc", "bathroom", "hallway"} <= labels
    small = two_rooms = side_by_side = corner = branched = 0
    for scene in real_houses.values():
        half = scene.metadata["wall_thickness"] / 2
        rooms_of = {r.id: {other for d in scene.doors if r.id in d.region_ids for other in d.region_ids} - {r.id}
                    for r in scene.regions}
        for region in scene.regions:
            small += signed_area(region.floor_polygon) < 2.0
            two_rooms += region.label == "bathroom" and len(rooms_of[region.id]) >= 2
            branched += region.label == "hallway" and len(region.floor_polygon) > 4
        centres = np.array([d.center[[0, 2]] for d in scene.doors])
        gaps = np.linalg.norm(centres[:, None] - centres[None], axis=2) - [[(a.width + b.width) / 2 for b in scene.doors]
                                                                            for a in scene.doors]
        np.fill_diagonal(gaps, np.inf)
        side_by_side += int(np.sum(gaps < 0.5)) // 2
        for door in scene.doors:
            poly = scene.region(door.region_ids[0]).floor_polygon
            axis = door_axis(scene, door)
            ends = door.center[[0, 2]][axis] + np.array([-1, 1]) * door.width / 2
            corners = poly[np.abs(poly[:, 1 - axis] - door.center[[0, 2]][1 - axis]) < 1e-6][:, axis]
            corner += bool(len(corners)) and np.min(np.abs(ends[:, None] - corners[None])) - half < 0.15
    assert small >= 10 and two_rooms >= 2 and side_by_side >= 2 and corner >= 5 and branched >= 2, \
        (small, two_rooms, side_by_side, corner, branched)
