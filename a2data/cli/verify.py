"""``a2data verify PATH``: every shard against the metadata, every row's invariants.

Prints each problem as ``file:row: what`` (``file: what`` for file-level ones) and
exits 1 if there is any, 0 when the dataset is clean.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ..errors import InputError
from ..verify import VerifyConfig, verify_dataset


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = VerifyConfig()
    parser.add_argument("path", type=Path, help="dataset directory")
    parser.add_argument("--files-only", action="store_true", help="check files against meta/ only, not the rows")
    parser.add_argument("--no-scenes", action="store_true", help="do not load scenes (skips bounds and region checks)")
    parser.add_argument("--bounds-margin", type=float, default=d.bounds_margin, metavar="M",
                        help="slack around scene bounds in m (default %(default)s)")
    parser.add_argument("--max-rows-per-check", type=int, default=d.max_rows_per_check, metavar="N",
                        help="rows listed per file and check (default %(default)s)")
    parser.add_argument("-v", "--verbose", action="store_true", help="name each shard as it is checked")


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.bounds_margin) and args.bounds_margin >= 0):
        raise InputError(f"--bounds-margin must be a finite number >= 0 m, got {args.bounds_margin}")
    if args.max_rows_per_check < 1:
        raise InputError(f"--max-rows-per-check must be >= 1, got {args.max_rows_per_check}")
    config = VerifyConfig(rows=not args.files_only, scenes=not args.no_scenes, bounds_margin=args.bounds_margin,
                          max_rows_per_check=args.max_rows_per_check)
    report = verify_dataset(args.path, config, log=print if args.verbose else None)
    for problem in report.problems:
        print(problem)
    print_environments(report.environments)
    files = len({p.file for p in report.problems})
    if report.ok:
        print(f"a2data verify: ok: {report.shards} shards, {report.rows} rows checked")
        return 0
    print(f"a2data verify: {len(report.problems)} problem(s) in {files} file(s) "
          f"({report.shards} shards, {report.rows} rows checked)")
    return 1


def print_environments(environments: dict) -> None:
    """The versions each action was built with, and what differs on this machine: a shard
    rebuilt here is byte-identical only where nothing differs (the CPU level aside)."""
    from ..provenance import describe, differences

    groups: dict[str, list[str]] = {}
    for action, recorded in environments.items():
        groups.setdefault(describe(recorded), []).append(action)
    for line, actions in groups.items():
        print(f"built with ({', '.join(actions)}): {line}")
        differ = differences(environments[actions[0]])
        if differ:
            print(f"  differs on this machine: {'; '.join(differ)}")
