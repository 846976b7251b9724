"""Episode sampling speed: episodes/s per core for each action (proposals, paths,
goal-view rendering, PNG encoding and the expert included; scene preparation
reported apart), then the wall-clock speed-up of a whole ``a2data build`` from 1 to
2 workers on the same manifest.

    python benchmarks/build.py [--houses 4] [--episodes 100]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

from a2data.build import BuildConfig, build
from a2data.sampling import ACTIONS, prepare_scene, sample_episodes
from a2data.scenes import load_scene


def per_core(houses: int, episodes: int) -> None:
    print(f"per core, {houses} generated houses × {episodes} episodes per action")
    prepare = []
    contexts = []
    for seed in range(2000, 2000 + houses):
        start = time.perf_counter()
        contexts.append(prepare_scene(load_scene(f"procedural:{seed}")))
        prepare.append(time.perf_counter() - start)
    print(f"  scene load + navmap + entrances + path graph + renderer: {sum(prepare) / houses:.2f} s per house")
    print(f"  {'action':<10}{'episodes/s':>12}{'proposals/episode':>20}")
    for action in ACTIONS:
        start = time.perf_counter()
        made = rejected = 0
        for i, context in enumerate(contexts):
            records, stats = sample_episodes(context, action, episodes, 0, seed=i)
            made += len(records)
            rejected += sum(stats.values())
        seconds = time.perf_counter() - start
        print(f"  {action:<10}{made / seconds:>12.1f}{(made + rejected) / made:>20.2f}")


def scaling(houses: int, episodes: int) -> None:
    tmp = Path(tempfile.mkdtemp())
    manifest = tmp / "m.txt"
    manifest.write_text("\n".join(f"procedural:{s}" for s in range(3000, 3000 + houses)))
    times = {}
    for workers in (1, 2):
        out = tmp / f"w{workers}"
        start = time.perf_counter()
        build(BuildConfig("goPast", manifest, out, episodes_per_scene=episodes, shard_size=max(episodes // 2, 1),
                          workers=workers, progress=False), log=lambda *_: None)
        times[workers] = time.perf_counter() - start
    total = houses * episodes
    print(f"whole build, goPast, {houses} houses × {episodes} episodes: 1 worker {times[1]:.1f} s "
          f"({total / times[1]:.1f} ep/s), 2 workers {times[2]:.1f} s ({total / times[2]:.1f} ep/s), "
          f"speed-up {times[1] / times[2]:.2f}× (cores available: {len(os.sched_getaffinity(0))})")
    shutil.rmtree(tmp)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--houses", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cores[0]})  # the per-core figures use one core
    per_core(args.houses, args.episodes)
    os.sched_setaffinity(0, set(cores))
    scaling(args.houses, args.episodes)


if __name__ == "__main__":
    main()
