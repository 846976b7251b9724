"""The dataset reader on a real two-scene build: selection, iteration, random access,
lone shards, HF ``datasets`` decoding of the shard files and no torch import."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from a2data.cli import main
from a2data.errors import DatasetError
from a2data.reader import Episode, open_dataset
from a2data.images import decode_png
from a2data.shards import DatasetLayout, read_shard_records, read_shards_table

SCENES = ("procedural:21", "procedural:22")
EPISODES, SHARD = 5, 2  # three shards per scene, the last one short


def build(tmp: Path, out: Path, action: str, split: str) -> None:
    manifest = tmp / f"{split}.txt"
    manifest.write_text("\n".join(SCENES) + "\n")
    code = main(["build", "--action", action, "--scenes", str(manifest), "--out", str(out), "--episodes-per-scene",
                 str(EPISODES), "--shard-size", str(SHARD), "--workers", "1", "--no-progress"])
    assert code == 0


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("reader")
    out = tmp / "ds"
    build(tmp, out, "goTo", "train")
    build(tmp, out, "goInto", "val")
    return out


def stored_records(root: Path) -> dict:
    layout = DatasetLayout(root)
    records = {}
    for row in read_shards_table(layout):
        for record in read_shard_records(layout.resolve(row["path"])):
            records[(record.scene_id, record.action, record.episode_id)] = record
    return records


def test_selection_by_action_scene_and_split(root):
    ds = open_dataset(root)
    assert len(ds) == 2 * len(SCENES) * EPISODES
    assert ds.actions == ("goInto", "goTo")
    assert ds.splits == ("train", "val")
    scene_ids = ds.scene_ids
    assert len(scene_ids) == 2
    assert len(ds.filter(action="goTo")) == len(SCENES) * EPISODES
    assert len(ds.filter(split="val")) == len(SCENES) * EPISODES
    assert ds.filter(split="val").actions == ("goInto",)
    assert len(ds.filter(scene=scene_ids[0], action=["goTo", "goInto"])) == 2 * EPISODES
    assert len(ds.filter(split="train", action="goInto")) == 0
    with pytest.raises(DatasetError, match="no action 'goPast'"):
        ds.filter(action="goPast")
    with pytest.raises(DatasetError, match="no split 'test'"):
        ds.filter(split="test")


def test_iteration_yields_decoded_episodes_equal_to_the_shards(root):
    ds = open_dataset(root)
    stored = stored_records(root)
    episodes = list(ds)
    assert len(episodes) == len(stored) == len(ds)
    assert [e.key for e in episodes] == list(ds.keys())
    for episode in episodes:
        assert isinstance(episode, Episode)
        record = stored[episode.key]
        assert episode.goal_image == record.goal_image
        np.testing.assert_array_equal(episode.path, record.path)
        np.testing.assert_array_equal(episode.expert_actions, record.expert_actions)
        assert episode.goal_image_rgb.shape == (ds.agent.image_height, ds.agent.image_width, 3)
        assert episode.goal_image_rgb.dtype == np.uint8 and not episode.goal_image_rgb.flags.writeable
        np.testing.assert_array_equal(episode.goal_image_rgb, decode_png(record.goal_image))
    # ids are dense per (scene, action) across the short last shard
    for scene in ds.scene_ids:
        for action in ds.actions:
            ids = [e.episode_id for e in episodes if e.scene_id == scene and e.action == action]
            assert ids == list(range(EPISODES))


def test_random_access_matches_the_stored_rows(root):
    ds = open_dataset(root)
    stored = stored_records(root)
    rng = np.random.default_rng(0)
    keys = list(stored)
    for i in rng.permutation(len(keys)):
        key = keys[i]
        episode = ds.episode(*key)
        assert episode.key == key
        np.testing.assert_array_equal(episode.start_position, stored[key].start_position)
        assert episode.geodesic_distance == stored[key].geodesic_distance
    scene = ds.scene_ids[0]
    with pytest.raises(DatasetError, match=f"episode ids 0..{EPISODES - 1}"):
        ds.episode(scene, "goTo", EPISODES)
    with pytest.raises(DatasetError, match="no goTo episodes"):
        ds.filter(action="goInto").episode(scene, "goTo", 0)


def test_one_shard_inside_and_outside_a_dataset(root, tmp_path):
    ds = open_dataset(root)
    entry = next(e for e in ds.entries if e.action == "goTo" and e.shard_index == 1)
    inside = open_dataset(entry.path)
    assert [e.key for e in inside] == [(entry.scene_id, "goTo", SHARD), (entry.scene_id, "goTo", SHARD + 1)]
    assert inside.splits == ("train",)
    lone = tmp_path / "copy.parquet"
    shutil.copy(entry.path, lone)
    alone = open_dataset(lone)
    assert [e.key for e in alone] == [e.key for e in inside]
    assert alone.episode(entry.scene_id, "goTo", SHARD + 1).key == (entry.scene_id, "goTo", SHARD + 1)
    with pytest.raises(DatasetError):
        open_dataset(tmp_path / "nothing")


def test_table_projects_columns_and_adds_the_split(root):
    ds = open_dataset(root).filter(action="goInto")
    table = ds.table(["episode_id", "geodesic_distance"])
    assert table.column_names == ["episode_id", "geodesic_distance", "split"]
    assert table.num_rows == len(ds)
    assert set(table.column("split").to_pylist()) == {"val"}
    assert (table.column("geodesic_distance").to_numpy() > 0).all()


def test_scene_maps_rebuild_the_scene_with_the_recorded_configs(root):
    ds = open_dataset(root)
    scene_id = ds.scene_ids[0]
    maps = ds.scene_maps(scene_id)
    assert maps.scene.scene_id == scene_id
    assert maps.navmaps[0].resolution == ds.settings("goTo")["navmap"]["resolution"]
    for episode in ds.filter(scene=scene_id, action="goTo"):
        navmap = maps.navmap(episode.level)
        assert navmap.is_navigable(episode.path[:, [0, 2]]).all()


def test_hf_datasets_decodes_goal_images_from_the_reader_shard_paths(root, tmp_path):
    import datasets

    ds = open_dataset(root).filter(action="goTo")
    hf = datasets.load_dataset("parquet", data_files=[str(p) for p in ds.shard_paths], split="train",
                               cache_dir=str(tmp_path / "hf"))
    assert isinstance(hf.features["goal_image"], datasets.Image)
    assert len(hf) == len(ds)
    first = hf[0]
    episode = ds.episode(first["scene_id"], first["action"], first["episode_id"])
    np.testing.assert_array_equal(np.asarray(first["goal_image"].convert("RGB")), episode.goal_image_rgb)
    assert len(first["path"]) == len(episode.path)


def test_reading_modules_do_not_import_torch():
    code = ("import sys, a2data.reader, a2data.viewer, a2data.stats, a2data.verify, a2data.cli.view, "
            "a2data.cli.stats, a2data.cli.verify; assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
