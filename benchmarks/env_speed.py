"""Environment and PPO throughput on the CPU.

Prints
  * environment steps/s with rendering, one environment in this process (≈ one core),
    at 64 px (small preset) and 128 px (ZSON camera), random MOVE/TURN actions
    (STOP every ~``stop_every`` steps so resets are included);
  * the same with 2 environments in worker processes (:class:`a2train.env.VecEnv`);
  * PPO with the small preset: the update alone on a full rollout (64 steps × E envs)
    and whole iterations (rollout + update) in env steps/s.

    python benchmarks/env_speed.py [--data DIR] [--scenes 2] [--steps 600]

Without ``--data`` it builds a small goTo dataset from the first scenes of
manifests/train.txt in a temporary folder. Goals use ``GoalConfig("pixels")`` (no
CLIP weights here); the cost of a goal lookup is the same either way.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from a2data.agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT

ROOT = Path(__file__).resolve().parents[1]


def build_dataset(out: Path, scenes: int) -> Path:
    from a2data.cli import main

    uris = [line.strip() for line in (ROOT / "manifests/train.txt").read_text().splitlines()
            if line.strip() and not line.startswith("#")][:scenes]
    manifest = out / "bench.txt"
    manifest.write_text("\n".join(uris) + "\n")
    data = out / "ds"
    assert main(["build", "--action", "goTo", "--scenes", str(manifest), "--out", str(data), "--episodes-per-scene", "8",
                 "--shard-size", "8", "--workers", "2", "--no-progress"]) == 0
    return data


def random_actions(rng: np.random.Generator, n: int, stop_every: int) -> np.ndarray:
    actions = rng.choice([MOVE_FORWARD, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT], size=n)
    actions[rng.random(n) < 1.0 / stop_every] = STOP
    return actions


def env_rate(envs, steps: int, rng, stop_every: int) -> float:
    envs.reset()
    actions = random_actions(rng, steps * envs.num_envs, stop_every).reshape(steps, envs.num_envs)
    envs.step(actions[0])  # warm: scenes loaded
    start = time.perf_counter()
    for a in actions[1:]:
        envs.step(a)
    return (steps - 1) * envs.num_envs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--steps", type=int, default=600, help="steps per environment per measurement")
    parser.add_argument("--stop-every", type=int, default=100)
    parser.add_argument("--num-envs", type=int, default=4, help="environments for the PPO measurement")
    args = parser.parse_args()

    import torch

    from a2train.env import EnvConfig, GoalConfig, InProcessVecEnv, NavEnv, VecEnv, make_vec_env
    from a2train.policy import PolicyConfig, ZSONPolicy
    from a2train.ppo import PPO, PPOConfig, RolloutStorage, bootstrap_value

    with tempfile.TemporaryDirectory() as tmp:
        data = args.data or build_dataset(Path(tmp), args.scenes)
        print(f"dataset {data}; {os.cpu_count()} CPU core(s), torch threads {torch.get_num_threads()}")
        rng = np.random.default_rng(0)
        for size in (64, 128):
            config = EnvConfig(data, "goTo", goal=GoalConfig("pixels"), image_size=size)
            one = InProcessVecEnv([NavEnv(config)])
            rate1 = env_rate(one, args.steps, rng, args.stop_every)
            two = VecEnv(config, 2)
            try:
                rate2 = env_rate(two, args.steps, rng, args.stop_every)
            finally:
                two.close()
            print(f"env {size:>3} px: {rate1:7.1f} steps/s in-process (1 env, ~1 core) | "
                  f"{rate2:7.1f} steps/s with 2 worker processes")

        # PPO, small preset
        cfg = PolicyConfig.small(goal_dim=32)
        torch.manual_seed(0)
        policy = ZSONPolicy(cfg).eval()
        ppo_cfg = PPOConfig()
        ppo = PPO(policy, ppo_cfg)
        n = args.num_envs
        storage = RolloutStorage.for_policy(policy, ppo_cfg.num_steps, n, (cfg.image_size, cfg.image_size, 3))
        storage.observations["rgb"].random_(0, 255)
        storage.observations["goal"].normal_()
        storage.step = ppo_cfg.num_steps
        storage.compute_returns(torch.zeros(n), ppo_cfg.gamma, ppo_cfg.tau)
        ppo.update(storage)
        start = time.perf_counter()
        repeats = 3
        for _ in range(repeats):
            ppo.update(storage)
        per_update = (time.perf_counter() - start) / repeats
        print(f"PPO update (small preset, {ppo_cfg.num_steps} steps x {n} envs, {ppo_cfg.ppo_epochs} epochs x "
              f"{ppo_cfg.num_minibatches} minibatches): {per_update:.2f} s = {1 / per_update:.2f} updates/s")

        config = EnvConfig(data, "goTo", goal=GoalConfig("pixels"), image_size=cfg.image_size)
        for processes in (False, True):
            envs = make_vec_env(config, n, processes)
            try:
                obs = envs.reset()
                storage = RolloutStorage.for_policy(policy, ppo_cfg.num_steps, n, obs["rgb"].shape[1:])
                storage.reset({k: torch.from_numpy(v) for k, v in obs.items()})
                generator = torch.Generator().manual_seed(0)
                times = {"act": 0.0, "env": 0.0, "update": 0.0}
                iterations = 2
                for _ in range(iterations):
                    for _ in range(ppo_cfg.num_steps):
                        t0 = time.perf_counter()
                        step = policy.act(*storage.current(), generator=generator)
                        t1 = time.perf_counter()
                        obs, rewards, dones, _ = envs.step(step.actions.numpy())
                        t2 = time.perf_counter()
                        storage.insert({k: torch.from_numpy(v) for k, v in obs.items()}, step,
                                       torch.from_numpy(rewards), torch.from_numpy(dones))
                        times["act"] += t1 - t0
                        times["env"] += t2 - t1
                    t0 = time.perf_counter()
                    storage.compute_returns(bootstrap_value(policy, storage), ppo_cfg.gamma, ppo_cfg.tau)
                    ppo.update(storage)
                    storage.after_update()
                    times["update"] += time.perf_counter() - t0
                total = sum(times.values())
                label = "worker processes" if processes else "in-process envs"
                print(f"PPO iteration ({n} {label}): {iterations * ppo_cfg.num_steps * n / total:6.1f} env steps/s, "
                      f"{iterations / total:.3f} updates/s (act {times['act'] / total:.0%}, env {times['env'] / total:.0%}, "
                      f"update {times['update'] / total:.0%})")
            finally:
                envs.close()


if __name__ == "__main__":
    main()
