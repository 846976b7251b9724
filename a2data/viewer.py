"""Browsing a dataset in Rerun: scenes, maps, entrances and replayed expert episodes.

World coordinates are the scenes' own (+Y up, ``RIGHT_HAND_Y_UP``); when several
scenes are shown they are laid side by side along +X by a ``Transform3D`` on
``world/<scene>`` (``ViewConfig.scene_gap`` apart), so everything below keeps
scene coordinates. Entity paths (``<scene>`` is the scene id, ``<ep>`` is
``episodes/<action>/<episode_id>``):

===========================================  ======================================  ==========
entity                                       archetypes                              time
===========================================  ======================================  ==========
``world``                                    ViewCoordinates RIGHT_HAND_Y_UP         static
``world/<scene>``                            Transform3D (side-by-side offset)       static
``world/<scene>/mesh``                       Mesh3D, vertex colours, no ceilings     static
``world/<scene>/navmap/level_<k>``           Mesh3D textured quad (navigable cells)  static
``world/<scene>/regions``                    Boxes3D, one per region, "id:label"     static
``world/<scene>/entrances``                  Arrows3D, one per entrance (inwards)    static
``world/<scene>/<ep>/path``                  LineStrips3D: the shortest path         static
``world/<scene>/<ep>/start``                 Transform3D + Pinhole: start camera     static
``world/<scene>/<ep>/goal``                  Transform3D + Pinhole: goal pose        static
``world/<scene>/<ep>/goal_image``            Transform3D + Pinhole + Image           static
``world/<scene>/<ep>/trajectory``            LineStrips3D: replayed expert poses     static
``world/<scene>/<ep>/agent``                 Transform3D + EncodedImage (PNG view)   ``step``
``world/<scene>/<ep>/agent``                 Pinhole                                 static
``world/<scene>/<ep>/info``                  TextDocument (markdown summary)         static
``topdown/<scene>/level_<k>``                Image of the navigable map              static
``topdown/<scene>/level_<k>/<ep>/path``      LineStrips2D (pixel coordinates)        static
``topdown/<scene>/level_<k>/<ep>/agent``     Points2D                                ``step``
===========================================  ======================================  ==========

``step`` is a sequence timeline: the expert's step within each episode (0 = the
start pose, ``i`` = after ``expert_actions[i - 1]``). The expert actions are
replayed with the simulator's motion model (:func:`a2data.sim.apply_action`,
exact) and every pose is rendered with :class:`a2data.render.Renderer`.

The default blueprint shows the 3-D world, and for the first episode its goal
image, the agent's current observation and the top-down map of its level.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .agent import AgentConfig, world_from_camera
from .errors import DatasetError, InputError
from .images import encode_png
from .navmap import NavMap
from .reader import Dataset, Episode, SceneMaps
from .scenes.meshio import triangle_normals_and_areas
from .sim import replay_actions

APPLICATION_ID = "a2data_view"
"""Rerun application id of every recording (no '/')."""
VIEWER_PORT = 9876
"""Port a spawned Rerun viewer listens on (the SDK's default)."""
WORLD = "world"
TOPDOWN = "topdown"
STEP_TIMELINE = "step"


@dataclass(frozen=True)
class ViewConfig:
    """What ``a2data view`` logs and how it looks."""

    max_mesh_faces: int = 200_000
    """Largest number of scene triangles logged; beyond it the smallest triangles are dropped."""
    hidden_categories: tuple[str, ...] = ("ceiling",)
    """Object categories left out of the mesh, so the 3-D view sees inside from above."""
    navmap_lift: float = 0.02
    """Height (m) of the 3-D navigable map above its floor (avoids z-fighting)."""
    navmap_rgba: tuple[int, int, int, int] = (60, 200, 90, 110)
    navmap_stride: int = 2
    """Navigable cells drawn in 3-D are every ``stride``-th cell in each direction."""
    """Colour of navigable cells on the 3-D map (RGB used; blocked cells are not drawn)."""
    path_lift: float = 0.05
    """Height (m) of logged paths above the floor."""
    path_radius: float = 0.025
    """Line radius (m) of paths in 3-D."""
    entrance_arrow_length: float = 0.5
    """Length (m) of the entrance arrows (pointing into the region)."""
    image_plane_distance: float = 0.25
    """Frustum depth (m) at which camera images are drawn in 3-D."""
    scene_gap: float = 2.0
    """Space (m) between scenes laid side by side along +X."""
    observations: bool = True
    """Render the agent's view at every replayed step (the slow part)."""
    render_batch: int = 64
    """Poses rendered per renderer call."""
    topdown_free_rgb: tuple[int, int, int] = (235, 235, 235)
    """Top-down image colour of navigable cells."""
    topdown_blocked_rgb: tuple[int, int, int] = (70, 70, 70)
    """Top-down image colour of other cells."""
    topdown_agent_radius_px: float = 2.0
    """Radius (pixels = grid cells) of the agent's marker on the top-down map."""


_PATH_COLOR = (255, 140, 0)
_TRAJECTORY_COLOR = (30, 110, 255)
_START_COLOR = (40, 180, 60)
_GOAL_COLOR = (220, 40, 60)
_GOAL_IMAGE_COLOR = (200, 60, 220)
_REGION_COLOR = (70, 120, 230)
_ENTRANCE_COLOR = (230, 30, 30)


def episode_path(episode: Episode) -> str:
    """``episodes/<action>/<episode_id>``: the part of an episode's entity paths below its scene."""
    return f"episodes/{episode.action}/{episode.episode_id}"


# --------------------------------------------------------------------------------------
# Pure pieces: mesh arrays, map images, replay
# --------------------------------------------------------------------------------------


def _texture_samples(scene, faces: np.ndarray) -> np.ndarray:
    """(k, 3, 3) uint8 texel under each corner uv of textured ``faces`` (k,) (nearest, wrapped)."""
    materials = scene.face_material[faces]
    out = np.empty((len(faces), 3, 3), np.uint8)
    for material in np.unique(materials):
        texture = scene.textures[material]
        h, w = texture.shape[:2]
        mine = materials == material
        uv = scene.uv[scene.faces[faces[mine]]].astype(np.float64)  # (s, 3, 2)
        cols = np.floor(uv[..., 0] * w).astype(np.int64) % w
        rows = np.floor((1.0 - uv[..., 1]) * h).astype(np.int64) % h  # glTF v points up the image
        out[mine] = texture[rows, cols]
    return out


def mesh_for_view(scene, config: ViewConfig = ViewConfig()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Un-indexed triangles of a scene for display.

    Faces of objects in ``config.hidden_categories`` are dropped; if more than
    ``config.max_mesh_faces`` remain, the largest by area are kept. Colours follow
    the renderer's precedence (texture, vertex colours, face colours, grey).
    Returns positions (3k, 3) float32, colours (3k, 3) uint8 and normals (3k, 3) float32.
    """
    hidden_ids = [o.id for o in scene.objects if o.category in config.hidden_categories]
    keep = ~np.isin(scene.face_object_ids, hidden_ids)
    faces = np.flatnonzero(keep)
    triangles = scene.vertices[scene.faces[faces]].astype(np.float64)  # (k, 3, 3)
    normals, area = triangle_normals_and_areas(triangles)
    if len(faces) > config.max_mesh_faces:
        largest = np.sort(np.argsort(-area, kind="stable")[: config.max_mesh_faces])
        faces, triangles, normals = faces[largest], triangles[largest], normals[largest]
    if scene.vertex_colors is not None:
        colors = scene.vertex_colors[scene.faces[faces]].copy()
    elif scene.face_colors is not None:
        colors = np.repeat(scene.face_colors[faces][:, None], 3, axis=1)
    else:
        colors = np.full((len(faces), 3, 3), 160, np.uint8)
    if scene.face_material is not None and scene.uv is not None and scene.textures:
        textured = scene.face_material[faces] >= 0
        if textured.any():
            colors[textured] = _texture_samples(scene, faces[textured])
    return (
        triangles.reshape(-1, 3).astype(np.float32),
        colors.reshape(-1, 3),
        np.repeat(normals, 3, axis=0).astype(np.float32),
    )


def topdown_image(navmap: NavMap, config: ViewConfig = ViewConfig()) -> np.ndarray:
    """(H, W, 3) uint8 picture of a navigable map: row = grid row (z grows down), col = grid col."""
    image = np.empty(navmap.shape + (3,), np.uint8)
    image[:] = config.topdown_blocked_rgb
    image[navmap.navigable] = config.topdown_free_rgb
    return image


def xz_to_pixels(navmap: NavMap, points: np.ndarray) -> np.ndarray:
    """(n, 3) world points → (n, 2) float pixel coordinates (x right, y down) on :func:`topdown_image`."""
    points = np.asarray(points, dtype=np.float64)
    return np.stack([(points[:, 0] - navmap.x0) / navmap.resolution, (points[:, 2] - navmap.z0) / navmap.resolution], axis=1)


def replay_expert(episode: Episode, navmap: NavMap, agent: AgentConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses of the expert's action list replayed from the start pose with the motion model.

    Returns positions (m + 1, 3) float64 (feet, y from the map), yaws (m + 1,) and
    collided (m,) bool, for ``m = len(episode.expert_actions)``.
    """
    return replay_actions(navmap, episode.start_position[[0, 2]], episode.start_yaw, episode.expert_actions, agent)


def scene_offsets(maps: Sequence[SceneMaps], gap: float) -> list[np.ndarray]:
    """(3,) translation of each scene so that they sit side by side along +X, ``gap`` apart."""
    offsets, cursor = [], 0.0
    for scene_maps in maps:
        lo, hi = scene_maps.scene.bounds
        offsets.append(np.array([cursor - lo[0], 0.0, 0.0]))
        cursor += float(hi[0] - lo[0]) + gap
    return offsets


# --------------------------------------------------------------------------------------
# Logging
# --------------------------------------------------------------------------------------


def _rr():
    import rerun as rr

    return rr


def _pinhole(agent: AgentConfig, config: ViewConfig, color):
    rr = _rr()
    return rr.Pinhole(
        focal_length=float(agent.focal_length_px), width=int(agent.image_width), height=int(agent.image_height),
        camera_xyz=rr.ViewCoordinates.RUB, image_plane_distance=float(config.image_plane_distance), color=color,
    )


def _camera_transform(position: np.ndarray, yaw: float, agent: AgentConfig):
    pose = world_from_camera(position, float(yaw), agent.camera_height)
    return _rr().Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3])


