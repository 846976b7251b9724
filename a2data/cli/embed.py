"""``a2data embed DATASET --clip-model RN50``: CLIP embeddings of every goal image."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..embed import DEFAULT_PRETRAINED, RANDOM_WEIGHTS, EmbedConfig, embed_dataset

_DEFAULTS = EmbedConfig(root=Path("."))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = _DEFAULTS
    parser.add_argument("path", type=Path, metavar="DATASET", help="dataset directory built by a2data build")
    parser.add_argument("--clip-model", default=d.clip_model, help="open_clip model name (default %(default)s, as ZSON)")
    weights = parser.add_mutually_exclusive_group()
    weights.add_argument("--clip-weights", type=Path, metavar="FILE", help="local weights file for the model")
    weights.add_argument("--clip-pretrained", metavar="TAG",
                         help=f"open_clip pretrained tag already in its cache (default {DEFAULT_PRETRAINED}); "
                              f"'{RANDOM_WEIGHTS}' = random weights, for tests")
    parser.add_argument("--device", default=d.device, help="cpu or cuda (default %(default)s)")
    parser.add_argument("--batch-size", type=int, default=d.batch_size, metavar="B", help="images per forward pass (default %(default)s)")
    parser.add_argument("--action", action="append", default=[], metavar="ACTION", help="only this action's shards (repeatable)")
    parser.add_argument("--scene", action="append", default=[], metavar="SCENE",
                        help="only this scene's shards, e.g. procedural-3 (repeatable)")
    parser.add_argument("--cache-dir", type=Path, default=None, help="open_clip / Hugging Face cache folder to look in")
    parser.add_argument("--overwrite", action="store_true", help="recompute all shards, replace embeddings of other weights")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    config = EmbedConfig(
        root=args.path, clip_model=args.clip_model, weights=args.clip_weights, pretrained=args.clip_pretrained,
        device=args.device, batch_size=args.batch_size, actions=tuple(args.action), scenes=tuple(args.scene), overwrite=args.overwrite,
        cache_dir=args.cache_dir, progress=not args.no_progress,
    )
    result = embed_dataset(config, log=print)
    print(f"a2data embed: {config.clip_model} ({result.info.get('weights', '?')}), dim {result.dim}: "
          f"{result.embedded} shard(s) embedded ({result.images} images), {result.skipped} already complete → {result.model_dir}")
    return 0
