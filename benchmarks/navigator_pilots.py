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
A pilot ``ENCODER/TEACHER/dagger`` starts from the ``ENCODER/TEACHER`` behaviour-cloning
pilot and goes on for ``--dagger-frames`` with DAgger, the same teacher labelling every
pose the student visits.

``--train-houses train`` trains on ``manifests/train.txt`` (procedural seeds 0–39, four
times the houses) instead of dev houses 200–209; evaluation stays on dev houses 210–219,
so the two sets of pilots share their evaluation episodes (use another ``--out``).

    OMP_NUM_THREADS=1 python benchmarks/navigator_pilots.py --out runs/pilots \\
        [--pilots lite0-frozen/recorded learned/scan/dagger ...] [--frames 12000] [--eval-episodes 100]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from action_matrix import DEV_SEEDS, Runner, build_one, cpu_seconds, stage_clock  # noqa: E402

ENCODERS = {"learned": [], "lite0-frozen": ["--visual-encoder", "efficientnet-lite0", "--freeze-encoder"],
            "lite0-tuned": ["--visual-encoder", "efficientnet-lite0"]}
TEACHERS = ("recorded", "scan", "search")
PILOTS = tuple(f"{e}/{t}{a}" for e in ENCODERS for t in TEACHERS for a in ("", "/dagger"))
#: Development houses: the first ten train, the other ten evaluate.
TRAIN_SEEDS, EVAL_SEEDS = DEV_SEEDS[:10], DEV_SEEDS[10:]
#: ``--train-houses train``: the repository's training houses.
TRAIN_MANIFEST = Path(__file__).resolve().parents[1] / "manifests" / "train.txt"


def run_name(pilot: str) -> str:
    return pilot.replace("/", "-")


def bc_pilot(pilot: str) -> str:
    """The behaviour-cloning pilot a DAgger pilot starts from (itself for a BC pilot)."""
    return pilot.removesuffix("/dagger")


def write_manifest(path: Path, seeds) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"procedural:{s}\n" for s in seeds))
    return path


def training_cpu(runner: Runner, pilot: str) -> str:
    """CPU-minutes of the pilot's training (a DAgger pilot's with its BC pilot's), or "?"."""
    names = [f"train-{run_name(p)}" for p in dict.fromkeys([bc_pilot(pilot), pilot])]
    parts = [runner.cpu_minutes(name) for name in names]
    if None not in parts:
        return f"{sum(parts):.1f}"
    # trained by a version of this script that did not record CPU: the wall time its log gives
    walls = [re.search(r"^done in ([^:]+):", (runner.log_dir / f"{name}.log").read_text(), re.M) for name in names]
    return " + ".join(w.group(1) for w in walls if w) + " wall" if all(walls) else "?"