def log_scene(rec, maps: SceneMaps, offset: np.ndarray, config: ViewConfig = ViewConfig()) -> None:
    """Static scene entities of one scene: mesh, navigable maps, regions, entrances, top-down images."""
    rr = _rr()
    scene = maps.scene
    root = f"{WORLD}/{scene.scene_id}"
    rec.log(root, rr.Transform3D(translation=offset), static=True)
    positions, colors, normals = mesh_for_view(scene, config)
    rec.log(f"{root}/mesh", rr.Mesh3D(vertex_positions=positions, vertex_colors=colors, vertex_normals=normals), static=True)
    for navmap in maps.navmaps:
        y = navmap.floor_y + config.navmap_lift
        # One quad per navigable cell (of a grid coarsened by ``navmap_stride``): blocked
        # cells stay see-through, so the map never hides the floor it lies on.
        stride = config.navmap_stride
        cells = np.argwhere(navmap.navigable[::stride, ::stride]) * stride
        size = navmap.resolution * stride
        x = navmap.x0 + cells[:, 1] * navmap.resolution
        z = navmap.z0 + cells[:, 0] * navmap.resolution
        corners = np.stack(
            [np.stack([x, np.full_like(x, y), z], 1), np.stack([x + size, np.full_like(x, y), z], 1),
             np.stack([x + size, np.full_like(x, y), z + size], 1), np.stack([x, np.full_like(x, y), z + size], 1)], 1
        ).reshape(-1, 3)
        base = np.arange(len(cells))[:, None] * 4
        triangles = np.concatenate([base + [0, 2, 1], base + [0, 3, 2]])
        rec.log(
            f"{root}/navmap/level_{navmap.level}",
            rr.Mesh3D(
                vertex_positions=corners,
                triangle_indices=triangles,
                vertex_colors=np.tile(np.array(config.navmap_rgba[:3], np.uint8), (len(corners), 1)),
            ),
            static=True,
        )
        rec.log(f"{TOPDOWN}/{scene.scene_id}/level_{navmap.level}", rr.Image(topdown_image(navmap, config)), static=True)
    if scene.regions:
        lo = np.array([r.aabb_min for r in scene.regions])
        hi = np.array([r.aabb_max for r in scene.regions])
        rec.log(
            f"{root}/regions",
            rr.Boxes3D(centers=(lo + hi) / 2, half_sizes=(hi - lo) / 2, labels=[f"{r.id}:{r.label}" for r in scene.regions],
                       colors=_REGION_COLOR),
            static=True,
        )
    if maps.entrances:
        centers = np.array([e.center for e in maps.entrances]) + [0.0, config.path_lift, 0.0]
        normals = np.array([[e.normal_xz[0], 0.0, e.normal_xz[1]] for e in maps.entrances])
        rec.log(
            f"{root}/entrances",
            rr.Arrows3D(origins=centers, vectors=normals * config.entrance_arrow_length, colors=_ENTRANCE_COLOR,
                        labels=[f"e{e.id}→r{e.region_id}" for e in maps.entrances]),
            static=True,
        )


