"""CPU-s a build worker spends on a scene before its first episode: ``prepare_scene(load_scene(uri))``.

    python benchmarks/prepare_scene.py "procthor:../shared/data/procthor/house_0.json?regions=infer" \\
        "procedural:3?regions=infer&rooms=12" procedural:3

Each URI is loaded and prepared ``--repeats`` times after one warm-up (the compiled loops'
first call); the median CPU-s of loading, preparing and both are printed, with the
share of the total that building navigable maps takes (every ``build_navmaps`` call).
With ``?regions=infer`` the rooms are inferred on maps that ``prepare_scene`` reuses.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import a2data.navmap
import a2data.rooms  # noqa: F401  (imported here so that its name for build_navmaps is timed too)
from a2data.scenes import load_scene
from a2data.sampling import prepare_scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("uris", nargs="+", help="scene URIs")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    build = a2data.navmap.build_navmaps
    spent = {"calls": 0, "cpu_s": 0.0}

    def timed_build(*a, **k):
        started = time.process_time()
        try:
            return build(*a, **k)
        finally:
            spent["calls"] += 1
            spent["cpu_s"] += time.process_time() - started

    for module in list(sys.modules.values()):  # each module that imported the function by name
        if getattr(module, "build_navmaps", None) is build:
            module.build_navmaps = timed_build
    print(f"{'scene':<64}{'load':>8}{'prepare':>9}{'total':>8}{'maps':>8}{'builds':>8}   (median CPU-s)")
    for uri in args.uris:
        prepare_scene(load_scene(uri))
        rows = []
        for _ in range(args.repeats):
            spent.update(calls=0, cpu_s=0.0)
            started = time.process_time()
            scene = load_scene(uri)
            loaded = time.process_time()
            prepare_scene(scene)
            done = time.process_time()
            rows.append((loaded - started, done - loaded, done - started, spent["cpu_s"], spent["calls"]))
        load, prepare, total, maps, calls = (statistics.median(column) for column in zip(*rows))
        print(f"{uri:<64}{load:>8.3f}{prepare:>9.3f}{total:>8.3f}{maps:>8.3f}{calls:>8.0f}")


if __name__ == "__main__":
    main()
