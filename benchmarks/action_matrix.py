"""The cross-action matrix: a goTo navigator and one navigator per other action
fine-tuned from it, each evaluated on every action's episodes of unseen houses.

    OMP_NUM_THREADS=1 python benchmarks/action_matrix.py [--out runs/action_matrix] [--jobs 2]
    OMP_NUM_THREADS=1 python benchmarks/action_matrix.py --tune --out runs/action_matrix_dev   # tuning

Steps (each skipped when its output exists, so a second run re-uses the first's):

1. datasets of all five actions from ``manifests/train.txt`` (``--train-episodes`` per
   house and action) and from ``manifests/val.txt`` (``--val-episodes`` per house),
   start–goal geodesic distances 1 to ``--max-geodesic`` m for every action;
2. a goTo navigator: ``a2train finetune --algo bc --goal-source learned`` (a siamese
   goal-image encoder trained with the policy: no CLIP weights can be had here) for
   ``--goto-frames`` expert frames;
3. one navigator per other action, fine-tuned *from the goTo one* (``--init``, the
   paper's recipe) on that action's training episodes for ``--finetune-frames``
   (behaviour cloning, or DAgger with ``--finetune-algo dagger``; ``--goto-dagger-frames``
   adds DAgger after the goTo navigator's behaviour cloning);
4. ``a2train eval`` with every navigator as a named ``--checkpoint`` on
   ``--eval-episodes`` validation episodes per action, with the random and expert rows;
5. ``docs/action_matrix.md`` (the table, the commands, seeds, CPU-minutes) and
   ``docs/action_matrix.png`` (success-rate heat map).

The paper's recipe starts from real weights instead: ``--clip-weights FILE`` embeds every
goal image with that CLIP model (``a2data embed``; ``--clip-model``, default RN50 as ZSON)
and trains ``zson``-preset navigators on the frozen CLIP goals, and ``--goto-init FILE``
starts the goTo navigator from a checkpoint (ZSON's released ImageNav policy, say) —
``--goto-frames 0`` evaluates it as it is, ``--goto-algo ppo`` fine-tunes it with DD-PPO
(``--device``, ``--num-envs``). Neither file can be downloaded at run time; both are read
from local paths.

``--tune`` evaluates on a development set of houses (procedural seeds 200–219, written
to ``<out>/dev.txt``) instead of ``manifests/val.txt`` and writes the documents under
``<out>``: hyper-parameters are chosen there, never on the reported houses. ``--houses N``
(a smoke run on the first N houses of each manifest) also writes them under ``<out>``.

The CPU time printed is that of this process and all its children (``getrusage``:
every stage runs in a child that is waited for). Run by hand, not in the tests.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ACTIONS = ("goTo", "goPast", "goInto", "goThrough", "exit")
DEV_SEEDS = range(200, 220)


def cpu_seconds() -> float:
    """User + system CPU of this process and of its waited-for children."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def build_one(action: str, manifest: str, out: str, per_house: int, max_geodesic: float, seed: int,
              sampling: dict | None = None) -> str:
    """One action's episodes of one manifest (run in a worker process, one build worker);
    ``sampling``: further :class:`~a2data.sampling.SamplingConfig` fields."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from a2data.build import BuildConfig, build
    from a2data.sampling.core import SamplingConfig

    lines: list[str] = []  # resume: the shards of an earlier run are kept
    code = build(BuildConfig(action=action, scenes=Path(manifest), out=Path(out), episodes_per_scene=per_house,
                             shard_size=per_house, workers=1, seed=seed, progress=False, resume=True,
                             sampling=SamplingConfig(max_geodesic=max_geodesic, **(sampling or {}))), log=lines.append)
    if code != 0:
        raise RuntimeError(f"build of {action} from {manifest} failed:\n" + "\n".join(lines))
    return " ".join(line.strip() for line in lines[:2])


def first_houses(manifest: Path, count: int, folder: Path) -> Path:
    """A copy of ``manifest`` (same name, so the same split) with its first ``count`` houses."""
    uris = [u for u in manifest.read_text().splitlines() if u.strip() and not u.lstrip().startswith("#")][:count]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / manifest.name).write_text("\n".join(uris) + "\n")
    return folder / manifest.name


class Runner:
    """Runs ``a2train`` commands as child processes, at most ``jobs`` at once, and records them
    (the commands; each one's CPU seconds in ``<log_dir>/<name>.cpu``, :meth:`cpu_minutes`)."""

    def __init__(self, jobs: int, log_dir: Path):
        self.jobs, self.log_dir, self.commands = jobs, log_dir, []
        log_dir.mkdir(parents=True, exist_ok=True)

    def all_commands(self, folder: Path) -> list[str]:
        """Every command run into ``folder`` by this and earlier runs (kept in
        ``folder/commands.json``), so a re-run that re-uses stages still lists them."""
        commands_file = folder / "commands.json"
        commands = json.loads(commands_file.read_text()) if commands_file.exists() else []
        commands += [c for c in self.commands if c not in commands]
        commands_file.write_text(json.dumps(commands, indent=1) + "\n")
        return commands

    def cpu_minutes(self, name: str) -> float | None:
        """CPU-minutes of the command ``name`` (this run's or an earlier one's); None if unknown."""
        file = self.log_dir / f"{name}.cpu"
        return float(file.read_text()) / 60 if file.exists() else None

    def run(self, named: list[tuple[str, list[str]]]) -> None:
        pending, running = list(named), []
        while pending or running:
            while pending and len(running) < self.jobs:
                name, argv = pending.pop(0)
                command = [sys.executable, "-m", "a2train.cli", *argv]
                self.commands.append("a2train " + shlex.join(argv))
                log = open(self.log_dir / f"{name}.log", "w")
                print(f"[{time.strftime('%H:%M:%S')}] start {name}: a2train {shlex.join(argv)}", flush=True)
                running.append((name, subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT), log))
            time.sleep(1.0)
            for item in list(running):
                name, process, log = item
                pid, status, usage = os.wait4(process.pid, os.WNOHANG)
                if pid == 0:
                    continue
                process.returncode = os.waitstatus_to_exitcode(status)
                running.remove(item)
                log.close()
                cpu = usage.ru_utime + usage.ru_stime
                (self.log_dir / f"{name}.cpu").write_text(f"{cpu:.1f}\n")
                print(f"[{time.strftime('%H:%M:%S')}] done {name} (exit {process.returncode}, "
                      f"{cpu / 60:.1f} CPU-min)", flush=True)
                if process.returncode != 0:
                    for other in running:
                        other[1].terminate()
                    raise SystemExit(f"{name} failed: see {self.log_dir / (name + '.log')}")


