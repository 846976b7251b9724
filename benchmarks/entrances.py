"""Entrances against ground-truth doors on generated houses, and navigable-map speed.

An entrance of region R matches a door joining R when their x-z centres are within
0.5 m. Prints recall and precision over houses whose seeds are outside the manifests,
in the default mode (floor polygons), box-only mode (the paper's rule) and with boxes
jittered by ±0.15 m (hand annotation), then the time of navigable map + entrances for
10-room houses on one core.

    python benchmarks/entrances.py [--houses 50] [--first-seed 1000]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from a2data.entrances import EntranceConfig, find_entrances, match_doors
from a2data.navmap import build_navmaps
from a2data.scenes import load_scene


def jitter_boxes(scene, rng, amount: float):
    regions = []
    for r in scene.regions:
        lo = r.aabb_min + np.r_[rng.uniform(-amount, amount), 0, rng.uniform(-amount, amount)]
        hi = r.aabb_max + np.r_[rng.uniform(-amount, amount), 0, rng.uniform(-amount, amount)]
        regions.append(dataclasses.replace(r, aabb_min=np.minimum(lo, hi), aabb_max=np.maximum(lo, hi), floor_polygon=None))
    return regions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--houses", type=int, default=50)
    parser.add_argument("--first-seed", type=int, default=1000)
    parser.add_argument("--distance", type=float, default=0.5)
    parser.add_argument("--jitter", type=float, default=0.15)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    rng = np.random.default_rng(0)
    counts = {mode: np.zeros(4, dtype=np.int64) for mode in ("polygon (default)", "box", f"box ±{args.jitter} m")}
    worst = []
    for seed in range(args.first_seed, args.first_seed + args.houses):
        scene = load_scene(f"procedural:{seed}")
        navmaps = build_navmaps(scene)
        runs = {
            "polygon (default)": find_entrances(scene, navmaps, EntranceConfig()),
            "box": find_entrances(scene, navmaps, EntranceConfig(mode="box")),
            f"box ±{args.jitter} m": find_entrances(
                scene, navmaps, EntranceConfig(mode="box"), regions=jitter_boxes(scene, rng, args.jitter)
            ),
        }
        for mode, entrances in runs.items():
            result = np.array(match_doors(entrances, scene.doors, args.distance))
            counts[mode] += result
            if mode.startswith("polygon") and (result[0] < result[1] or result[2] < result[3]):
                worst.append((seed, result.tolist()))
    print(f"entrances vs doors over {args.houses} generated houses (seeds {args.first_seed}..{args.first_seed + args.houses - 1}), "
          f"match within {args.distance} m")
    print(f"{'mode':<22}{'recall':>8}{'precision':>11}{'doors':>8}{'entrances':>11}")
    for mode, (found, doors, matched, entrances) in counts.items():
        print(f"{mode:<22}{found / max(doors, 1):>8.3f}{matched / max(entrances, 1):>11.3f}{doors:>8}{entrances:>11}")
    if worst:
        print("houses with misses in the default mode (seed, [doors found, doors, entrances matched, entrances]):")
        for seed, result in worst[:10]:
            print(f"  {seed}: {result}")

    timings = []
    for seed in range(args.first_seed, args.first_seed + 200):
        scene = load_scene(f"procedural:{seed}?rooms=10")
        start = time.perf_counter()
        navmaps = build_navmaps(scene)
        find_entrances(scene, navmaps)
        timings.append(time.perf_counter() - start)
        if len(timings) == 10:
            break
    print(f"navigable map + entrances, 10-room houses, one core: median {np.median(timings):.3f} s, "
          f"max {np.max(timings):.3f} s over {len(timings)} houses (target < 2 s)")


if __name__ == "__main__":
    main()
