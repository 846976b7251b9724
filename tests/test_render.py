"""Ray-cast renderer: geometry (z-depth, yaw, image orientation), colours (face,
vertex, texture), object ids, misses and batching."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
import trimesh

import a2data.render as render_module
from a2data.agent import AgentConfig, world_from_camera
from a2data.errors import InputError
from a2data.render import RenderConfig, Renderer, camera_ray_directions
from a2data.scenes.model import Scene

AGENT = AgentConfig(image_width=64, image_height=48, hfov_deg=90.0)
ROOM = (4.0, 3.0, 4.0)  # x, y, z extents; floor at y = 0, centred on x = z = 0

# Wall name -> (axis, sign of the outward normal, colour, object id).
WALLS = {
    "-x": (0, -1, (200, 30, 30), 10),
    "+x": (0, +1, (30, 200, 30), 11),
    "floor": (1, -1, (90, 60, 30), 12),
    "ceiling": (1, +1, (240, 240, 240), 13),
    "-z": (2, -1, (30, 30, 200), 14),
    "+z": (2, +1, (200, 200, 30), 15),
}


def box_room() -> Scene:
    """Closed 4×3×4 box room, one colour and one object id per wall."""
    box = trimesh.creation.box(ROOM)
    box.apply_translation((0, ROOM[1] / 2, 0))
    normals = box.face_normals
    colors = np.zeros((len(box.faces), 3), np.uint8)
    ids = np.zeros(len(box.faces), np.int32)
    for axis, sign, color, object_id in WALLS.values():
        faces = np.isclose(normals[:, axis], sign)
        colors[faces] = color
        ids[faces] = object_id
    return Scene("room", "test", box.vertices, box.faces, ids, face_colors=colors)


def quad(z: float, half: float, y_center: float):
    """Vertices (4, 3) and faces (2, 3) of a square facing +Z at depth ``z``;
    vertex order bottom-left, bottom-right, top-right, top-left."""
    vertices = np.array(
        [[-half, y_center - half, z], [half, y_center - half, z], [half, y_center + half, z], [-half, y_center + half, z]]
    )
    return vertices, np.array([[0, 1, 2], [0, 2, 3]])


def checker_texture(rows: int = 4, cols: int = 4) -> np.ndarray:
    """(rows, cols, 3) uint8 with a distinct colour per texel."""
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    return np.stack([40 + 50 * r, 40 + 50 * c, np.full_like(r, 100)], axis=-1).astype(np.uint8)


def textured_quad_scene(uv_offset: float = 0.0, vertex_colors=None) -> Scene:
    vertices, faces = quad(z=-2.0, half=1.0, y_center=AGENT.camera_height)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32) + uv_offset
    return Scene(
        "textured",
        "test",
        vertices,
        faces,
        np.array([7, 7]),
        uv=uv,
        face_material=np.zeros(2),
        textures=(checker_texture(),),
        vertex_colors=vertex_colors,
    )


def camera_points(renderer: Renderer, out, pose: np.ndarray) -> np.ndarray:
    """(H, W, 3) world points of the hits, from depth and the camera rays."""
    h, w = renderer.image_shape
    directions = camera_ray_directions(renderer.agent) @ pose[:3, :3].T
    return (pose[:3, 3] + directions * out.depth[0].reshape(-1, 1)).reshape(h, w, 3)


def test_module_doctests():
    assert doctest.testmod(render_module).failed == 0


def test_camera_rays_have_unit_depth_and_pinhole_geometry():
    directions = camera_ray_directions(AGENT).reshape(AGENT.image_height, AGENT.image_width, 3)
    assert np.all(directions[..., 2] == -1)
    # Row 0 looks up, column 0 looks left; the extreme pixel centres sit half a
    # pixel inside the field of view.
    assert np.all(directions[0, :, 1] > 0) and np.all(directions[-1, :, 1] < 0)
    assert np.all(directions[:, 0, 0] < 0) and np.all(directions[:, -1, 0] > 0)
    half = math.tan(math.radians(AGENT.hfov_deg) / 2)
    assert directions[0, -1, 0] == pytest.approx(half * (1 - 1 / AGENT.image_width), rel=1e-6)


def test_depth_of_wall_ahead_is_constant_z_depth():
    room = box_room()
    renderer = Renderer(room, AGENT)
    out = renderer.render_agent(np.zeros((1, 3)), np.zeros(1))
    front = out.object_ids[0] == WALLS["-z"][3]
    assert front.sum() > 0.5 * front.size
    np.testing.assert_allclose(out.depth[0][front], ROOM[2] / 2, rtol=1e-5)
    assert out.hit.all() and out.rgb.shape == (1, AGENT.image_height, AGENT.image_width, 3)
    assert out.rgb.dtype == np.uint8 and out.depth.dtype == np.float32 and out.object_ids.dtype == np.int32


@pytest.mark.parametrize(
    "yaw, wall", [(0.0, "-z"), (math.pi / 2, "-x"), (math.pi, "+z"), (-math.pi / 2, "+x")]
)
def test_yaw_convention(yaw, wall):
    renderer = Renderer(box_room(), AGENT)
    out = renderer.render_agent(np.zeros((1, 3)), np.array([yaw]))
    h, w = renderer.image_shape
    assert out.object_ids[0, h // 2, w // 2] == WALLS[wall][3]
    assert tuple(out.rgb[0, h // 2, w // 2]) == WALLS[wall][2]
    assert out.depth[0, h // 2, w // 2] == pytest.approx(2.0, rel=1e-5)


def test_image_orientation_top_is_ceiling_left_is_left():
    renderer = Renderer(box_room(), AGENT)
    # Feet 1 m from the -X wall, 3 m from the +X wall and 3.5 m from the -Z wall,
    # looking along -Z: left edge of the image on the -X wall, right edge on the +X
    # wall, centre on the -Z wall, top on the ceiling, bottom on the floor.
    out = renderer.render_agent(np.array([[-1.0, 0.0, 1.5]]), np.zeros(1))
    ids = out.object_ids[0]
    h, w = ids.shape
    assert ids[h // 2, 0] == WALLS["-x"][3]
    assert ids[h // 2, -1] == WALLS["+x"][3]
    assert ids[h // 2, w // 2] == WALLS["-z"][3]
    assert ids[0, w // 2] == WALLS["ceiling"][3]
    assert ids[-1, w // 2] == WALLS["floor"][3]
    # Every pixel's colour is that of the wall it reports.
    for _, _, color, object_id in WALLS.values():
        assert np.all(out.rgb[0][ids == object_id] == color)


def test_render_agent_equals_render_of_world_from_camera():
    renderer = Renderer(box_room(), AGENT)
    position, yaw = np.array([0.3, 0.0, -0.4]), 0.7
    by_agent = renderer.render_agent(position[None], np.array([yaw]))
    by_pose = renderer.render(world_from_camera(position, yaw, AGENT.camera_height))
    for name in ("rgb", "depth", "object_ids", "hit"):
        np.testing.assert_array_equal(getattr(by_agent, name), getattr(by_pose, name))


def test_batched_render_equals_individual_renders():
    rng = np.random.default_rng(3)
    positions = rng.uniform((-1.5, 0.0, -1.5), (1.5, 0.0, 1.5), (7, 3))
    yaws = rng.uniform(-math.pi, math.pi, 7)
    scene = textured_quad_scene()
    # Split into Embree calls of 3 poses to cover chunking.
    small_calls = RenderConfig(max_rays_per_call=3 * AGENT.image_width * AGENT.image_height)
    for config in (RenderConfig(), small_calls):
        renderer = Renderer(scene, AGENT, config)
        batch = renderer.render_agent(positions, yaws)
        assert len(batch) == 7
        for i in range(7):
            single = renderer.render_agent(positions[i : i + 1], yaws[i : i + 1])
            for name in ("rgb", "depth", "object_ids", "hit"):
                np.testing.assert_array_equal(getattr(batch, name)[i], getattr(single, name)[0])


def expected_texels(points: np.ndarray, uv_offset: float = 0.0):
    """Texel (rows, cols) of hits ``points`` (k, 3) on the textured quad, and a mask of
    points safely inside a texel (away from texel borders)."""
    texture = checker_texture()
    h, w = texture.shape[:2]
    u = (points[:, 0] + 1.0) / 2.0 + uv_offset
    v = (points[:, 1] - (AGENT.camera_height - 1.0)) / 2.0 + uv_offset
    su, sv = u * w, (1.0 - v) * h
    inside = (np.abs(su - np.rint(su)) > 1e-3) & (np.abs(sv - np.rint(sv)) > 1e-3)
    return np.floor(sv).astype(int) % h, np.floor(su).astype(int) % w, inside


@pytest.mark.parametrize("uv_offset", [0.0, 1.0, -2.0])
def test_texture_sampling_nearest_with_wraparound(uv_offset):
    background = (5, 10, 15)
    renderer = Renderer(textured_quad_scene(uv_offset), AGENT, RenderConfig(background=background))
    pose = world_from_camera(np.zeros(3), 0.0, AGENT.camera_height)
    out = renderer.render(pose)
    hit = out.hit[0]
    assert 0 < hit.sum() < hit.size
    points = camera_points(renderer, out, pose)[hit]
    rows, cols, inside = expected_texels(points, uv_offset)
    expected = checker_texture()[rows, cols]
    assert inside.mean() > 0.9
    np.testing.assert_array_equal(out.rgb[0][hit][inside], expected[inside])
    assert np.all(out.object_ids[0][hit] == 7)
    # glTF v points up: the texture's first row lies at the top of the quad.
    top = np.flatnonzero(hit.any(axis=1))[0]
    assert np.all(out.rgb[0, top][hit[top]][:, 0] == checker_texture()[0, 0, 0])
    # Misses: background, depth 0, id −1.
    assert np.all(out.rgb[0][~hit] == background)
    assert np.all(out.depth[0][~hit] == 0) and np.all(out.object_ids[0][~hit] == -1)


def test_texture_is_modulated_by_vertex_colors():
    tint = np.array([255, 128, 0], np.uint8)
    plain = Renderer(textured_quad_scene(), AGENT).render_agent(np.zeros((1, 3)), np.zeros(1))
    tinted = Renderer(textured_quad_scene(vertex_colors=np.tile(tint, (4, 1))), AGENT).render_agent(
        np.zeros((1, 3)), np.zeros(1)
    )
    hit = plain.hit[0]
    expected = np.rint(plain.rgb[0][hit] * (tint / 255.0)).astype(np.uint8)
    np.testing.assert_array_equal(tinted.rgb[0][hit], expected)


@pytest.mark.parametrize("in_room", [False, True])
def test_vertex_colors_are_interpolated_barycentrically(in_room):
    """A vertex-coloured triangle alone (every hit interpolated) or small inside the
    box room whose walls carry flat vertex colours (few hits interpolated)."""
    scale = 0.4 if in_room else 1.0
    corners = np.array([[-1.5, 0.0, -2.0], [1.5, 0.0, -2.0], [0.0, 2.5, -2.0]]) * [scale, scale, 0.9]
    corners[:, 1] += AGENT.camera_height - 1.25 * scale
    colors = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)
    scene = Scene("tri", "test", corners, [[0, 1, 2]], [3], vertex_colors=colors)
    if in_room:
        room = box_room()
        wall_vertices = room.vertices[room.faces].reshape(-1, 3)  # unshared: one colour per wall
        scene = Scene(
            "room+tri",
            "test",
            np.concatenate([corners, wall_vertices]),
            np.concatenate([[[0, 1, 2]], 3 + np.arange(len(wall_vertices)).reshape(-1, 3)]),
            np.concatenate([[3], room.face_object_ids]),
            vertex_colors=np.concatenate([colors, np.repeat(room.face_colors, 3, axis=0)]),
        )
    renderer = Renderer(scene, AGENT)
    pose = world_from_camera(np.zeros(3), 0.0, AGENT.camera_height)
    out = renderer.render(pose)
    hit = out.hit[0]
    assert hit.sum() > 100
    points = camera_points(renderer, out, pose)[hit][:, :2]
    # Barycentric weights of each point in the x-y plane of the triangle.
    a, b, c = corners[:, :2]
    matrix = np.stack([b - a, c - a], axis=1)
    wu, wv = np.linalg.solve(matrix, (points - a).T)
    weights = np.stack([1 - wu - wv, wu, wv], axis=1)
    expected = weights @ colors.astype(float)
    on_triangle = out.object_ids[0][hit] == 3
    assert 0 < on_triangle.sum() and (on_triangle.mean() < 0.5) == in_room
    assert np.abs(out.rgb[0][hit][on_triangle].astype(float) - expected[on_triangle]).max() <= 1.0
    assert len(np.unique(out.rgb[0][hit][on_triangle], axis=0)) > 50  # really interpolated, not flat
    for _, _, color, object_id in WALLS.values():
        assert np.all(out.rgb[0][out.object_ids[0] == object_id] == color)


@pytest.mark.parametrize("quad_half", [0.3, 1.9])
def test_mixed_scene_flat_walls_and_textured_quad(quad_half):
    """Flat walls and a textured quad in one scene; a small quad takes the sparse
    shading path, a quad filling the view the dense one: same rules either way."""
    room = box_room()
    vertices, faces = quad(z=-1.0, half=quad_half, y_center=AGENT.camera_height)
    m = len(room.faces)
    scene = Scene(
        "mixed",
        "test",
        np.concatenate([room.vertices, vertices]),
        np.concatenate([room.faces, faces + len(room.vertices)]),
        np.concatenate([room.face_object_ids, [7, 7]]),
        face_colors=np.concatenate([room.face_colors, [[0, 0, 0]] * 2]),
        uv=np.concatenate([np.zeros((len(room.vertices), 2)), [[0, 0], [1, 0], [1, 1], [0, 1]]]),
        face_material=np.concatenate([np.full(m, -1), [0, 0]]),
        textures=(checker_texture(),),
    )
    out = Renderer(scene, AGENT).render_agent(np.zeros((1, 3)), np.zeros(1))
    ids, rgb = out.object_ids[0], out.rgb[0]
    on_quad = ids == 7
    assert 0 < on_quad.sum() and (on_quad.mean() < 0.5) == (quad_half < 1)
    for _, _, color, object_id in WALLS.values():
        assert np.all(rgb[ids == object_id] == color)
    texels = {tuple(c) for c in checker_texture().reshape(-1, 3)}
    assert {tuple(c) for c in rgb[on_quad]} <= texels
    np.testing.assert_allclose(out.depth[0][on_quad], 1.0, rtol=1e-5)


def test_faces_without_colour_get_default_grey():
    vertices, faces = quad(z=-2.0, half=1.0, y_center=AGENT.camera_height)
    scene = Scene("grey", "test", vertices, faces, [-1, -1])
    config = RenderConfig(default_color=(111, 112, 113))
    out = Renderer(scene, AGENT, config).render_agent(np.zeros((1, 3)), np.zeros(1))
    assert np.all(out.rgb[0][out.hit[0]] == (111, 112, 113))
    assert np.all(out.object_ids[0][out.hit[0]] == -1)  # structure id passes through


def test_all_misses_and_empty_scene():
    background = (1, 2, 3)
    vertices, faces = quad(z=-2.0, half=1.0, y_center=AGENT.camera_height)
    scenes = [
        Scene("quad", "test", vertices, faces, [0, 0], face_colors=[[9, 9, 9]] * 2),
        Scene("empty", "test", np.zeros((0, 3)), np.zeros((0, 3)), []),
    ]
    for scene in scenes:
        renderer = Renderer(scene, AGENT, RenderConfig(background=background))
        out = renderer.render_agent(np.zeros((2, 3)), np.array([math.pi, math.pi / 2]))  # facing away
        assert not out.hit.any()
        assert np.all(out.depth == 0) and np.all(out.object_ids == -1) and np.all(out.rgb == background)


def test_lambert_headlight_darkens_oblique_surfaces_only():
    room = box_room()
    lit = Renderer(room, AGENT, RenderConfig(shading="lambert", ambient=0.2))
    flat = Renderer(room, AGENT)
    a = lit.render_agent(np.zeros((1, 3)), np.zeros(1))
    b = flat.render_agent(np.zeros((1, 3)), np.zeros(1))
    h, w = lit.image_shape
    # Pixel near the optical axis sees the wall almost head-on: nearly unchanged.
    assert np.abs(a.rgb[0, h // 2, w // 2].astype(int) - b.rgb[0, h // 2, w // 2]).max() <= 2
    assert np.all(a.rgb[0] <= b.rgb[0])
    assert np.all(a.rgb[0].astype(float) >= 0.2 * b.rgb[0] - 1)
    assert a.rgb[0, 0, 0].sum() < b.rgb[0, 0, 0].sum()  # the corner ray is oblique
    np.testing.assert_array_equal(a.depth, b.depth)


def test_lambert_on_textures_keeps_head_on_texels_and_background():
    background = (50, 60, 70)
    config = RenderConfig(shading="lambert", ambient=0.5, background=background)
    lit = Renderer(textured_quad_scene(), AGENT, config).render_agent(np.zeros((1, 3)), np.zeros(1))
    flat = Renderer(textured_quad_scene(), AGENT).render_agent(np.zeros((1, 3)), np.zeros(1))
    hit = flat.hit[0]
    assert np.all(lit.rgb[0][~hit] == background)
    ratio = lit.rgb[0][hit].astype(float) / np.maximum(flat.rgb[0][hit], 1)
    assert np.all(ratio <= 1.0 + 1e-6) and ratio.min() > 0.8  # the quad is near head-on


def test_bad_arrays_raise_value_error_and_bad_config_input_error():
    # Poses come from the toolkit's own code: a wrong one is a bug (ValueError, with
    # its traceback); a config value comes from a user (InputError, a clean message).
    renderer = Renderer(box_room(), AGENT)
    with pytest.raises(ValueError, match="world_from_camera"):
        renderer.render(np.eye(3))
    with pytest.raises(ValueError, match="rotation"):
        renderer.render(np.diag([2.0, 2.0, 2.0, 1.0]))
    with pytest.raises(ValueError, match="yaws"):
        renderer.render_agent(np.zeros((2, 3)), np.zeros(3))
    with pytest.raises(InputError, match="shading"):
        RenderConfig(shading="phong")
    with pytest.raises(InputError, match="background"):
        RenderConfig(background=(0, 0, 256))


def test_generated_house_is_closed_and_depth_matches_the_metric_ray_casts():
    from a2data.scenes import load_scene

    scene = load_scene("procedural:0")
    renderer = Renderer(scene, AGENT)
    feet = np.array([(r.aabb_min + r.aabb_max) / 2 for r in scene.regions])
    feet[:, 1] = [r.aabb_min[1] for r in scene.regions]
    positions, yaws = np.repeat(feet, 4, axis=0), np.tile(np.arange(4) * math.pi / 2, len(feet))
    out = renderer.render_agent(positions, yaws)
    # A closed house: every ray from inside a room hits something, within the house.
    assert out.hit.all()
    assert out.depth.min() > 0 and out.depth.max() <= np.linalg.norm(np.ptp(scene.bounds, axis=0))
    seen = set(np.unique(out.object_ids).tolist())
    assert seen <= set(scene.face_object_ids.tolist()) and len(seen & {o.id for o in scene.objects}) > 0
    # Depth is the metric hit distance of the same rays scaled to the optical axis.
    pose = world_from_camera(positions[0], float(yaws[0]), AGENT.camera_height)
    directions = camera_ray_directions(AGENT) @ pose[:3, :3].T
    distance, _ = renderer.caster.cast(np.tile(pose[:3, 3], (len(directions), 1)), directions)
    np.testing.assert_allclose(out.depth[0].reshape(-1) * np.linalg.norm(directions, axis=1), distance, rtol=1e-5)


def test_pose_trace_rows_in_any_order_give_the_render_image():
    renderer = Renderer(textured_quad_scene(), AGENT)
    position, yaw = np.array([0.2, 0.0, 0.1]), 0.3
    whole = renderer.render_agent(position[None], np.array([yaw]))
    trace = renderer.trace_agent(position, yaw)
    h = AGENT.image_height
    hit, depth = trace.trace_rows(slice(1, h, 3))
    np.testing.assert_array_equal(hit, whole.hit[0, 1::3].reshape(-1))
    np.testing.assert_array_equal(depth, whole.depth[0, 1::3].reshape(-1))
    assert not trace.complete
    with pytest.raises(ValueError, match="traced already"):
        trace.trace_rows(slice(4, 5))
    trace.trace_rows(slice(h - 1, 2, -3))  # some rows the other way round; rgb() traces the rest
    np.testing.assert_array_equal(trace.rgb(), whole.rgb[0])
    assert trace.complete
    np.testing.assert_array_equal(renderer.trace_agent(position, yaw).rgb(), whole.rgb[0])  # nothing traced yet
    small_calls = Renderer(textured_quad_scene(), AGENT, RenderConfig(max_rays_per_call=5 * AGENT.image_width))
    np.testing.assert_array_equal(small_calls.trace_agent(position, yaw).rgb(), whole.rgb[0])  # Embree calls of 5 rows


def test_row_slices_cover_rows_in_few_slices():
    def covered(rows):
        slices = render_module._row_slices(np.asarray(rows))
        return sorted(r for s in slices for r in range(100)[s]), len(slices)

    assert covered(range(48)) == (list(range(48)), 1)
    assert covered(range(1, 48, 2)) == (list(range(1, 48, 2)), 1)
    assert covered([3, 4, 5, 9, 12, 13]) == ([3, 4, 5, 9, 12, 13], 3)
    assert covered([7]) == ([7], 1) and covered([]) == ([], 0)


@pytest.mark.parametrize("colours", ["textures", "vertex colours", "both"])
def test_compiled_unlit_lookup_equals_the_float32_colours_to_the_bit(colours):
    """The unlit shader's compiled lookup gives, for every kind of face (flat, vertex
    colours, textures of power-of-two and other sizes, uvs far outside [0, 1] both ways),
    exactly the bytes of the numpy float32 colours lambert shading starts from."""
    rng = np.random.default_rng(3)
    m = 600
    vertices = rng.uniform(-3, 3, (3 * m, 3))
    faces = np.arange(3 * m).reshape(m, 3)
    textured = colours != "vertex colours"
    scene = Scene(
        "mixed", "test", vertices, faces, np.arange(m) % 5,
        face_colors=rng.integers(0, 256, (m, 3)).astype(np.uint8),
        vertex_colors=None if colours == "textures" else rng.integers(0, 256, (3 * m, 3)).astype(np.uint8),
        uv=rng.uniform(-40, 40, (3 * m, 2)).astype(np.float32) if textured else None,
        face_material=np.where(rng.random(m) < 0.7, rng.integers(0, 2, m), -1) if textured else None,
        textures=(checker_texture(4, 8), rng.integers(0, 256, (5, 3, 3)).astype(np.uint8)) if textured else (),
    )
    shader = Renderer(scene, AGENT)._shader
    k = 50_000
    prim_ids = rng.integers(-1, m, k).astype(np.int32)
    u = rng.random(k, dtype=np.float32)
    v = (rng.random(k, dtype=np.float32) * (1 - u)).astype(np.float32)
    compiled = np.empty((k, 3), np.uint8)
    shader.shade(prim_ids, u, v, None, compiled)
    faces_hit = prim_ids.astype(np.intp)
    reference = render_module._to_uint8(shader._colors(faces_hit, u, v, np.take(shader.kind, faces_hit)))
    assert shader.any_varying
    assert np.array_equal(compiled, reference)
    assert np.array_equal(compiled[prim_ids == -1], np.zeros((np.count_nonzero(prim_ids == -1), 3), np.uint8))
