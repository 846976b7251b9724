"""``a2data stats`` on a real two-scene build: the figures' numbers and the PNGs + README."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from dataset_fixtures import build_dataset, run_command
from a2data.reader import open_dataset
from a2data.shards import DatasetLayout, read_shards_table
from a2data.stats import dataset_figures

SCENES = ("procedural:41", "procedural:42")
ACTIONS = ("goTo", "goThrough")
EPISODES = 4


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("stats"), SCENES, ACTIONS, episodes=EPISODES)


@pytest.fixture(scope="module")
def report(root, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report")
    assert run_command("stats", [str(root), "--out", str(out)]) == 0
    return out


def test_figures_count_every_episode_and_rejection(root):
    ds = open_dataset(root)
    figures = dataset_figures(ds)
    assert figures.actions == tuple(sorted(ACTIONS))
    assert figures.total == len(ds) == len(SCENES) * len(ACTIONS) * EPISODES
    for action in ACTIONS:
        assert len(figures.geodesic[action]) == len(SCENES) * EPISODES
        assert (figures.ratio[action] >= 1.0 - 1e-9).all()  # a path is never shorter than the straight line
        assert (figures.expert_steps[action] > 0).all()
    assert set(figures.episodes.values()) == {EPISODES}
    totals: dict = {}
    for row in read_shards_table(DatasetLayout(root)):
        for reason, count in json.loads(row["rejections"]).items():
            totals.setdefault(row["action"], {}).setdefault(reason, 0)
            totals[row["action"]][reason] += count
    assert {a: dict(r) for a, r in figures.rejections.items() if r} == totals


def test_report_writes_readable_pngs_linked_from_the_readme(root, report):
    ds = open_dataset(root)
    names = ["geodesic_distance", "geodesic_ratio", "episodes_per_scene", "rejections", "goal_images",
             *(f"topdown_{s}" for s in ds.scene_ids)]
    readme = (report / "README.md").read_text()
    for name in names:
        image = cv2.imread(str(report / f"{name}.png"))
        assert image is not None and image.shape[0] > 100 and image.shape[1] > 100, name
        assert image.std() > 5, f"{name}.png is blank"
        assert f"]({name}.png)" in readme
    assert f"{len(ds)} episodes" in readme
    for action in ACTIONS:
        assert re.search(rf"^\| {action} \| {len(SCENES) * EPISODES} \| {len(SCENES)} \|", readme, re.M)


def test_goal_image_grid_shows_the_goal_images(report):
    # the grid holds the goal images themselves: its colours include those of the scene textures,
    # far more distinct colours than a plot of bars
    grid = cv2.imread(str(report / "goal_images.png"))
    bars = cv2.imread(str(report / "episodes_per_scene.png"))
    distinct = lambda image: len(np.unique(image.reshape(-1, 3) // 8, axis=0))  # noqa: E731
    assert distinct(grid) > 4 * distinct(bars)


def test_bad_arguments_are_user_errors(root, tmp_path):
    assert run_command("stats", [str(root), "--out", str(tmp_path), "--bins", "0"]) == 2
    assert run_command("stats", [str(root), "--out", str(tmp_path), "--action", "exit"]) == 2
    assert run_command("stats", [str(tmp_path / "none"), "--out", str(tmp_path)]) == 2
