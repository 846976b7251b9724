import numpy as np
import pytest

from a2data.agent import AgentConfig
from a2data.errors import SceneError
from a2data.navmap import NavMapConfig, build_navmaps, find_floor_levels, label_islands, save_navmaps
from a2data.scenes.model import Scene
from scenes import box_room, two_rooms


def _dist_to_boxes(xz, boxes):
    """Distance from x-z points to the union of axis-aligned x-z rectangles."""
    best = np.full(len(xz), np.inf)
    for lo, hi in boxes:
        dx = np.maximum(np.maximum(lo[0] - xz[:, 0], 0), xz[:, 0] - hi[0])
        dz = np.maximum(np.maximum(lo[1] - xz[:, 1], 0), xz[:, 1] - hi[1])
        best = np.minimum(best, np.hypot(dx, dz))
    return best


def test_empty_room_area_is_floor_shrunk_by_radius():
    agent = AgentConfig()
    navmap = build_navmaps(box_room(4.0, 3.0), agent)[0]
    r, res = agent.radius, navmap.resolution
    expected = (4.0 - 2 * r) * (3.0 - 2 * r)
    # to a cell: each side may lose at most one more cell
    lower = (4.0 - 2 * r - 2 * res) * (3.0 - 2 * r - 2 * res)
    assert lower <= navmap.navigable_area <= expected + 1e-9
    assert len(navmap.island_areas) == 1


@pytest.mark.parametrize("resolution", [0.05, 0.1])
def test_navigable_cells_keep_radius_from_walls_and_furniture(resolution):
    agent = AgentConfig()
    furniture = [((1.0, 0.0, 1.0), (1.7, 0.8, 1.4)), ((2.5, 0.0, 0.0), (3.2, 2.0, 0.6))]
    scene = box_room(4.0, 3.0, boxes=tuple(furniture))
    navmap = build_navmaps(scene, agent, NavMapConfig(resolution=resolution))[0]
    xz = navmap.cells_to_xz(np.argwhere(navmap.navigable))
    assert len(xz) > 0
    inner = (xz[:, 0] - 0) >= agent.radius
    inner &= (4.0 - xz[:, 0]) >= agent.radius
    inner &= xz[:, 1] >= agent.radius
    inner &= (3.0 - xz[:, 1]) >= agent.radius
    assert inner.all(), "navigable cell within the radius of a wall"
    footprints = [((lo[0], lo[2]), (hi[0], hi[2])) for lo, hi in furniture]
    assert (_dist_to_boxes(xz, footprints) >= agent.radius).all()


def test_table_with_clearance_below_blocks_and_low_step_does_not():
    # a slab at 0.75 m blocks (not enough clearance), a 0.1 m platform is climbable
    scene = box_room(4.0, 3.0, boxes=(((0.5, 0.7, 0.5), (1.5, 0.75, 1.5)), ((2.5, 0.0, 1.0), (3.5, 0.1, 2.0))))
    navmap = build_navmaps(scene)[0]
    assert not navmap.is_navigable(np.array([[1.0, 1.0]]))[0]
    assert navmap.is_navigable(np.array([[3.0, 1.5]]))[0]
    assert abs(navmap.height_at(np.array([[3.0, 1.5]]))[0] - 0.1) < 1e-3


def test_zero_thickness_wall_splits_islands():
    navmap = build_navmaps(box_room(4.0, 3.0, zero_thickness_wall_x=2.0))[0]
    assert len(navmap.island_areas) == 2
    left, right = navmap.island_of(np.array([[1.0, 1.5], [3.0, 1.5]]))
    assert left != right and left >= 0 and right >= 0


def test_doorway_connects_two_rooms():
    navmap = build_navmaps(two_rooms())[0]
    assert len(navmap.island_areas) == 1
    narrow = build_navmaps(two_rooms(door_width=0.18))[0]
    assert len(narrow.island_areas) == 2  # narrower than the agent's 0.2 m


