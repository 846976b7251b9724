"""``a2data export habitat``: habitat PointNav-v1 layout, round trip to the shard records,
habitat-lab's keyword-only episode classes, exported scene meshes, ZSON goal cache."""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from a2data.cli import export as export_cli
from a2data.cli import main
from a2data.errors import DatasetError, InputError
from a2data.export import (
    EPISODE_KEYS,
    GOAL_KEYS,
    INFO_KEYS,
    HabitatExportConfig,
    export_habitat,
    goal_cache,
    read_json_gz,
)
from a2data.navmap import build_navmaps
from a2data.scenes import load_scene
from a2data.scenes.mesh import export_scene
from a2data.shards import DatasetLayout, read_shard_records

ACTIONS = ("goTo", "goInto")
EPISODES = 4


# habitat-lab's NavigationEpisode / NavigationGoal are keyword-only attrs classes with
# these fields: an unknown key raises TypeError, as it would in habitat.
@dataclasses.dataclass(kw_only=True)
class NavigationGoal:
    position: list | None = None
    radius: float | None = None


@dataclasses.dataclass(kw_only=True)
class NavigationEpisode:
    episode_id: str | None = None
    scene_id: str | None = None
    scene_dataset_config: str | None = None
    additional_obj_config_paths: list | None = None
    start_position: list | None = None
    start_rotation: list | None = None
    info: dict | None = None
    goals: list | None = None
    start_room: str | None = None
    shortest_paths: list | None = None


def habitat_from_json(document: dict, scenes_dir: str | None = None) -> list[NavigationEpisode]:
    """What ``PointNavDatasetV1.from_json`` does with a content file."""
    episodes = []
    for raw in document["episodes"]:
        episode = NavigationEpisode(**raw)
        if scenes_dir is not None:
            episode.scene_id = os.path.join(scenes_dir, episode.scene_id)
        episode.goals = [NavigationGoal(**goal) for goal in episode.goals]
        episodes.append(episode)
    return episodes


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """goTo and goInto episodes of a generated house and a mesh + sidecar (2 shards each)."""
    tmp = tmp_path_factory.mktemp("export")
    data = tmp / "data"
    glb, _ = export_scene(load_scene("procedural:21"), data / "meshes")
    manifest = tmp / "val_scenes.txt"
    manifest.write_text(f"procedural:22\nmeshes/{glb.name}\n")
    out = tmp / "ds"
    for action in ACTIONS:
        code = main(["build", "--action", action, "--scenes", str(manifest), "--out", str(out), "--data-root", str(data),
                     "--episodes-per-scene", str(EPISODES), "--shard-size", "2", "--workers", "1", "--no-progress"])
        assert code == 0
    return out, data


def shard_records(out: Path) -> dict:
    """(action, scene, episode id) → record of every shard in the dataset."""
    found = {}
    for path in DatasetLayout(out).shard_files():
        for record in read_shard_records(path):
            found[record.action, record.scene_id, record.episode_id] = record
    return found


@pytest.fixture(scope="module")
def exported(dataset, tmp_path_factory):
    out, data = dataset
    target = tmp_path_factory.mktemp("habitat")
    result = export_habitat(HabitatExportConfig(dataset=out, out=target, data_root=data), log=lambda _: None)
    return result, target


def test_layout_split_and_empty_top_level_file(exported, dataset):
    result, target = exported
    assert result.split == "val_scenes"  # the manifest stem
    assert read_json_gz(target / "val_scenes" / "val_scenes.json.gz") == {"episodes": []}
    names = sorted(p.name for p in (target / "val_scenes" / "content").iterdir())
    assert names == ["procedural-21.json.gz", "procedural-22.json.gz"]
    assert result.episodes == {"goTo": 2 * EPISODES, "goInto": 2 * EPISODES}
    for path in (target / "val_scenes").rglob("*.json.gz"):
        header = path.read_bytes()[:10]
        assert header[4:8] == b"\0\0\0\0" and not header[3] & 0x08  # mtime 0, no file name