def eval_in_parts(runner: Runner, args, eval_dir: Path, eval_split: str, navigators: list[str], out: Path,
                  extra: tuple[str, ...] = ()) -> dict:
    """``a2train eval`` of ``navigators`` (``--checkpoint`` arguments) on the actions split over
    ``args.jobs`` processes, each part's report in ``out/matrix-<i>.json`` (re-used when it
    exists), merged into one matrix in action order. ``extra``: further eval flags."""
    from a2train.matrix import action_order

    parts = [list(ACTIONS[i::args.jobs]) for i in range(args.jobs)]
    reports = [out / f"matrix-{i}.json" for i in range(len(parts))]
    runner.run([(f"eval-{i}", ["eval", "--data", str(eval_dir), "--split", eval_split, *navigators,
                               *[x for a in part for x in ("--action", a)], "--episodes", str(args.eval_episodes),
                               "--num-envs", str(args.eval_envs), "--seed", str(args.seed), *extra,
                               "--json", str(report)])
                for i, (part, report) in enumerate(zip(parts, reports)) if part and not report.exists()])
    matrix = None
    for report in reports:
        part = json.loads(report.read_text())
        if matrix is None:
            matrix = part
            continue
        matrix["actions"] = sorted(matrix["actions"] + part["actions"], key=action_order)
        for name, row in part["navigators"].items():
            matrix["navigators"][name]["actions"].update(row["actions"])
    return matrix


