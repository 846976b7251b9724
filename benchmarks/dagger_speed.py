"""The cost of DAgger's expert and DAgger's training speed beside BC's, on one core.

Prints
  * the expert query from arbitrary poses (:mod:`a2data.expert_query`): the per-map cell
    graph, the per-episode distance field and the per-pose query in ms, beside what a
    re-run of the follower costs (:meth:`PathFinder.shortest_path` + :func:`follow_path`
    from the same poses);
  * ``a2train finetune --algo bc`` and ``--algo dagger`` (small preset, pixel goals, one
    process, environments in this process, torch on one thread) in frames per CPU-second
    of the process (one core), and per second of wall time (``steps_per_s`` of metrics.csv).

All times are CPU time of this one-threaded process, so the figures are per core even on
a shared, loaded machine. BC's frames are rendered once and re-used by later epochs
(``--bc-cache-frames``); DAgger renders every frame it plays, queries the expert and, with
the defaults, trains on each frame about ``updates × batch / episodes`` = 4 times.

    OMP_NUM_THREADS=1 python benchmarks/dagger_speed.py [--data DIR] [--frames 3000] [--poses 200]

Without ``--data`` it builds a small goTo dataset from the first scenes of
manifests/train.txt in a temporary folder (as ``env_speed.py``).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np



def expert_costs(data: Path, poses: int) -> None:
    from a2data.agent import quaternion_to_yaw
    from a2data.expert import ExpertConfig, follow_path
    from a2data.expert_query import CellGraph, ExpertQuery
    from a2data.navmap import NavMapConfig, build_navmaps
    from a2data.paths import PathConfig, PathFinder
    from a2data.reader import config_from_json, open_dataset
    from a2data.scenes import load_scene

    dataset = open_dataset(data).filter(action="goTo")
    settings = dataset.settings("goTo")
    expert_config = config_from_json(ExpertConfig, settings.get("expert", {}))
    rng = np.random.default_rng(0)
    graph_s, field_s, query_s, replan_s, queries, replans, episodes = 0.0, 0.0, 0.0, 0.0, 0, 0, 0
    for scene_id in sorted({k[0] for k in dataset.keys()}):
        scene = load_scene(dataset.scene_uri(scene_id))
        navmaps = {m.level: m for m in build_navmaps(scene, dataset.agent, config_from_json(NavMapConfig, settings.get("navmap", {})))}
        keys = [k for k in sorted(dataset.keys()) if k[0] == scene_id]
        level = dataset.record(*keys[0]).level
        navmap = navmaps[level]
        started = time.process_time()
        graph = CellGraph(navmap)
        graph_s += time.process_time() - started
        finder = PathFinder(navmap, config_from_json(PathConfig, settings.get("paths", {})))
        for key in keys:
            record = dataset.record(*key)
            if record.level != level:
                continue
            goal = np.asarray(record.goal_position, np.float64)[[0, 2]]
            goal_yaw = float(quaternion_to_yaw(record.goal_rotation))
            started = time.process_time()
            query = ExpertQuery.build(graph, goal, goal_yaw, dataset.agent, expert_config)
            field_s += time.process_time() - started
            episodes += 1
            cells = np.argwhere(navmap.islands == navmap.island_of(goal[None])[0])
            points = navmap.cells_to_xz(cells[rng.integers(len(cells), size=max(poses // len(keys), 1))])
            yaws = rng.uniform(-math.pi, math.pi, len(points))
            started = time.process_time()
            for p, yaw in zip(points, yaws):
                query.action(p, yaw)
            query_s += time.process_time() - started
            queries += len(points)
            started = time.process_time()
            for p, yaw in zip(points[:5], yaws[:5]):
                path = finder.shortest_path(p, goal)
                if path is not None:
                    follow_path(navmap, finder, path, yaw, goal_yaw, dataset.agent, expert_config)
            replan_s += time.process_time() - started
            replans += len(points[:5])
    print(f"expert query: {1e3 * query_s / queries:.3f} ms per pose ({queries} poses); distance field "
          f"{1e3 * field_s / episodes:.1f} ms per episode ({episodes}); cell graph {1e3 * graph_s:.0f} ms per map; "
          f"re-running the follower instead: {1e3 * replan_s / replans:.1f} ms per pose ({replans} poses)")


def training_rate(data: Path, out: Path, algo: str, frames: int) -> float:
    from a2train.cli import main

    run = out / algo
    extra = ["--dagger-episodes", "4", "--dagger-updates", "4"] if algo == "dagger" else []
    assert main(["finetune", "--data", str(data), "--action", "goTo", "--algo", algo, "--goal-source", "pixels",
                 "--total-steps", str(frames), "--bc-batch-episodes", "4", "--num-envs", "2", "--in-process-envs",
                 "--no-augment", "--no-progress", "--device", "cpu", "--checkpoint-interval", "100000",
                 "--out", str(run), *extra]) == 0
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    return float(rows[-1]["steps_per_s"])


def cpu_seconds() -> float:
    now = os.times()
    return now.user + now.system


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--frames", type=int, default=3000, help="frames each training run trains on")
    parser.add_argument("--poses", type=int, default=200, help="random poses per scene for the expert query")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(1)
    from env_speed import build_dataset

    with tempfile.TemporaryDirectory() as tmp:
        data = args.data or build_dataset(Path(tmp), args.scenes)
        expert_costs(data, args.poses)
        for algo in ("bc", "dagger"):
            started = cpu_seconds()
            wall_rate = training_rate(data, Path(tmp), algo, args.frames)
            cpu = cpu_seconds() - started
            print(f"{algo}: {args.frames / cpu:.0f} frames per CPU-second (one core; {wall_rate:.0f} frames/s of wall "
                  f"time on this machine), small preset, 64 px, one process, start-up included")


if __name__ == "__main__":
    main()
