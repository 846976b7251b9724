"""``a2data build`` over every scene source at once (procedural, mesh + sidecar, Matterport
.house + mesh, HM3D glb + semantics, ProcTHOR JSON), two-floor houses, and bad scene
files going through the build."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import trimesh

import formats
from a2data.agent import AgentConfig
from a2data.cli import main
from a2data.export import HabitatExportConfig, export_habitat, read_json_gz
from a2data.navmap import build_navmaps
from a2data.scenes import load_scene
from a2data.scenes.mesh import export_scene, sidecar_path
from a2data.shards import DatasetLayout, read_scenes_table, read_shard_records

EPISODES = 4
SAME_FLOOR = 0.5
"""Largest |Δy| (m) between an episode's start and goal (habitat's same-floor rule)."""


def build(manifest: Path, out: Path, action: str, data_root: Path | None = None, episodes: int = EPISODES) -> int:
    args = ["build", "--action", action, "--scenes", str(manifest), "--out", str(out), "--episodes-per-scene", str(episodes),
            "--shard-size", str(min(episodes, 6)), "--workers", "1", "--no-progress"]
    return main(args + (["--data-root", str(data_root)] if data_root is not None else []))


def records_by_scene(out: Path) -> dict:
    found: dict = {}
    for path in DatasetLayout(out).shard_files():
        for record in read_shard_records(path):
            found.setdefault((record.scene_id, record.action), []).append(record)
    return found


# --- fixtures in the real formats -------------------------------------------------------------


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def write_mp3d_walled(folder: Path, name: str = "scan") -> Path:
    """The formats.py ``.house`` layout with a Z-up mesh that has walls and slab floors:
    bedroom x∈[0, 4] and kitchen x∈[4, 8] (y∈[0, 3]) joined by a doorway y∈[1, 2] in
    the wall x = 4 (the house's portal), and the upper hallway's floor a slab at z = 3."""
    house = formats.write_mp3d(folder, name, mesh=None)
    t, h = 0.15, 2.5
    parts = [
        _box([-t, -t, -0.1], [8 + t, 3 + t, 0.0]),  # ground floor slab
        _box([-t, -t, 0], [0, 3 + t, h]), _box([8, -t, 0], [8 + t, 3 + t, h]),
        _box([-t, -t, 0], [8 + t, 0, h]), _box([-t, 3, 0], [8 + t, 3 + t, h]),
        _box([4 - t / 2, 0, 0], [4 + t / 2, 1, h]), _box([4 - t / 2, 2, 0], [4 + t / 2, 3, h]),  # doorway y∈[1, 2]
        _box([0, 0, 2.9], [4, 3, 3.0]),  # upper floor slab: its underside faces down
        _box([-t, -t, 3], [0, 3 + t, 3 + h]), _box([4, -t, 3], [4 + t, 3 + t, 3 + h]),
        _box([-t, -t, 3], [4 + t, 0, 3 + h]), _box([-t, 3, 3], [4 + t, 3 + t, 3 + h]),
    ]  # fmt: skip
    trimesh.util.concatenate(parts).export(folder / f"{name}.glb")
    return house


def write_plain_mesh(folder: Path, seed: int, name: str = "plain") -> Path:
    """A generated house exported as a plain GLB + regions sidecar, renamed ``<name>``."""
    glb, side = export_scene(load_scene(f"procedural:{seed}"), folder)
    target = folder / f"{name}.glb"
    glb.rename(target)
    side.rename(sidecar_path(target))
    return target


SOURCES = {"procedural-31": "procedural", "plain": "mesh", "scan": "mp3d", "abc": "hm3d", "house": "procthor"}


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """goTo and goInto built from a manifest of all five sources, relative paths, --data-root."""
    tmp = tmp_path_factory.mktemp("mixed")
    data = tmp / "scene_data"
    write_plain_mesh(data / "meshes", 32)
    write_mp3d_walled(data / "mp3d")
    formats.write_hm3d(data / "hm3d", "abc")
    formats.write_procthor(data / "procthor" / "house.json")
    lists = tmp / "lists"  # not the data folder: relative entries need --data-root
    lists.mkdir()
    manifest = lists / "mixed.txt"
    manifest.write_text("procedural:31\nmeshes/plain.glb\nmp3d/scan.house\nhm3d/abc.glb  # HM3D\nprocthor/house.json\n")
    out = tmp / "ds"
    codes = {action: build(manifest, out, action, data) for action in ("goTo", "goInto")}
    return out, data, codes


def test_every_source_gives_episodes_of_both_actions(mixed):
    out, _, codes = mixed
    assert codes == {"goTo": 0, "goInto": 0}
    rows = read_scenes_table(DatasetLayout(out))
    assert {(r["scene_id"], r["action"]) for r in rows} == {(s, a) for s in SOURCES for a in ("goTo", "goInto")}
    for row in rows:
        assert row["status"] == "ok", row
        assert row["source"] == SOURCES[row["scene_id"]] and row["episodes"] == EPISODES
        assert not Path(row["uri"]).is_absolute()  # the manifest's relative entry, as written
        if row["action"] == "goInto":
            assert row["num_regions"] >= 2 and row["num_entrances"] >= 1
    found = records_by_scene(out)
    for scene in SOURCES:
        for action in ("goTo", "goInto"):
            records = found[scene, action]
            assert [r.episode_id for r in records] == list(range(EPISODES))
            for r in records:
                assert abs(r.start_position[1] - r.goal_position[1]) <= SAME_FLOOR
                if action == "goInto":
                    assert r.region_id >= 0 and len(r.entrance_ids) == 1


def test_mixed_dataset_exports_to_habitat(mixed, tmp_path):
    out, data, _ = mixed
    result = export_habitat(HabitatExportConfig(dataset=out, out=tmp_path, data_root=data), log=lambda _: None)
    assert result.split == "mixed"
    paths = {scene: Path(p) for scene, p in result.scene_files.items()}
    assert paths["scan"] == data / "mp3d" / "scan.glb" and paths["abc"] == data / "hm3d" / "abc.glb"
    assert paths["plain"] == data / "meshes" / "plain.glb"
    assert paths["house"] == tmp_path / "scenes" / "house.glb" and paths["procedural-31"].parent == tmp_path / "scenes"
    assert all(p.is_file() for p in paths.values())
    assert sum(len(read_json_gz(f)["episodes"]) for f in result.content_files) == 2 * EPISODES * len(SOURCES)


# --- two floors ----------------------------------------------------------------------------


def test_two_floor_house_episodes_stay_on_one_level(tmp_path):
    uri = "procedural:3?floors=2"
    manifest = tmp_path / "two.txt"
    manifest.write_text(uri + "\n")
    out = tmp_path / "ds"
    episodes = 6
    for action in ("goTo", "goInto"):
        assert build(manifest, out, action, episodes=episodes) == 0
    scene = load_scene(uri)
    navmaps = {m.level: m for m in build_navmaps(scene)}
    assert len(navmaps) == 2
    regions = {r.id: r for r in scene.regions}
    max_climb = AgentConfig().max_climb
    for (scene_id, action), records in records_by_scene(out).items():
        assert len(records) == episodes
        for r in records:
            navmap = navmaps[r.level]
            points = np.array([r.start_position, r.goal_position, r.goal_image_position])
            assert abs(points[0, 1] - points[1, 1]) <= SAME_FLOOR
            assert np.all(np.abs(points[:, 1] - navmap.floor_y) <= max_climb), (action, r.level, points[:, 1])
            assert navmap.is_navigable(points[:2][:, [0, 2]]).all()
            if action == "goInto":
                assert regions[r.region_id].level == r.level
        assert {r.level for r in records} == set(navmaps), f"{action}: levels {[r.level for r in records]}"


# --- bad scene files through the build ----------------------------------------------------------


def _bad_house(folder: Path) -> tuple[Path, list[str]]:
    lines = formats.mp3d_house_text().splitlines()
    number = next(i for i, line in enumerate(lines) if line.startswith("R  1 "))
    lines[number] = " ".join(lines[number].split()[:10])
    house = formats.write_mp3d(folder, "scan", text="\n".join(lines) + "\n")
    return house, [str(house), f"line {number + 1}", "R record has 9 fields", "'ylo'"]


def _bad_semantic_txt(folder: Path) -> tuple[Path, list[str]]:
    glb = formats.write_hm3d(folder, "abc", extra_txt_lines=('9,123456,"lamp",0',))
    return glb, ["abc.semantic.txt", f"line {len(formats.HM3D_OBJECTS) + 2}", "123456"]


def _bad_procthor_door(folder: Path) -> tuple[Path, list[str]]:
    house = copy.deepcopy(formats.procthor_house())
    house["doors"][0]["room1"] = "room|9"
    path = formats.write_procthor(folder / "house.json", house)
    return path, [str(path), "door 'door|2|3'", "'room1'", "room|9"]


@pytest.mark.parametrize("write_bad", [_bad_house, _bad_semantic_txt, _bad_procthor_door], ids=["house", "hm3d", "procthor"])
def test_bad_scene_fails_alone_and_the_build_exits_1(tmp_path, write_bad):
    bad, expected = write_bad(tmp_path / "data")
    manifest = tmp_path / "m.txt"
    manifest.write_text(f"{bad.relative_to(tmp_path / 'data')}\nprocedural:41\n")
    out = tmp_path / "ds"
    assert build(manifest, out, "goTo", tmp_path / "data", episodes=2) == 1
    rows = {r["scene_id"]: r for r in read_scenes_table(DatasetLayout(out))}
    good = rows.pop("procedural-41")
    assert good["status"] == "ok" and good["episodes"] == 2
    (row,) = rows.values()
    assert row["status"] == "failed" and row["episodes"] == 0
    for text in expected:
        assert text in row["error"], (text, row["error"])
    assert not (out / "data" / "goTo" / row["scene_id"]).exists()
