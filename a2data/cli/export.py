"""``a2data export habitat|vlnce DATASET --out DIR``: the dataset as habitat-lab PointNav-v1 episodes,
or its VLN episodes as VLN-CE's R2R-Habitat files."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from ..export import SCENE_FILE_MODES, HabitatExportConfig, export_habitat
from ..vln.vlnce import VLNCEExportConfig, export_vlnce

FORMATS = ("habitat", "vlnce")
_DEFAULTS = HabitatExportConfig(dataset=Path("."), out=Path("."))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = _DEFAULTS
    parser.add_argument("format", choices=FORMATS, help="output format")
    parser.add_argument("dataset", type=Path, metavar="PATH", help="a2data dataset (the --out of a2data build)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder the export is written to")
    parser.add_argument("--split", default=d.split, metavar="NAME",
                        help="split name (default: the stem of the build's manifest, else train)")
    parser.add_argument("--action", action="append", default=[], metavar="ACTION", dest="actions",
                        help="export this action (repeatable; default: every action in the dataset)")
    parser.add_argument("--data-root", type=Path, default=d.data_root,
                        help="folder relative scene URIs resolve against, as given to a2data build (default: the manifest's folder)")
    parser.add_argument("--scenes-dir", type=Path, default=d.scenes_dir,
                        help="write scene_id relative to this folder (habitat's scenes_dir; default: absolute paths)")
    parser.add_argument("--scene-files", choices=SCENE_FILE_MODES, default=d.scene_files,
                        help="source: name loadable source meshes, export generated scenes; export: export every scene as a Y-up GLB "
                             "(default %(default)s)")
    parser.add_argument("--scene-dataset-config", default=d.scene_dataset_config, metavar="PATH",
                        help="scene_dataset_config written into every episode (e.g. habitat's hm3d config)")
    parser.add_argument("--numeric-ids", action="store_true", help='episode_id "<id>" instead of "<action>-<id>" (one --action; ZSON)')
    parser.add_argument("--clip-model", default=d.clip_model, metavar="MODEL",
                        help="write ZSON goal caches from the `a2data embed` embeddings of this model "
                             "(default: the one model embedded, if any)")
    parser.add_argument("--max-tokens", type=int, default=VLNCEExportConfig.max_tokens, metavar="N",
                        help="vlnce: instruction_tokens padded to N (default %(default)s, as VLN-CE's R2R)")
    parser.add_argument("--turn-deg", type=float, default=None, metavar="DEG",
                        help=f"vlnce: turn angle the ground-truth actions assume (default {VLNCEExportConfig.turn_deg:g}, "
                             f"VLN-CE's R2R and RxR configs; the dataset's own expert is replayed when it turns by DEG)")
    parser.add_argument("--overwrite", action="store_true", help="replace <out>/<split> if it exists")


def run(args: argparse.Namespace) -> int:
    if args.format == "vlnce":
        if args.actions or args.numeric_ids or args.clip_model or args.scene_dataset_config:
            raise InputError("a2data export vlnce: --action, --numeric-ids, --clip-model and --scene-dataset-config "
                             "are habitat options")
        export_vlnce(VLNCEExportConfig(
            dataset=args.dataset, out=args.out, split=args.split, data_root=args.data_root, scenes_dir=args.scenes_dir,
            scene_files=args.scene_files, max_tokens=args.max_tokens, overwrite=args.overwrite,
            turn_deg=VLNCEExportConfig.turn_deg if args.turn_deg is None else args.turn_deg))
        return 0
    if args.turn_deg is not None:
        raise InputError("a2data export habitat: --turn-deg is a vlnce option")
    config = HabitatExportConfig(
        dataset=args.dataset,
        out=args.out,
        split=args.split,
        actions=tuple(args.actions),
        data_root=args.data_root,
        scenes_dir=args.scenes_dir,
        scene_files=args.scene_files,
        scene_dataset_config=args.scene_dataset_config,
        numeric_ids=args.numeric_ids,
        clip_model=args.clip_model,
        overwrite=args.overwrite,
    )
    export_habitat(config)
    return 0
