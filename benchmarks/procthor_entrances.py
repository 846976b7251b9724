"""Entrances against the doors of real ProcTHOR-10K houses.

    python benchmarks/procthor_entrances.py ../shared/data/procthor/*.json

An entrance of region R matches a door joining R within 0.5 m (x-z), counted per door
side. Exterior doors (one room) have no floor outside to meet, so the figures are
printed over all door sides and over interior doors only.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from a2data.entrances import EntranceConfig, find_entrances, match_doors
from a2data.navmap import build_navmaps
from a2data.scenes import load_scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("houses", nargs="+", type=Path, help="ProcTHOR house JSON files")
    parser.add_argument("--distance", type=float, default=0.5)
    args = parser.parse_args()
    totals = {"all": np.zeros(4, int), "interior": np.zeros(4, int)}
    print(f"{'house':<16}{'regions':>8}{'doors':>7}{'entrances':>11}{'recall':>8}{'precision':>11}{'interior recall':>17}")
    for path in args.houses:
        scene = load_scene(f"procthor:{path}")
        navmaps = build_navmaps(scene)
        entrances = find_entrances(scene, navmaps, EntranceConfig())
        everything = np.array(match_doors(entrances, scene.doors, args.distance))
        interior_doors = [d for d in scene.doors if len(set(d.region_ids)) == 2]
        interior = np.array(match_doors(entrances, interior_doors, args.distance))
        totals["all"] += everything
        totals["interior"] += interior
        print(f"{path.stem:<16}{len(scene.regions):>8}{len(scene.doors):>7}{len(entrances):>11}"
              f"{everything[0] / max(everything[1], 1):>8.2f}{everything[2] / max(everything[3], 1):>11.2f}"
              f"{interior[0] / max(interior[1], 1):>17.2f}")
    a, i = totals["all"], totals["interior"]
    print(f"all door sides: recall {a[0]}/{a[1]} = {a[0] / max(a[1], 1):.2f}, precision {a[2]}/{a[3]} = {a[2] / max(a[3], 1):.2f}")
    print(f"interior doors: recall {i[0]}/{i[1]} = {i[0] / max(i[1], 1):.2f}")


if __name__ == "__main__":
    main()