def stage_clock(out: Path):
    """``stage(name, since) -> now``: prints a stage's wall and CPU time since ``since``
    (``(perf_counter, cpu_seconds)``) and adds it to ``out/stages.json``, so a stage re-used
    from an earlier run keeps its cost; ``stage.stages`` holds every stage's ``[wall, cpu]``."""
    stages_file = out / "stages.json"
    stages: dict[str, list[float]] = json.loads(stages_file.read_text()) if stages_file.exists() else {}

    def stage(name: str, since: tuple[float, float]) -> tuple[float, float]:
        now = (time.perf_counter(), cpu_seconds())
        wall, cpu = now[0] - since[0], now[1] - since[1]
        previous = stages.get(name, [0.0, 0.0])
        stages[name] = [previous[0] + wall, previous[1] + cpu]
        stages_file.write_text(json.dumps(stages, indent=1) + "\n")
        print(f"[{time.strftime('%H:%M:%S')}] {name}: {wall:.0f} s wall, {cpu / 60:.1f} CPU-min "
              f"(all runs: {stages[name][1] / 60:.1f})", flush=True)
        return now

    stage.stages = stages  # every stage's [wall, CPU] so far, for the documents
    return stage


def manifests(tune: bool, houses: int | None, out: Path) -> tuple[Path, Path]:
    """(train, evaluation) manifests: the repository's train and val houses, or with ``tune``
    the development houses (:data:`DEV_SEEDS`, disjoint from both) in place of val; the first
    ``houses`` of each for a smoke run."""
    if tune:
        eval_manifest = out / "dev.txt"
        eval_manifest.write_text("# development houses for choices, disjoint from train.txt and val.txt\n"
                                 + "".join(f"procedural:{s}\n" for s in DEV_SEEDS))
    else:
        eval_manifest = ROOT / "manifests" / "val.txt"
    train_manifest = ROOT / "manifests" / "train.txt"
    if houses:
        train_manifest, eval_manifest = (first_houses(m, houses, out / "manifests") for m in (train_manifest, eval_manifest))
    return train_manifest, eval_manifest


