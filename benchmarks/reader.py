"""Reader speed: opening, random access to one episode (cold and warm), iteration, column scans.

    python benchmarks/reader.py [--dataset DIR] [--episodes 600] [--queries 2000]

Without ``--dataset`` a goTo dataset of two generated houses is built in a
temporary folder (``--episodes`` per scene, 256-row shards, as many workers as
cores). "Warm" means every row group has been read once and stays cached
(``ReaderConfig.row_groups`` large enough); "cold" opens a fresh ``Dataset`` per
query, so each access parses a footer and reads a row group (the OS page cache
is warm either way).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from a2data.build import BuildConfig, build
from a2data.reader import ReaderConfig, open_dataset


def make_dataset(folder: Path, episodes: int) -> Path:
    manifest = folder / "bench.txt"
    manifest.write_text("procedural:101\nprocedural:102\n")
    out = folder / "ds"
    started = time.perf_counter()
    build(BuildConfig(action="goTo", scenes=manifest, out=out, episodes_per_scene=episodes, shard_size=256,
                      progress=False), log=lambda line: None)
    print(f"built {2 * episodes} goTo episodes in {time.perf_counter() - started:.1f} s")
    return out


def percentiles(seconds: list[float]) -> str:
    ms = np.asarray(seconds) * 1e3
    return f"median {np.median(ms):.3f} ms, p95 {np.percentile(ms, 95):.3f} ms, max {ms.max():.3f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, help="an existing dataset (default: build one)")
    parser.add_argument("--episodes", type=int, default=600, help="episodes per scene of the built dataset")
    parser.add_argument("--queries", type=int, default=2000, help="random accesses timed")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.dataset or make_dataset(Path(tmp), args.episodes)
        started = time.perf_counter()
        ds = open_dataset(root, ReaderConfig(row_groups=1 << 16))
        print(f"open_dataset: {(time.perf_counter() - started) * 1e3:.1f} ms "
              f"({len(ds)} episodes, {len(ds.entries)} shards)")
        keys = list(ds.keys())
        rng = np.random.default_rng(args.seed)
        order = rng.integers(len(keys), size=args.queries)

        cold = []
        for i in order[: min(200, args.queries)]:
            fresh = open_dataset(root)
            t = time.perf_counter()
            fresh.episode(*keys[i])
            cold.append(time.perf_counter() - t)
        print(f"random access, cold (new Dataset per query): {percentiles(cold)}")

        for key in keys:  # touch every row group once
            ds.record(*key)
        warm, warm_record = [], []
        for i in order:
            t = time.perf_counter()
            ds.episode(*keys[i])
            warm.append(time.perf_counter() - t)
            t = time.perf_counter()
            ds.record(*keys[i])
            warm_record.append(time.perf_counter() - t)
        print(f"random access, warm, Episode (goal image decoded): {percentiles(warm)}")
        print(f"random access, warm, EpisodeRecord (image still PNG): {percentiles(warm_record)}")

        t = time.perf_counter()
        n = sum(1 for _ in open_dataset(root))
        seconds = time.perf_counter() - t
        print(f"iteration (fresh Dataset, images decoded): {n / seconds:.0f} episodes/s")

        t = time.perf_counter()
        table = open_dataset(root).table(["geodesic_distance", "euclidean_distance"])
        print(f"column scan of 2 columns: {(time.perf_counter() - t) * 1e3:.1f} ms for {table.num_rows} rows")


if __name__ == "__main__":
    main()