def test_round_trip_equals_the_shard_records(exported, dataset):
    result, _ = exported
    records = shard_records(dataset[0])
    seen = set()
    for content in result.content_files:
        episodes = read_json_gz(content)["episodes"]
        ids = [e["episode_id"] for e in episodes]
        assert len(set(ids)) == len(ids)
        for episode in episodes:
            info = episode["info"]
            key = (info["action"], info["scene"], info["episode_index"])
            record = records[key]
            seen.add(key)
            assert episode["episode_id"] == f"{record.action}-{record.episode_id}"
            assert content.name == f"{record.scene_id}.json.gz"
            assert np.array_equal(episode["start_position"], record.start_position)
            assert np.array_equal(episode["start_rotation"], record.start_rotation)
            (goal,) = episode["goals"]
            assert np.array_equal(goal["position"], record.goal_position) and goal["radius"] == record.goal_radius
            for name in ("goal_rotation", "goal_image_position", "goal_image_rotation", "expert_actions", "path", "entrance_ids"):
                assert np.array_equal(np.asarray(info[name]), getattr(record, name)), name
            for name in ("geodesic_distance", "euclidean_distance", "level", "region_id", "region_label", "seed"):
                assert info[name] == getattr(record, name), name
            assert tuple(info) == tuple(sorted(INFO_KEYS))
    assert seen == set(records)


def test_habitat_classes_accept_every_record(exported):
    result, _ = exported
    count = 0
    for content in result.content_files:
        document = read_json_gz(content)
        for raw in document["episodes"]:
            assert set(raw) <= set(EPISODE_KEYS) and all(set(g) <= set(GOAL_KEYS) for g in raw["goals"])
            assert isinstance(raw["episode_id"], str)
        for episode in habitat_from_json(document):
            assert isinstance(episode.goals[0], NavigationGoal) and len(episode.start_rotation) == 4
            count += 1
    assert count == 4 * EPISODES
    with pytest.raises(TypeError):  # the classes refuse what habitat refuses
        NavigationEpisode(goal_rotation=[0, 0, 0, 1])


def test_scene_files_generated_exported_and_source_named(exported, dataset):
    result, target = exported
    _, data = dataset
    generated = Path(result.scene_files["procedural-22"])
    assert generated == target / "scenes" / "procedural-22.glb" and generated.is_file()
    assert Path(result.scene_files["procedural-21"]) == data / "meshes" / "procedural-21.glb"
    # The exported mesh is in the episodes' frame: its navigable map holds every start and goal.
    reloaded = load_scene(str(generated))
    navmaps = {m.level: m for m in build_navmaps(reloaded)}
    episodes = read_json_gz(target / "val_scenes" / "content" / "procedural-22.json.gz")["episodes"]
    for episode in episodes:
        navmap = navmaps[episode["info"]["level"]]
        points = np.array([episode["start_position"], episode["goals"][0]["position"]])
        assert navmap.is_navigable(points[:, [0, 2]]).all()


def test_deterministic_and_relative_to_scenes_dir(dataset, tmp_path):
    out, data = dataset
    files = []
    for name in ("a", "b"):
        target = tmp_path / name
        config = HabitatExportConfig(dataset=out, out=target, split="train", data_root=data, scene_files="export",
                                     scenes_dir=target)
        result = export_habitat(config, log=lambda _: None)
        for episode in habitat_from_json(read_json_gz(result.content_files[0]), scenes_dir=str(target)):
            assert not Path(episode.scene_id.removeprefix(str(target) + "/")).is_absolute()
            assert Path(episode.scene_id).is_file()
        files.append({p.relative_to(target).as_posix(): p.read_bytes() for p in sorted(target.rglob("*.json.gz"))})
    assert files[0] == files[1] and len(files[0]) == 3
    with pytest.raises(InputError, match="is not inside it"):
        export_habitat(HabitatExportConfig(dataset=out, out=tmp_path / "c", data_root=data, scenes_dir=tmp_path / "c"),
                       log=lambda _: None)