def bearing_error_deg(run: Path, data: Path, split: str, episodes: int) -> float:
    """Median first-step bearing error (degrees) of the run's goal-pose head on the evaluation episodes."""
    import numpy as np

    from a2train.checkpoint import load_policy
    from a2train.env import EnvConfig, GoalConfig, NavEnv
    from a2train.evaluate import select_episodes
    from a2train.goals import GoalKind, GoalSpec
    from navigator_diagnosis import bearing_errors

    policy, _ = load_policy(run, goals=GoalSpec(GoalKind.IMAGE))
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
    parser.add_argument("--dagger-frames", type=int, default=30_000, help="DAgger frames of each .../dagger pilot, "
                        "after its BC pilot")
    parser.add_argument("--train-houses", choices=("dev", "train"), default="dev",
                        help="training houses: dev seeds 200-209, or manifests/train.txt (seeds 0-39)")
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
    train_manifest = (write_manifest(out / "manifests" / "dev-train.txt", TRAIN_SEEDS) if args.train_houses == "dev"
                      else TRAIN_MANIFEST)
    train_split = train_manifest.stem
    eval_manifest = write_manifest(out / "manifests" / "dev-eval.txt", EVAL_SEEDS)
    train_dir, eval_dir = out / "train", out / "eval-houses"
    per_eval_house = -(-args.eval_episodes // len(EVAL_SEEDS))
    print(build_one("goTo", str(train_manifest), str(train_dir), args.train_episodes, args.max_geodesic, args.seed))
    print(build_one("goTo", str(eval_manifest), str(eval_dir), per_eval_house, args.max_geodesic, args.seed + 1))
    since = stage("datasets", since)

    runner = Runner(args.jobs, out / "logs")
    wanted = list(dict.fromkeys([bc_pilot(p) for p in args.pilots] + list(args.pilots)))  # BC pilots first
    runs = {p: out / "runs" / run_name(p) for p in wanted}
    common = ["--action", "goTo", "--split", train_split, "--goal-source", "learned", "--goal-encoder",
              "siamese", "--preset", "small", "--no-augment",
              "--checkpoint-interval", "1000", "--seed", str(args.seed), "--no-progress"]
    bc = ["--algo", "bc", "--lr", "0.001", "--goal-pose-weight", "1", "--bc-batch-episodes", str(args.batch_episodes),
          "--total-steps", str(args.frames)]
    dagger = ["--algo", "dagger", "--lr", "0.0005", "--beta-start", "0.5", "--beta-decay", "0.95", "--num-envs", "4",
              "--total-steps", str(args.dagger_frames)]
    from a2train.run import latest_checkpoint

    def train(pilots: list[str]) -> None:
        runner.run([(f"train-{run_name(p)}",
                     ["finetune", "--data", str(train_dir), "--out", str(runs[p]), *common,
                      "--demonstration", p.split("/")[1], *ENCODERS[p.split("/")[0]],
                      *(dagger + ["--init", str(latest_checkpoint(runs[bc_pilot(p)]))] if p.endswith("/dagger") else bc)])
                    for p in pilots if latest_checkpoint(runs[p]) is None])

    train([p for p in wanted if not p.endswith("/dagger")])
    train([p for p in wanted if p.endswith("/dagger")])
    since = stage("training", since)
    reports = {p: out / "reports" / (run_name(p) + ".json") for p in args.pilots}
    reports[args.pilots[0]].parent.mkdir(parents=True, exist_ok=True)
    runner.run([(f"eval-{run_name(p)}",
                 ["eval", "--data", str(eval_dir), "--split", "dev-eval", "--checkpoint", str(runs[p]), "--action", "goTo",
                  "--episodes", str(args.eval_episodes), "--seed", str(args.seed), "--json", str(reports[p])])
                for p in args.pilots if not reports[p].exists()])
    since = stage("evaluation", since)

    from a2train.matrix import wilson_interval

    print(f"\ngoTo, BC {args.frames:,} frames each (+ DAgger {args.dagger_frames:,} frames for .../dagger), trained on "
          f"{train_split} houses; {args.eval_episodes} episodes of unseen dev houses "
          f"(seeds {EVAL_SEEDS[0]}-{EVAL_SEEDS[-1]}), sampled actions")
    print("| encoder | teacher | algorithm | SR [95 % Wilson] | SPL | first-step bearing error (median; chance 90°) "
          "| training CPU-min |")
    print("|---|---|---|---|---|---|---|")
    for p in args.pilots:
        metrics = json.loads(reports[p].read_text())["actions"]["goTo"]
        n = int(metrics["episodes"])
        successes = int(round(metrics["success"] * n))
        lo, hi = wilson_interval(successes, n)
        bearing = bearing_error_deg(runs[p], eval_dir, "dev-eval", args.eval_episodes)
        encoder, teacher = p.split("/")[:2]
        algo = "BC + DAgger" if p.endswith("/dagger") else "BC"
        print(f"| {encoder} | {teacher} | {algo} | {metrics['success']:.2f} [{lo:.2f}, {hi:.2f}] | {metrics['spl']:.2f} | "
              f"{bearing:.0f}° | {training_cpu(runner, p)} |", flush=True)
    stage("table", since)


if __name__ == "__main__":
    main()
