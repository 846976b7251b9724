"""DD-PPO under torchrun on the CPU (gloo): two ranks train from the CLI and end with
identical weights, equal to the checkpoint rank 0 wrote."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from a2data.cli import main as a2data_main
from a2train.checkpoint import load_policy
from a2train.run import latest_checkpoint, weights_sha256

ROOT = Path(__file__).resolve().parents[1]


def test_two_ranks_hold_identical_weights(tmp_path):
    manifest = tmp_path / "m.txt"
    manifest.write_text("procedural:9\nprocedural:10\n")
    data = tmp_path / "ds"
    assert a2data_main(["build", "--action", "goTo", "--scenes", str(manifest), "--out", str(data),
                        "--episodes-per-scene", "4", "--shard-size", "4", "--workers", "1", "--no-progress"]) == 0
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "a2train.cli", "finetune", "--data", str(data), "--action", "goTo", "--algo", "ppo",
           "--goal-source", "pixels", "--pixel-goal-dim", "16", "--total-steps", "64", "--num-envs", "2",
           "--num-steps", "8", "--in-process-envs", "--no-progress", "--out", str(run), "--debug-rank-hashes",
           "--device", "cpu"]
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}", "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    hashes = [(run / f"rank-{r}.sha256").read_text().strip() for r in range(2)]
    assert hashes[0] == hashes[1]
    policy, ckpt = load_policy(latest_checkpoint(run))
    assert weights_sha256(policy) == hashes[0]
    # 2 ranks × 2 envs × 8 steps = 32 steps per update
    assert (ckpt.step, ckpt.update) == (64, 2)
    assert ckpt.config["num_envs"] == 2 and policy.cfg.goal_dim == 16