def test_floor_levels_from_up_facing_area():
    scene = box_room()
    bare = Scene(scene.scene_id, "test", scene.vertices, scene.faces, scene.face_object_ids)
    levels = find_floor_levels(bare)
    assert len(levels) == 1 and abs(levels[0].floor_y) < 1e-6


def test_mesh_without_floor_is_a_scene_error():
    wall = Scene("wall", "test", [[0, 0, 0], [0, 2, 0], [0, 2, 2]], [[0, 1, 2]], [-1])
    with pytest.raises(SceneError, match="no floor"):
        find_floor_levels(wall)


def test_label_islands_orders_by_area():
    grid = np.zeros((10, 10), bool)
    grid[0:2, 0:2] = True
    grid[5:10, 5:10] = True
    labels, areas = label_islands(grid, 1.0)
    assert areas.tolist() == [25.0, 4.0]
    assert labels[6, 6] == 0 and labels[0, 0] == 1 and labels[3, 3] == -1
    labels, areas = label_islands(grid, 1.0, min_area=5.0)
    assert areas.tolist() == [25.0] and labels[0, 0] == -1


def test_save_navmaps_npz(tmp_path):
    navmaps = build_navmaps(box_room())
    save_navmaps(tmp_path / "n.npz", navmaps)
    data = np.load(tmp_path / "n.npz")
    assert np.array_equal(data["level0_navigable"], navmaps[0].navigable)
    assert data["level0_origin"].tolist() == [navmaps[0].x0, navmaps[0].z0]
    assert float(data["level0_resolution"]) == navmaps[0].resolution


def test_one_sided_surface_above_does_not_block():
    """A scan's upper floor is a one-sided, up-facing quad: seen from below it is no solid."""
    import trimesh

    room = box_room(4.0, 3.0)
    quad = trimesh.Trimesh([[0, 2.2, 0], [0, 2.2, 3], [4, 2.2, 3], [4, 2.2, 0]], [[0, 1, 2], [0, 2, 3]])
    assert quad.face_normals[0, 1] > 0.99  # faces up, so the clearance ray meets its back
    vertices = np.vstack([room.vertices, quad.vertices])
    faces = np.vstack([room.faces, quad.faces + len(room.vertices)])
    scene = Scene("upper", "test", vertices, faces, np.r_[room.face_object_ids, [-1, -1]], levels=room.levels)
    covered = build_navmaps(scene)[0]
    assert abs(covered.navigable_area - build_navmaps(room)[0].navigable_area) < 1e-9


def test_clearance_is_the_distance_to_the_nearest_cell_that_is_not_navigable():
    from navgrids import navmap_from_grid, pillar_room

    grid = pillar_room(30, 40, pillar=(10, 16, 12, 20))
    grid[5, 30] = False
    navmap = navmap_from_grid(grid, resolution=0.1)
    rows, cols = np.mgrid[-1 : grid.shape[0] + 1, -1 : grid.shape[1] + 1]
    padded = np.zeros((grid.shape[0] + 2, grid.shape[1] + 2), bool)
    padded[1:-1, 1:-1] = grid
    blocked = np.stack([rows[~padded], cols[~padded]], axis=1)  # off-grid ring included
    for cell in [(1, 1), (5, 29), (20, 5), (13, 11), (12, 25)]:
        expected = np.hypot(*(blocked - np.array(cell)).T).min() * 0.1
        assert navmap.clearance[cell] == pytest.approx(expected, abs=1e-12)
    assert (navmap.clearance[~grid] == 0).all() and (navmap.clearance[grid] >= 0.1 - 1e-12).all()


