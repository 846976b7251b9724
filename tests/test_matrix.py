"""`--goal-source learned` navigators through finetune and eval, and the cross-action
matrix of `a2train eval` (a row per navigator plus random and expert, a column per
action, Wilson intervals, JSON and CSV), on a tiny generated dataset of two actions."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from a2train.checkpoint import read_checkpoint
from a2train.cli import main
from a2train.finetune import latest_checkpoint
from a2train.matrix import wilson_interval
from dataset_fixtures import build_dataset

ACTIONS = ("goTo", "exit")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("matrix"), ["procedural:7"], ACTIONS, episodes=3,
                         manifest_name="val.txt")


@pytest.fixture(scope="module")
def runs(dataset, tmp_path_factory) -> dict[str, Path]:
    """One learned-goal BC navigator per action (the exit one started from goTo's)."""
    tmp = tmp_path_factory.mktemp("runs")
    out = {}
    for action in ACTIONS:
        out[action] = tmp / action
        init = ["--init", str(latest_checkpoint(out["goTo"]))] if action != "goTo" else []
        assert main(["finetune", "--data", str(dataset), "--action", action, "--algo", "bc", "--goal-source", "learned",
                     "--total-steps", "60", "--bc-batch-episodes", "2", "--no-augment", "--no-progress",
                     "--out", str(out[action]), *init]) == 0
    return out


def test_learned_goal_checkpoint_round_trips_through_eval(dataset, runs, tmp_path, capsys):
    ckpt = read_checkpoint(latest_checkpoint(runs["goTo"]))
    assert ckpt.model_args.goal_encoder == "siamese" and ckpt.config["goal"]["source"] == "learned"
    # the goal source comes from the checkpoint's run config; a run directory names its newest checkpoint
    report = tmp_path / "eval.json"
    assert main(["eval", "--data", str(dataset), "--checkpoint", str(runs["goTo"]), "--action", "goTo",
                 "--episodes", "3", "--json", str(report)]) == 0
    metrics = json.loads(report.read_text())["actions"]["goTo"]
    assert metrics["episodes"] == 3 and 0 <= metrics["success"] <= 1 and metrics["num_steps"] >= 1
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:8] == ["policy", "action", "episodes", "SR", "regionSR", "SPL", "softSPL", "angleSR"]
    assert table[1].split()[:2] == [runs["goTo"].name, "goTo"]  # the run, not its checkpoint file
    assert float(table[1].split()[6]) == pytest.approx(metrics["soft_spl"], abs=5e-4)
    # a learned-goal policy given CLIP-style embeddings is refused with a clear message
    assert main(["eval", "--data", str(dataset), "--checkpoint", str(runs["goTo"]), "--goal-source", "pixels"]) == 2
    assert "--goal-source learned" in capsys.readouterr().err
    # the other two learned encoders train and evaluate too
    for encoder in ("separate", "early_fusion"):
        run = tmp_path / encoder
        assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--goal-source", "learned",
                     "--goal-encoder", encoder, "--total-steps", "30", "--bc-batch-episodes", "2", "--no-augment",
                     "--no-progress", "--out", str(run)]) == 0
        state = read_checkpoint(latest_checkpoint(run)).state_dict
        assert any(k.startswith("net.goal_visual_encoder.") for k in state) == (encoder == "separate")
        assert state["net.visual_encoder.backbone.conv1.weight"].shape[1] == (6 if encoder == "early_fusion" else 3)
    assert main(["eval", "--data", str(dataset), "--checkpoint", str(tmp_path / "early_fusion"), "--action", "goTo",
                 "--episodes", "2", "--json", str(report)]) == 0
    assert json.loads(report.read_text())["actions"]["goTo"]["episodes"] == 2


def test_matrix_prints_a_row_per_navigator_and_a_column_per_action(dataset, runs, tmp_path, capsys):
    out_json, out_csv = tmp_path / "m.json", tmp_path / "m.csv"
    assert main(["eval", "--data", str(dataset), "--split", "val", "--episodes", "2", "--num-envs", "2",
                 *[a for action, run in runs.items() for a in ("--checkpoint", f"{action}={run}")],
                 "--json", str(out_json), "--csv", str(out_csv)]) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("navigator"))
    assert lines[header].split()[1:] == list(ACTIONS)
    body = [line.split()[0] for line in lines[header + 2:header + 6]]
    assert body == ["goTo", "exit", "random", "expert"]
    matrix = json.loads(out_json.read_text())
    assert list(matrix["navigators"]) == body and matrix["actions"] == list(ACTIONS)
    for name, row in matrix["navigators"].items():
        for action in ACTIONS:
            cell = row["actions"][action]
            assert cell["episodes"] == 2
            assert cell["success_low"] <= cell["success"] <= cell["success_high"]
            assert (cell["success_low"], cell["success_high"]) == pytest.approx(wilson_interval(cell["successes"], 2))
    expert = matrix["navigators"]["expert"]["actions"]
    assert all(expert[a]["success"] == 1.0 for a in ACTIONS)
    assert "1.00 [0.34,1.00]" in text  # the expert's 2/2 with its interval
    assert lines[header + 1].split() == ["SR", "[95%", "CI]", "regionSR", "[CI]", "SPL", "sSPL", "aSR"] * len(ACTIONS)
    assert "SPL, soft SPL, angle SR)" in text
    rows = list(csv.DictReader(open(out_csv)))
    assert [(r["navigator"], r["action"]) for r in rows] == [(n, a) for n in body for a in ACTIONS]
    assert float(rows[-1]["success"]) == 1.0