def test_goal_cache_from_embeddings(dataset, tmp_path):
    """`a2data embed` (a small CLIP model with random weights) → ZSON goal caches."""
    from a2data.embed import load_embeddings

    out, data = dataset
    copy = tmp_path / "ds"
    shutil.copytree(out, copy)
    assert main(["embed", str(copy), "--clip-model", "ViT-S-32", "--clip-pretrained", "none", "--no-progress"]) == 0
    config = HabitatExportConfig(dataset=copy, out=tmp_path / "hab", actions=("goTo",), data_root=data, numeric_ids=True)
    result = export_habitat(config, log=lambda _: None)
    cache_path = next(p for p in result.goal_caches if p.stem == "procedural-22")
    assert cache_path == tmp_path / "hab" / "val_scenes" / "goal_cache" / "goTo" / "procedural-22.npy"
    cache = np.load(cache_path)
    embeddings = load_embeddings(copy, "goTo", "procedural-22")
    assert cache.dtype == np.float16 and cache.shape == (EPISODES, 1, embeddings.shape[1])
    # ZSON indexes the cache with int(episode_id)
    for episode in read_json_gz(result.split_dir / "content" / "procedural-22.json.gz")["episodes"]:
        index = int(episode["episode_id"])
        assert np.array_equal(cache[index, 0], embeddings[episode["info"]["episode_index"]].astype(np.float16))
    assert result.episodes == {"goTo": 2 * EPISODES}
    with pytest.raises(InputError, match="no embeddings of RN50"):
        export_habitat(dataclasses.replace(config, clip_model="RN50", out=tmp_path / "hab2"), log=lambda _: None)


def test_goal_cache_checks():
    assert goal_cache(np.zeros((0, 8))).shape == (0, 1, 8)
    values = np.linspace(-1, 1, 12).reshape(3, 4)
    cache = goal_cache(values)
    assert cache.dtype == np.float16 and np.allclose(cache[:, 0], values, atol=1e-3)
    for bad in (np.zeros(4), np.zeros((2, 3), dtype=np.int64), np.array([[np.nan, 0.0]])):
        with pytest.raises(ValueError, match="goal embeddings"):
            goal_cache(bad)


def test_bad_requests_are_input_errors(dataset, tmp_path):
    out, data = dataset
    with pytest.raises(InputError, match="--numeric-ids needs exactly one --action"):
        export_habitat(HabitatExportConfig(dataset=out, out=tmp_path, data_root=data, numeric_ids=True))
    with pytest.raises(InputError, match="has no goPast episodes"):
        export_habitat(HabitatExportConfig(dataset=out, out=tmp_path, actions=("goPast",)))
    with pytest.raises(InputError, match="--scene-files"):
        HabitatExportConfig(dataset=out, out=tmp_path, scene_files="copy")
    export_habitat(HabitatExportConfig(dataset=out, out=tmp_path, data_root=data, actions=("goTo",)), log=lambda _: None)
    with pytest.raises(InputError, match="exists; pass --overwrite"):
        export_habitat(HabitatExportConfig(dataset=out, out=tmp_path, data_root=data, actions=("goTo",)))
    export_habitat(HabitatExportConfig(dataset=out, out=tmp_path, data_root=data, overwrite=True), log=lambda _: None)
    with pytest.raises(DatasetError, match="no dataset at"):
        export_habitat(HabitatExportConfig(dataset=tmp_path / "nothing", out=tmp_path / "x"))


def test_command_line(dataset, tmp_path, capsys):
    out, data = dataset
    parser = argparse.ArgumentParser()
    export_cli.add_arguments(parser)
    args = parser.parse_args(["habitat", str(out), "--out", str(tmp_path), "--split", "val", "--action", "goInto",
                              "--data-root", str(data), "--scene-dataset-config", "hm3d.scene_dataset_config.json"])
    assert export_cli.run(args) == 0
    assert "episodes (goInto 8) of 2 scenes" in capsys.readouterr().out
    episodes = read_json_gz(tmp_path / "val" / "content" / "procedural-21.json.gz")["episodes"]
    assert {e["scene_dataset_config"] for e in episodes} == {"hm3d.scene_dataset_config.json"}
    assert all(e["info"]["region_id"] >= 0 and e["info"]["entrance_ids"] for e in episodes)
    with gzip.open(tmp_path / "val" / "val.json.gz", "rt") as f:
        assert f.read() == '{"episodes":[]}'
