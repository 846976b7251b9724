"""`a2train finetune --algo dagger` and PPO after imitation on a tiny generated dataset
(pixel goals): a few DAgger iterations from the CLI with resume, β = 1 labels equal to the
expert's actions, and a critic warm-up that leaves the imitated actor untouched."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch

from dataset_fixtures import build_dataset

from a2train.checkpoint import read_checkpoint
from a2train.cli import main
from a2train.dagger import EpisodeCollector
from a2train.env import EnvConfig, GoalConfig, InProcessVecEnv, NavEnv
from a2train.policy import PolicyConfig, ZSONPolicy
from a2train.run import latest_checkpoint

PIXELS = ["--goal-source", "pixels", "--pixel-goal-dim", "16", "--in-process-envs", "--no-progress", "--no-augment"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("dagger"), ("procedural:7", "procedural:8"), ("goTo",), episodes=3,
                         shard_size=3)


def test_with_beta_one_the_labels_are_the_experts_actions(dataset):
    config = EnvConfig(dataset, "goTo", goal=GoalConfig("pixels", pixel_dim=16), image_size=64)
    envs = InProcessVecEnv([NavEnv(config, g, 2) for g in range(2)])
    policy = ZSONPolicy(PolicyConfig.small(goal_dim=16))
    collector = EpisodeCollector(envs, policy, torch.device("cpu"))
    episodes = collector.collect(4, 1.0, np.random.default_rng(0), torch.Generator().manual_seed(0))
    assert len(episodes) >= 4
    for episode in episodes:
        expert = envs.envs[0].dataset.record(*episode.key).expert_actions
        np.testing.assert_array_equal(episode.labels, expert)  # the expert drove its recorded episode
        np.testing.assert_array_equal(episode.executed, episode.labels)
        np.testing.assert_array_equal(episode.prev_actions[1:], episode.executed[:-1])
        assert episode.prev_actions[0] == 0 and episode.rgb.shape == (len(expert), 64, 64, 3)
    # with β = 0 the untrained learner drives and the expert's labels differ from what it does
    learner = collector.collect(2, 0.0, np.random.default_rng(1), torch.Generator().manual_seed(1))
    assert any((e.labels != e.executed).any() for e in learner)


def test_dagger_from_the_cli_logs_checkpoints_and_resumes(dataset, tmp_path):
    run = tmp_path / "dagger"
    args = ["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "dagger", "--out", str(run),
            "--num-envs", "2", "--dagger-episodes", "2", "--dagger-updates", "2", "--bc-batch-episodes", "2",
            "--beta-decay", "0.5", "--checkpoint-interval", "1", "--lr", "1e-3", *PIXELS]
    assert main([*args, "--total-steps", "40"]) == 0
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert len(rows) >= 1 and float(rows[0]["beta"]) == 1.0 and float(rows[0]["expert_agreement"]) == 1.0
    assert all(np.isfinite(float(r["loss"])) for r in rows) and int(rows[-1]["step"]) >= 40
    first = read_checkpoint(latest_checkpoint(run))
    assert first.config["algo"] == "dagger" and first.optimizer is not None and first.update == len(rows)
    assert list((run / "tb").iterdir())
    assert main([*args, "--total-steps", str(first.step + 30), "--resume"]) == 0
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [int(r["update"]) for r in rows] == list(range(1, len(rows) + 1)) and len(rows) > first.update
    assert float(rows[first.update]["beta"]) == 0.5 ** first.update  # β goes on from the update count


def test_ppo_after_imitation_warms_up_the_critic_only(dataset, tmp_path):
    imitation = tmp_path / "bc"
    assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--out", str(imitation),
                 "--total-steps", "60", "--bc-batch-episodes", "2", *PIXELS]) == 0
    init = latest_checkpoint(imitation)
    ppo = tmp_path / "ppo"
    assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "ppo", "--init", str(imitation),
                 "--critic-warmup", "2", "--total-steps", "32", "--num-envs", "2", "--num-steps", "8",
                 "--out", str(ppo), *PIXELS]) == 0
    a, b = read_checkpoint(init), read_checkpoint(latest_checkpoint(ppo))
    assert b.update == 2
    changed = {k for k in a.state_dict if not torch.equal(a.state_dict[k], b.state_dict[k])}
    # the critic learnt; nothing else moved (running mean/var buffers of the normaliser aside)
    assert {"critic.fc.weight", "critic.fc.bias"} <= changed
    assert all(k.startswith("critic.") or "normalize" in k for k in changed), sorted(changed)
    assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--critic-warmup", "1",
                 "--out", str(tmp_path / "bad"), *PIXELS]) == 2