def _info_markdown(episode: Episode, collided: np.ndarray, final_distance: float) -> str:
    return "\n".join([
        f"### {episode.scene_id} / {episode.action} / {episode.episode_id}",
        f"- level {episode.level}, region {episode.region_id} {episode.region_label!r}, entrances {episode.entrance_ids.tolist()}",
        f"- geodesic {episode.geodesic_distance:.2f} m, euclidean {episode.euclidean_distance:.2f} m",
        f"- {len(episode.expert_actions)} expert actions, {int(collided.sum())} collisions in replay",
        f"- replay ends {final_distance:.2f} m from the goal (goal radius {episode.goal_radius:.2f} m)",
    ])


def log_episode(rec, episode: Episode, maps: SceneMaps, agent: AgentConfig, renderer=None,
                config: ViewConfig = ViewConfig()) -> int:
    """Log one episode (static poses and paths, the replay on the ``step`` timeline); returns its step count."""
    rr = _rr()
    navmap = maps.navmap(episode.level)
    root = f"{WORLD}/{episode.scene_id}/{episode_path(episode)}"
    flat = f"{TOPDOWN}/{episode.scene_id}/level_{episode.level}/{episode_path(episode)}"
    lift = np.array([0.0, config.path_lift, 0.0])
    rec.log(f"{root}/path", rr.LineStrips3D([episode.path + lift], radii=config.path_radius, colors=_PATH_COLOR), static=True)
    for name, position, yaw, color in (
        ("start", episode.start_position, episode.start_yaw, _START_COLOR),
        ("goal", episode.goal_position, episode.goal_yaw, _GOAL_COLOR),
        ("goal_image", episode.goal_image_position, episode.goal_image_yaw, _GOAL_IMAGE_COLOR),
    ):
        rec.log(f"{root}/{name}", _camera_transform(position, yaw, agent), _pinhole(agent, config, color), static=True)
    rec.log(f"{root}/goal_image", rr.Image(episode.goal_image_rgb), static=True)
    rec.log(f"{flat}/path", rr.LineStrips2D([xz_to_pixels(navmap, episode.path)], colors=_PATH_COLOR), static=True)

    positions, yaws, collided = replay_expert(episode, navmap, agent)
    final = float(np.linalg.norm((positions[-1] - episode.goal_position)[[0, 2]]))
    rec.log(f"{root}/trajectory", rr.LineStrips3D([positions + lift], radii=config.path_radius / 2, colors=_TRAJECTORY_COLOR),
            static=True)
    rec.log(f"{root}/info", rr.TextDocument(_info_markdown(episode, collided, final), media_type=rr.MediaType.MARKDOWN),
            static=True)
    rec.log(f"{root}/agent", _pinhole(agent, config, _TRAJECTORY_COLOR), static=True)
    pixels = xz_to_pixels(navmap, positions)
    for start in range(0, len(positions), config.render_batch):
        chunk = slice(start, min(len(positions), start + config.render_batch))
        images = renderer.render_agent(positions[chunk], yaws[chunk]).rgb if (renderer is not None and config.observations) else None
        for j, step in enumerate(range(chunk.start, chunk.stop)):
            rec.set_time(STEP_TIMELINE, sequence=step)
            rec.log(f"{root}/agent", _camera_transform(positions[step], yaws[step], agent))
            if images is not None:
                rec.log(f"{root}/agent", rr.EncodedImage(contents=encode_png(images[j]), media_type="image/png"))
            rec.log(f"{flat}/agent", rr.Points2D(pixels[step : step + 1], radii=config.topdown_agent_radius_px,
                                                 colors=_TRAJECTORY_COLOR))
    rec.reset_time()
    return len(positions)


