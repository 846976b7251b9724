"""Instruction parser against hand-labelled sub-tasks: P / R / F1, action accuracy, exact rate, confusion, speed.

    python benchmarks/parser.py --labels ../shared/data/r2r_dev/labels.jsonl [--split dev|heldout|all]
        [--dev-lines 20] [--parser rules|llm [--llm-url URL --llm-model M]] [--show-errors] [--speed-seconds 2]

Lines 1..``--dev-lines`` of the labels file are the development part (the rules were
tuned looking only at them), the rest the held-out part. ``--split all`` (default)
prints the scores of dev, held-out and all lines, then the confusion matrix of the
chosen split. Scoring (:mod:`a2train.vln.scoring`): a predicted sub-task matches a
labelled one, in order, when actions and landmark head nouns are equal. Speed is
single-process instructions/s (one core) over repeated passes of the file.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from a2data.errors import InputError
from a2train.vln.llm import LLMConfig
from a2train.vln.parsing import PARSERS, ParseConfig, make_parser
from a2train.vln.scoring import read_labels, score
from a2train.vln.subtask import head_noun


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--labels", type=Path, required=True, metavar="FILE.jsonl")
    ap.add_argument("--split", choices=("dev", "heldout", "all"), default="all")
    ap.add_argument("--dev-lines", type=int, default=20, help="lines 1..N are the development part (default 20)")
    ap.add_argument("--parser", choices=PARSERS, default="rules")
    ap.add_argument("--llm-url", default=LLMConfig.url)
    ap.add_argument("--llm-model", default=LLMConfig.model)
    ap.add_argument("--show-errors", action="store_true", help="print the instructions of the split not parsed exactly")
    ap.add_argument("--speed-seconds", type=float, default=2.0, help="time spent measuring speed (0: skip)")
    args = ap.parse_args(argv)
    try:
        labels = read_labels(args.labels)
    except InputError as e:
        print(f"parser benchmark: error: {e}", file=sys.stderr)
        return 2
    parser = make_parser(ParseConfig(parser=args.parser, llm=LLMConfig(url=args.llm_url, model=args.llm_model)))
    predictions = {item.line: [(s.action, s.landmark) for s in parser.parse(item.instruction)] for item in labels}
    parts = {"dev": [x for x in labels if x.line <= args.dev_lines],
             "heldout": [x for x in labels if x.line > args.dev_lines], "all": labels}
    shown = ("dev", "heldout", "all") if args.split == "all" else (args.split,)
    print(f"parser {args.parser} on {args.labels} (dev: lines 1-{args.dev_lines}, held-out: the rest)")
    print(f"{'split':<8} {'instr':>5} {'pred':>5} {'label':>5} {'match':>5} {'P':>6} {'R':>6} {'F1':>6} "
          f"{'act.acc':>8} {'exact':>6}")
    for name in shown:
        items = parts[name]
        s = score([predictions[x.line] for x in items], [x.subtasks for x in items])
        print(f"{name:<8} {s.instructions:>5} {s.predicted:>5} {s.labelled:>5} {s.matched:>5} {s.precision:>6.3f} "
              f"{s.recall:>6.3f} {s.f1:>6.3f} {s.action_accuracy:>8.3f} {s.exact_rate:>6.3f}"
              f"   (action accuracy on {s.landmark_matched} landmark-matched pairs)")
    items = parts[args.split]
    s = score([predictions[x.line] for x in items], [x.subtasks for x in items])
    print(f"\naction confusion on landmark-matched pairs ({args.split}; rows: label, columns: prediction)")
    print(s.confusion_table())
    if args.show_errors:
        for x in items:
            pred = predictions[x.line]
            if [(a, head_noun(l)) for a, l in pred] != [(a, head_noun(l)) for a, l in x.subtasks]:
                print(f"\nline {x.line}: {x.instruction.strip()}\n  label: {x.subtasks}\n  pred:  {pred}")
    if args.speed_seconds > 0:
        texts = [x.instruction for x in labels]
        count, started = 0, time.perf_counter()
        while time.perf_counter() - started < args.speed_seconds:
            head_noun.cache_clear()         # each pass sees its landmarks for the first time
            for text in texts:
                parser.parse(text)
            count += len(texts)
        elapsed = time.perf_counter() - started
        words = sum(len(t.split()) for t in texts) / len(texts)
        print(f"\nspeed: {count / elapsed:,.0f} instructions/s on one core ({count} parses of {len(texts)} "
              f"instructions, {words:.0f} words on average, {elapsed:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
