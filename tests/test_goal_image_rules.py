"""The goal-image rules beside the paper's (``--well-posed``, ``--gopast-beyond``,
``--exit-image door``, ``--gothrough-image door``): each action's end follows from its
goal image. Built through the real CLI on generated houses, checked from the stored rows."""

from __future__ import annotations

import numpy as np
import pytest

from a2data.agent import quaternion_to_yaw
from a2data.cli import main
from a2data.errors import InputError
from a2data.reader import open_dataset
from a2data.sampling import SamplingConfig
from a2data.wellposed import beyond_landmark, well_posedness
from dataset_fixtures import build_dataset

SCENES = ("procedural:0", "procedural:5?rooms=8")


@pytest.fixture(scope="module")
def well_posed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wellposed")
    return open_dataset(build_dataset(tmp, SCENES, ("goPast", "goThrough", "exit"), 8, shard_size=8,
                                      extra=("--well-posed", "--max-geodesic", "8")))


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("paper")
    return open_dataset(build_dataset(tmp, SCENES, ("goPast", "exit"), 8, shard_size=8, extra=("--max-geodesic", "8")))


def _facing(yaw: float) -> np.ndarray:
    return np.array([-np.sin(yaw), -np.cos(yaw)])  # yaw 0 looks along −Z


def test_gopast_ends_the_set_distance_past_its_image(well_posed, paper):
    records = list(well_posed.filter(action="goPast").records())
    assert len(records) == 16
    for r in records:
        path = np.asarray(r.path)[:, [0, 2]]
        image = np.asarray(r.goal_image_position)[[0, 2]]
        assert beyond_landmark(path, image) == pytest.approx(1.5, abs=0.05)
        assert np.linalg.norm(np.diff(path, axis=0), axis=1).sum() >= 1.5 + 1.5 - 1e-6
        # and it looks the way on: along the path's segment it stands on
        seg = path[1:] - path[:-1]
        t = np.clip(np.einsum("ij,ij->i", image - path[:-1], seg) / np.maximum((seg ** 2).sum(1), 1e-12), 0, 1)
        i = int(np.argmin(np.linalg.norm(path[:-1] + t[:, None] * seg - image, axis=1)))
        way = seg[i] / np.linalg.norm(seg[i])
        assert _facing(float(quaternion_to_yaw(r.goal_image_rotation))) @ way == pytest.approx(1.0, abs=1e-3)
    assert well_posed.settings("goPast")["sampling"]["gopast_yaw_jitter_deg"] == 0.0
    # the paper's rule leaves the distance open: the image at the path's middle
    spread = [beyond_landmark(np.asarray(r.path)[:, [0, 2]], np.asarray(r.goal_image_position)[[0, 2]])
              for r in paper.filter(action="goPast").records()]
    assert np.ptp(spread) > 0.5


@pytest.mark.parametrize("action", ["exit", "goThrough"])
def test_door_image_stands_inside_at_the_entrance_left_by_facing_in(well_posed, action):
    records = list(well_posed.filter(action=action).records())
    assert len(records) == 16
    for r in records:
        maps = well_posed.scene_maps(r.scene_id)
        entrance = next(e for e in maps.entrances if e.id == r.entrance_ids[-1])
        image = np.asarray(r.goal_image_position)[[0, 2]]
        assert np.linalg.norm(image - entrance.center[[0, 2]]) <= 1.0
        # facing back into the region: along the entrance's inward normal
        assert _facing(float(quaternion_to_yaw(r.goal_image_rotation))) @ entrance.normal_xz > 0.3
        # and the episode ends beyond it, outside the region, within the entrance radius
        end = np.asarray(r.goal_position)[[0, 2]]
        assert (end - entrance.center[[0, 2]]) @ entrance.normal_xz < 0
        assert np.linalg.norm(end - image) <= 1.5 + 1.0 + 1e-6


def test_well_posedness_figures_see_the_door_rule(well_posed, paper):
    ours = well_posedness(well_posed)
    for action in ("exit", "goThrough"):
        assert ours[action].image_at_end_entrance.mean() >= 0.9
    theirs = well_posedness(paper)
    assert theirs["exit"].image_at_end_entrance.mean() < ours["exit"].image_at_end_entrance.mean()


