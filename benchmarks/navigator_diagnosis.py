"""Where an image-goal navigator fails: closed-loop behaviour and what it knows of the goal.

For each checkpoint, on the first ``--episodes`` episodes of one action and split (the
order ``a2train eval`` uses), played one at a time with sampled actions (``--deterministic``:
arg-max) it prints

  * SR, and the *oracle* SR: episodes that came within the success distance at any step,
    whether or not they stopped there — the gap between the two is the stop decision;
  * who ended the episodes (the navigator's STOP or the step limit), the median number of
    steps, the median start, closest and final geodesic distances, and the mean P(STOP)
    per step;
  * SR and oracle SR by start distance;
  * with a goal-pose head (``a2train finetune --goal-pose-weight``): its median error in the
    goal's bearing along the episodes' expert trajectories (teacher forcing), at the first
    step and later on, beside chance (90°). At the first step the navigator has only the two
    images; later on, the expert's previous actions also hint at where the goal is.

    OMP_NUM_THREADS=1 python benchmarks/navigator_diagnosis.py --data DIR --split dev \\
        --checkpoint NAME=runs/goTo [--checkpoint ...] [--action goTo] [--episodes 100]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import torch

from a2train.bc import bc_batch
from a2train.checkpoint import load_policy
from a2train.env import GOAL_POSE_SCALE_M, EnvConfig, GoalConfig, NavEnv
from a2train.evaluate import select_episodes
from a2train.goals import GoalKind, GoalSpec
from a2train.matrix import parse_navigators
from a2train.policy import to_torch


def closed_loop(policy, config: EnvConfig, keys: list, deterministic: bool, seed: int) -> np.ndarray:
    """(n, 7) rows: start dtg, closest dtg, final dtg, steps, success, stopped, mean P(STOP)."""
    env = NavEnv(config, episodes=keys)
    generator = torch.Generator().manual_seed(seed)
    cpu = torch.device("cpu")
    rows = []
    for _ in keys:
        observation = env.reset()
        start = closest = env.dtg
        hidden = policy.initial_hidden(1)
        prev, mask = torch.zeros(1, dtype=torch.long), torch.zeros(1, dtype=torch.bool)
        p_stop, done = [], False
        while not done:
            with torch.no_grad():
                dist, _, hidden = policy(to_torch({k: v[None] for k, v in observation.items()}, cpu), hidden, prev, mask)
            probs = dist.probs[0]
            action = int(probs.argmax()) if deterministic else int(torch.multinomial(probs, 1, generator=generator))
            p_stop.append(float(probs[0]))
            prev, mask = torch.tensor([action]), torch.ones(1, dtype=torch.bool)
            observation, _, done, info = env.step(action, auto_reset=False)
            closest = min(closest, info["dtg"])
        m = info["metrics"]
        rows.append((start, closest, m["distance_to_goal"], m["num_steps"], m["success"], action == 0, np.mean(p_stop)))
    return np.array(rows, float)


def bearing_errors(policy, env: NavEnv, keys: list) -> tuple[np.ndarray, np.ndarray] | None:
    """Goal-pose head's bearing error (rad) on expert frames, and a first-step flag; None without a head."""
    if not policy.cfg.goal_pose_head:
        return None
    errors, first = [], []
    for i in range(0, len(keys), 8):
        batch = bc_batch([env.expert_frames(k) for k in keys[i:i + 8]], None, torch.device("cpu"), goal_pose=True)
        with torch.no_grad():
            _, pose = policy.imitate(batch.observations, policy.initial_hidden(batch.num_episodes), batch.prev_actions,
                                     batch.masks)
        valid = (batch.weights > 0).numpy()
        p, t = pose.numpy()[valid], batch.goal_pose.numpy()[valid]
        far = np.hypot(t[:, 0], t[:, 1]) * GOAL_POSE_SCALE_M > 0.5  # a bearing means little on the goal itself
        e = np.abs((np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(t[:, 1], t[:, 0]) + math.pi) % (2 * math.pi) - math.pi)
        errors.append(e[far])
        first.append((~batch.masks.numpy())[valid][far])
    return np.concatenate(errors), np.concatenate(first)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--split", default=None)
    parser.add_argument("--action", default="goTo")
    parser.add_argument("--checkpoint", action="append", required=True, metavar="[NAME=]PATH")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--deterministic", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    for navigator in parse_navigators(args.checkpoint, "learned"):
        name, path = navigator.name, navigator.checkpoint
        policy, _ = load_policy(path, goals=GoalSpec(GoalKind.IMAGE))
        policy.eval()
        config = EnvConfig(args.data, args.action, split=args.split, goal=GoalConfig(source="learned"),
                           image_size=policy.cfg.image_size)
        probe = NavEnv(config)
        keys = select_episodes(list(probe.dataset.keys()), args.episodes)
        r = closed_loop(policy, config, keys, args.deterministic, args.seed)
        success_m = probe.agent.success_distance
        print(f"{name} ({path}), {len(r)} {args.action} episodes, split {args.split}")
        print(f"  SR {r[:, 4].mean():.2f}   oracle SR {(r[:, 1] < success_m).mean():.2f}   "
              f"ended by STOP {r[:, 5].mean():.2f}   steps median {np.median(r[:, 3]):.0f}   "
              f"mean P(STOP) per step {r[:, 6].mean():.3f}")
        print(f"  geodesic distance to the goal, median: start {np.median(r[:, 0]):.2f} m, closest "
              f"{np.median(r[:, 1]):.2f} m, final {np.median(r[:, 2]):.2f} m")
        for lo, hi in ((0, 2), (2, 4), (4, 30)):
            m = (r[:, 0] >= lo) & (r[:, 0] < hi)
            if m.any():
                print(f"  start {lo}-{hi} m: {m.sum():3d} episodes, SR {r[m, 4].mean():.2f}, "
                      f"oracle SR {(r[m, 1] < success_m).mean():.2f}")
        bearing = bearing_errors(policy, probe, keys)
        if bearing is not None:
            e, first = bearing
            print(f"  goal-pose head, bearing error median: first step {np.degrees(np.median(e[first])):.0f}°, "
                  f"later steps {np.degrees(np.median(e[~first])):.0f}° (chance 90°)")


if __name__ == "__main__":
    main()
