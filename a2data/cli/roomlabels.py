"""``--room-labels`` and its CLIP options, shared by ``a2data scene`` and ``a2data build``
(a module of their own, so that neither command imports the other's)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..rooms import RoomLabelConfig


def add_room_label_arguments(parser: argparse.ArgumentParser) -> None:
    """``--room-labels`` and the CLIP model options (``a2data scene`` and ``a2data build``)."""
    labels = parser.add_argument_group("room labels (for rooms inferred with ?regions=infer or ?regions=auto)")
    labels.add_argument("--room-labels", choices=("room", "clip"), default="room",
                        help="'room' (default) or 'clip': zero-shot CLIP classification of rendered views")
    labels.add_argument("--clip-model", default=RoomLabelConfig.clip_model, help="open_clip model name (default %(default)s)")
    weights = labels.add_mutually_exclusive_group()
    weights.add_argument("--clip-weights", type=Path, metavar="FILE", help="local weights file for the model")
    weights.add_argument("--clip-pretrained", metavar="TAG",
                         help="open_clip pretrained tag already in its cache; 'none' = random weights, for tests")


def room_label_config(args: argparse.Namespace) -> RoomLabelConfig | None:
    """The :class:`RoomLabelConfig` of ``--room-labels clip``; None for ``room``."""
    if args.room_labels != "clip":
        return None
    return RoomLabelConfig(clip_model=args.clip_model, weights=args.clip_weights, pretrained=args.clip_pretrained)