def default_blueprint(first: Episode | None, scene_ids: Sequence[str], focus: np.ndarray | None = None):
    """3-D world beside the first episode's goal image, current observation and top-down map.

    focus : (2, 3) bounds of the first scene; the 3-D eye then starts above it, looking
    down at 60° so the rooms are seen from inside-out rather than from the side."""
    import rerun.blueprint as rrb

    if first is None:
        topdown = f"{TOPDOWN}/{scene_ids[0]}" if scene_ids else TOPDOWN
        side = [rrb.Spatial2DView(origin=topdown, name="top-down map")]
    else:
        root = f"{WORLD}/{first.scene_id}/{episode_path(first)}"
        side = [
            rrb.Spatial2DView(origin=f"{root}/goal_image", name="goal image"),
            rrb.Spatial2DView(origin=f"{root}/agent", name="observation"),
            rrb.Spatial2DView(origin=f"{TOPDOWN}/{first.scene_id}/level_{first.level}", name="top-down map"),
        ]
    eye = None
    if focus is not None:
        lo, hi = np.asarray(focus, dtype=np.float64)
        # the first scene is logged shifted to start at x = 0 (see scene_offsets)
        shift = np.array([-lo[0], 0.0, 0.0])
        lo, hi = lo + shift, hi + shift
        centre = (lo + hi) / 2
        span = float(max(hi[0] - lo[0], hi[2] - lo[2]))
        eye = rrb.EyeControls3D(
            position=[float(centre[0]), float(hi[1] + 1.1 * span), float(centre[2] + 0.6 * span)],
            look_target=[float(centre[0]), float(lo[1]), float(centre[2])],
            eye_up=[0.0, 1.0, 0.0],
        )
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Spatial3DView(origin=WORLD, name="world", eye_controls=eye), rrb.Vertical(*side),
                       column_shares=[3, 1]),
        collapse_panels=False,
    )


