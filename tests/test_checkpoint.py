"""Reading a checkpoint never runs code from it: a crafted .pt whose unpickling would call
os.system / builtins.exec is refused before anything runs; a habitat-style file with a
pickled config object of an unknown class loads through inert stand-ins without importing
that class; run folders stand for their newest checkpoint."""

from __future__ import annotations

import os
import sys
import types

import pytest
import torch

from dataset_fixtures import build_dataset

from a2train.checkpoint import (CheckpointError, ForeignObject, latest_checkpoint, load_policy, read_checkpoint,
                                save_checkpoint)
from a2train.cli import main
from a2train.goals import GoalSpec
from a2train.policy import PolicyConfig, ZSONPolicy


@pytest.fixture(scope="module")
def policy():
    return ZSONPolicy(PolicyConfig.small(goal_dim=8))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return build_dataset(tmp_path_factory.mktemp("ckpt"), ("procedural:7",), ("goTo",), episodes=2)


def weights(policy):
    return {"actor_critic." + k: v for k, v in policy.state_dict().items()}


class RunsShell:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


class RunsPython:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return exec, (f"open({str(self.marker)!r}, 'w').write('ran')",)


@pytest.mark.parametrize("payload", [RunsShell, RunsPython])
def test_a_crafted_checkpoint_runs_nothing_and_is_refused(policy, dataset, tmp_path, capsys, payload):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.pt"
    torch.save({"state_dict": weights(policy), "config": payload(marker)}, path)
    with pytest.raises(CheckpointError, match="no checkpoint needs"):
        read_checkpoint(path)
    pixels = ["--goal-source", "pixels", "--pixel-goal-dim", "8"]
    assert main(["eval", "--data", str(dataset), "--checkpoint", str(path), *pixels]) == 2
    assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--init", str(path),
                 "--out", str(tmp_path / "run"), *pixels]) == 2
    err = capsys.readouterr().err
    assert err.count("refused, nothing of it was run") == 2 and "Traceback" not in err
    assert not marker.exists()


def test_weights_that_are_not_tensors_are_refused(policy, tmp_path):
    module = types.ModuleType("some_plugin")

    class Blob:
        pass

    Blob.__module__, Blob.__qualname__ = module.__name__, "Blob"
    module.Blob = Blob
    sys.modules[module.__name__] = module
    try:
        path = tmp_path / "odd.pt"
        torch.save({"state_dict": {**weights(policy), "actor_critic.extra": Blob()}}, path)
    finally:
        del sys.modules[module.__name__]
    with pytest.raises(CheckpointError, match="some_plugin.Blob besides tensors"):
        read_checkpoint(path)


def test_an_unknown_config_class_becomes_an_inert_stand_in_without_an_import(policy, tmp_path, monkeypatch):
    module = types.ModuleType("yacs_like_config")
    imported = []

    class Config(dict):
        def __setstate__(self, state):  # would run if the real class were used
            imported.append("setstate")

    Config.__module__, Config.__qualname__ = module.__name__, "Config"
    module.Config = Config
    monkeypatch.setitem(sys.modules, module.__name__, module)
    path = tmp_path / "habitat.pth"
    torch.save({"state_dict": weights(policy), "config": Config(RL=Config(POLICY=Config(name="ZSONPolicy")))}, path)
    # the class is importable here, and still not used: stand-ins only
    loaded, ckpt = load_policy(path, cfg=policy.cfg)
    assert isinstance(ckpt.config, ForeignObject) and ckpt.config.foreign_name == "yacs_like_config.Config"
    assert ckpt.config["RL"]["POLICY"]["name"] == "ZSONPolicy" and not imported
    assert all(torch.equal(loaded.state_dict()[k], v) for k, v in policy.state_dict().items())


def test_a_run_folder_stands_for_its_newest_checkpoint(policy, tmp_path):
    run = tmp_path / "run"
    for update in (2, 10, 7):
        save_checkpoint(run / "checkpoints" / f"ckpt-{update:06d}.pt", policy, update=update)
    assert latest_checkpoint(run).name == "ckpt-000010.pt"
    assert read_checkpoint(run).update == 10
    with pytest.raises(CheckpointError, match="without checkpoints/ckpt"):
        read_checkpoint(tmp_path)


