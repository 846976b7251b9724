"""``a2data view --save`` end to end: the .rrd read back with the venv's ``rerun rrd print``
holds the scene, map, region, entrance and per-episode entities with the right counts;
plus the pure pieces (mesh for display, replay, top-down pixels)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from dataset_fixtures import build_dataset, run_command
from a2data.errors import InputError
from a2data.reader import open_dataset
from a2data.viewer import ViewConfig, mesh_for_view, replay_expert, select_episodes, topdown_image, xz_to_pixels

SCENES = ("procedural:31", "procedural:32")
RERUN = Path(sys.executable).with_name("rerun")


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("view"), SCENES, ("goTo", "goInto"), episodes=2)


def rrd_print(path: Path, *args: str) -> str:
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    done = subprocess.run([str(RERUN), "rrd", "print", *args, str(path)], capture_output=True, text=True, env=env, check=True)
    return done.stdout


CHUNK = re.compile(r"with (\d+) rows .* - (/\S*) - data columns: \[(.*)\]")


def chunk_rows(text: str) -> dict[str, dict[str, int]]:
    """entity → component → rows summed over the chunks of ``rerun rrd print``."""
    rows: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for match in CHUNK.finditer(text):
        n, entity, columns = int(match.group(1)), match.group(2), match.group(3).split()
        for column in columns:
            rows[entity][column] += n
    return rows


def instances(path: Path, entity: str, component: str) -> list:
    """Values of one list component of a static entity, read with the SDK's ``RrdReader``
    (``rerun rrd print`` shortens long cells)."""
    from rerun.chunk import RrdReader

    for chunk in RrdReader(str(path)).store().stream():
        if chunk.entity_path == entity and chunk.is_static:
            batch = chunk.to_record_batch()
            if component in batch.schema.names:
                return batch.column(component)[0].as_py()
    raise AssertionError(f"{entity} has no static {component}")


@pytest.fixture(scope="module")
def recording(root, tmp_path_factory):
    ds = open_dataset(root)
    a, b = ds.scene_ids
    chosen = [f"{a}/goTo/0", f"{a}/goInto/1", f"{b}/goTo/1"]
    path = tmp_path_factory.mktemp("rrd") / "view.rrd"
    assert run_command("view", [str(root), "--episode", *chosen, "--save", str(path)]) == 0
    return path, [ds.episode(*c.split("/")[:2], int(c.split("/")[2])) for c in chosen]


def test_saved_recording_holds_scene_entities(root, recording):
    path, episodes = recording
    rows = chunk_rows(rrd_print(path))
    ds = open_dataset(root)
    assert rows["/world"]["ViewCoordinates:xyz"] == 1
    for scene_id in ds.scene_ids:
        maps = ds.scene_maps(scene_id)
        base = f"/world/{scene_id}"
        assert rows[base]["Transform3D:translation"] == 1
        assert rows[f"{base}/mesh"]["Mesh3D:vertex_positions"] == 1
        assert rows[f"{base}/mesh"]["Mesh3D:vertex_colors"] == 1
        for navmap in maps.navmaps:
            assert rows[f"{base}/navmap/level_{navmap.level}"]["Mesh3D:vertex_colors"] == 1
            assert rows[f"/topdown/{scene_id}/level_{navmap.level}"]["Image:buffer"] == 1
        regions = instances(path, f"{base}/regions", "Boxes3D:labels")
        assert regions == [f"{r.id}:{r.label}" for r in maps.scene.regions]
        entrances = instances(path, f"{base}/entrances", "Arrows3D:labels")
        assert len(entrances) == len(maps.entrances) > 0
        assert len(instances(path, f"{base}/entrances", "Arrows3D:vectors")) == len(maps.entrances)


def test_saved_recording_holds_each_episode_and_its_replay(recording):
    path, episodes = recording
    rows = chunk_rows(rrd_print(path))
    logged = {e for e in rows if "/episodes/" in e}
    expected = set()
    for episode in episodes:
        base = f"/world/{episode.scene_id}/episodes/{episode.action}/{episode.episode_id}"
        flat = f"/topdown/{episode.scene_id}/level_{episode.level}/episodes/{episode.action}/{episode.episode_id}"
        steps = len(episode.expert_actions) + 1
        assert rows[f"{base}/path"]["LineStrips3D:strips"] == 1
        for pose in ("start", "goal", "goal_image"):
            assert rows[f"{base}/{pose}"]["Transform3D:translation"] == 1
            assert rows[f"{base}/{pose}"]["Pinhole:image_from_camera"] == 1
        assert rows[f"{base}/goal_image"]["Image:buffer"] == 1
        assert rows[f"{base}/trajectory"]["LineStrips3D:strips"] == 1
        assert rows[f"{base}/info"]["TextDocument:text"] == 1
        assert rows[f"{base}/agent"]["Pinhole:image_from_camera"] == 1
        assert rows[f"{base}/agent"]["Transform3D:translation"] == steps
        assert rows[f"{base}/agent"]["EncodedImage:blob"] == steps
        assert rows[f"{flat}/path"]["LineStrips2D:strips"] == 1
        assert rows[f"{flat}/agent"]["Points2D:positions"] == steps
        expected |= {f"{base}/{leaf}" for leaf in ("path", "start", "goal", "goal_image", "trajectory", "info", "agent")}
        expected |= {f"{flat}/path", f"{flat}/agent"}
    assert logged == expected  # only the chosen episodes


def test_recording_carries_the_step_timeline_and_blueprint(recording):
    path, _ = recording
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    stats = subprocess.run([str(RERUN), "rrd", "stats", str(path)], capture_output=True, text=True, env=env, check=True).stdout
    assert re.search(r"^step: \d+", stats, re.M)
    summary = rrd_print(path)
    assert "a2data_view" in summary
    assert "ViewBlueprint:space_origin" in summary and "/viewport" in summary


def test_expert_replay_reaches_the_goal(root):
    ds = open_dataset(root)
    agent = ds.agent
    for episode in ds:
        navmap = ds.scene_maps(episode.scene_id).navmap(episode.level)
        positions, yaws, collided = replay_expert(episode, navmap, agent)
        assert len(positions) == len(yaws) == len(episode.expert_actions) + 1
        np.testing.assert_allclose(positions[0][[0, 2]], episode.start_position[[0, 2]])
        assert np.linalg.norm((positions[-1] - episode.goal_position)[[0, 2]]) <= agent.success_distance
        assert navmap.is_navigable(positions[:, [0, 2]]).all()
        assert len(collided) == len(episode.expert_actions)


def test_mesh_for_view_drops_ceilings_and_limits_faces(root):
    ds = open_dataset(root)
    scene = ds.load_scene(ds.scene_ids[0])
    ceiling_ids = [o.id for o in scene.objects if o.category == "ceiling"]
    assert ceiling_ids
    shown = len(scene.faces) - int(np.isin(scene.face_object_ids, ceiling_ids).sum())
    positions, colors, normals = mesh_for_view(scene)
    assert positions.shape == colors.shape == normals.shape == (3 * shown, 3)
    assert colors.dtype == np.uint8 and positions.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    # no downward-facing triangle is left at ceiling height (there are some when ceilings are kept)
    ceiling_y = scene.vertices[scene.faces[np.isin(scene.face_object_ids, ceiling_ids)]][..., 1].min()

    def ceiling_like(positions, normals):
        return int(((normals[:, 1] < -0.9) & (positions[:, 1] >= ceiling_y - 1e-4)).sum())

    assert ceiling_like(positions, normals) == 0
    everything, _, all_normals = mesh_for_view(scene, ViewConfig(hidden_categories=()))
    assert len(everything) == 3 * len(scene.faces) and ceiling_like(everything, all_normals) > 0
    few, _, _ = mesh_for_view(scene, ViewConfig(max_mesh_faces=50))
    assert few.shape == (150, 3)


def test_topdown_pixels_put_paths_on_navigable_cells(root):
    ds = open_dataset(root)
    for episode in ds.filter(action="goTo"):
        navmap = ds.scene_maps(episode.scene_id).navmap(episode.level)
        image = topdown_image(navmap)
        pixels = xz_to_pixels(navmap, episode.path)
        rows, cols = np.floor(pixels[:, 1]).astype(int), np.floor(pixels[:, 0]).astype(int)
        assert (image[rows, cols] == ViewConfig().topdown_free_rgb).all()


def test_bad_selection_is_a_user_error(root, tmp_path):
    ds = open_dataset(root)
    with pytest.raises(InputError):
        select_episodes(ds, ["seven"])
    with pytest.raises(InputError):
        select_episodes(ds, ["99"])
    assert len(select_episodes(ds, ["1"])) == len(ds.scene_ids) * len(ds.actions)
    assert len(select_episodes(ds, [], limit=3)) == 3
    assert run_command("view", [str(root), "--save", str(tmp_path / "x.txt")]) == 2
    assert run_command("view", [str(root), "--action", "goPast", "--save", str(tmp_path / "x.rrd")]) == 2


def test_no_display_is_said_once_before_any_work(root, monkeypatch, capsys):
    import socket

    from a2data import viewer

    with socket.socket() as free:  # a port no viewer listens on
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]
    monkeypatch.setattr(viewer, "VIEWER_PORT", port)
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert run_command("view", [str(root), "--limit", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no display" in err and "--save OUT.rrd" in err
    with socket.socket() as listening:  # a viewer already listens: spawning only connects to it
        listening.bind(("127.0.0.1", port))
        listening.listen()
        assert viewer.display_problem() is None
    monkeypatch.setenv("DISPLAY", ":0")
    assert viewer.display_problem() is None