def select_episodes(dataset: Dataset, episode_ids: Iterable[int | str] = (), limit: int | None = None,
                    problems: list[str] | None = None) -> list[Episode]:
    """Episodes of a selection: the given ids (``7`` for id 7 in every scene/action of the
    selection, or ``scene/action/7``), else all, in dataset order; at most ``limit``.

    With ``problems`` (a list), episodes of missing or damaged shards are skipped (and
    ``limit`` filled from the next ones) and each problem appended once."""
    wanted = list(episode_ids)
    if not wanted:
        keys = list(dataset.keys())
    else:
        keys = []
        for item in wanted:
            text = str(item)
            if "/" in text:
                parts = text.split("/")
                if len(parts) != 3 or not parts[2].isdigit():
                    raise InputError(f"--episode {text!r}: expected an id or scene/action/id")
                keys.append((parts[0], parts[1], int(parts[2])))
            elif text.isdigit():
                matches = [k for k in dataset.keys() if k[2] == int(text)]
                if not matches:
                    raise InputError(f"--episode {text}: no episode with this id in the selection")
                keys.extend(matches)
            else:
                raise InputError(f"--episode {text!r}: expected an id or scene/action/id")
    if problems is None:
        return [dataset.episode(*key) for key in (keys if limit is None else keys[: max(int(limit), 0)])]
    episodes: list[Episode] = []
    for key in keys:
        if limit is not None and len(episodes) >= limit:
            break
        try:
            episodes.append(dataset.episode(*key))
        except DatasetError as error:
            if str(error) not in problems:
                problems.append(str(error))
    return episodes