def test_clearance_field_answers_exactly_as_is_navigable():
    from navgrids import multi_room, navmap_from_grid

    navmap = navmap_from_grid(multi_room(np.random.default_rng(3), 60, 80, 3), x0=-1.3, z0=0.7)
    field = navmap.clearance_field
    rng = np.random.default_rng(0)
    lo, hi = np.array([navmap.x0, navmap.z0]) - 0.2, np.array([navmap.x0, navmap.z0]) + np.array([80, 60]) * 0.05 + 0.2
    starts = rng.uniform(lo, hi, (3000, 2))
    starts[:1000] = navmap.cells_to_xz(np.argwhere(navmap.navigable)[rng.integers(navmap.navigable.sum(), size=1000)])
    deltas = rng.normal(0, 1.0, (3000, 2)) * rng.choice([0.05, 0.3, 2.0], size=(3000, 1))
    deltas[:10] = 0.0  # a segment of length zero
    answers = []
    for (ax, az), (dx, dz), n in zip(starts.tolist(), deltas.tolist(), rng.integers(2, 200, 3000).tolist()):
        fractions = np.linspace(0.0, 1.0, n)
        points = np.array([ax, az]) + np.array([dx, dz]) * fractions[:, None]
        expected = bool(navmap.is_navigable(points).all())
        assert field.samples_free(ax, az, dx, dz, fractions.tolist()) == expected, (ax, az, dx, dz, n)
        answers.append(expected)
    assert 0.2 < np.mean(answers) < 0.8  # both answers are exercised


def test_cross_sections_are_trimeshs_mesh_plane_to_the_bit():
    """a2data.sections.plane_sections against trimesh.intersections.mesh_plane: generated
    houses at every vertex height and between, and random meshes with vertices on the plane
    and within its tolerance (the through-vertex, along-edge and in-plane cases)."""
    import trimesh

    from a2data.scenes import load_scene
    from a2data.sections import plane_sections

    rng = np.random.default_rng(0)
    meshes = []
    for uri in ("procedural:1", "procedural:2?rooms=6&floors=2"):
        scene = load_scene(uri)
        heights = np.concatenate([np.unique(scene.vertices[:, 1])[:25], rng.uniform(0, 5, 10)])
        meshes.append((scene.vertices, scene.faces, heights))
    for _ in range(60):
        vertices = rng.integers(-3, 4, (30, 3)).astype(float) * 0.5
        vertices[rng.random(30) < 0.2, 1] += rng.choice([1e-9, -1e-9, 2e-8, -2e-8])
        meshes.append((vertices, rng.integers(0, 30, (60, 3)), [0.0, 0.5, -0.5]))
    cases = set()
    for vertices, faces, heights in meshes:
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        for y in heights:
            expected = trimesh.intersections.mesh_plane(mesh, plane_normal=[0.0, 1.0, 0.0], plane_origin=[0.0, y, 0.0])
            got = plane_sections(vertices, faces, float(y))
            assert got.shape == expected.shape and np.array_equal(got, expected), y
            on_plane = np.abs(np.asarray(vertices, float)[np.asarray(faces)][..., 1] - y) <= 1e-8
            cases |= set(on_plane.sum(axis=1).tolist())
    assert cases == {0, 1, 2, 3}  # faces with no, one, two and three vertices on a plane were cut


def test_an_inside_out_room_is_warned_about():
    import warnings

    import trimesh

    from a2data.navmap import InsideOutWarning, find_floor_levels
    from a2data.scenes import Scene

    box = trimesh.creation.box(extents=(5.0, 2.5, 4.0))  # normals outward: a room seen from inside is inside-out
    box.apply_translation((2.5, 1.25, 2.0))

    def scene(faces):
        return Scene("box", "mesh", box.vertices, faces, np.full(len(faces), -1))

    with pytest.warns(InsideOutWarning, match="inside-out"):
        levels = find_floor_levels(scene(box.faces))
    assert levels[0].floor_y == pytest.approx(2.5)  # what it would otherwise take silently: the roof
    with warnings.catch_warnings():
        warnings.simplefilter("error", InsideOutWarning)
        assert find_floor_levels(scene(box.faces[:, ::-1]))[0].floor_y == pytest.approx(0.0)