def test_the_rules_are_recorded_in_the_dataset(well_posed, paper):
    assert well_posed.settings("exit")["sampling"]["exit_image"] == "door"
    assert well_posed.settings("goThrough")["sampling"]["gothrough_image"] == "door"
    assert well_posed.settings("goPast")["sampling"]["gopast_beyond"] == 1.5
    assert paper.settings("exit")["sampling"]["exit_image"] == "start"
    assert paper.settings("goPast")["sampling"]["gopast_beyond"] is None


def test_flags_given_beside_well_posed_win(tmp_path):
    out = build_dataset(tmp_path, SCENES[:1], ("exit",), 2, extra=("--well-posed", "--exit-image", "start"))
    settings = open_dataset(out).settings("exit")["sampling"]
    assert settings["exit_image"] == "start" and settings["gothrough_image"] == "door"


@pytest.mark.parametrize("fields, words", [
    ({"exit_image": "door-ish"}, ["exit_image", "'start', 'door'", "'door-ish'"]),
    ({"gothrough_image": "end"}, ["gothrough_image", "'middle', 'door'"]),
    ({"gopast_beyond": -1.0}, ["gopast_beyond", "-1.0"]),
    ({"gopast_beyond": 40.0}, ["gopast_beyond", "max_geodesic"]),
    ({"gopast_beyond": 4.0, "max_geodesic": 5.0}, ["gopast_min_geodesic", "3.5 m"]),
])
def test_bad_rules_are_named(fields, words):
    with pytest.raises(InputError) as error:
        SamplingConfig(**fields)
    for word in words:
        assert word in str(error.value)


def test_cli_rejects_a_bad_beyond_distance(tmp_path, capsys):
    manifest = tmp_path / "m.txt"
    manifest.write_text("procedural:0\n")
    code = main(["build", "--action", "goPast", "--scenes", str(manifest), "--out", str(tmp_path / "ds"),
                 "--gopast-beyond", "0", "--no-progress"])
    assert code != 0
    assert "gopast_beyond" in capsys.readouterr().err
    assert not (tmp_path / "ds" / "data").exists()


def test_settings_recorded_before_a_field_existed_compare_equal_with_its_default(paper):
    """A dataset written before the goal-image fields existed records none of them; filled in
    with their defaults (the paper's rules, the behaviour before them) its settings equal this
    version's, so ``--resume`` goes on; a recorded value is never replaced."""
    from a2data.buildsettings import with_defaults

    now = paper.settings("exit")
    older = {**now, "sampling": {k: v for k, v in now["sampling"].items()
                                 if k not in ("exit_image", "gothrough_image", "gopast_beyond")}}
    assert older != now and with_defaults(older) == now
    door = {**now, "sampling": {**now["sampling"], "exit_image": "door"}}
    assert with_defaults(door)["sampling"]["exit_image"] == "door"


@pytest.mark.parametrize("rules", [(), ("--well-posed",)])
def test_vln_figure_is_the_geodesic_from_the_last_goal_image_to_the_end(tmp_path, rules):
    """How often going to the last sub-task's goal image is already a VLN success: the
    geodesic from that camera to the episode's end, never shorter than the straight line."""
    from a2data.wellposed import markdown

    dataset = open_dataset(build_dataset(tmp_path, SCENES, ("vln",), 3, shard_size=3, extra=rules))
    figures = well_posedness(dataset)["vln"]
    records = list(dataset.records())
    assert len(figures.image_to_end_m) == len(records) == 6
    straight = np.array([np.linalg.norm((np.asarray(r.goal_image_position) - np.asarray(r.goal_position))[[0, 2]])
                         for r in records])
    assert np.all(np.isfinite(figures.image_to_end_m)) and np.all(figures.image_to_end_m >= straight - 1e-6)
    share = f"{np.mean(figures.image_to_end_m <= 3.0):.0%} of 6 episodes"
    assert f"of the episode's end in {share}" in markdown({"vln": figures})