def test_matrix_bad_inputs_exit_2(dataset, runs, tmp_path, capsys):
    assert main(["eval", "--data", str(dataset), "--checkpoint", f"random={runs['goTo']}"]) == 2
    assert "reference row" in capsys.readouterr().err
    assert main(["eval", "--data", str(dataset), "--checkpoint", f"a={tmp_path}"]) == 2
    assert "not a finetune run folder" in capsys.readouterr().err
    assert main(["eval", "--data", str(dataset), "--checkpoint", f"a={runs['goTo']}",
                 "--checkpoint", f"a={runs['exit']}"]) == 2
    assert "twice" in capsys.readouterr().err


def test_each_navigator_is_read_once_for_every_action_and_plays_as_if_alone(dataset, runs, monkeypatch):
    """The goal source comes from the checkpoint with its weights only mapped; eval then reads
    them once for all actions, and a navigator shared by two actions plays each as it would alone."""
    import a2train.checkpoint as checkpoint_module
    from a2train.env import GoalConfig
    from a2train.evaluate import EvalConfig, evaluate
    from a2train.matrix import parse_navigators

    reads = []
    real = checkpoint_module.read_checkpoint

    def counted(path, map_location="cpu", mmap=False):
        reads.append(mmap)
        return real(path, map_location, mmap)

    monkeypatch.setattr(checkpoint_module, "read_checkpoint", counted)
    import a2train.matrix as matrix_module

    monkeypatch.setattr(matrix_module, "read_checkpoint", counted)
    [navigator] = parse_navigators([f"goTo={runs['goTo']}"], None)
    assert navigator.goal_source == "learned" and reads == [True]
    config = EvalConfig(dataset, navigator.checkpoint, episodes=2, goal=GoalConfig(source=navigator.goal_source))
    both = evaluate(config)
    assert sorted(both["actions"]) == sorted(ACTIONS) and reads == [True, False]
    for action in ACTIONS:
        alone = evaluate(EvalConfig(dataset, navigator.checkpoint, actions=(action,), episodes=2,
                                    goal=GoalConfig(source="learned")))
        assert alone["actions"][action] == both["actions"][action]
    mapped, whole = real(navigator.checkpoint, mmap=True), real(navigator.checkpoint)
    assert mapped.config == whole.config and mapped.state_dict.keys() == whole.state_dict.keys()
    assert all(mapped.state_dict[k].equal(whole.state_dict[k]) for k in whole.state_dict)
    assert whole.goal_source() == "learned" and whole.goal_source("pixels") == "pixels"


def test_wilson_interval():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    low, high = wilson_interval(70, 200)
    assert low == pytest.approx(0.2874, abs=1e-3) and high == pytest.approx(0.4181, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)


def test_rows_and_actions_share_loaded_scenes_with_the_same_results(dataset, runs, monkeypatch):
    """One evaluation loads each scene once for all its rows and actions (in-process
    environments), and the figures are those of environments that load their own."""
    from dataclasses import replace

    import a2train.env as env_module
    from a2train.evaluate import EvalConfig
    from a2train.matrix import Navigator, evaluate_matrix

    loads = []
    real = env_module.load_scene
    monkeypatch.setattr(env_module, "load_scene", lambda uri: loads.append(uri) or real(uri))
    config = EvalConfig(dataset, policy="random", episodes=3, num_envs=2, seed=3)
    navigators = [Navigator(a, latest_checkpoint(runs[a]), "learned") for a in ACTIONS]
    shared = evaluate_matrix(config, navigators)
    shared_loads = len(loads)
    # one scene; the learned rows and the reference rows (rendered at another size) load it once each
    assert shared_loads == 2
    # environments that load their own scenes give the same figures
    from a2train.evaluate import evaluate_action

    for name in ACTIONS:
        row = replace(config, policy="checkpoint", checkpoint=latest_checkpoint(runs[name]),
                      goal=replace(config.goal, source="learned"))
        for action in ACTIONS:
            alone = evaluate_action(row, action, scenes=None)
            cell = shared["navigators"][name]["actions"][action]
            assert [e["key"] for e in alone["per_episode"]] == [e["key"] for e in cell["per_episode"]]
            assert {k: alone[k] for k in ("success", "spl", "num_steps", "region_success")} == \
                {k: cell[k] for k in ("success", "spl", "num_steps", "region_success")}, (name, action)
