"""``a2train`` command line: ``finetune`` and ``eval``.

User errors (:class:`~a2data.errors.InputError`) print one line and exit 2.
Run DD-PPO on K processes with ``torchrun --nproc_per_node K -m a2train.cli finetune ...``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from a2data.errors import InputError

from a2train.env import GOAL_SOURCES


def _add_goal_arguments(parser: argparse.ArgumentParser, default: str | None = "clip") -> None:
    default_help = "default" if default else "default: what the checkpoint was trained with"
    parser.add_argument("--goal-source", choices=GOAL_SOURCES, default=default,
                        help=f"clip: embeddings from `a2data embed` ({default_help}); learned: the goal image, encoded "
                             "by the policy and trained with it; pixels: random projection of the goal image (tests/dev)")
    parser.add_argument("--clip-model", default=None, help="CLIP model of the stored embeddings (default: the only one)")
    parser.add_argument("--pixel-goal-dim", type=int, default=32, help="goal width with --goal-source pixels")


def _finetune_parser(parser: argparse.ArgumentParser) -> None:
    from a2train.finetune import ALGOS, FinetuneConfig
    from a2train.policy import PRESETS

    d = FinetuneConfig(data=Path("."), action="goTo")
    parser.add_argument("--data", required=True, type=Path, metavar="PATH", help="dataset directory")
    parser.add_argument("--action", required=True, metavar="A", help="action whose episodes to train on")
    parser.add_argument("--init", default=d.init, metavar="FILE|scratch", help="checkpoint to start from (default scratch)")
    parser.add_argument("--algo", choices=ALGOS, default=d.algo, help="ppo (DD-PPO) or bc (default %(default)s)")
    parser.add_argument("--total-steps", type=int, default=d.total_steps, metavar="N", help="env steps (ppo) / expert frames (bc)")
    parser.add_argument("--num-envs", type=int, default=d.num_envs, metavar="E", help="environments per process (default %(default)s)")
    parser.add_argument("--in-process-envs", action="store_true", help="step the environments in this process (no workers)")
    parser.add_argument("--out", type=Path, default=d.out, metavar="runs/NAME", help="run directory (default %(default)s)")
    parser.add_argument("--preset", choices=tuple(PRESETS), default=d.preset, help="architecture (default %(default)s)")
    parser.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    parser.add_argument("--split", default=None, help="dataset split to train on (default: all episodes)")
    parser.add_argument("--num-steps", type=int, default=d.ppo.num_steps, help="PPO rollout length (default %(default)s)")
    parser.add_argument("--lr", type=float, default=None, help="learning rate (default: PPO 2.25e-4, BC 2.5e-4)")
    parser.add_argument("--bc-batch-episodes", type=int, default=d.bc_batch_episodes, help="episodes per BC batch")
    parser.add_argument("--no-inflection-weighting", action="store_true", help="plain cross-entropy in BC")
    parser.add_argument("--no-augment", action="store_true", help="no colour jitter / random shift")
    parser.add_argument("--checkpoint-interval", type=int, default=d.checkpoint_interval, metavar="K", help="updates between checkpoints")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--device", default=d.device, help="auto, cpu or cuda (default %(default)s)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--goal-encoder", choices=("siamese", "separate"), default=d.goal_encoder,
                        help="goal encoder of a new policy with --goal-source learned: the observation's visual encoder "
                             "(siamese, default) or one of its own")
    parser.add_argument("--debug-rank-hashes", action="store_true", help="each rank writes a hash of its final weights")
    _add_goal_arguments(parser)


def _run_finetune(args: argparse.Namespace) -> int:
    from a2train.finetune import FinetuneConfig, finetune
    from a2train.ppo import PPOConfig

    ppo = PPOConfig(num_steps=args.num_steps, **({"lr": args.lr} if args.lr and args.algo == "ppo" else {}))
    config = FinetuneConfig(
        data=args.data, action=args.action, out=args.out, algo=args.algo, init=args.init, preset=args.preset,
        total_steps=args.total_steps, num_envs=args.num_envs, env_processes=not args.in_process_envs,
        split=args.split, goal_source=args.goal_source, clip_model=args.clip_model, pixel_goal_dim=args.pixel_goal_dim,
        goal_encoder=args.goal_encoder, seed=args.seed, device=args.device, ppo=ppo, bc_batch_episodes=args.bc_batch_episodes,
        bc_inflection_weighting=not args.no_inflection_weighting, checkpoint_interval=args.checkpoint_interval,
        resume=args.resume, progress=not args.no_progress, debug_rank_hashes=args.debug_rank_hashes,
    )
    if args.lr and args.algo == "bc":
        config = replace(config, bc_lr=args.lr)
    if args.no_augment:
        config = replace(config, augment=None)
    path = finetune(config)
    if path is not None:
        print(f"a2train finetune: checkpoint {path}")
    return 0


def _eval_parser(parser: argparse.ArgumentParser) -> None:
    from a2train.evaluate import POLICIES

    parser.add_argument("--checkpoint", action="append", default=[], metavar="[NAME=]PATH",
                        help="navigator checkpoint or run directory (its newest checkpoint); repeat, or name it "
                             "(goTo=runs/goTo), for the cross-action matrix with random and expert rows")
    parser.add_argument("--data", required=True, type=Path, metavar="PATH", help="dataset directory")
    parser.add_argument("--split", default=None, help="only this split, e.g. val (default: all)")
    parser.add_argument("--action", action="append", default=[], help="action to evaluate (repeatable; default all)")
    parser.add_argument("--episodes", type=int, default=100, metavar="N", help="episodes per action (default %(default)s)")
    parser.add_argument("--policy", choices=[p for p in POLICIES if p != "checkpoint"], default=None,
                        help="a reference policy instead of --checkpoint")
    parser.add_argument("--no-references", action="store_true", help="matrix without the random and expert rows")
    parser.add_argument("--num-envs", type=int, default=1, help="parallel environments (default %(default)s)")
    parser.add_argument("--env-processes", action="store_true", help="environments in worker processes")
    parser.add_argument("--deterministic", action="store_true", help="arg-max actions instead of sampling")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--json", "--json-out", dest="json", type=Path, metavar="FILE", help="write the report as JSON")
    parser.add_argument("--csv", type=Path, metavar="FILE", help="write one row per (navigator, action) as CSV")
    _add_goal_arguments(parser, default=None)


def _run_eval(args: argparse.Namespace) -> int:
    import csv

    from a2train.evaluate import EvalConfig, evaluate, format_table
    from a2train.matrix import (CSV_COLUMNS, REFERENCE_GOAL_SOURCE, evaluate_matrix, format_matrix, matrix_rows,
                                parse_navigators)

    if args.policy and args.checkpoint:
        raise InputError("give --checkpoint or --policy, not both")
    matrix_mode = len(args.checkpoint) > 1 or any("=" in c for c in args.checkpoint)
    navigators = parse_navigators(args.checkpoint, args.goal_source)
    first = navigators[0] if navigators else None  # the matrix replaces it row by row
    goal_source = args.goal_source or (first.goal_source if first else REFERENCE_GOAL_SOURCE)
    config = EvalConfig(
        data=args.data, checkpoint=first.checkpoint if first else None, policy=args.policy or "checkpoint",
        split=args.split, actions=tuple(args.action), episodes=args.episodes, num_envs=args.num_envs,
        env_processes=args.env_processes, deterministic=args.deterministic, goal_source=goal_source,
        clip_model=args.clip_model, pixel_goal_dim=args.pixel_goal_dim, seed=args.seed, device=args.device,
    )
    if matrix_mode:
        report = evaluate_matrix(config, navigators, references=not args.no_references, progress=True)
        print(format_matrix(report))
        rows = matrix_rows(report)
    else:
        report = evaluate(config)
        print(format_table(report))
        summary = {a: {k: v for k, v in m.items() if k != "per_episode"} for a, m in report["actions"].items()}
        print(json.dumps(summary))
        name = report["policy"] if report["policy"] != "checkpoint" else str(config.checkpoint)
        rows = [{"navigator": name, "action": a, "checkpoint": report["checkpoint"] or "", "goal_source": goal_source,
                 **{k: m[k] for k in CSV_COLUMNS if k in m}} for a, m in summary.items()]
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    if args.csv:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
    return 0


COMMANDS = {
    "finetune": ("Fine-tune a ZSON navigator on one action's episodes (DD-PPO or behaviour cloning).", _finetune_parser, _run_finetune),
    "eval": ("Evaluate a navigator (or the random / expert reference) on a dataset's episodes.", _eval_parser, _run_eval),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="a2train", description="Fine-tune and evaluate A²Nav action navigators.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (help_text, add, _) in COMMANDS.items():
        add(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(COMMANDS[args.command][2](args) or 0)
    except InputError as error:
        print(f"a2train {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"a2train {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
