"""``a2data stats PATH --out DIR``: PNG figures and a Markdown summary of a dataset."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from . import report_problems
from ..reader import open_dataset
from ..outputs import output_folder
from ..stats import StatsConfig, earlier_report, write_report


MAX_BINS = 10_000
"""Most histogram bins drawn (a figure is a few hundred pixels wide)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = StatsConfig()
    parser.add_argument("path", type=Path, help="dataset directory or one shard .parquet")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the PNGs and README.md")
    parser.add_argument("--scene", nargs="+", default=None, metavar="S", help="only these scenes")
    parser.add_argument("--action", nargs="+", default=None, metavar="A", help="only these actions")
    parser.add_argument("--split", nargs="+", default=None, metavar="NAME", help="only these splits (manifest stems)")
    parser.add_argument("--bins", type=int, default=d.bins, help="histogram bins (default %(default)s)")
    parser.add_argument("--paths-per-scene", type=int, default=d.paths_per_scene, metavar="N",
                        help="paths drawn on each top-down map (default %(default)s)")
    parser.add_argument("--max-topdown", type=int, default=d.max_topdown_scenes, metavar="N",
                        help="top-down maps of at most N scenes, the first in natural order (default %(default)s)")
    parser.add_argument("--seed", type=int, default=d.seed, help="seed of the image and path samples (default %(default)s)")
    parser.add_argument("--no-well-posedness", action="store_true",
                        help="leave out the well-posedness figures per action (shares of exit/goThrough episodes whose "
                             "end entrance the region determines, goPast distances beyond the landmark, goal views "
                             "that show mostly wall); they load every scene's maps")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.bins <= MAX_BINS:
        raise InputError(f"--bins must be in 1..{MAX_BINS}, got {args.bins}")
    if args.paths_per_scene < 0:
        raise InputError(f"--paths-per-scene must be >= 0, got {args.paths_per_scene}")
    if not 0 <= args.seed < 2**63:
        raise InputError(f"--seed must be in 0..2**63-1, got {args.seed}")
    if args.max_topdown < 0:
        raise InputError(f"--max-topdown must be >= 0, got {args.max_topdown}")
    output_folder(args.out, "--out", inside=args.path)
    earlier_report(args.out)  # before the work: a README.md of someone else's is refused, not replaced
    dataset = open_dataset(args.path).filter(action=args.action, scene=args.scene, split=args.split)
    if len(dataset) == 0:
        raise InputError(f"{args.path}: no episodes match the selection")
    damaged = dataset.damaged()
    problems = list(damaged.values())
    dataset = dataset.without(damaged)
    if len(dataset):
        config = StatsConfig(bins=args.bins, paths_per_scene=args.paths_per_scene, max_topdown_scenes=args.max_topdown,
                             seed=args.seed, progress=not args.no_progress, well_posedness=not args.no_well_posedness)
        written = write_report(dataset, args.out, config, problems)
        print(f"a2data stats: {len(dataset)} episodes → {len(written) - 1} figures and {written['README']}")
    return report_problems("stats", problems)
