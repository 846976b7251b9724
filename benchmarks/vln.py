"""VLN on the val houses: random, goTo-only (ZSON), action-aware (A²Nav) and expert rows.

    python benchmarks/vln.py [--scenes manifests/val.txt] [--episodes-per-scene 20] [--data vln-val]
        [--navigator goTo=CKPT --navigator exit=CKPT ...] [--goal image] [--m-s 100] [--m-e 500]
        [--limit N] [--workers 2] [--out docs/vln.md]

Builds (or resumes) ``a2data build --action vln`` on the manifest's houses, scores the
rule parser on the generated instructions, then runs ``a2train vln-eval`` with gold and
with rule-parsed sub-tasks and writes the tables (mean ± 95 % half-width over episodes)
and the exact commands to ``--out``. Rows goto and a2nav need navigators
(``--navigator goTo=...``, e.g. the action-matrix checkpoints); without them only the
random and expert rows are run, and the report says so.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from a2data.cli import main as a2data_main
from a2data.reader import open_dataset
from a2data.vln.record import vln_records
from a2train.vln.evaluation import VLNEvalConfig, format_table, parse_navigator, parser_scores, vln_eval

sys.path.insert(0, str(Path(__file__).resolve().parent))
from action_matrix import cpu_seconds  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", type=Path, default=Path("manifests/val.txt"))
    ap.add_argument("--episodes-per-scene", type=int, default=20)
    ap.add_argument("--data", type=Path, default=Path("vln-val"), help="dataset folder (built or resumed here)")
    ap.add_argument("--navigator", action="append", default=[], metavar="ACTION=CKPT")
    ap.add_argument("--goal", default="image", choices=("image", "text"))
    ap.add_argument("--m-s", type=int, default=100)
    ap.add_argument("--m-e", type=int, default=500)
    ap.add_argument("--limit", type=int, default=None, help="evaluate the first N episodes")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("docs/vln.md"))
    args = ap.parse_args(argv)
    command = "python benchmarks/vln.py " + shlex.join(argv if argv is not None else sys.argv[1:])

    started = time.perf_counter()
    cpu_started = cpu_seconds()
    build = ["build", "--action", "vln", "--scenes", str(args.scenes), "--out", str(args.data),
             "--episodes-per-scene", str(args.episodes_per_scene), "--workers", str(args.workers),
             "--seed", str(args.seed), "--resume", "--no-progress"]
    if a2data_main(build) != 0:
        print("vln benchmark: the build failed", file=sys.stderr)
        return 1
    build_seconds = time.perf_counter() - started
    records = vln_records(open_dataset(args.data))
    scores = parser_scores(records)
    navigators = tuple(parse_navigator(n) for n in args.navigator)
    rows = ("random", "goto", "a2nav", "expert") if any(a == "goTo" for a, _ in navigators) else ("random", "expert")
    sections, timings = [], []
    for subtasks in ("gold", "rules"):
        config = VLNEvalConfig(episodes=args.data, navigators=navigators, goal=args.goal, subtasks=subtasks,
                               m_s=args.m_s, m_e=args.m_e, rows=rows, limit=args.limit, seed=args.seed,
                               progress=False)
        t = time.perf_counter()
        report = vln_eval(config)
        table = format_table(report)
        timings.append(f"{subtasks} {time.perf_counter() - t:.0f} s")
        print(f"\n--subtasks {subtasks} ({time.perf_counter() - t:.0f} s)\n{table}")
        flags = "".join(f" --navigator {a}={p}" for a, p in navigators)
        eval_command = (f"a2train vln-eval --episodes {args.data}{flags} --goal {args.goal} --subtasks {subtasks} "
                        f"--m-s {args.m_s} --m-e {args.m_e} --rows {' '.join(rows)}"
                        + (f" --limit {args.limit}" if args.limit else ""))
        sections.append(f"### Sub-tasks: {subtasks}\n\n```\n{eval_command}\n```\n\n```\n{table}\n```\n")

    cpu_minutes = (cpu_seconds() - cpu_started) / 60
    lengths = [len(r.subtasks) for r in records]
    missing = "" if "goto" in rows else (
        "\n**Not measured: the goto (ZSON) and a2nav (A²Nav) rows.** No navigator checkpoints were passed "
        "(`--navigator goTo=... --navigator exit=...`), so only the random and expert rows ran; "
        "they bound the task from below and above.\n")
    text = f"""# VLN on generated houses

Produced by

```
{command}
```

which runs `a2data {' '.join(build)}` ({build_seconds:.0f} s here), then `a2train vln-eval` with gold and
with rule-parsed sub-tasks. {len(records)} episodes of {len({r.episode.scene_id for r in records})} houses
(`{args.scenes}`){f", the first {args.limit} of them evaluated" if args.limit else ""}, {min(lengths)}–{max(lengths)} sub-tasks each (mean {sum(lengths) / len(lengths):.2f}),
goal {args.goal}, m_s {args.m_s}, m_e {args.m_e}. Success: the agent's STOP ended its last sub-task
less than 3 m (geodesic) from the goal; SPL, navigation error (NE), oracle success (OSR), nDTW (against
the expert's gt locations) and SDTW as VLN-CE defines them; sub-task SR: within 1 m of each sub-task's end when it ends. ± is the half-width of the
normal 95 % interval over episodes (over sub-tasks for sub-task SR).
Cost: {cpu_minutes:.1f} CPU-minutes in all (this process and its children; evaluation wall time
{', '.join(timings)}).
{missing}
How to read the rows: random takes uniform actions, so its STOP (one action in four) ends each
sub-task after about four steps; expert replays the expert along the reference path, which passes
through every sub-task's end, so its SPL is bounded by the shortest start–goal distance over the
reference path's length, and its rows are the same with gold and parsed sub-tasks (it ignores them;
only its sub-task SR is measured on the gold sub-tasks).

Rule parser on these instructions (sub-task P / R / F1, `a2train.vln.scoring`):
{scores.precision:.3f} / {scores.recall:.3f} / {scores.f1:.3f}, exact sequence {scores.exact_rate:.3f}.

{chr(10).join(sections)}"""
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
