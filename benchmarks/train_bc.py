"""Behaviour cloning of a goTo navigator on the training houses, evaluated on the
validation houses against the random and expert references.

    python benchmarks/train_bc.py [--out runs/bench_bc] [--total-steps 60000]

Steps (each resumable, so a second run re-uses what the first built):

1. ``a2data build --action goTo`` from manifests/train.txt and manifests/val.txt
   (``--train-episodes`` / ``--val-episodes`` per house) into ``<out>/train``, ``<out>/val``;
2. ``a2data embed`` both with ``--clip-model`` (default ViT-S-32 with *random* weights:
   no CLIP weights can be downloaded here; pass ``--clip-weights``/``--clip-pretrained``
   for real ones — with random weights the goal code is a fixed random conv feature);
3. ``a2train finetune --algo bc --preset small`` for ``--total-steps`` expert frames;
4. ``a2train eval`` on ``--eval-episodes`` val episodes: random, expert, the BC policy
   (and the BC policy on training episodes, to show the generalisation gap).

Run by hand (10–20 min on 2 cores with the defaults), not in the tests.

Measured here (2 shared cores, defaults, random-weight ViT-S-32 goals): builds 81 s + 28 s,
BC 60k frames in 357 s; on 40 val episodes random SR 0.000 / SPL 0.000, expert SR 1.000 /
SPL 0.985, BC SR 0.050 / SPL 0.029 sampled (0.000 arg-max; 0.000 on train episodes).
400 episodes are far too few for goal-reaching: the policy mostly learns the action prior.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "bench_bc")
    parser.add_argument("--train-episodes", type=int, default=10, help="goTo episodes per training house")
    parser.add_argument("--val-episodes", type=int, default=4, help="goTo episodes per validation house")
    parser.add_argument("--total-steps", type=int, default=60_000, help="expert frames to train on")
    parser.add_argument("--eval-episodes", type=int, default=40)
    parser.add_argument("--clip-model", default="ViT-S-32")
    parser.add_argument("--clip-pretrained", default="none")
    parser.add_argument("--clip-weights", default=None)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    from a2data.cli import main as a2data
    from a2data.embed import EmbedConfig, embed_dataset
    from a2train.cli import main as a2train
    from a2train.finetune import latest_checkpoint

    timings = {}
    datasets = {}
    for split, per_house in (("train", args.train_episodes), ("val", args.val_episodes)):
        out = args.out / split
        started = time.perf_counter()
        resume = ["--resume"] if (out / "meta" / "info.json").exists() else []
        code = a2data(["build", "--action", "goTo", "--scenes", str(ROOT / "manifests" / f"{split}.txt"), "--out", str(out),
                       "--episodes-per-scene", str(per_house), "--shard-size", str(per_house), "--workers", str(args.workers),
                       "--no-progress", *resume])
        assert code == 0, f"build {split} failed"
        embed_dataset(EmbedConfig(out, clip_model=args.clip_model, pretrained=args.clip_pretrained,
                                  weights=args.clip_weights, progress=False))
        timings[f"build+embed {split}"] = time.perf_counter() - started
        datasets[split] = out

    run = args.out / "run"
    started = time.perf_counter()
    resume = ["--resume"] if latest_checkpoint(run) else []
    assert a2train(["finetune", "--data", str(datasets["train"]), "--action", "goTo", "--algo", "bc", "--preset", "small",
                    "--total-steps", str(args.total_steps), "--out", str(run), "--bc-batch-episodes", "8",
                    "--lr", "1e-3", "--checkpoint-interval", "100", "--no-progress", *resume]) == 0
    timings["bc training"] = time.perf_counter() - started
    checkpoint = latest_checkpoint(run)

    rows = []
    for label, data, policy in (("random", "val", ["--policy", "random"]), ("expert", "val", ["--policy", "expert"]),
                                ("bc (val houses)", "val", ["--checkpoint", str(checkpoint)]),
                                ("bc argmax (val)", "val", ["--checkpoint", str(checkpoint), "--deterministic"]),
                                ("bc (train houses)", "train", ["--checkpoint", str(checkpoint)])):
        started = time.perf_counter()
        report_path = args.out / f"eval-{re.sub(r'[^a-z0-9]+', '-', label).strip('-')}.json"
        assert a2train(["eval", "--data", str(datasets[data]), "--episodes", str(args.eval_episodes), "--num-envs", "4",
                        "--json-out", str(report_path), *policy]) == 0
        metrics = json.loads(report_path.read_text())["actions"]["goTo"]
        timings[f"eval {label}"] = time.perf_counter() - started
        rows.append((label, metrics))

    print()
    print(f"goTo, BC small preset, {args.total_steps} expert frames, CLIP {args.clip_model} "
          f"({args.clip_weights or args.clip_pretrained}); train {args.train_episodes}/house × 40, val {args.val_episodes}/house × 10")
    print(f"{'policy':<20} {'episodes':>8} {'SR':>6} {'SPL':>6} {'angle SR':>9} {'DTG (m)':>8}")
    for label, m in rows:
        print(f"{label:<20} {m['episodes']:>8d} {m['success']:>6.3f} {m['spl']:>6.3f} {m['angle_success']:>9.3f} "
              f"{m['distance_to_goal']:>8.2f}")
    print("timings: " + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()))


if __name__ == "__main__":
    main()
