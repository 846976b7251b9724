"""`a2train finetune` (PPO and BC) and `a2train eval` end to end from the CLI on a tiny
generated dataset with CLIP embeddings (a small open_clip model, random weights):
checkpoints that eval loads, resume, the critic kept from --init, the expert scoring SR 1."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from a2data.cli import main as a2data_main
from a2data.embed import EmbedConfig, embed_dataset
from a2train.checkpoint import read_checkpoint
from a2train.cli import main
from a2train.bc import bc_batch, imitation_step, inflection_coefficient, inflection_weights, selection_inflection_coefficient
from a2train.env import EnvConfig, GoalConfig, NavEnv, dataset_selection
from a2train.policy import PolicyConfig, ZSONPolicy
from a2train.run import latest_checkpoint

SCENES = ("procedural:7", "procedural:8")
TINY = ["--num-envs", "2", "--num-steps", "8", "--in-process-envs", "--no-progress"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("finetune")
    manifest = tmp / "train.txt"
    manifest.write_text("\n".join(SCENES) + "\n")
    out = tmp / "ds"
    assert a2data_main(["build", "--action", "goTo", "--scenes", str(manifest), "--out", str(out),
                        "--episodes-per-scene", "4", "--shard-size", "4", "--workers", "1", "--no-progress"]) == 0
    embed_dataset(EmbedConfig(out, clip_model="ViT-S-32", pretrained="none", progress=False))
    return out


def eval_report(dataset: Path, tmp_path: Path, *argv: str) -> dict:
    out = tmp_path / "eval.json"
    assert main(["eval", "--data", str(dataset), "--episodes", "4", "--json-out", str(out), *argv]) == 0
    return json.loads(out.read_text())


def test_ppo_from_the_cli_writes_checkpoints_logs_and_resumes(dataset, tmp_path, capsys):
    run = tmp_path / "ppo"
    args = ["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "ppo", "--out", str(run),
            "--checkpoint-interval", "1", "--split", "train", *TINY]
    assert main([*args, "--total-steps", "32"]) == 0
    ckpt = read_checkpoint(latest_checkpoint(run))
    assert (ckpt.step, ckpt.update) == (32, 2)
    assert ckpt.model_args.goal_dim == 384 and ckpt.model_args.image_size == 64
    assert ckpt.config["algo"] == "ppo" and ckpt.optimizer is not None
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [int(r["update"]) for r in rows] == [1, 2] and all(np.isfinite(float(r["value_loss"])) for r in rows)
    assert list((run / "tb").iterdir())
    # resume continues from update 2
    assert main([*args, "--total-steps", "64", "--resume"]) == 0
    resumed = read_checkpoint(latest_checkpoint(run))
    assert (resumed.step, resumed.update) == (64, 4)
    assert [int(r["update"]) for r in csv.DictReader(open(run / "metrics.csv"))] == [1, 2, 3, 4]
    changed = [k for k in ckpt.state_dict if not torch.equal(ckpt.state_dict[k], resumed.state_dict[k])]
    assert changed
    report = eval_report(dataset, tmp_path, "--checkpoint", str(latest_checkpoint(run)))
    metrics = report["actions"]["goTo"]
    assert metrics["episodes"] == 4 and 0.0 <= metrics["success"] <= 1.0 and metrics["distance_to_goal"] > 0
    assert "SPL" in capsys.readouterr().out


def test_bc_from_the_cli_learns_and_keeps_the_critic_of_its_init(dataset, tmp_path):
    first = tmp_path / "bc1"
    base = ["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--bc-batch-episodes", "4",
            "--no-progress", "--lr", "1e-3", "--no-augment"]
    assert main([*base, "--out", str(first), "--total-steps", "400"]) == 0
    init = latest_checkpoint(first)
    rows = list(csv.DictReader(open(first / "metrics.csv")))
    assert float(rows[-1]["loss"]) < float(rows[0]["loss"])
    second = tmp_path / "bc2"
    assert main([*base, "--out", str(second), "--total-steps", "200", "--init", str(init)]) == 0
    a, b = read_checkpoint(init), read_checkpoint(latest_checkpoint(second))
    for key in ("critic.fc.weight", "critic.fc.bias"):  # BC does not train the critic: it is the init's
        assert torch.equal(a.state_dict[key], b.state_dict[key])
    assert not torch.equal(a.state_dict["action_distribution.linear.weight"], b.state_dict["action_distribution.linear.weight"])
    report = eval_report(dataset, tmp_path, "--checkpoint", str(latest_checkpoint(second)), "--deterministic")
    assert report["actions"]["goTo"]["episodes"] == 4


def test_bc_with_the_goal_pose_loss_adds_a_head_to_its_init_and_learns_it(dataset, tmp_path, capsys):
    base = ["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--bc-batch-episodes", "4",
            "--no-progress", "--lr", "1e-3", "--no-augment"]
    plain = tmp_path / "plain"
    assert main([*base, "--out", str(plain), "--total-steps", "100"]) == 0
    assert "goal_pose.weight" not in read_checkpoint(latest_checkpoint(plain)).state_dict
    assert "goal_pose_loss" not in open(plain / "metrics.csv").readline()  # the columns runs had before: they resume
    run = tmp_path / "pose"
    assert main([*base, "--out", str(run), "--total-steps", "600", "--goal-pose-weight", "2", "--checkpoint-interval",
                 "1", "--init", str(latest_checkpoint(plain))]) == 0
    first, last = (read_checkpoint(p) for p in sorted((run / "checkpoints").glob("ckpt-*.pt"))[::3])
    assert last.model_args.goal_pose_head and "goal_pose.weight" in last.state_dict
    assert not torch.equal(first.state_dict["goal_pose.weight"], last.state_dict["goal_pose.weight"])
    losses = [float(r["goal_pose_loss"]) for r in csv.DictReader(open(run / "metrics.csv"))]
    assert len(losses) == 4 and all(0 < x < 10 for x in losses)
    # acting ignores the head: eval loads the checkpoint as any other
    assert eval_report(dataset, tmp_path, "--checkpoint", str(latest_checkpoint(run)))["actions"]["goTo"]["episodes"] == 4
    capsys.readouterr()
    assert main([*base, "--algo", "dagger", "--goal-pose-weight", "1", "--out", str(tmp_path / "d")]) == 2
    assert "--goal-pose-weight is for --algo bc" in capsys.readouterr().err


def test_reference_policies_expert_scores_one_random_scores_low(dataset, tmp_path):
    expert = eval_report(dataset, tmp_path, "--policy", "expert", "--num-envs", "2")["actions"]["goTo"]
    assert expert["success"] == 1.0 and expert["angle_success"] == 1.0 and expert["spl"] > 0.8
    assert expert["distance_to_goal"] < 1.0
    random = eval_report(dataset, tmp_path, "--policy", "random")["actions"]["goTo"]
    assert random["spl"] <= expert["spl"] and random["episodes"] == 4


def test_bad_inputs_exit_2(dataset, tmp_path, capsys):
    assert main(["eval", "--data", str(dataset), "--checkpoint", str(tmp_path / "none.pt")]) == 2
    assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--init", str(tmp_path / "x.pt")]) == 2
    assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--goal-source", "clip",
                 "--clip-model", "RN50", "--out", str(tmp_path / "r")]) == 2
    assert "a2data embed" in capsys.readouterr().err
    assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--num-steps", "0",
                 "--out", str(tmp_path / "r0")]) == 2
    assert "num_steps must be >= 1, got 0" in capsys.readouterr().err
    assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--lr", "-1",
                 "--out", str(tmp_path / "r1")]) == 2
    assert "lr" in capsys.readouterr().err


def test_an_action_the_dataset_lacks_fails_before_the_run_starts(dataset, tmp_path, capsys):
    run = tmp_path / "runs" / "goInto-bc"
    assert main(["finetune", "--data", str(dataset), "--action", "goInto", "--algo", "bc", "--out", str(run)]) == 2
    err = capsys.readouterr().err
    assert "no action 'goInto' (it has 'goTo')" in err and "%|" not in err  # no progress bar was shown
    assert not (tmp_path / "runs").exists()


def test_the_goal_pose_loss_fits_one_batch_of_expert_frames(dataset):
    env = NavEnv(EnvConfig(dataset, "goTo", goal=GoalConfig(source="learned"), image_size=64))
    frames = [env.expert_frames(k) for k in sorted(env.dataset.keys())[:2]]
    torch.manual_seed(0)
    policy = ZSONPolicy(PolicyConfig.small(goal_encoder="siamese", goal_pose_head=True))
    run = SimpleNamespace(policy=policy, augment=None, device=torch.device("cpu"))
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    batch = bc_batch(frames, None, run.device, goal_pose=True)
    stats = [imitation_step(run, optimizer, batch, 1.0, goal_pose_weight=1.0) for _ in range(40)]
    assert stats[-1].goal_pose_loss < 0.5 * stats[0].goal_pose_loss
    assert stats[0].frames == sum(len(f.actions) for f in frames)
    # without targets or weight the step is the plain cross-entropy one
    assert np.isnan(imitation_step(run, optimizer, bc_batch(frames, None, run.device), 1.0).goal_pose_loss)


def test_inflection_weights():
    assert inflection_weights(np.array([1, 1, 1, 2, 0]), 2.5).tolist() == [2.5, 1.0, 1.0, 2.5, 2.5]
    assert inflection_coefficient([np.array([1, 1, 1, 0])]) == 2.0  # 4 steps, 2 inflections


def test_the_selection_coefficient_is_that_of_every_recorded_episode_it_holds(dataset):
    selection = dataset_selection(EnvConfig(dataset, "goTo"))
    scene = selection.scene_ids[0]
    for part in (selection, selection.filter(scene=scene)):
        lists = [record.expert_actions for record in part.records()]
        assert len(lists) == (8 if part is selection else 4)
        assert selection_inflection_coefficient(part) == inflection_coefficient(lists)


def test_a_run_folder_is_not_reused_nor_resumed_with_other_settings(dataset, tmp_path, capsys, monkeypatch):
    import a2train.run

    monkeypatch.setattr(a2train.run, "ESTIMATE_AFTER_S", 0.0)  # print the estimate at the second update
    monkeypatch.setattr(a2train.run, "ESTIMATE_AFTER_UPDATES", 1)  # (the first starts its clock)
    run = tmp_path / "bc"
    base = ["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--bc-batch-episodes", "4",
            "--no-progress", "--no-augment", "--out", str(run)]
    assert main([*base, "--total-steps", "500"]) == 0  # three updates of the 8 episodes' ~210 frames
    assert "--total-steps need ≈" in capsys.readouterr().err
    rows = (run / "metrics.csv").read_text()
    assert main([*base, "--total-steps", "500"]) == 2  # a second run into the same folder
    assert "already holds a run" in capsys.readouterr().err
    assert main([*base, "--total-steps", "500", "--resume", "--lr", "1e-3"]) == 2
    assert "bc.lr: 0.00025 → 0.001" in capsys.readouterr().err
    assert main([*base, "--total-steps", "500", "--resume", "--preset", "zson"]) == 2
    assert "preset: 'small' → 'zson'" in capsys.readouterr().err
    assert main([*base[:-1], str(run), "--total-steps", "500", "--resume", "--algo", "dagger"]) == 2
    assert "algo: 'bc' → 'dagger'" in capsys.readouterr().err
    assert (run / "metrics.csv").read_text() == rows  # nothing appended by a refused run
    assert main([*base, "--total-steps", "900", "--resume"]) == 0  # the same settings, longer: continues
    assert read_checkpoint(latest_checkpoint(run)).step >= 900


def test_every_flag_says_what_it_does_and_its_default(capsys):
    import argparse

    from a2train.cli import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    for name in ("finetune", "eval"):
        for action in commands[name]._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            flag = action.option_strings[0]
            assert action.help, f"{name} {flag} has no help"
            if not (action.required or isinstance(action, argparse._StoreTrueAction) or action.default is None
                    or action.default == []):
                assert "default" in action.help, f"{name} {flag} does not show its default"
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.startswith("a2train ")


def test_bc_ends_with_a_summary_and_the_eval_command(dataset, tmp_path, capsys):
    run = tmp_path / "bc-summary"
    assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--bc-batch-episodes", "4",
                 "--total-steps", "60", "--out", str(run), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert f"a2train finetune: checkpoint {run}/checkpoints/" in out
    assert "done in " in out and " expert frames in " in out and "expert frames/s after set-up" in out
    assert "last logged update: loss " in out and ", accuracy " in out
    assert f"next: a2train eval --checkpoint {run} --data {dataset} --action goTo --episodes 50" in out


def test_the_time_estimate_leaves_set_up_out(monkeypatch, capsys):
    """BC renders its first epoch before the first update: the estimate's clock starts there,
    so a long set-up does not make the rest look slow."""
    import a2train.run as run_module

    clock = [0.0]
    monkeypatch.setattr(run_module.time, "perf_counter", lambda: clock[0])
    written = []
    fake = SimpleNamespace(step=0, update=0, started=0.0, _first_update=None, _estimated=False, done=False,
                           ranks=SimpleNamespace(main=True), config=SimpleNamespace(total_steps=10_000),
                           bar=SimpleNamespace(update=lambda n: None, write=lambda text, file=None: written.append(text)))
    clock[0] = 60.0  # a minute of rendering, then 100 frames per update, one update a second
    for _ in range(12):
        run_module.Run.advance(fake, 100)
        clock[0] += 1.0
    assert len(written) == 1 and "100 steps/s since the first update (set-up took 60 s)" in written[0]
    assert "need ≈ 89 s more" in written[0]


def test_preset_paper_sets_the_papers_recipe_and_given_flags_win():
    from a2train.cli import _finetune_defaults, apply_recipe, build_parser
    from a2train.ppo import PPOConfig

    def parsed(*flags):
        args = build_parser("finetune").parse_args(["finetune", "--data", "d", "--action", "exit", *flags])
        return apply_recipe(args, _finetune_defaults())

    paper = parsed("--preset", "paper", "--init", "zson.pth")
    assert (paper.preset, paper.algo, paper.num_envs, paper.total_steps, paper.num_steps) == (
        "zson", "ppo", 32, 100_000_000, 64)
    assert paper.lr == PPOConfig().lr == 2.25e-4 and paper.goal_source == "clip" and paper.init == "zson.pth"
    mine = parsed("--preset", "paper", "--num-envs", "8", "--total-steps", "1000")
    assert (mine.preset, mine.num_envs, mine.total_steps, mine.algo) == ("zson", 8, 1000, "ppo")
    assert parsed("--preset", "small").preset == "small" and parsed().algo == "ppo"


def test_vln_eval_takes_the_clip_a_navigator_was_trained_with(dataset, tmp_path):
    """A navigator trained on random-weight CLIP embeddings (--clip-pretrained none) gets the same
    random CLIP in vln-eval without the flag again; unknown or absent datasets leave it to the flags."""
    from a2train.vln.evaluation import trained_clip_weights

    def ckpt(data):
        return SimpleNamespace(config={"data": data}, goal={"source": "clip", "clip_model": "ViT-S-32"})

    assert trained_clip_weights(ckpt(str(dataset))) == (None, "none")
    assert trained_clip_weights(ckpt(str(tmp_path / "gone"))) is None
    assert trained_clip_weights(SimpleNamespace(config=None, goal={})) is None
