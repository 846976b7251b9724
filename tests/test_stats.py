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
from a2data.stats import dataset_figures, topdown_scenes, uniform_counts
from a2data.topdown import LEGEND, draw_level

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
    names = ["geodesic_distance", "geodesic_ratio", "rejections", "goal_images", *(f"topdown_{s}" for s in ds.scene_ids)]
    readme = (report / "README.md").read_text()
    for name in names:
        image = cv2.imread(str(report / f"{name}.png"))
        assert image is not None and image.shape[0] > 100 and image.shape[1] > 100, name
        assert image.std() > 5, f"{name}.png is blank"
        assert f"]({name}.png)" in readme
    assert f"{len(ds)} episodes" in readme
    for action in ACTIONS:
        assert re.search(rf"^\| {action} \| {len(SCENES) * EPISODES} \| {len(SCENES)} \|", readme, re.M)


def test_equal_counts_are_a_line_not_bars(root, report):
    readme = (report / "README.md").read_text()
    assert not (report / "episodes_per_scene.png").exists()
    assert f"Every scene has {EPISODES} episodes of goThrough, {EPISODES} episodes of goTo" in readme
    assert "2 actions, 2 scenes" in readme


def test_unequal_counts_get_bars_and_one_action_is_singular(tmp_path):
    # goPast is built in the first scene only, goTo in both: goPast's count differs per scene
    root = build_dataset(tmp_path, SCENES[:1], ("goPast",), episodes=2)
    both = tmp_path / "both" / "train.txt"
    both.parent.mkdir()
    both.write_text("\n".join(SCENES) + "\n")
    assert run_command("build", ["--action", "goTo", "--scenes", str(both), "--out", str(root), "--episodes-per-scene", "2",
                                 "--workers", "1", "--no-progress"]) == 0
    ds = open_dataset(root)
    figures = dataset_figures(ds)
    assert figures.episodes.get((ds.scene_ids[1], "goPast"), 0) == 0 and uniform_counts(figures) is None
    out = tmp_path / "report"
    assert run_command("stats", [str(root), "--out", str(out), "--no-progress"]) == 0
    assert cv2.imread(str(out / "episodes_per_scene.png")).std() > 5
    assert "Every scene has" not in (out / "README.md").read_text()
    single = tmp_path / "single"
    assert run_command("stats", [str(root), "--out", str(single), "--action", "goTo", "--no-progress"]) == 0
    assert "4 episodes, 1 action, 2 scenes" in (single / "README.md").read_text()


def test_topdown_maps_cover_scenes_in_natural_order_up_to_the_limit(root, tmp_path):
    assert topdown_scenes(["procedural-10", "procedural-3", "procedural-2", "hm3d-x"], 3) == [
        "hm3d-x", "procedural-2", "procedural-3"]
    out = tmp_path / "one"
    assert run_command("stats", [str(root), "--out", str(out), "--max-topdown", "1", "--no-progress"]) == 0
    first = topdown_scenes(open_dataset(root).scene_ids, 1)[0]
    assert sorted(p.name for p in out.glob("topdown_*.png")) == [f"topdown_{first}.png"]
    assert "Top-down maps of the first 1 of 2 scenes" in (out / "README.md").read_text()


def test_topdown_legend_names_every_mark_drawn(root):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = open_dataset(root)
    maps = ds.scene_maps(ds.scene_ids[0])
    episode = next(iter(ds.filter(scene=ds.scene_ids[0], action="goThrough")))
    fig, ax = plt.subplots()
    draw_level(ax, maps.navmaps[0], maps.scene.regions, maps.entrances, maps.scene.doors, [episode.path])
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    plt.close(fig)
    assert labels == [LEGEND[k] for k in ("navigable", "region", "door", "entrance", "path", "start", "goal")]


def test_goal_image_grid_shows_the_goal_images(report):
    # the grid holds the goal images themselves: its colours include those of the scene textures,
    # far more distinct colours than a plot of bars
    grid = cv2.imread(str(report / "goal_images.png"))
    bars = cv2.imread(str(report / "rejections.png"))
    distinct = lambda image: len(np.unique(image.reshape(-1, 3) // 8, axis=0))  # noqa: E731
    assert distinct(grid) > 4 * distinct(bars)


def test_bad_arguments_are_user_errors(root, tmp_path):
    assert run_command("stats", [str(root), "--out", str(tmp_path), "--bins", "0"]) == 2
    assert run_command("stats", [str(root), "--out", str(tmp_path), "--action", "exit"]) == 2
    assert run_command("stats", [str(tmp_path / "none"), "--out", str(tmp_path)]) == 2


def test_well_posedness_figures_per_action(root, report):
    from a2data.wellposed import WellPosedConfig, markdown, well_posedness

    figures = well_posedness(open_dataset(root))
    through = figures["goThrough"]
    assert through.episodes == len(SCENES) * EPISODES and len(through.entrances) == through.episodes
    assert (through.entrances >= 2).all()  # the sampler needs two entrances
    assert len(figures["goTo"].entrances) == 0 and len(figures["goTo"].view_free_m) == figures["goTo"].episodes
    assert (figures["goTo"].view_free_m >= 0).all() and (figures["goTo"].view_free_m <= WellPosedConfig().max_ray).all()
    text = markdown(figures)
    assert "| goThrough | 8 |" in text and "## Well-posedness" in (report / "README.md").read_text()
