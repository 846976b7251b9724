"""``a2data scene URI``: levels, regions, entrances (and doors) of one scene."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from ..entrances import MODES, EntranceConfig, find_entrances
from ..errors import InputError
from ..navmap import NavMapConfig, save_navmaps, scene_navmaps
from ..outputs import output_file, output_folder
from ..rooms import label_rooms_clip
from ..scenes import load_scene
from .roomlabels import add_room_label_arguments, room_label_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("uri", help="scene URI: procedural:<seed>[?rooms=8&floors=2], a mesh path, .house, ProcTHOR .json ...")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--png", type=Path, metavar="PATH", help="draw the top-down map to a PNG")
    parser.add_argument("--save-navmap", type=Path, metavar="PATH.npz", help="write each level's navigable grid")
    parser.add_argument("--resolution", type=float, default=NavMapConfig.resolution, help="grid cell size in m (default %(default)s)")
    parser.add_argument("--entrance-mode", choices=MODES, default=EntranceConfig.mode, help="entrance rule (default %(default)s)")
    parser.add_argument("--export", type=Path, metavar="DIR", help="write the scene as <DIR>/<scene>.glb + regions JSON")
    parser.add_argument("--data-root", type=Path, help="folder relative scene paths are resolved against")
    add_room_label_arguments(parser)


def describe(scene, navmaps, entrances) -> dict:
    """The JSON summary ``a2data scene --json`` prints."""
    summary = {
        "scene_id": scene.scene_id,
        "source": scene.source,
        "levels": [
            {
                "index": m.level,
                "floor_y": round(m.floor_y, 4),
                "navigable_area_m2": round(m.navigable_area, 3),
                "islands": int(len(m.island_areas)),
                "largest_island_m2": round(float(m.island_areas[0]) if len(m.island_areas) else 0.0, 3),
            }
            for m in navmaps
        ],
        "regions": [
            {
                "id": r.id,
                "label": r.label,
                "level": r.level,
                "aabb_min": [round(float(v), 4) for v in r.aabb_min],
                "aabb_max": [round(float(v), 4) for v in r.aabb_max],
                **({"inferred": True} if r.inferred else {}),
                **({"score": round(r.score, 4)} if r.score is not None else {}),
            }
            for r in scene.regions
        ],
        "entrances": [e.to_json() for e in entrances],
    }
    if scene.doors:
        summary["doors"] = [
            {"center": [round(float(v), 4) for v in d.center], "width": round(d.width, 4), "region_ids": list(d.region_ids)}
            for d in scene.doors
        ]
    return summary


def run(args: argparse.Namespace) -> int:
    from ..scenes.mesh import export_scene
    from ..topdown import save_topdown

    if not (math.isfinite(args.resolution) and args.resolution > 0):
        raise InputError(f"--resolution must be a finite number > 0 m, got {args.resolution}")
    # every output checked before the scene loads; the names are the ones really written
    png = output_file(args.png, "--png", suffix=".png") if args.png else None
    npz = output_file(args.save_navmap, "--save-navmap", suffix=".npz") if args.save_navmap else None
    export_dir = output_folder(args.export, "--export") if args.export else None
    scene = load_scene(args.uri, base=args.data_root)
    navmaps = scene_navmaps(scene, config=NavMapConfig(resolution=args.resolution))
    if args.room_labels == "clip":
        if not any(r.inferred for r in scene.regions):
            raise InputError("--room-labels clip names inferred rooms; add ?regions=infer (or ?regions=auto) to the scene URI")
        scene = label_rooms_clip(scene, room_label_config(args), navmaps)
    entrances = find_entrances(scene, navmaps, EntranceConfig(mode=args.entrance_mode))
    summary = describe(scene, navmaps, entrances)
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"{scene.scene_id} ({scene.source}): {len(scene.regions)} regions, {len(entrances)} entrances, {len(scene.doors)} doors")
        for level in summary["levels"]:
            print(
                f"  level {level['index']}: floor y {level['floor_y']:.2f} m, navigable {level['navigable_area_m2']:.1f} m², "
                f"{level['islands']} island(s), largest {level['largest_island_m2']:.1f} m²"
            )
        for region in scene.regions:
            count = sum(e.region_id == region.id for e in entrances)
            how = " (inferred" + (f", score {region.score:.2f})" if region.score is not None else ")") if region.inferred else ""
            print(f"  region {region.id:>3} {region.label:<14} level {region.level}  entrances {count}{how}")
    if png:
        written = save_topdown(png, navmaps, scene.regions, entrances, scene.doors, title=scene.scene_id)
        if not args.json:
            print(f"  top-down map → {written}")
    if npz:
        save_navmaps(npz, navmaps)
        if not args.json:
            print(f"  navigable grids → {npz}")
    if export_dir:
        glb, sidecar = export_scene(scene, export_dir)
        if not args.json:
            print(f"  exported {glb} and {sidecar}")
    return 0