def log_dataset(rec, dataset: Dataset, episodes: Sequence[Episode], config: ViewConfig = ViewConfig(), log=None,
                problems: list[str] | None = None) -> dict:
    """Log the scenes of ``episodes`` (all scenes of the dataset when none) and the episodes.

    Returns counts: ``{"scenes": ..., "episodes": ..., "steps": ...}``. With ``problems`` (a
    list), a scene that cannot be rebuilt is left out (with its episodes) and its error appended.
    """
    from .render import Renderer

    rr = _rr()
    scene_ids = list(dict.fromkeys(e.scene_id for e in episodes)) or list(dataset.scene_ids)
    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)
    agent = dataset.agent
    maps = []
    for scene_id in scene_ids:
        try:
            maps.append(dataset.scene_maps(scene_id))
        except DatasetError as error:
            if problems is None:
                raise
            problems.append(str(error))
    shown = {m.scene.scene_id for m in maps}
    episodes = [e for e in episodes if e.scene_id in shown]
    steps = 0
    for scene_maps, offset in zip(maps, scene_offsets(maps, config.scene_gap)):
        log_scene(rec, scene_maps, offset, config)
        mine = [e for e in episodes if e.scene_id == scene_maps.scene.scene_id]
        renderer = Renderer(scene_maps.scene, agent) if (mine and config.observations) else None
        for episode in mine:
            steps += log_episode(rec, episode, scene_maps, agent, renderer, config)
            if log is not None:
                log(f"  logged {episode.scene_id}/{episode.action}/{episode.episode_id}")
    return {"scenes": len(maps), "episodes": len(episodes), "steps": steps}


def display_problem(port: int | None = None) -> str | None:
    """Why a spawned Rerun viewer could not show anything here, or None.

    On Linux the viewer needs an X11 or Wayland display (``DISPLAY`` /
    ``WAYLAND_DISPLAY``) unless a viewer already listens on ``port`` (default
    :data:`VIEWER_PORT`; then ``rr.spawn`` only connects to it). Checked before
    spawning, since a viewer that cannot open a window prints seconds of errors
    before the SDK gives up.
    """
    import os
    import socket

    port = VIEWER_PORT if port is None else port
    if not sys.platform.startswith("linux") or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return None
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return None
    except OSError:
        return (f"no display to open a Rerun viewer in (DISPLAY and WAYLAND_DISPLAY are unset and no viewer listens "
                f"on port {port}); use --save OUT.rrd (then `rerun OUT.rrd` where there is a display) or --serve")


def recording(save: Path | None = None, serve: bool = False, spawn: bool = False, blueprint=None,
              recording_id: str | None = None):
    """A Rerun recording stream writing to ``save`` (.rrd), serving a web viewer, or spawning a viewer."""
    rr = _rr()
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    if save is not None:
        Path(save).parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(save), default_blueprint=blueprint)
    elif serve:
        uri = rec.serve_grpc(default_blueprint=blueprint)
        rr.serve_web_viewer(connect_to=uri, open_browser=False)
    elif spawn:
        problem = display_problem()
        if problem is not None:
            raise InputError(problem)
        # The viewer binary ships with rerun-sdk beside the interpreter; a venv's bin/ need not be on PATH.
        beside = Path(sys.executable).with_name("rerun")
        try:
            rr.spawn(default_blueprint=blueprint, recording=rec, executable_path=str(beside) if beside.is_file() else None)
        except RuntimeError as e:
            raise InputError(f"cannot spawn a Rerun viewer ({str(e).strip().splitlines()[0]}); "
                             f"use --save OUT.rrd or --serve") from None
    return rec