def _yacs_like(monkeypatch):
    module = types.ModuleType("yacs_like_config")

    class Config(dict):
        pass

    Config.__module__, Config.__qualname__ = module.__name__, "Config"
    module.Config = Config
    monkeypatch.setitem(sys.modules, module.__name__, module)
    return Config


def test_a_habitat_file_names_its_architecture_in_rl_policy_and_its_step_in_extra_state(tmp_path, monkeypatch):
    """finetune --init zson.pth without --preset zson: the architecture comes from the
    file's config (as ZSON's ZSONPolicy.from_config reads it), not the default preset."""
    Config = _yacs_like(monkeypatch)
    named = PolicyConfig.zson(block="basic", layers=(2, 2, 2, 2), base_planes=16, ngroups=8, hidden_size=64,
                              mlp_hidden=32, rnn_type="GRU", rnn_layers=1)
    torch.manual_seed(0)
    policy = ZSONPolicy(named)
    path = tmp_path / "zson.pth"
    config = Config(RL=Config(POLICY=Config(name="ZSONPolicy", backbone="resnet18", baseplanes=16, hidden_size=64,
                                            rnn_type="GRU", rnn_num_layers=1, CLIP_MODEL="RN50")))
    torch.save({"state_dict": weights(policy), "config": config, "extra_state": {"step": 1234}}, path)
    loaded, ckpt = load_policy(path, default_cfg=PolicyConfig.small(goal_dim=1024), goals=GoalSpec.embedding(1024))
    assert loaded.cfg == named and ckpt.step == 1234
    assert all(torch.equal(loaded.state_dict()[k], v) for k, v in policy.state_dict().items())


def test_a_habitat_file_without_an_architecture_says_which_preset_fits(policy, tmp_path, monkeypatch):
    path = tmp_path / "bare.pth"
    torch.save({"state_dict": weights(policy), "config": _yacs_like(monkeypatch)(RL={})}, path)
    with pytest.raises(CheckpointError, match="fits --preset zson"):
        load_policy(path, default_cfg=PolicyConfig.small(goal_dim=16))


@pytest.mark.parametrize("change, expected", [
    ({"step": "abc"}, "'step' is 'abc', expected an int >= 0"),
    ({"update": -1}, "'update' is -1, expected an int >= 0"),
    ({"model_args": {**PolicyConfig.small(goal_dim=8).to_dict(), "hidden_size": 4_000_000}}, "hidden_size must be in 1..65536"),
    ({"model_args": {**PolicyConfig.small(goal_dim=8).to_dict(), "hidden_size": 60_000, "mlp_hidden": 60_000}},
     "parameters, more than"),
    ({"model_args": {**PolicyConfig.small(goal_dim=8).to_dict(), "image_size": "64"}}, "image_size: expected an int"),
])
def test_counters_and_model_args_of_a_checkpoint_are_checked(policy, dataset, tmp_path, capsys, change, expected):
    path = tmp_path / "odd.pt"
    torch.save({"state_dict": weights(policy), "model_args": PolicyConfig.small(goal_dim=8).to_dict(), **change}, path)
    with pytest.raises(CheckpointError, match="odd.pt: "):
        read_checkpoint(path)
    assert main(["eval", "--data", str(dataset), "--checkpoint", str(path), "--goal-source", "pixels",
                 "--pixel-goal-dim", "8"]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err


def test_init_of_another_architecture_than_the_preset_says_so(policy, dataset, tmp_path, capsys):
    path = save_checkpoint(tmp_path / "small.pt", policy)
    assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--init", str(path), "--preset", "zson",
                 "--out", str(tmp_path / "run"), "--goal-source", "pixels", "--pixel-goal-dim", "8", "--algo", "bc",
                 "--total-steps", "8", "--bc-batch-episodes", "2", "--in-process-envs", "--num-envs", "1", "--no-progress",
                 "--no-augment"]) == 0
    assert "is another architecture than --preset zson" in capsys.readouterr().err
