"""Shortest-path speed and quality, and expert follower speed.

Builds the navigable map of a generated house (``procedural:<seed>``) when the scene
loader and navmap builder are available, else a synthetic multi-room grid of
~250×200 cells, then prints:

* the load time of the compiled (numba) path and expert loops, then PathFinder build
  time and graph size,
* shortest_path queries/s and batched geodesic_distance goals/s on random navigable
  start/goal pairs of the largest island,
* path length / grid-Dijkstra length (8- and 16-connected; both overestimate, by ≤ 8 %
  and ≤ 2.7 %, so ratios a little below 1 are expected),
* expert follow_path ms/episode, success rate and fallback count.

    python benchmarks/paths.py [--scene procedural:0] [--queries 2000] [--synthetic]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path as FsPath

import numpy as np

sys.path.insert(0, str(FsPath(__file__).resolve().parents[1] / "tests"))

from navgrids import grid_dijkstra_length, multi_room, navmap_from_grid, random_free_points  # noqa: E402

from a2data.agent import AgentConfig  # noqa: E402
from a2data.expert import ExpertConfig, follow_path  # noqa: E402
from a2data.paths import PathConfig, PathFinder  # noqa: E402


def load_navmap(scene_uri: str, synthetic: bool):
    if not synthetic:
        try:
            from a2data.navmap import build_navmaps
            from a2data.scenes import load_scene

            t = time.perf_counter()
            navmaps = build_navmaps(load_scene(scene_uri))
            print(f"navmap of {scene_uri}: {navmaps[0].shape} cells, built in {time.perf_counter() - t:.2f} s")
            return navmaps[0]
        except (ImportError, AttributeError) as error:
            print(f"scene navmaps unavailable ({error}); using a synthetic grid")
    navmap = navmap_from_grid(multi_room(np.random.default_rng(0), 200, 250, 4))
    print(f"synthetic multi-room grid: {navmap.shape} cells")
    return navmap


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="procedural:0")
    parser.add_argument("--synthetic", action="store_true", help="skip the scene, use a synthetic grid")
    parser.add_argument("--queries", type=int, default=2000)
    parser.add_argument("--reference-pairs", type=int, default=30)
    parser.add_argument("--episodes", type=int, default=300)
    args = parser.parse_args()

    navmap = load_navmap(args.scene, args.synthetic)
    print(f"navigable area {navmap.navigable_area:.1f} m², {len(navmap.island_areas)} islands")
    t = time.perf_counter()
    from a2data import pursuit  # noqa: F401  the compiled loops (and a2data.lineofsight), once per process

    print(f"compiled path and expert loops loaded (numba import + JIT start-up; a first run compiles them) "
          f"in {time.perf_counter() - t:.2f} s")
    t = time.perf_counter()
    finder = PathFinder(navmap, PathConfig())
    build = time.perf_counter() - t
    edges = int(np.isfinite(finder.node_distances).sum())
    print(f"PathFinder build {build * 1e3:.1f} ms: {len(finder.nodes)} nodes, {edges} finite node pairs")

    rng = np.random.default_rng(0)
    starts = random_free_points(navmap, rng, args.queries)
    goals = random_free_points(navmap, rng, args.queries)
    t = time.perf_counter()
    paths = [finder.shortest_path(s, g) for s, g in zip(starts, goals)]
    elapsed = time.perf_counter() - t
    fallback = finder.fallback_count
    print(f"shortest_path: {args.queries / elapsed:.0f} queries/s, {fallback} fell back to the grid, "
          f"{sum(p is None for p in paths)} unreachable")

    batch = 100
    t = time.perf_counter()
    for s in starts[: args.queries // batch]:
        finder.geodesic_distance(s, goals[:batch])
    elapsed = time.perf_counter() - t
    print(f"geodesic_distance batched ({batch} goals per start): {args.queries // batch * batch / elapsed:.0f} goals/s")

    ratios8, ratios16 = [], []
    for s, g, p in list(zip(starts, goals, paths))[: args.reference_pairs]:
        if p is None or p.length < 1.0:
            continue
        ratios8.append(p.length / grid_dijkstra_length(navmap, s, g, connectivity=8))
        ratios16.append(p.length / grid_dijkstra_length(navmap, s, g, connectivity=16))
    for name, r in (("8-connected", ratios8), ("16-connected", ratios16)):
        if r:
            print(f"path / {name} grid Dijkstra: mean {np.mean(r):.4f} min {np.min(r):.4f} max {np.max(r):.4f} (n={len(r)})")

    agent, config = AgentConfig(), ExpertConfig()
    usable = [p for p in paths if p is not None][: args.episodes]
    t = time.perf_counter()
    results = [
        follow_path(navmap, finder, p, float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(-math.pi, math.pi)), agent, config)
        for p in usable
    ]
    elapsed = time.perf_counter() - t
    done = [r for r in results if r is not None]
    print(f"expert: {elapsed / len(usable) * 1e3:.2f} ms/episode, {len(done)}/{len(usable)} reached the goal, "
          f"mean {np.mean([len(r.actions) for r in done]):.1f} actions, {sum(r.replans for r in done)} re-plans")


if __name__ == "__main__":
    main()
