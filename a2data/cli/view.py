"""``a2data view PATH``: browse a dataset (or one shard) in Rerun.

Logs the scenes, the chosen episodes and the expert replay (see
:mod:`a2data.viewer` for the entity paths) to a viewer it spawns (default), to a
web viewer it serves (``--serve``) or to an ``.rrd`` file (``--save``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import DatasetError, InputError
from . import report_problems
from ..reader import open_dataset
from ..viewer import ViewConfig, default_blueprint, display_problem, log_dataset, recording, select_episodes

DEFAULT_LIMIT = 8
"""Episodes shown when --limit is not given (each is rendered at every step)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", type=Path, help="dataset directory or one shard .parquet")
    parser.add_argument("--episode", nargs="+", default=[], metavar="ID",
                        help="episode ids to show: N (id N in every scene/action selected) or scene/action/N")
    parser.add_argument("--scene", nargs="+", default=None, metavar="S", help="only these scenes")
    parser.add_argument("--action", nargs="+", default=None, metavar="A", help="only these actions")
    parser.add_argument("--split", nargs="+", default=None, metavar="NAME", help="only these splits (manifest stems)")
    parser.add_argument("--limit", type=int, default=DEFAULT_LIMIT, metavar="N", help="at most N episodes (default %(default)s)")
    sink = parser.add_mutually_exclusive_group()
    sink.add_argument("--save", type=Path, metavar="OUT.rrd", help="write the recording to a file")
    sink.add_argument("--serve", action="store_true", help="serve a web viewer (gRPC + web) until interrupted")
    parser.add_argument("--no-observations", action="store_true", help="do not render the agent's view at each step")
    parser.add_argument("--max-faces", type=int, default=ViewConfig.max_mesh_faces, metavar="N",
                        help="largest number of scene triangles logged (default %(default)s)")


def run(args: argparse.Namespace) -> int:
    if args.limit < 1:
        raise InputError(f"--limit must be >= 1, got {args.limit}")
    if args.max_faces < 1:
        raise InputError(f"--max-faces must be >= 1, got {args.max_faces}")
    if args.save is not None and args.save.suffix != ".rrd":
        raise InputError(f"--save {args.save}: expected a .rrd file name")
    if args.save is not None:
        from ..outputs import output_file

        args.save = output_file(args.save, "--save", inside=args.path)
    spawn = args.save is None and not args.serve
    if spawn and (problem := display_problem()) is not None:  # before loading anything
        raise InputError(problem)
    dataset = open_dataset(args.path).filter(action=args.action, scene=args.scene, split=args.split)
    if len(dataset) == 0:
        raise InputError(f"{args.path}: no episodes match the selection")
    problems: list[str] = []
    episodes = select_episodes(dataset, args.episode, args.limit, problems)
    dataset = dataset.without(dataset.damaged(read=False))
    config = ViewConfig(max_mesh_faces=args.max_faces, observations=not args.no_observations)
    first_scene = episodes[0].scene_id if episodes else (dataset.scene_ids[0] if dataset.scene_ids else None)
    focus = None
    if first_scene is not None:
        try:
            focus = dataset.scene_maps(first_scene).scene.bounds
        except DatasetError:  # reported when the scene is logged
            pass
    blueprint = default_blueprint(episodes[0] if episodes else None, dataset.scene_ids, focus)
    rec = recording(save=args.save, serve=args.serve, spawn=spawn, blueprint=blueprint)
    started = time.perf_counter()
    counts = log_dataset(rec, dataset, episodes, config, problems=problems)
    try:
        rec.flush()
    except RuntimeError as e:  # a spawned viewer that could not start (no display) is never reachable
        raise InputError(f"the Rerun viewer is not reachable ({str(e).strip().splitlines()[0]}); "
                         f"use --save OUT.rrd or --serve") from None
    print(f"a2data view: {counts['episodes']} episodes ({counts['steps']} steps) of {counts['scenes']} scene(s) "
          f"in {time.perf_counter() - started:.1f} s" + (f" → {args.save}" if args.save else ""))
    if args.serve:
        print("serving; press Ctrl-C to stop")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return report_problems("view", problems)