def heat_map(matrix: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names, actions = list(matrix["navigators"]), matrix["actions"]
    sr = np.array([[matrix["navigators"][n]["actions"][a]["success"] for a in actions] for n in names])
    fig, ax = plt.subplots(figsize=(1.7 * len(actions) + 2, 0.75 * len(names) + 1.6))
    image = ax.imshow(sr, cmap="viridis", vmin=0, vmax=1)
    for i, n in enumerate(names):
        for j, a in enumerate(actions):
            cell = matrix["navigators"][n]["actions"][a]
            ax.text(j, i, f"{cell['success']:.2f}\n[{cell['success_low']:.2f}, {cell['success_high']:.2f}]",
                    ha="center", va="center", fontsize=8, color="white" if cell["success"] < 0.6 else "black")
    ax.set_xticks(range(len(actions)), actions)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("episodes of action")
    ax.set_ylabel("navigator")
    ax.set_title(title, fontsize=10, wrap=True)
    fig.colorbar(image, ax=ax, label="success rate")
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def markdown_table(matrix: dict) -> str:
    actions = matrix["actions"]
    lines = ["| navigator | " + " | ".join(actions) + " |", "|---|" + "---|" * len(actions)]
    for name, row in matrix["navigators"].items():
        cells = []
        for a in actions:
            m = row["actions"][a]
            cells.append(f"{m['success']:.3f} [{m['success_low']:.3f}, {m['success_high']:.3f}] / {m['spl']:.3f} / "
                         f"{m['angle_success']:.3f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def verdict(matrix: dict) -> list[str]:
    """The issue's targets, checked against the matrix."""
    rows = matrix["navigators"]
    goto = rows["goTo"]["actions"]["goTo"]
    out = [f"- goTo navigator on goTo val episodes: SR {goto['success']:.3f} (target ≥ 0.25), "
           f"SPL {goto['spl']:.3f} (target ≥ 0.18) — {'met' if goto['success'] >= 0.25 and goto['spl'] >= 0.18 else 'NOT met'}"]
    separated = 0
    for action in matrix["actions"]:
        if action == "goTo" or action not in rows:
            continue
        own, base = rows[action]["actions"][action], rows["goTo"]["actions"][action]
        apart = own["success_low"] > base["success_high"]
        separated += apart
        out.append(f"- {action}: own navigator SR {own['success']:.3f} [{own['success_low']:.3f}, {own['success_high']:.3f}] "
                   f"vs goTo navigator {base['success']:.3f} [{base['success_low']:.3f}, {base['success_high']:.3f}] — "
                   f"{'higher, intervals apart' if apart else ('higher, intervals overlap' if own['success'] > base['success'] else 'NOT higher')}")
    out.append(f"- actions whose own navigator beats goTo's with non-overlapping 95 % intervals: {separated} of "
               f"{len(matrix['actions']) - 1} (target ≥ 3) — {'met' if separated >= 3 else 'NOT met'}")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "action_matrix")
    parser.add_argument("--tune", action="store_true", help="evaluate on dev houses (seeds 200-219), not manifests/val.txt")
    parser.add_argument("--train-episodes", type=int, default=80, help="episodes per training house and action")
    parser.add_argument("--goto-train-episodes", type=int, default=None, help="goTo episodes per training house "
                        "(default: --train-episodes)")
    parser.add_argument("--val-episodes", type=int, default=40, help="episodes per validation house and action")
    parser.add_argument("--max-geodesic", type=float, default=6.0, help="longest start-goal geodesic distance (m)")
    parser.add_argument("--goto-frames", type=int, default=400_000, help="expert frames of the goTo navigator")
    parser.add_argument("--finetune-frames", type=int, default=150_000, help="expert frames of each fine-tune from goTo")
    parser.add_argument("--lr", type=float, default=1e-3, help="BC learning rate of the goTo navigator")
    parser.add_argument("--finetune-lr", type=float, default=5e-4, help="BC learning rate of the fine-tunes")
    parser.add_argument("--batch-episodes", type=int, default=8)
    parser.add_argument("--clip-weights", type=Path, default=None, metavar="FILE",
                        help="embed goals with this local CLIP weights file and train zson-preset navigators on them "
                             "(default: a learned goal encoder, small preset)")
    parser.add_argument("--clip-model", default="RN50", help="open_clip model of --clip-weights (default %(default)s)")
    parser.add_argument("--goto-init", type=Path, default=None, metavar="FILE",
                        help="start the goTo navigator from this checkpoint (ours, habitat's or ZSON's)")
    parser.add_argument("--goto-algo", choices=("bc", "ppo"), default="bc",
                        help="how the goTo navigator is trained (ppo: DD-PPO from --goto-init as the paper, the first 10 updates "
                             "training the critic only)")
    parser.add_argument("--goal-pose-weight", type=float, default=0.0,
                        help="weight of the goal-pose auxiliary loss in every behaviour cloning stage")
    parser.add_argument("--demonstration", choices=("recorded", "scan", "search"), default="recorded",
                        help="teacher of the goTo navigator's behaviour cloning and of every DAgger stage "
                             "(a2train.teachers)")
    parser.add_argument("--visual-encoder", default="resnet-gn", choices=("resnet-gn", "efficientnet-lite0"),
                        help="visual encoder of every navigator (efficientnet-lite0: ImageNet weights from its wheel)")
    parser.add_argument("--freeze-encoder", action="store_true", help="keep a pretrained visual encoder frozen")
    parser.add_argument("--device", default="auto", help="torch device of training and evaluation (default %(default)s)")
    parser.add_argument("--num-envs", type=int, default=4, help="environments per process of PPO and DAgger")
    parser.add_argument("--goal-encoder", default="siamese", choices=("siamese", "separate", "early_fusion"))
    parser.add_argument("--augment", action="store_true", help="colour jitter and random shift while training")
    parser.add_argument("--goto-dagger-frames", type=int, default=0,
                        help="DAgger frames after the goTo navigator's BC (0: none)")
    parser.add_argument("--finetune-algo", choices=("bc", "dagger"), default="bc", help="algorithm of the fine-tunes")
    parser.add_argument("--dagger-lr", type=float, default=5e-4, help="DAgger learning rate")
    parser.add_argument("--beta-start", type=float, default=0.5, help="DAgger β of the first iteration")
    parser.add_argument("--beta-decay", type=float, default=0.95, help="DAgger β decay per iteration")
    parser.add_argument("--eval-episodes", type=int, default=400, help="validation episodes per action")
    parser.add_argument("--eval-envs", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0, help="dataset and training seed")
    parser.add_argument("--jobs", type=int, default=2, help="child processes at once (builds, fine-tunes, eval)")
    parser.add_argument("--houses", type=int, default=None, help="only the first N houses of each manifest (smoke runs)")
    parser.add_argument("--until", choices=("datasets", "goTo", "finetunes"), default=None,
                        help="stop after this stage (a later run re-uses what is done)")
    args = parser.parse_args()
    if args.freeze_encoder and args.visual_encoder == "resnet-gn":
        parser.error("--freeze-encoder keeps pretrained weights: give --visual-encoder efficientnet-lite0")
    if args.goto_frames == 0 and args.goto_init is None:
        parser.error("--goto-frames 0 needs --goto-init (the navigator to evaluate as it is)")
    if args.goto_algo == "ppo" and args.goto_init is None:
        parser.error("--goto-algo ppo needs --goto-init: PPO from scratch takes far more than this benchmark's budget")
    for path in (args.clip_weights, args.goto_init):
        if path is not None and not path.is_file():
            parser.error(f"{path}: no such file")
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    stage = stage_clock(out)

    # -- 1. datasets ------------------------------------------------------------------------
    train_manifest, eval_manifest = manifests(args.tune, args.houses, out)
    eval_split = eval_manifest.stem
    train_dir, eval_dir = out / "train", out / eval_split
    mark = (time.perf_counter(), 0.0)  # CPU from the start of this process
    import multiprocessing as mp

    with ProcessPoolExecutor(args.jobs, mp_context=mp.get_context("spawn")) as pool:
        # one dataset directory is written by one build at a time: train and eval alternate
        for train_action, eval_action in zip(ACTIONS, ACTIONS):
            per_house = args.goto_train_episodes if train_action == "goTo" and args.goto_train_episodes else args.train_episodes
            jobs = [pool.submit(build_one, train_action, str(train_manifest), str(train_dir),
                                per_house, args.max_geodesic, args.seed),
                    pool.submit(build_one, eval_action, str(eval_manifest), str(eval_dir), args.val_episodes,
                                args.max_geodesic, args.seed + 1)]
            for job in jobs:
                print("  " + job.result().splitlines()[0], flush=True)
    if args.clip_weights is not None:
        for directory in (train_dir, eval_dir):
            subprocess.run([sys.executable, "-m", "a2data.cli", "embed", str(directory), "--clip-model", args.clip_model,
                            "--clip-weights", str(args.clip_weights), "--no-progress"], check=True)
    mark = stage("datasets", mark)
    if args.until == "datasets":
        return

    # -- 2-3. navigators ----------------------------------------------------------------------
    from a2train.finetune import latest_checkpoint

    runner = Runner(args.jobs, out / "logs")
    runs = {a: out / "runs" / a for a in ACTIONS}
    for run in runs.values():  # a stage killed before its first checkpoint starts again
        if run.exists() and latest_checkpoint(run) is None:
            shutil.rmtree(run)
    goals = (["--goal-source", "clip", "--clip-model", args.clip_model, "--preset", "zson"] if args.clip_weights else
              ["--goal-source", "learned", "--goal-encoder", args.goal_encoder, "--preset", "small"])
    common = [*goals, "--split", "train", "--bc-batch-episodes", str(args.batch_episodes), "--no-progress",
              "--checkpoint-interval", "100000", "--seed", str(args.seed), "--device", args.device] + \
        ([] if args.augment else ["--no-augment"])
    encoder = ["--visual-encoder", args.visual_encoder] + (["--freeze-encoder"] if args.freeze_encoder else [])
    pose = ["--goal-pose-weight", str(args.goal_pose_weight)] if args.goal_pose_weight else []
    dagger = ["--algo", "dagger", "--lr", str(args.dagger_lr), "--beta-start", str(args.beta_start),
              "--beta-decay", str(args.beta_decay), "--num-envs", str(args.num_envs), "--demonstration", args.demonstration]
    goto_bc = out / "runs" / "goTo-bc" if args.goto_dagger_frames else runs["goTo"]
    if args.goto_dagger_frames and goto_bc.exists() and latest_checkpoint(goto_bc) is None:
        shutil.rmtree(goto_bc)
    init = ["--init", str(args.goto_init)] if args.goto_init else []
    if args.goto_frames == 0:
        goto_bc = args.goto_init
    elif latest_checkpoint(goto_bc) is None:
        algo = (["--algo", "ppo", "--num-envs", str(args.num_envs), "--critic-warmup", "10"] if args.goto_algo == "ppo"
                else ["--algo", "bc", "--lr", str(args.lr), *pose, "--demonstration", args.demonstration])
        runner.run([("train-goTo", ["finetune", "--data", str(train_dir), "--action", "goTo", "--out", str(goto_bc),
                                    *init, "--total-steps", str(args.goto_frames), *algo, *encoder, *common])])
    if args.goto_dagger_frames and latest_checkpoint(runs["goTo"]) is None:
        runner.run([("dagger-goTo", ["finetune", "--data", str(train_dir), "--action", "goTo", "--out", str(runs["goTo"]),
                                     "--init", str(goto_bc if goto_bc.is_file() else latest_checkpoint(goto_bc)),
                                     "--total-steps",
                                     str(args.goto_dagger_frames), *dagger, *encoder, *common])])
    goto_checkpoint = args.goto_init if args.goto_frames == 0 and not args.goto_dagger_frames else latest_checkpoint(runs["goTo"])
    mark = stage("goTo navigator", mark)
    if args.until == "goTo":
        return
    finetune = dagger if args.finetune_algo == "dagger" else ["--algo", "bc", "--lr", str(args.finetune_lr), *pose]
    runner.run([(f"train-{a}", ["finetune", "--data", str(train_dir), "--action", a, "--out", str(runs[a]),
                                "--init", str(goto_checkpoint), "--total-steps", str(args.finetune_frames),
                                *finetune, *encoder, *common])
                for a in ACTIONS[1:] if latest_checkpoint(runs[a]) is None])
    mark = stage("fine-tunes from goTo", mark)
    if args.until == "finetunes":
        return

    # -- 4. the matrix ------------------------------------------------------------------------
    import torch

    eval_device = ("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device
    navigators = [a for name in ACTIONS
                  for a in ("--checkpoint", f"{name}={goto_checkpoint if name == 'goTo' else runs[name]}")]
    from a2train.matrix import format_matrix

    matrix = eval_in_parts(runner, args, eval_dir, eval_split, navigators, out, ("--device", eval_device))
    (out / "matrix.json").write_text(json.dumps(matrix, indent=1) + "\n")
    mark = stage("evaluation", mark)

    # -- 5. documents -------------------------------------------------------------------------
    stages = stage.stages
    total_wall, total_cpu = sum(w for w, _ in stages.values()), sum(c for _, c in stages.values())
    table = format_matrix(matrix)
    print()
    print(table)
    checks = verdict(matrix)
    print("\n".join(checks))
    docs = out if args.tune or args.houses else ROOT / "docs"  # tuning and smoke runs leave the reported documents alone
    docs.mkdir(parents=True, exist_ok=True)
    goal_text = f"CLIP {args.clip_model} goals" if args.clip_weights else "learned goal encoder"
    title = (f"SR on {matrix['episodes']} {eval_split} episodes per action ({eval_manifest.name}), "
             f"imitation-learned navigators, {goal_text}")
    heat_map(matrix, docs / "action_matrix.png", title)
    command = "OMP_NUM_THREADS=1 python benchmarks/action_matrix.py " + shlex.join(sys.argv[1:])
    stage_lines = "\n".join(f"| {name} | {wall:.0f} | {cpu / 60:.1f} |" for name, (wall, cpu) in stages.items())
    dagger_text = f"DAgger (lr {args.dagger_lr:g}, β {args.beta_start:g} × {args.beta_decay:g} per iteration)"
    dagger_goto = f", then {args.goto_dagger_frames} frames of {dagger_text}" if args.goto_dagger_frames else ""
    finetune_text = (f"{args.finetune_frames} frames of {dagger_text}" if args.finetune_algo == "dagger" else
                     f"behaviour cloning for {args.finetune_frames} frames at lr {args.finetune_lr:g}")
    navigator_text = (f"`zson` preset (ResNet-50-GN, 128 px), frozen CLIP {args.clip_model} goal embeddings "
                      f"(`a2data embed --clip-weights {args.clip_weights.name}`)" if args.clip_weights else
                      f"`small` preset (64 px), goal images encoded by a {args.goal_encoder} goal encoder trained "
                      "end to end with the policy (`--goal-source learned`: no CLIP weights can be had here)")
    if args.visual_encoder != "resnet-gn":
        navigator_text += (f", visual encoder `{args.visual_encoder}` (ImageNet weights"
                           + (", frozen)" if args.freeze_encoder else ", fine-tuned)"))
    pose_text = f" with the goal-pose auxiliary loss (weight {args.goal_pose_weight:g})" if args.goal_pose_weight else ""
    start = f" from `{args.goto_init.name}`" if args.goto_init else ""
    goto_text = (f"`{args.goto_init.name}` as it is" if args.goto_frames == 0 else
                 f"DD-PPO{start} for {args.goto_frames} steps" if args.goto_algo == "ppo" else
                 f"behaviour cloning{start} on {args.goto_frames} expert frames at lr {args.lr:g}"
                 + (f" of the `{args.demonstration}` teacher's demonstrations" if args.demonstration != "recorded" else ""))
    text = f"""# The cross-action matrix

Written by `{command}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}).

Rows are navigators, columns the actions whose {eval_split} episodes they play; each cell
is **SR [95 % Wilson interval] / SPL / angle SR** over {matrix['episodes']} episodes per
action (the first of each action, round-robin over the {eval_split} houses of
`{eval_manifest.relative_to(ROOT) if eval_manifest.is_relative_to(ROOT) else eval_manifest}`,
never seen in training), actions sampled from the policy. `random` picks uniformly among
the four actions; `expert` replays the episode's expert actions (the ceiling).

{markdown_table(matrix)}

![SR heat map](action_matrix.png)

Against the targets:

{chr(10).join(checks)}

## Set-up

- Houses: training `manifests/train.txt` (procedural seeds 0–39), evaluation
  `{eval_manifest.name}`; hyper-parameters were chosen on development houses (procedural
  seeds 200–219, `--tune`), not on these: [action_matrix_pilots.md](action_matrix_pilots.md) and, for the visual
  encoder, the teacher and DAgger, [navigator_pilots.md](navigator_pilots.md).
- Episodes: {args.train_episodes} per training house and action (goTo: {args.goto_train_episodes or args.train_episodes}), {args.val_episodes} per evaluation house and
  action, start–goal geodesic 1–{args.max_geodesic:g} m for every action; dataset seeds {args.seed} (train) and
  {args.seed + 1} (evaluation).
- Navigators: {navigator_text},
  inflection-weighted imitation{pose_text}, {'colour jitter and random shift' if args.augment else 'no augmentation'}, seed {args.seed}.
  goTo: {goto_text}{dagger_goto}; every other
  action: fine-tuned from the goTo checkpoint with {finetune_text}.
- Evaluation: `a2train eval` sampling actions with seed {args.seed}, {args.eval_envs} environments.

## Commands

Datasets: `a2data.build.build(BuildConfig(action, manifest, episodes_per_scene, sampling=SamplingConfig(max_geodesic={args.max_geodesic:g})))`
for each action and manifest (see `build_one` in the script), then:

```
{chr(10).join(runner.all_commands(out)) or '(all stages re-used from an earlier run)'}
```

## Cost

| stage | wall (s) | CPU-min |
|---|---|---|
{stage_lines}
| **total** | {total_wall:.0f} | **{total_cpu / 60:.1f}** |

CPU time is that of the benchmark process and all its children (builds, training, evaluation),
on a 2-core machine shared with other work (wall time depends on that load).

Plain-text table as `a2train eval` prints it:

```
{table}
```
"""
    (docs / "action_matrix.md").write_text(text.replace(f"{ROOT}/", ""))  # paths as from the repository root
    print(f"\nwrote {docs / 'action_matrix.md'} and {docs / 'action_matrix.png'}")
    print(f"CPU: {total_cpu:.0f} s = {total_cpu / 60:.1f} CPU-min (this process and its children); wall {total_wall:.0f} s")


if __name__ == "__main__":
    main()
