"""The action probe: what each action's dataset can teach, measured without perception.

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/action_probe.py [--out runs/action_probe] [--jobs 2]
    OMP_NUM_THREADS=1 python benchmarks/action_probe.py --tune --out runs/action_probe_dev   # choices

A probe navigator (:mod:`a2train.probe`) sees the known navigable map around it, the pose
of the goal image's camera relative to itself and its previous action; no image. What
it cannot learn from an action's dataset is then a property of the data. Steps (each
skipped when its output exists, so a second run re-uses the first's):

1. datasets of all five actions from ``manifests/train.txt`` (``--train-episodes`` per
   house and action) and ``manifests/val.txt`` (``--val-episodes``), start–goal geodesic
   1 to ``--max-geodesic`` m, and ``--vln-episodes`` VLN episodes per val house;
2. the goTo probe: behaviour cloning for ``--goto-bc-frames`` expert frames, then DAgger
   for ``--goto-dagger-frames`` steps;
3. one probe per other action, fine-tuned from the goTo probe by DAgger on that
   action's training episodes for ``--finetune-frames`` steps;
4. ``a2train eval`` with the five probes as named ``--checkpoint`` rows (plus random and
   expert) on ``--eval-episodes`` val episodes per action: point and region success,
   each with its 95 % Wilson interval;
5. ``a2train vln-eval`` on the VLN episodes with gold sub-tasks, the probes given each
   sub-task's goal pose (oracle perception): ``goto`` (every sub-task by the goTo
   probe) against ``a2nav`` (each by its action's probe);
6. ``docs/action_probe.md`` (tables, targets, commands, CPU-minutes) and
   ``docs/action_probe.png`` (region and point success).

``--tune`` evaluates on development houses (procedural seeds 200–219; their VLN episodes
too) and writes the documents under ``<out>``: choices are made there, never on the
reported val houses. ``--houses N`` (the first N houses of each manifest, a smoke run)
also writes under ``<out>``. CPU time is that of this process and its children
(``getrusage``). Run by hand, not in the tests.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
import time

import numpy as np
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from action_matrix import ACTIONS, ROOT, Runner, build_one, eval_in_parts, manifests, stage_clock  # noqa: E402

from a2data.sampling.core import WELL_POSED  # noqa: E402

#: ``--goal-images`` → the sampling fields it sets (``a2data build --well-posed``).
GOAL_IMAGES = {"paper": {}, "well-posed": WELL_POSED}

GOAL_IMAGE_TEXT = {
    "paper": "the paper's rules (DESIGN table): goPast and goThrough at the path's middle facing the "
             "direction of travel, exit at the path's start inside R with a random yaw. The well-posed rules' "
             "run is [action_probe.md](action_probe.md).",
    "well-posed": "`a2data build --well-posed`: goPast 1.5 m before the path's end, facing the direction of "
                  "travel (its end lies a fixed distance past the landmark, where the image looks), exit and goThrough at the path's last point inside R facing back "
                  "into R (the room as seen from the entrance the episode leaves by); goTo and goInto as the "
                  "paper. The paper's rules' run is [action_probe_paper.md](action_probe_paper.md).",
}

#: Region rules, as the README and docs name them.
RULES = {
    "goTo": "point success (no region)",
    "goPast": "came within 1 m of the landmark view's pose, stopped more than 1 m beyond it along the direction "
              "of travel",
    "goInto": "stopped inside R",
    "goThrough": "entered R by one entrance, stopped outside it within 1.5 m of another",
    "exit": "stopped outside R within 1.5 m of one of its entrances",
}


def wilson(successes: int, n: int) -> tuple[float, float]:
    from a2train.matrix import wilson_interval

    return wilson_interval(successes, n)


def heat_maps(matrix: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names, actions = list(matrix["navigators"]), matrix["actions"]
    fig, axes = plt.subplots(1, 2, figsize=(2.0 * len(actions) + 3, 0.6 * len(names) + 1.8))
    for ax, (key, label) in zip(axes, (("region_success", "region success"), ("success", "point success (1 m)"))):
        values = np.array([[matrix["navigators"][n]["actions"][a][key] for a in actions] for n in names])
        image = ax.imshow(values, cmap="viridis", vmin=0, vmax=1)
        for i, n in enumerate(names):
            for j, a in enumerate(actions):
                cell = matrix["navigators"][n]["actions"][a]
                ax.text(j, i, f"{cell[key]:.2f}\n[{cell[key + '_low']:.2f}, {cell[key + '_high']:.2f}]", ha="center",
                        va="center", fontsize=7, color="white" if cell[key] < 0.6 else "black")
        ax.set_xticks(range(len(actions)), actions, fontsize=8)
        ax.set_yticks(range(len(names)), names, fontsize=8)
        ax.set_xlabel("episodes of action")
        ax.set_ylabel("probe navigator")
        ax.set_title(label, fontsize=10)
        fig.colorbar(image, ax=ax, fraction=0.046)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def cell_text(m: dict, key: str) -> str:
    return f"{m[key]:.3f} [{m[key + '_low']:.3f}, {m[key + '_high']:.3f}]"


def markdown_table(matrix: dict, key: str) -> str:
    actions = matrix["actions"]
    lines = ["| navigator | " + " | ".join(actions) + " |", "|---|" + "---|" * len(actions)]
    for name, row in matrix["navigators"].items():
        lines.append(f"| {name} | " + " | ".join(cell_text(row["actions"][a], key) for a in actions) + " |")
    return "\n".join(lines)


def vln_rows(report: dict) -> dict:
    """Row → SR with its Wilson interval and the other means of a vln-eval report."""
    out = {}
    for row, summary in report["rows"].items():
        n = summary["episodes"]
        successes = int(round(summary["success"] * n))
        low, high = wilson(successes, n)
        out[row] = {**summary, "successes": successes, "success_low": low, "success_high": high}
    return out


def rate_text(rate: float, n: int) -> str:
    """``0.412 [0.33, 0.50] (n)``: a rate over ``n`` trials with its Wilson interval."""
    low, high = wilson(int(round(rate * n)), n)
    return f"{rate:.3f} [{low:.2f}, {high:.2f}]"


def subtask_type_table(report: dict, rows: tuple[str, ...] = ("goto", "a2nav")) -> str:
    """Per sub-task type: point and region SR of each row, with Wilson intervals over its sub-tasks."""
    present = [r for r in rows if r in report["rows"]]
    types = sorted({t for r in present for t in report["rows"][r].get("subtask_type_success", {})})
    head = ["sub-task type", "n", *[f"{r} SR" for r in present], *[f"{r} region SR" for r in present]]
    lines = ["| " + " | ".join(head) + " |", "|---|---:|" + "---|" * (2 * len(present))]
    for t in types:
        cells, n = [], 0
        for key in ("subtask_type_success", "subtask_type_region_success"):
            for r in present:
                rate, _, count = report["rows"][r].get(key, {}).get(t, [float("nan"), 0, 0])
                n = max(n, count)
                cells.append(rate_text(rate, count) if count else "–")
        lines.append(f"| {t} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def verdict(matrix: dict, vln: dict) -> list[str]:
    """The issue's targets, checked."""
    rows = matrix["navigators"]
    goto = rows["goTo"]["actions"]["goTo"]
    out = [f"- goTo probe on goTo val episodes: SR {cell_text(goto, 'success')} (target ≥ 0.9) — "
           f"{'met' if goto['success'] >= 0.9 else 'NOT met'}"]
    separated = 0
    for action in ACTIONS[1:]:
        own, base = rows[action]["actions"][action], rows["goTo"]["actions"][action]
        apart = own["region_success_low"] > base["region_success_high"]
        separated += apart
        word = ("higher, intervals apart" if apart else "higher, intervals overlap"
                if own["region_success"] > base["region_success"] else "NOT higher")
        out.append(f"- {action}: own probe region SR {cell_text(own, 'region_success')} vs goTo probe "
                   f"{cell_text(base, 'region_success')} — {word}")
    out.append(f"- actions whose own probe beats the goTo probe on region success, intervals apart: {separated} of 4 "
               f"(target ≥ 3) — {'met' if separated >= 3 else 'NOT met'}")
    if vln:
        a, g = vln["a2nav"], vln["goto"]
        ok = a["success"] >= 2 * g["success"] and a["success_low"] > g["success_high"]
        out.append(f"- VLN, oracle perception: action-aware SR {cell_text(a, 'success')} vs goTo-only "
                   f"{cell_text(g, 'success')} (target ≥ 2×, intervals apart) — {'met' if ok else 'NOT met'}")
        n = {r: sum(v[2] for v in vln[r].get("subtask_type_region_success", {}).values()) for r in ("a2nav", "goto")}
        if all(n.values()):
            out.append(f"- VLN sub-tasks, oracle perception, by their action's region rule: action-aware "
                       f"{rate_text(a['subtask_region_success'], n['a2nav'])} vs goTo-only "
                       f"{rate_text(g['subtask_region_success'], n['goto'])} over {n['a2nav']} sub-tasks (not a target)")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "action_probe")
    parser.add_argument("--tune", action="store_true", help="evaluate on dev houses (seeds 200-219), not manifests/val.txt")
    parser.add_argument("--train-episodes", type=int, default=30, help="episodes per training house and action")
    parser.add_argument("--val-episodes", type=int, default=20, help="episodes per evaluation house and action")
    parser.add_argument("--vln-episodes", type=int, default=8, help="VLN episodes per evaluation house")
    parser.add_argument("--max-geodesic", type=float, default=6.0, help="longest start-goal geodesic distance (m)")
    parser.add_argument("--goal-images", choices=GOAL_IMAGES, default="well-posed",
                        help="goal-image rules of the datasets: the paper's, or a2data build --well-posed "
                             "(writes docs/action_probe.md; paper: docs/action_probe_paper.md)")
    parser.add_argument("--goto-bc-frames", type=int, default=100_000, help="expert frames of the goTo probe's BC")
    parser.add_argument("--goto-dagger-frames", type=int, default=140_000, help="DAgger steps after the goTo BC")
    parser.add_argument("--finetune-frames", type=int, default=30_000, help="DAgger steps of each probe from goTo")
    parser.add_argument("--lr", type=float, default=3e-3, help="BC learning rate of the goTo probe")
    parser.add_argument("--dagger-lr", type=float, default=1e-3, help="DAgger learning rate")
    parser.add_argument("--max-grad-norm", type=float, default=5.0, help="gradient-norm clip of BC and DAgger")
    parser.add_argument("--beta-start", type=float, default=0.5, help="DAgger β of the first iteration")
    parser.add_argument("--beta-decay", type=float, default=0.9, help="DAgger β decay per iteration")
    parser.add_argument("--batch-episodes", type=int, default=16, help="BC episodes per gradient step")
    parser.add_argument("--dagger-batch-episodes", type=int, default=8, help="DAgger episodes per gradient step")
    parser.add_argument("--dagger-updates", type=int, default=2, help="DAgger gradient steps per iteration")
    parser.add_argument("--num-envs", type=int, default=8, help="DAgger environments (in process: nothing is rendered)")
    parser.add_argument("--eval-episodes", type=int, default=150, help="evaluation episodes per action")
    parser.add_argument("--eval-envs", type=int, default=4)
    parser.add_argument("--m-s", type=int, default=100, help="VLN steps per sub-task")
    parser.add_argument("--m-e", type=int, default=500, help="VLN steps per episode")
    parser.add_argument("--seed", type=int, default=0, help="dataset and training seed")
    parser.add_argument("--jobs", type=int, default=2, help="child processes at once")
    parser.add_argument("--houses", type=int, default=None, help="only the first N houses of each manifest (smoke runs)")
    parser.add_argument("--until", choices=("datasets", "goTo", "finetunes", "matrix"), default=None,
                        help="stop after this stage (a later run re-uses what is done)")
    args = parser.parse_args()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    stage = stage_clock(out)

    # -- 1. datasets ------------------------------------------------------------------------
    train_manifest, eval_manifest = manifests(args.tune, args.houses, out)
    eval_split = eval_manifest.stem
    train_dir, eval_dir, vln_dir = out / "train", out / eval_split, out / f"vln-{eval_split}"
    mark = (time.perf_counter(), 0.0)
    sampling = GOAL_IMAGES[args.goal_images]
    import multiprocessing as mp

    with ProcessPoolExecutor(args.jobs, mp_context=mp.get_context("spawn")) as pool:
        for action in ACTIONS:  # one dataset directory is written by one build at a time
            jobs = [pool.submit(build_one, action, str(train_manifest), str(train_dir), args.train_episodes,
                                args.max_geodesic, args.seed, sampling),
                    pool.submit(build_one, action, str(eval_manifest), str(eval_dir), args.val_episodes,
                                args.max_geodesic, args.seed + 1, sampling)]
            for job in jobs:
                print("  " + job.result().splitlines()[0], flush=True)
    vln_build = ["build", "--action", "vln", "--scenes", str(eval_manifest), "--out", str(vln_dir),
                 "--episodes-per-scene", str(args.vln_episodes), "--workers", str(args.jobs), "--seed", str(args.seed + 2),
                 "--resume", "--no-progress", *(["--well-posed"] if sampling else [])]
    subprocess.run([sys.executable, "-m", "a2data.cli", *vln_build], check=True, stdout=subprocess.DEVNULL)
    mark = stage("datasets", mark)
    if args.until == "datasets":
        return

    # -- 2-3. probes --------------------------------------------------------------------------
    from a2train.run import latest_checkpoint

    runner = Runner(args.jobs, out / "logs")
    runs = {a: out / "runs" / a for a in ACTIONS}
    goto_bc = out / "runs" / "goTo-bc"
    for run in (*runs.values(), goto_bc):  # a stage killed before its first checkpoint starts again
        if run.exists() and latest_checkpoint(run) is None:
            shutil.rmtree(run)
    common = ["--preset", "probe", "--goal-source", "pose", "--split", "train", "--no-progress",
              "--max-grad-norm", str(args.max_grad_norm),
              "--checkpoint-interval", "100000", "--seed", str(args.seed), "--device", "cpu"]
    dagger = ["--algo", "dagger", "--lr", str(args.dagger_lr), "--beta-start", str(args.beta_start), "--beta-decay",
              str(args.beta_decay), "--num-envs", str(args.num_envs), "--in-process-envs", "--dagger-episodes",
              str(args.num_envs), "--bc-batch-episodes", str(args.dagger_batch_episodes), "--dagger-updates",
              str(args.dagger_updates)]
    if latest_checkpoint(goto_bc) is None:
        runner.run([("train-goTo-bc", ["finetune", "--data", str(train_dir), "--action", "goTo", "--out", str(goto_bc),
                                       "--algo", "bc", "--lr", str(args.lr), "--total-steps", str(args.goto_bc_frames),
                                       "--bc-batch-episodes", str(args.batch_episodes), *common])])
    if latest_checkpoint(runs["goTo"]) is None:
        runner.run([("train-goTo", ["finetune", "--data", str(train_dir), "--action", "goTo", "--out", str(runs["goTo"]),
                                    "--init", str(latest_checkpoint(goto_bc)), "--total-steps",
                                    str(args.goto_dagger_frames), *dagger, *common])])
    goto_checkpoint = latest_checkpoint(runs["goTo"])
    mark = stage("goTo probe", mark)
    if args.until == "goTo":
        return
    runner.run([(f"train-{a}", ["finetune", "--data", str(train_dir), "--action", a, "--out", str(runs[a]),
                                "--init", str(goto_checkpoint), "--total-steps", str(args.finetune_frames),
                                *dagger, *common])
                for a in ACTIONS[1:] if latest_checkpoint(runs[a]) is None])
    mark = stage("probes from goTo", mark)
    if args.until == "finetunes":
        return

    # -- 4. the matrix --------------------------------------------------------------------------
    from a2train.matrix import format_matrix

    navigators = [x for name in ACTIONS for x in ("--checkpoint", f"{name}={latest_checkpoint(runs[name])}")]
    matrix = eval_in_parts(runner, args, eval_dir, eval_split, navigators, out)
    for row in matrix["navigators"].values():  # the per-episode lists stay in matrix-*.json
        for cell in row["actions"].values():
            cell.pop("per_episode", None)
    (out / "matrix.json").write_text(json.dumps(matrix, indent=1) + "\n")
    mark = stage("evaluation", mark)
    if args.until == "matrix":
        return

    # -- 5. VLN with oracle perception ----------------------------------------------------------
    vln_file = out / "vln.json"
    if not vln_file.exists():
        argv = ["vln-eval", "--episodes", str(vln_dir), "--subtasks", "gold", "--rows", "goto", "a2nav", "expert",
                "--m-s", str(args.m_s), "--m-e", str(args.m_e), "--seed", str(args.seed), "--no-progress", "--json",
                *[x for name in ACTIONS for x in ("--navigator", f"{name}={latest_checkpoint(runs[name])}")]]
        runner.commands.append("a2train " + shlex.join(argv))
        print(f"[{time.strftime('%H:%M:%S')}] start vln-eval", flush=True)
        done = subprocess.run([sys.executable, "-m", "a2train.cli", *argv], check=True, capture_output=True, text=True)
        vln_file.write_text(done.stdout)
    vln_report = json.loads(vln_file.read_text())
    vln = vln_rows(vln_report)
    mark = stage("VLN oracle rows", mark)

    # -- 6. documents ---------------------------------------------------------------------------
    stages = stage.stages
    commands = runner.all_commands(out)
    total_wall, total_cpu = sum(w for w, _ in stages.values()), sum(c for _, c in stages.values())
    checks = verdict(matrix, vln)
    from a2data.reader import open_dataset
    from a2data.wellposed import well_posedness

    to_end = well_posedness(open_dataset(vln_dir))["vln"].image_to_end_m
    checks.append(f"- ceiling of goTo-only with perfect perception: in {np.mean(to_end <= 3.0):.0%} of the {len(to_end)} "
                  "VLN episodes the last sub-task's goal image lies within 3 m (geodesic) of the end, so going there "
                  "and stopping is a VLN success (`a2data stats`, well-posedness)")
    table = format_matrix(matrix)
    print()
    print(table)
    print("\n".join(checks))
    docs = out if args.tune or args.houses else ROOT / "docs"
    docs.mkdir(parents=True, exist_ok=True)
    title = f"probe navigators on {matrix['episodes']} {eval_split} episodes per action ({eval_manifest.name})"
    stem = "action_probe" if args.goal_images == "well-posed" else "action_probe_paper"
    heat_maps(matrix, docs / f"{stem}.png", title)
    command = "OMP_NUM_THREADS=1 nice -n 10 python benchmarks/action_probe.py " + shlex.join(sys.argv[1:])
    stage_lines = "\n".join(f"| {name} | {wall:.0f} | {cpu / 60:.1f} |" for name, (wall, cpu) in stages.items())
    vln_lines = "\n".join(
        f"| {row} | {m['episodes']} | {cell_text(m, 'success')} | {m['spl']:.3f} | {m['ndtw']:.3f} | "
        f"{m['subtask_success']:.3f} | {m['subtask_region_success']:.3f} |" for row, m in vln.items())
    rules = "\n".join(f"| {a} | {rule} |" for a, rule in RULES.items())
    text = f"""# The action probe

Written by `{command}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}).

A probe navigator sees no image: an egocentric, heading-up crop of the known navigable map
(32×32 cells of 0.2 m), the goal image camera's pose relative to itself (distance, bearing,
relative yaw; drawn into the crop as well when it lies inside) and its previous action, into a
small CNN and a GRU (`a2train finetune --preset probe --goal-source pose`). Perception is
perfect by construction, so what a probe cannot do on an action's episodes is what that
action's dataset does not determine. Rows are probes (and the random and expert references),
columns the actions whose {eval_split} episodes they play; {matrix['episodes']} episodes per
action, the first of each action round-robin over the {eval_split} houses
(`{eval_manifest.relative_to(ROOT) if eval_manifest.is_relative_to(ROOT) else eval_manifest}`, never seen in
training or used for choices); actions sampled from the policy. Each cell: rate [95 % Wilson interval].

Goal images: {GOAL_IMAGE_TEXT[args.goal_images]}

Region success (`a2train.regions`; the agent's own STOP in every case):

| action | region rule |
|---|---|
{rules}

### Region success

{markdown_table(matrix, 'region_success')}

### Point success (STOP within 1 m of the episode's end)

{markdown_table(matrix, 'success')}

![region and point success]({stem}.png)

### VLN with oracle perception

`a2train vln-eval` on {vln['goto']['episodes'] if 'goto' in vln else 0} VLN episodes of the {eval_split} houses, gold
sub-tasks, m_s {args.m_s}, m_e {args.m_e}: each probe is given its sub-task's goal image pose.
`goto` runs every sub-task with the goTo probe (ZSON's baseline), `a2nav` each with its
action's probe. SR is VLN-CE's (own STOP within 3 m of the episode's end) with its Wilson
interval; sub-task SR is point success (1 m) of each sub-task's end, sub-task region SR its
action's region rule.

| row | episodes | SR [95 % CI] | SPL | nDTW | sub-task SR | sub-task region SR |
|---|---|---|---|---|---|---|
{vln_lines}

By sub-task type (point SR: the sub-task's own STOP within 1 m of its end; region SR: its
action's region rule), each with its Wilson interval over that type's sub-tasks:

{subtask_type_table(vln_report)}

## Against the targets

{chr(10).join(checks)}

## Set-up

- Houses: training `manifests/train.txt` (procedural seeds 0–39), evaluation `{eval_manifest.name}`.
- Episodes: {args.train_episodes} per training house and action, {args.val_episodes} per evaluation house and
  action, start–goal geodesic 1–{args.max_geodesic:g} m; {args.vln_episodes} VLN episodes per evaluation house;
  dataset seeds {args.seed} (train), {args.seed + 1} (evaluation), {args.seed + 2} (VLN).
- goTo probe: behaviour cloning on {args.goto_bc_frames} expert frames (lr {args.lr:g}, {args.batch_episodes}
  episodes a batch, gradient norm clipped at {args.max_grad_norm:g}), then DAgger for {args.goto_dagger_frames} steps (lr {args.dagger_lr:g}, β {args.beta_start:g} ×
  {args.beta_decay:g} per iteration, {args.num_envs} environments); every other probe: DAgger from the goTo probe
  on its action's training episodes for {args.finetune_frames} steps, same settings. Seed {args.seed}.

## Commands

Datasets: `a2data.build.build(BuildConfig(action, manifest, episodes_per_scene, sampling=SamplingConfig(max_geodesic={args.max_geodesic:g}{''.join(f", {k}={v!r}" for k, v in sampling.items())})))`
for each action and manifest (`build_one` in benchmarks/action_matrix.py), `a2data {shlex.join(vln_build)}`, then:

```
{chr(10).join(commands) or '(all stages re-used from an earlier run)'}
```

## Cost

| stage | wall (s) | CPU-min |
|---|---|---|
{stage_lines}
| **total** | {total_wall:.0f} | **{total_cpu / 60:.1f}** |

CPU time of the benchmark process and its children on a 2-core machine shared with other work.

Plain-text table as `a2train eval` prints it:

```
{table}
```
"""
    (docs / f"{stem}.md").write_text(text.replace(f"{ROOT}/", ""))
    print(f"\nwrote {docs / (stem + '.md')} and {docs / (stem + '.png')}")
    print(f"CPU: {total_cpu / 60:.1f} CPU-min (this process and its children); wall {total_wall:.0f} s")


if __name__ == "__main__":
    main()
