"""Probe navigators (a2train.probe, a2train.egocentric): the observation's geometry and
packing, training by BC and DAgger from the CLI, eval / the matrix with region success,
vln-eval's oracle-perception rows, bad inputs, and that the probe tells a goThrough
dataset whose paths skip the region from a correct one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from navgrids import empty_room, navmap_from_grid

from a2data.agent import quaternion_to_yaw
from a2train.checkpoint import read_checkpoint
from a2train.cli import main
from a2train.egocentric import ProbeViewConfig, egocentric_crop, goal_plane, probe_observation, unpack_observation
from a2train.env import EnvConfig, GoalConfig, NavEnv
from a2train.probe import ProbeConfig, ProbePolicy, unpack
from a2train.run import latest_checkpoint

SCENES = ("procedural:7",)
SCENE_ID = "procedural-7"
VIEW = ProbeViewConfig(size=16, cell_m=0.25)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    from dataset_fixtures import build_dataset

    return build_dataset(tmp_path_factory.mktemp("probe"), SCENES, ["goTo", "goThrough"], 6, shard_size=6)


def test_crop_is_heading_up_and_marks_the_goal():
    navmap = navmap_from_grid(empty_room(60, 60))  # 3 m × 3 m at 5 cm
    centre = navmap.cells_to_xz(np.array([[30, 30]]))[0]
    ahead = centre + [0.0, -1.2]  # yaw 0 looks along −Z
    crop = egocentric_crop(navmap, centre, 0.0, VIEW)  # 16 cells of 0.25 m: 2 m each way
    assert crop[VIEW.size // 2, VIEW.size // 2]  # the agent stands on floor
    assert not crop[0].any() and not crop[-1].any()  # 1.9 m ahead and behind lie beyond the room's 1.5 m half
    assert crop[VIEW.size // 2].sum() < VIEW.size and crop[VIEW.size // 2, 4:12].all()
    turned = egocentric_crop(navmap, centre, np.pi / 2, VIEW)  # a quarter turn left: the map turns right
    np.testing.assert_array_equal(turned, np.rot90(crop, k=-1))
    plane = goal_plane(centre, 0.0, ahead, VIEW)
    rows, cols = np.nonzero(plane)
    assert abs(rows.mean() - 2.7) < 0.6 and abs(cols.mean() + 0.5 - VIEW.size / 2) < 1  # 1.2 m ahead, centred
    assert not goal_plane(centre, 0.0, centre + [0.0, 50.0], VIEW).any()  # off the crop: no marker


def test_packing_round_trips_in_numpy_and_torch():
    navmap = navmap_from_grid(empty_room(60, 60))
    position = navmap.cells_to_xz(np.array([[30, 30]]))[0]
    packed = probe_observation(navmap, position, 0.3, position + [1.0, 0.0], 1.0, VIEW)
    assert packed.shape == (VIEW.num_bytes,) and packed.dtype == np.uint8
    crop, plane, pose = unpack_observation(packed, VIEW)
    np.testing.assert_array_equal(crop, egocentric_crop(navmap, position, 0.3, VIEW))
    planes, pose_t = unpack(torch.from_numpy(np.stack([packed, packed])), VIEW)
    np.testing.assert_array_equal(planes[1, 0].numpy().astype(bool), crop)
    np.testing.assert_array_equal(planes[0, 1].numpy().astype(bool), plane)
    np.testing.assert_allclose(pose_t[0].numpy(), pose)
    with pytest.raises(Exception, match="goal source 'pose'"):
        unpack(torch.zeros(1, 7, dtype=torch.uint8), VIEW)


def test_pose_environment_renders_nothing_and_scores_region_success(dataset):
    env = NavEnv(EnvConfig(dataset, "goThrough", goal=GoalConfig(source="pose"), probe_view=VIEW),
                 episodes=[(SCENE_ID, "goThrough", 0)])
    obs = env.reset()
    assert set(obs) == {"probe", "goal"} and obs["probe"].shape == (VIEW.num_bytes,)
    record = env.dataset.record(SCENE_ID, "goThrough", 0)
    np.testing.assert_allclose(obs["goal"], [record.goal_image_position[0], record.goal_image_position[2],
                                             quaternion_to_yaw(record.goal_image_rotation)], atol=1e-5)
    assert env._scenes[SCENE_ID].renderer is None
    for action in record.expert_actions:  # the expert meets its own region rule
        _, _, done, info = env.step(int(action))
    assert done and info["metrics"]["success"] == 1.0 and info["metrics"]["region_success"] == 1.0


def train(dataset: Path, out: Path, action: str, *extra: str) -> Path:
    argv = ["finetune", "--data", str(dataset), "--action", action, "--out", str(out), "--preset", "probe",
            "--goal-source", "pose", "--no-progress", "--bc-batch-episodes", "3", *extra]
    assert main(argv) == 0
    return latest_checkpoint(out)


def test_probe_trains_by_bc_and_dagger_and_plays_in_eval_and_the_matrix(dataset, tmp_path, capsys):
    goto = train(dataset, tmp_path / "goTo", "goTo", "--algo", "bc", "--total-steps", "60")
    ckpt = read_checkpoint(goto)
    assert isinstance(ckpt.model_args, ProbeConfig) and ckpt.config["goal"]["source"] == "pose"
    through = train(dataset, tmp_path / "goThrough", "goThrough", "--algo", "dagger", "--init", str(goto),
                    "--total-steps", "40", "--num-envs", "2", "--in-process-envs", "--dagger-episodes", "2")
    capsys.readouterr()
    out = tmp_path / "m.json"
    assert main(["eval", "--data", str(dataset), "--checkpoint", f"goTo={goto}", "--checkpoint",
                 f"goThrough={through}", "--episodes", "3", "--json", str(out)]) == 0
    assert "regionSR" in capsys.readouterr().out
    matrix = json.loads(out.read_text())
    assert list(matrix["navigators"]) == ["goTo", "goThrough", "random", "expert"]
    cell = matrix["navigators"]["expert"]["actions"]["goThrough"]
    assert cell["region_success"] == 1.0 and cell["region_success_low"] > 0.3
    assert all(m["goal_source"] == "pose" for m in matrix["navigators"].values())


def test_probe_bad_inputs_exit_2(dataset, tmp_path, capsys):
    base = ["finetune", "--data", str(dataset), "--action", "goTo", "--out", str(tmp_path / "x"), "--no-progress"]
    assert main([*base, "--preset", "probe"]) == 2  # no --goal-source pose
    assert main([*base, "--goal-source", "pose"]) == 2  # no --preset probe
    assert main([*base, "--preset", "probe", "--goal-source", "pose", "--algo", "ppo"]) == 2
    err = capsys.readouterr().err
    assert "--goal-source pose" in err and "--algo bc or dagger" in err
    policy = ProbePolicy(ProbeConfig())
    from a2train.checkpoint import save_checkpoint

    ckpt = save_checkpoint(tmp_path / "p.pt", policy, config={"goal": {"source": "pose"}})
    assert main(["eval", "--data", str(dataset), "--checkpoint", str(ckpt), "--episodes", "1",
                 "--goal-source", "learned"]) == 2
    assert "use --goal-source pose" in capsys.readouterr().err


def test_vln_eval_gives_probe_navigators_the_goal_pose(tmp_path, capsys):
    from dataset_fixtures import build_dataset

    from a2train.checkpoint import save_checkpoint

    data = build_dataset(tmp_path, ["procedural:3"], ["vln"], 2, shard_size=2)
    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "probe.pt", ProbePolicy(ProbeConfig()), config={"goal": {"source": "pose"}})
    seen = []
    original = ProbePolicy.act

    def spy(self, observations, *args, **kwargs):
        seen.append(tuple(observations["goal"].shape))
        return original(self, observations, *args, **kwargs)

    ProbePolicy.act = spy
    try:
        capsys.readouterr()
        argv = ["vln-eval", "--episodes", str(data), "--navigator", f"goTo={ckpt}", "--navigator", f"exit={ckpt}",
                "--rows", "goto", "a2nav", "expert", "--m-s", "4", "--m-e", "10", "--no-progress", "--json"]
        assert main(argv) == 0
    finally:
        ProbePolicy.act = original
    report = json.loads(capsys.readouterr().out)
    assert seen and all(shape == (1, 3) for shape in seen)
    assert report["rows"]["expert"]["subtask_region_success"] > 0.5
    assert all(0 <= r["subtask_region_success"] <= 1 for r in report["rows"].values())
    assert main(argv[:-1] + ["--goal", "text", "--clip-pretrained", "none"]) == 2


def skipping_go_through(context, config, rng):
    """A broken goThrough sampler: start and end both beside entrance A, outside R, the path never
    inside R (as a sampler that lost its crossing check and its second entrance would make them)."""
    from a2data.sampling import actions as sampling

    region_ctx = sampling._pick_region(context, rng, 2)
    level = context.level(region_ctx.level)
    a, b = rng.choice(len(region_ctx.entrances), size=2, replace=False)
    start = sampling.random_point(level.navmap, region_ctx.outside_near[a], rng)
    end = sampling.random_point(level.navmap, region_ctx.outside_near[a], rng)
    path = sampling.plan(level, start, end, config, config.min_geodesic)
    if sampling.inside_region(region_ctx, level, path.points).any():
        raise sampling.Rejected("path_misses_region")
    middle, travel_yaw = sampling.point_at_arc_length(path, 0.5)
    yaws = sampling.jittered_yaws(rng, travel_yaw, config.gothrough_yaw_jitter_deg, config.view_attempts)
    return sampling.Proposal(level, path, float(rng.uniform(-np.pi, np.pi)), sampling.final_heading(path), middle,
                             yaws, False, region_ctx.region, (region_ctx.entrances[a].id, region_ctx.entrances[b].id))


def test_probe_catches_go_through_episodes_that_skip_the_region(tmp_path, monkeypatch, capsys):
    """The same probe recipe on correct goThrough episodes and on ones whose paths skip the
    region: the probe's goThrough region success on the broken dataset is far lower."""
    from dataset_fixtures import build_dataset

    from a2data.sampling import actions as sampling

    (tmp_path / "correct").mkdir()
    (tmp_path / "broken").mkdir()
    correct = build_dataset(tmp_path / "correct", SCENES, ["goThrough"], 12, shard_size=12)
    monkeypatch.setitem(sampling.PROPOSERS, "goThrough", skipping_go_through)
    broken = build_dataset(tmp_path / "broken", SCENES, ["goThrough"], 12, shard_size=12)
    monkeypatch.undo()
    region = {}
    for name, data in (("correct", correct), ("broken", broken)):
        ckpt = train(data, tmp_path / f"run-{name}", "goThrough", "--algo", "bc", "--lr", "0.003",
                     "--max-grad-norm", "5", "--total-steps", "8000", "--bc-batch-episodes", "4")
        out = tmp_path / f"{name}.json"
        assert main(["eval", "--data", str(data), "--checkpoint", str(ckpt), "--episodes", "12", "--deterministic",
                     "--json", str(out)]) == 0
        region[name] = json.loads(out.read_text())["actions"]["goThrough"]["region_success"]
    capsys.readouterr()
    assert region["broken"] <= 0.1 and region["correct"] >= region["broken"] + 0.3, region
