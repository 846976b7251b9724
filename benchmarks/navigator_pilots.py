"""Pilots of the goTo navigator: visual encoder × teacher, behaviour cloning at one small
fixed budget each, on development houses only (procedural seeds 200–219; never
``manifests/val.txt``).

Houses 200–209 give the training episodes, houses 210–219 (unseen in training) the
evaluation episodes, both goTo with start–goal geodesic 1 to ``--max-geodesic`` m. Each
pilot is ``a2train finetune --algo bc`` for ``--frames`` expert frames, many epochs over
few episodes (a frozen encoder then encodes each frame once; siamese goal image,
``--preset small``, a goal-pose head with ``--goal-pose-weight 1`` so that the first-step
bearing error can be read), then ``a2train eval`` on the evaluation episodes with sampled
actions. The table gives SR [95 % Wilson interval], SPL, and the goal-pose head's median
bearing error at the first step of the evaluation episodes' expert trajectories (chance
90°: at the first step the navigator has only the image pair).

Encoders: ``learned`` (ZSON's GroupNorm ResNet from scratch), ``lite0-frozen`` (ImageNet
EfficientNet-Lite0, frozen: each frame encoded once) and ``lite0-tuned`` (fine-tuned).
Teachers: ``recorded`` (the omniscient expert), ``scan`` and ``search`` (:mod:`a2train.teachers`).

    OMP_NUM_THREADS=1 python benchmarks/navigator_pilots.py --out runs/pilots \\
        [--pilots lite0-frozen/recorded learned/recorded ...] [--frames 12000] [--eval-episodes 100]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from action_matrix import DEV_SEEDS, Runner, build_one, cpu_seconds, stage_clock  # noqa: E402

ENCODERS = {"learned": [], "lite0-frozen": ["--visual-encoder", "efficientnet-lite0", "--freeze-encoder"],
            "lite0-tuned": ["--visual-encoder", "efficientnet-lite0"]}
TEACHERS = ("recorded", "scan", "search")
PILOTS = tuple(f"{e}/{t}" for e in ENCODERS for t in TEACHERS)
#: Development houses: the first ten train, the other ten evaluate.
TRAIN_SEEDS, EVAL_SEEDS = DEV_SEEDS[:10], DEV_SEEDS[10:]


def write_manifest(path: Path, seeds) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"procedural:{s}\n" for s in seeds))
    return path


def bearing_error_deg(run: Path, data: Path, split: str, episodes: int) -> float:
    """Median first-step bearing error (degrees) of the run's goal-pose head on the evaluation episodes."""
    import numpy as np

    from a2train.checkpoint import load_policy
    from a2train.env import EnvConfig, GoalConfig, NavEnv
    from a2train.evaluate import select_episodes
    from navigator_diagnosis import bearing_errors

    policy, _ = load_policy(run, goals="image")
    policy.eval()
    env = NavEnv(EnvConfig(data, "goTo", split=split, goal=GoalConfig(source="learned"), image_size=policy.cfg.image_size))
    errors, first = bearing_errors(policy, env, select_episodes(list(env.dataset.keys()), episodes))
    return float(np.degrees(np.median(errors[first])))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/pilots"))
    parser.add_argument("--pilots", nargs="+", choices=PILOTS, default=list(PILOTS), metavar="ENCODER/TEACHER",
                        help=f"which pilots (default: all): {', '.join(PILOTS)}")
    parser.add_argument("--frames", type=int, default=60_000, help="BC expert frames of each pilot")
    parser.add_argument("--train-episodes", type=int, default=10, help="goTo episodes per training house")
    parser.add_argument("--batch-episodes", type=int, default=4, help="BC episodes per gradient step")
    parser.add_argument("--eval-episodes", type=int, default=100, help="evaluation episodes (10 houses)")
    parser.add_argument("--max-geodesic", type=float, default=6.0, help="longest start-goal geodesic distance (m)")
    parser.add_argument("--jobs", type=int, default=2, help="child processes at once")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    out = args.out
    stage = stage_clock(out)
    since = (time.perf_counter(), cpu_seconds())
    train_manifest = write_manifest(out / "manifests" / "dev-train.txt", TRAIN_SEEDS)
    eval_manifest = write_manifest(out / "manifests" / "dev-eval.txt", EVAL_SEEDS)
    train_dir, eval_dir = out / "train", out / "eval-houses"
    per_eval_house = -(-args.eval_episodes // len(EVAL_SEEDS))
    print(build_one("goTo", str(train_manifest), str(train_dir), args.train_episodes, args.max_geodesic, args.seed))
    print(build_one("goTo", str(eval_manifest), str(eval_dir), per_eval_house, args.max_geodesic, args.seed + 1))
    since = stage("datasets", since)

    runner = Runner(args.jobs, out / "logs")
    runs = {p: out / "runs" / p.replace("/", "-") for p in args.pilots}
    common = ["--action", "goTo", "--algo", "bc", "--split", "dev-train", "--goal-source", "learned", "--goal-encoder",
              "siamese", "--preset", "small", "--no-augment", "--goal-pose-weight", "1", "--lr", "0.001",
              "--bc-batch-episodes", str(args.batch_episodes), "--total-steps", str(args.frames), "--checkpoint-interval", "1000",
              "--seed", str(args.seed), "--no-progress"]
    from a2train.run import latest_checkpoint

    todo = [(f"train-{p.replace('/', '-')}",
             ["finetune", "--data", str(train_dir), "--out", str(runs[p]), *common,
              "--demonstration", p.split("/")[1], *ENCODERS[p.split("/")[0]]])
            for p in args.pilots if latest_checkpoint(runs[p]) is None]
    runner.run(todo)
    since = stage("training", since)
    reports = {p: out / "reports" / (p.replace("/", "-") + ".json") for p in args.pilots}
    reports[args.pilots[0]].parent.mkdir(parents=True, exist_ok=True)
    runner.run([(f"eval-{p.replace('/', '-')}",
                 ["eval", "--data", str(eval_dir), "--split", "dev-eval", "--checkpoint", str(runs[p]), "--action", "goTo",
                  "--episodes", str(args.eval_episodes), "--seed", str(args.seed), "--json", str(reports[p])])
                for p in args.pilots if not reports[p].exists()])
    since = stage("evaluation", since)

    from a2train.matrix import wilson_interval

    print(f"\ngoTo, BC {args.frames:,} frames each; {args.eval_episodes} episodes of unseen dev houses "
          f"(seeds {EVAL_SEEDS[0]}-{EVAL_SEEDS[-1]}), sampled actions")
    print("| encoder | teacher | SR [95 % Wilson] | SPL | first-step bearing error (median; chance 90°) |")
    print("|---|---|---|---|---|")
    for p in args.pilots:
        metrics = json.loads(reports[p].read_text())["actions"]["goTo"]
        n = int(metrics["episodes"])
        successes = int(round(metrics["success"] * n))
        lo, hi = wilson_interval(successes, n)
        bearing = bearing_error_deg(runs[p], eval_dir, "dev-eval", args.eval_episodes)
        encoder, teacher = p.split("/")
        print(f"| {encoder} | {teacher} | {metrics['success']:.2f} [{lo:.2f}, {hi:.2f}] | {metrics['spl']:.2f} | "
              f"{bearing:.0f}° |", flush=True)
    stage("table", since)


if __name__ == "__main__":
    main()
