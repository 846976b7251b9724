"""``a2data build --action ACTION --scenes MANIFEST``: the main job."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from ..build import EXECUTORS, BuildConfig, build
from ..entrances import MODES
from ..sampling import ACTIONS, REJECTION_REASONS
from ..sampling.core import EXIT_IMAGES, GOTHROUGH_IMAGES, WELL_POSED
from ..vln.chain import VLN_REJECTION_REASONS
from .roomlabels import add_room_label_arguments, room_label_config

_DEFAULTS = BuildConfig(action="goTo", scenes=Path("."))
EPILOG_COLUMNS = 100
"""Width the rejection reasons of ``--help`` are wrapped to."""


def rejections_epilog() -> str:
    """``--help``'s explanation of the rejection reasons the summary counts."""
    import textwrap

    reasons = {**REJECTION_REASONS, **VLN_REJECTION_REASONS}
    width = max(map(len, reasons))
    lines = [textwrap.fill(text, EPILOG_COLUMNS, initial_indent=f"  {reason:<{width}}  ", subsequent_indent=" " * (width + 4))
             for reason, text in reasons.items()]
    return "rejection reasons (proposals dropped, counted in the summary and meta/shards.parquet):\n" + "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = _DEFAULTS
    parser.epilog = rejections_epilog()
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("--action", required=True, metavar="ACTION",
                        help=f"one of {', '.join(ACTIONS)}, or vln (instructions over chains of them)")
    parser.add_argument("--scenes", required=True, type=Path, metavar="MANIFEST", help="text file of scene URIs")
    parser.add_argument("--out", type=Path, default=d.out, help="dataset directory (default %(default)s)")
    parser.add_argument("--episodes-per-scene", type=int, default=d.episodes_per_scene, metavar="N",
                        help="episodes per scene (default %(default)s; the paper uses 9000)")
    parser.add_argument("--shard-size", type=int, default=d.shard_size, metavar="K", help="episodes per shard (default %(default)s)")
    parser.add_argument("--workers", type=int, default=d.workers, metavar="W", help="worker processes, 0 = one per core (default)")
    parser.add_argument("--seed", type=int, default=d.seed, help="global seed (default %(default)s)")
    parser.add_argument("--resume", action="store_true", help="keep the intact shards of an interrupted build and redo the rest")
    parser.add_argument("--overwrite", action="store_true", help="replace this action's episodes in --out")
    parser.add_argument("--executor", choices=EXECUTORS, default=d.executor, help="local process pool or Ray (default %(default)s)")
    parser.add_argument("--ray-address", default=None, help="Ray cluster address, e.g. auto (default: start a local Ray)")
    parser.add_argument("--ray-timeout", type=float, default=d.ray_timeout_s, metavar="S",
                        help="seconds Ray gets to start or answer (default %(default)s)")
    parser.add_argument("--data-root", type=Path, default=None, help="resolve relative manifest entries against this folder")
    parser.add_argument("--entrance-mode", choices=MODES, default=d.entrances.mode,
                        help="entrance rule: polygon (the region's floor polygon), box (its bounding box, the paper's "
                             "rule) or auto (polygon where the region has one) (default %(default)s)")
    images = parser.add_argument_group(
        "goal images", "where goPast, goThrough and exit take their goal image; the defaults are the paper's rules")
    images.add_argument("--well-posed", action="store_true",
                        help="every action's end follows from its goal image: --gopast-beyond "
                             f"{WELL_POSED['gopast_beyond']:g} --gopast-jitter {WELL_POSED['gopast_yaw_jitter_deg']:g} "
                             f"--exit-image {WELL_POSED['exit_image']} --gothrough-image {WELL_POSED['gothrough_image']} "
                             "(flags given as well win)")
    images.add_argument("--gopast-beyond", type=float, default=None, metavar="M",
                        help="goPast: take the image M metres before the path's end, not at its middle")
    images.add_argument("--gopast-jitter", type=float, default=None, metavar="DEG",
                        help=f"goPast: the image faces the direction of travel ± U(-DEG, DEG) "
                             f"(default {d.sampling.gopast_yaw_jitter_deg:g}, the paper's)")
    images.add_argument("--exit-image", choices=EXIT_IMAGES, default=None,
                        help=f"exit: at the path's start (paper) or at the entrance it leaves by, facing back into "
                             f"the room (default {d.sampling.exit_image})")
    images.add_argument("--gothrough-image", choices=GOTHROUGH_IMAGES, default=None,
                        help=f"goThrough: at the path's middle (paper) or at entrance B, facing back into the "
                             f"room (default {d.sampling.gothrough_image})")
    images.add_argument("--max-geodesic", type=float, default=None, metavar="M",
                        help=f"longest start-goal geodesic distance (default {d.sampling.max_geodesic:g} m)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_room_label_arguments(parser)


def sampling_config(args: argparse.Namespace):
    """The sampling settings the goal-image flags ask for (the defaults where none is given)."""
    chosen = dict(WELL_POSED) if args.well_posed else {}
    for field, value in (("gopast_beyond", args.gopast_beyond), ("gopast_yaw_jitter_deg", args.gopast_jitter),
                         ("exit_image", args.exit_image),
                         ("gothrough_image", args.gothrough_image), ("max_geodesic", args.max_geodesic)):
        if value is not None:
            chosen[field] = value
    return replace(_DEFAULTS.sampling, **chosen)


def run(args: argparse.Namespace) -> int:
    config = BuildConfig(
        action=args.action,
        scenes=args.scenes,
        out=args.out,
        episodes_per_scene=args.episodes_per_scene,
        shard_size=args.shard_size,
        workers=args.workers,
        seed=args.seed,
        resume=args.resume,
        overwrite=args.overwrite,
        executor=args.executor,
        ray_address=args.ray_address,
        ray_timeout_s=args.ray_timeout,
        data_root=args.data_root,
        progress=not args.no_progress,
        room_labels=room_label_config(args),
        entrances=replace(_DEFAULTS.entrances, mode=args.entrance_mode),
        sampling=sampling_config(args),
    )
    return build(config)
