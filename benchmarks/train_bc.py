"""Behaviour cloning of a goTo navigator on the training houses, evaluated on the
validation houses against the random and expert references.

    OMP_NUM_THREADS=1 python benchmarks/train_bc.py [--out runs/bench_bc] [--total-steps 600000]

Steps (each resumable, so a second run re-uses what the first built):

1. goTo episodes from manifests/train.txt and manifests/val.txt (``--train-episodes`` /
   ``--val-episodes`` per house) into ``<out>/train``, ``<out>/val``, with start–goal
   geodesic distances of 1 to ``--max-geodesic`` m (default 6 m; the dataset default is
   30 m, far beyond what a few CPU-minutes of cloning can learn to reach);
2. ``a2data embed`` both with ``--clip-model`` (default ViT-S-32 with *random* weights:
   no CLIP weights can be downloaded here, so the goal code is a fixed random ViT
   feature of the goal image — a stand-in; pass ``--clip-weights``/``--clip-pretrained``
   for real CLIP, which is what the navigator is meant to be trained with);
3. ``a2train finetune --algo bc --preset small --no-augment`` for ``--total-steps``
   expert frames. Augmentation is off: its colour jitter is most of the cost of a BC
   step on the CPU (about 5× fewer frames per second with it), and many epochs over the
   cached expert frames matter more here than the invariance it buys. torch runs on one
   thread (``--torch-threads``): the small preset's ops are too small to split;
4. ``a2train eval`` (sampled actions) on ``--eval-episodes`` val episodes: random, expert,
   the BC policy, and the BC policy on training episodes (the generalisation gap).

Run by hand, not in the tests.

Measured here (2 shared cores, the defaults, random-weight ViT-S-32 goals): builds and
embeddings 77 s; BC 600k frames (≈ 12 epochs of 1600 episodes; the first epoch is
rendering-bound at ≈ 150 frames/s, later ones ≈ 1000 frames/s) in 738 s; evals 77 s;
892 s wall, 14.4 CPU-minutes in all. On 80 episodes of each split (sampled actions):

    policy              SR     SPL    angle SR  DTG (m)  steps
    random              0.000  0.000  0.000     3.33      4.3
    expert              1.000  0.985  1.000     0.09     28.3
    bc (val houses)     0.113  0.098  0.000     3.78     30.5
    bc (train houses)   0.125  0.117  0.000     3.32     31.5

Clearly above the random row (9/80 against 0/80 on unseen houses) and still far below
the expert: the policy learns when to stop (its episodes last about as long as the
expert's) better than where to go, and scores about the same on training houses, so it
underfits rather than overfits; 300k frames gave SR 0.075 / SPL 0.056 on val, the
first setting (10 episodes/house up to 30 m, augmentation on, 60k frames) SR 0.05.
Random-weight goal features are the main handicap; real CLIP weights are what the
navigator is meant for.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "bench_bc")
    parser.add_argument("--train-episodes", type=int, default=40, help="goTo episodes per training house")
    parser.add_argument("--val-episodes", type=int, default=8, help="goTo episodes per validation house")
    parser.add_argument("--max-geodesic", type=float, default=6.0, help="longest start-goal geodesic distance (m)")
    parser.add_argument("--total-steps", type=int, default=600_000, help="expert frames to train on (all epochs)")
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--batch-episodes", type=int, default=8)
    parser.add_argument("--eval-episodes", type=int, default=80)
    parser.add_argument("--clip-model", default="ViT-S-32")
    parser.add_argument("--clip-pretrained", default="none")
    parser.add_argument("--clip-weights", default=None)
    parser.add_argument("--workers", type=int, default=2, help="build worker processes")
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch CPU threads (1: the small preset's ops are too small to split; 2 threads ran 4× slower here)")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(args.torch_threads)

    from a2data.build import BuildConfig, build
    from a2data.embed import EmbedConfig, embed_dataset
    from a2data.sampling.core import SamplingConfig
    from a2train.cli import main as a2train
    from a2train.run import latest_checkpoint

    timings, cpu = {}, {}
    datasets = {}

    def timed(name, started, cpu_started):
        timings[name] = time.perf_counter() - started
        now = os.times()
        cpu[name] = now.user + now.system + now.children_user + now.children_system - cpu_started

    def cpu_now():
        now = os.times()
        return now.user + now.system + now.children_user + now.children_system

    for split, per_house in (("train", args.train_episodes), ("val", args.val_episodes)):
        out = args.out / split
        started, c0 = time.perf_counter(), cpu_now()
        config = BuildConfig(action="goTo", scenes=ROOT / "manifests" / f"{split}.txt", out=out,
                             episodes_per_scene=per_house, shard_size=per_house, workers=args.workers, progress=False,
                             resume=(out / "meta" / "info.json").exists(),
                             sampling=SamplingConfig(max_geodesic=args.max_geodesic))
        assert build(config) == 0, f"build {split} failed"
        embed_dataset(EmbedConfig(out, clip_model=args.clip_model, pretrained=args.clip_pretrained,
                                  weights=args.clip_weights, progress=False))
        timed(f"build+embed {split}", started, c0)
        datasets[split] = out

    run = args.out / "run"
    started, c0 = time.perf_counter(), cpu_now()
    resume = ["--resume"] if latest_checkpoint(run) else []
    assert a2train(["finetune", "--data", str(datasets["train"]), "--action", "goTo", "--algo", "bc", "--preset", "small",
                    "--total-steps", str(args.total_steps), "--out", str(run), "--bc-batch-episodes", str(args.batch_episodes),
                    "--lr", str(args.lr), "--no-augment", "--checkpoint-interval", "500", "--no-progress", *resume]) == 0
    timed("bc training", started, c0)
    checkpoint = latest_checkpoint(run)

    rows = []
    for label, data, policy in (("random", "val", ["--policy", "random"]), ("expert", "val", ["--policy", "expert"]),
                                ("bc (val houses)", "val", ["--checkpoint", str(checkpoint)]),
                                ("bc (train houses)", "train", ["--checkpoint", str(checkpoint)])):
        started, c0 = time.perf_counter(), cpu_now()
        report_path = args.out / f"eval-{re.sub(r'[^a-z0-9]+', '-', label).strip('-')}.json"
        assert a2train(["eval", "--data", str(datasets[data]), "--episodes", str(args.eval_episodes), "--num-envs", "4",
                        "--json-out", str(report_path), *policy]) == 0
        metrics = json.loads(report_path.read_text())["actions"]["goTo"]
        timed(f"eval {label}", started, c0)
        rows.append((label, metrics))

    print()
    print(f"goTo ≤ {args.max_geodesic:g} m, BC small preset, {args.total_steps} expert frames, CLIP {args.clip_model} "
          f"({args.clip_weights or args.clip_pretrained}); train {args.train_episodes}/house, val {args.val_episodes}/house")
    print(f"{'policy':<20} {'episodes':>8} {'SR':>6} {'SPL':>6} {'angle SR':>9} {'DTG (m)':>8} {'steps':>6}")
    for label, m in rows:
        print(f"{label:<20} {m['episodes']:>8d} {m['success']:>6.3f} {m['spl']:>6.3f} {m['angle_success']:>9.3f} "
              f"{m['distance_to_goal']:>8.2f} {m['num_steps']:>6.1f}")
    print("wall: " + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()) + f"; total {sum(timings.values()):.0f} s")
    print(f"CPU: total {sum(cpu.values()):.0f} s ({sum(cpu.values()) / 60:.1f} CPU-min)")


if __name__ == "__main__":
    main()
