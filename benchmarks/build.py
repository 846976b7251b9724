"""Episode sampling speed, against the render bound, and whole-build scaling and memory.

    python benchmarks/build.py [--houses 4] [--episodes 100] [--passes 3] [--scaling-houses 10]
                               [--repeats 2] [--procthor DIR]

1. Per core (the process pinned to one CPU): loading the compiled (numba) path, expert,
   shading and PNG loops, once per process (a first run compiles them, ~6 CPU-s, and says so); scene
   preparation per house (load, maps, entrances, path graphs, renderer); the **render
   bound** — goal-view renders plus PNG encodes per second at random navigable poses, the
   floor of one episode — then each action's episodes/s (proposals, paths, goal views, PNG, expert) and its
   ratio to that bound, all in the same run. ``--passes`` times the very same renders and
   episodes again, interleaved: the best pass is the code's own speed (on a shared machine
   its neighbours only ever add time), the median what one pass sees; each ratio divides by
   the bound's same statistic.
2. Whole ``a2data build`` (goPast) with 1 and 2 workers on the same manifest, run
   alternately ``--repeats`` times, each in a fresh process as the command runs, with the
   load average around each run and (with psutil) the CPU seconds of all the build's
   processes: extra CPU with 2 workers is work done again per worker or in the pool's start.
   Beside them, the machine's own **ceiling**: two independent 1-worker builds of half the
   houses each (even and odd seeds), started at once and sharing nothing; the 1-worker
   build's time over the slower of the two is the most any pool could get here, with the
   imports and scene preparations of each process, the imbalance of the halves and the two
   cores slowing each other down all in it. And the serial part: the seconds the 1-worker
   build spends importing before its first scene (numba and the compiled loops, scipy),
   paid once by any build, and the speed-up that leaves possible (Amdahl).
3. Peak RSS of a one-worker build process on a 12-room two-storey generated house and
   on the largest ProcTHOR house (by floor area) in ``--procthor``.

Both rates are printed per CPU-second of this process and per wall-second: on a shared
machine the CPU-second figure is the one that compares across runs.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from a2data.build import BuildConfig, build
from a2data.images import encode_png
from a2data.sampling import ACTIONS, prepare_scene, sample_episodes
from a2data.scenes import load_scene

TWO_STOREY = "procedural:2100?rooms=12&floors=2"
"""The 12-room two-storey house of the memory figure."""


class Clock:
    """Wall and CPU seconds of this process since construction."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def elapsed(self) -> tuple[float, float]:
        return time.perf_counter() - self.wall, time.process_time() - self.cpu


def bound_poses(contexts, renders_per_house: int) -> list:
    """Random navigable goal-view poses, ``renders_per_house`` per house: (context, feet, yaw)."""
    poses = []
    for i, context in enumerate(contexts):
        rng = np.random.default_rng(i)
        for _ in range(renders_per_house):
            level = context.levels[int(rng.integers(len(context.levels)))]
            cell = level.cells[rng.integers(len(level.cells))]
            xz = level.navmap.cells_to_xz(cell)
            y = float(level.navmap.height_at(xz[None])[0])
            poses.append((context, np.array([xz[0], y, xz[1]]), float(rng.uniform(-np.pi, np.pi))))
    return poses


def render_bound(poses) -> tuple[float, float]:
    """Goal-view renders + PNG encodes per (CPU, wall) second at ``poses``, the way the
    samplers render an accepted goal view (every ray traced, shaded, no depth or object-id
    image)."""
    clock = Clock()
    for context, position, yaw in poses:
        encode_png(context.renderer.trace_agent(position, yaw).rgb())
    wall, cpu = clock.elapsed()
    return len(poses) / cpu, len(poses) / wall


def sample_all(contexts, action: str, episodes: int) -> tuple[float, float, float]:
    """(episodes per CPU-s, per s, proposals per episode) of ``action`` over ``contexts``."""
    clock = Clock()
    made = rejected = 0
    for i, context in enumerate(contexts):
        records, stats = sample_episodes(context, action, episodes, 0, seed=i)
        made += len(records)
        rejected += sum(stats.values())
    wall, cpu = clock.elapsed()
    return made / cpu, made / wall, (made + rejected) / made


def per_core(houses: int, episodes: int, renders_per_house: int, passes: int, first_seed: int = 2000) -> None:
    print(f"per core, {houses} generated houses (procedural:{first_seed}…) × {episodes} episodes per action, {passes} passes "
          f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")
    clock = Clock()
    from a2data import lineofsight, pngrows, pursuit, shade  # what the build's parent imports before its workers fork

    wall, cpu = clock.elapsed()
    entry_points = (lineofsight.segments_free, lineofsight.start_costs, lineofsight.first_free, pursuit.point_at,
                    pursuit.follow, shade.shade_unlit, pngrows.filter_rows)
    compiled = sum(sum(f.stats.cache_misses.values()) for f in entry_points)
    how = f"compiled now: no cache of {compiled} of them yet" if compiled else "loaded from the cache"
    print(f"  compiled path, expert, shading and PNG loops (numba import + JIT start-up, {how}): "
          f"{cpu:.2f} CPU-s, {wall:.2f} s once per build (before the workers fork)")
    from a2data.executors import preload

    clock = Clock()
    preload()  # the rest of what the parent imports before its workers fork
    wall, cpu = clock.elapsed()
    print(f"  the other imports before the workers fork (scipy.ndimage): "
          f"{cpu:.2f} CPU-s, {wall:.2f} s once per build")
    contexts, prepare = [], []
    for seed in range(first_seed, first_seed + houses):
        clock = Clock()
        contexts.append(prepare_scene(load_scene(f"procedural:{seed}")))
        prepare.append(clock.elapsed())
    wall, cpu = np.mean(prepare, axis=0)
    print(f"  scene preparation (load + navmaps + entrances + path graphs + renderer): "
          f"{cpu:.2f} CPU-s, {wall:.2f} s per house (once per scene per worker)")
    # Every pass times the same renders and the same episodes (same seeds), so the passes
    # differ only by what the machine does beside them: the best pass is the code's own
    # speed (timeit's convention), the median what a run of it sees here.
    poses = bound_poses(contexts, renders_per_house)
    bound, rates, proposals = [], {action: [] for action in ACTIONS}, {}
    for _ in range(passes):
        bound.append(render_bound(poses))
        for action in ACTIONS:
            per_cpu, per_wall, proposals[action] = sample_all(contexts, action, episodes)
            rates[action].append((per_cpu, per_wall))
    bound = np.array(bound)
    best_bound, median_bound = bound[:, 0].max(), np.median(bound[:, 0])
    print(f"  render bound (goal-view render + PNG encode): {best_bound:.0f} per CPU-s best, "
          f"{median_bound:.0f} median, {np.median(bound[:, 1]):.0f} per s median")
    print(f"  {'action':<10}{'ep/CPU-s':>10}{'÷ bound':>9}{'median':>8}{'÷ bound':>9}{'ep/s':>8}{'proposals/ep':>14}"
          f"   (best pass, then median; ÷ the same statistic of the bound)")
    for action in ACTIONS:
        r = np.array(rates[action])
        best, median = r[:, 0].max(), np.median(r[:, 0])
        print(f"  {action:<10}{best:>10.1f}{best / best_bound:>9.2f}{median:>8.1f}{median / median_bound:>9.2f}"
              f"{np.median(r[:, 1]):>8.1f}{proposals[action]:>14.2f}")


def tree_cpu() -> float | None:
    """CPU seconds of this process, its waited-for children and its live children with
    theirs (the forkserver holds the pool workers' times); None without psutil."""
    try:
        import psutil
    except ImportError:
        return None
    usage = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    total = sum(u.ru_utime + u.ru_stime for u in usage)
    for child in psutil.Process().children(recursive=True):
        try:
            times = child.cpu_times()
        except psutil.Error:
            continue
        total += times.user + times.system + times.children_user + times.children_system
    return total


def one_build(workers: int, manifest: Path, out: Path, episodes: int) -> None:
    """``--one-build``: one goPast build of the manifest, then its wall seconds and the CPU
    seconds of all its processes as JSON (run by :func:`scaling` in a fresh process)."""
    from a2data.executors import preload

    clock, cpu_before = Clock(), tree_cpu()
    # What any build imports before its first episode, first and timed on its own: the pool
    # imports it before it forks, a 1-worker build on its first scene, path and shard.
    preload()
    imports, _ = clock.elapsed()
    build(BuildConfig("goPast", manifest, out, episodes_per_scene=episodes, shard_size=max(episodes // 2, 1),
                      workers=workers, progress=False), log=lambda *_: None)
    wall, _ = clock.elapsed()
    cpu_after = tree_cpu()
    print(json.dumps({"wall": wall, "imports": imports, "cpu": None if cpu_before is None else cpu_after - cpu_before}))


def scaling(houses: int, episodes: int, repeats: int) -> None:
    """Each build runs in a fresh process, as ``a2data build`` does: this one has made Embree
    scenes by now, and the pool of such a process starts its workers another way
    (:func:`a2data.executors.start_method`)."""
    from a2data import pursuit  # noqa: F401 — a checkout's first use compiles the loops: not in the timed builds

    tmp = Path(tempfile.mkdtemp())
    seeds = list(range(3000, 3000 + houses))
    manifest = tmp / "m.txt"
    manifest.write_text("\n".join(f"procedural:{s}" for s in seeds))
    halves = [tmp / "even.txt", tmp / "odd.txt"]  # the ceiling's two independent builds
    for half, part in zip(halves, (seeds[0::2], seeds[1::2])):
        half.write_text("\n".join(f"procedural:{s}" for s in part))
    print(f"whole build, goPast, {houses} houses × {episodes} episodes, shards of {max(episodes // 2, 1)}")

    def launch(workers: int, scenes: Path, out: Path) -> subprocess.Popen:
        shutil.rmtree(out, ignore_errors=True)
        command = [sys.executable, __file__, "--one-build", str(workers), str(scenes), str(out), str(episodes)]
        return subprocess.Popen(command, stdout=subprocess.PIPE, text=True)

    def result(process: subprocess.Popen) -> dict:
        stdout, _ = process.communicate()
        if process.returncode != 0:
            raise RuntimeError(f"a timed build failed (exit {process.returncode})")
        return json.loads(stdout)

    speedups, ceilings = [], []
    for repeat in range(repeats):
        seconds, imports = {}, {}
        for workers in (1, 2):
            load_before = os.getloadavg()[0]
            run = result(launch(workers, manifest, tmp / f"w{workers}"))
            wall = run["wall"]
            cpu = "" if run["cpu"] is None else f", {run['cpu']:.1f} CPU-s in all its processes"
            seconds[workers], imports[workers] = wall, run["imports"]
            print(f"  run {repeat + 1}, {workers} worker(s): {wall:.1f} s, {houses * episodes / wall:.1f} ep/s{cpu} "
                  f"(load average {load_before:.1f} → {os.getloadavg()[0]:.1f})")
        # the machine's own ceiling: two 1-worker builds of half the houses each, at once, nothing shared
        pair = [launch(1, half, tmp / f"half{i}") for i, half in enumerate(halves)]
        walls = [result(p)["wall"] for p in pair]
        speedups.append(seconds[1] / seconds[2])
        ceilings.append(seconds[1] / max(walls))
        serial = imports[1]
        print(f"  run {repeat + 1}: the 1-worker build spent {serial:.2f} s importing before its first scene, which no "
              f"pool shares out: 2 workers can do at most {seconds[1] / (serial + (seconds[1] - serial) / 2):.2f}× "
              f"(Amdahl)")
        print(f"  run {repeat + 1}, two independent 1-worker builds of {len(seeds[0::2])} + {len(seeds[1::2])} houses "
              f"at once: {walls[0]:.1f} s and {walls[1]:.1f} s")
        print(f"  run {repeat + 1}: speed-up 1 → 2 workers {speedups[-1]:.2f}×; ceiling (1 worker ÷ the pair) "
              f"{ceilings[-1]:.2f}×; the pool gets {speedups[-1] / ceilings[-1]:.0%} of it")
    print(f"  speed-up: {', '.join(f'{s:.2f}×' for s in speedups)}; ceiling: {', '.join(f'{c:.2f}×' for c in ceilings)} "
          f"(cores available: {len(os.sched_getaffinity(0))})")
    shutil.rmtree(tmp)


def largest_procthor(folder: Path) -> Path | None:
    """The house JSON with the largest total room floor area (shoelace over floorPolygon)."""
    best, best_area = None, -1.0
    for path in sorted(folder.glob("*.json")):
        area = 0.0
        for room in json.loads(path.read_text()).get("rooms", []):
            poly = np.array([[p["x"], p["z"]] for p in room.get("floorPolygon", [])], dtype=np.float64).reshape(-1, 2)
            if len(poly) >= 3:
                x, z = poly[:, 0], poly[:, 1]
                area += abs(float(np.dot(x, np.roll(z, -1)) - np.dot(z, np.roll(x, -1)))) / 2
        if area > best_area:
            best, best_area = path, area
    return best


_LAUNCHER = (
    "import os, subprocess, sys\n"
    "process = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL)\n"
    "_, status, usage = os.wait4(process.pid, 0)\n"
    "print(status, usage.ru_maxrss)\n"
)
"""Runs a command and prints its exit status and peak RSS (KiB). A child's peak RSS counts
the pages of the process it was forked from, so the build is started from this small
launcher rather than from the benchmark, which holds prepared scenes by then."""


def peak_rss(uri: str, episodes: int) -> float:
    """Peak RSS (MiB) of a one-worker ``a2data build`` (goPast) of one scene, in a fresh process."""
    with tempfile.TemporaryDirectory() as tmp:
        manifest = Path(tmp) / "m.txt"
        manifest.write_text(uri + "\n")
        command = [sys.executable, "-m", "a2data.cli", "build", "--action", "goPast", "--scenes", str(manifest),
                   "--out", str(Path(tmp) / "ds"), "--episodes-per-scene", str(episodes), "--workers", "1", "--no-progress"]
        output = subprocess.run([sys.executable, "-c", _LAUNCHER, *command], capture_output=True, text=True, check=True)
        status, kib = map(int, output.stdout.split())
        if status != 0:
            raise RuntimeError(f"build of {uri} failed (status {status})")
    return kib / 1024


def memory(episodes: int, procthor: Path) -> None:
    print(f"peak RSS of a one-worker build process (goPast, {episodes} episodes):")
    scenes = [("12-room two-storey generated house", TWO_STOREY)]
    house = largest_procthor(procthor) if procthor.is_dir() else None
    if house is not None:
        scenes.append((f"largest ProcTHOR house ({house.name})", f"procthor:{house}"))
    else:
        print(f"  (no ProcTHOR houses in {procthor})")
    for name, uri in scenes:
        print(f"  {name}: {peak_rss(uri, episodes):.0f} MiB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--houses", type=int, default=4, help="houses of the per-core figures")
    parser.add_argument("--house-seed", type=int, default=2000,
                        help="seed of the first generated house of the per-core figures (procedural:<seed>, …)")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per house and action")
    parser.add_argument("--renders", type=int, default=100, help="renders per house of the render bound")
    parser.add_argument("--passes", type=int, default=3,
                        help="passes over the same renders and episodes of the per-core figures (best and median)")
    parser.add_argument("--scaling-houses", type=int, default=10, help="houses of the 1 → 2 worker build")
    parser.add_argument("--repeats", type=int, default=2, help="alternating 1- and 2-worker builds")
    parser.add_argument("--procthor", type=Path, default=Path(__file__).resolve().parents[1].parent / "shared/data/procthor",
                        help="folder of ProcTHOR house JSONs (default: ../shared/data/procthor beside the repository)")
    parser.add_argument("--skip", nargs="*", default=[], choices=["per-core", "scaling", "memory"])
    parser.add_argument("--one-build", nargs=4, metavar=("WORKERS", "MANIFEST", "OUT", "EPISODES"),
                        help=argparse.SUPPRESS)  # one run of the scaling figure, in its own process
    args = parser.parse_args()
    if args.one_build:
        workers, manifest, out, episodes = args.one_build
        one_build(int(workers), Path(manifest), Path(out), int(episodes))
        return
    if "per-core" not in args.skip:
        cores = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cores[0]})  # the per-core figures use one core
        per_core(args.houses, args.episodes, args.renders, args.passes, args.house_seed)
        os.sched_setaffinity(0, set(cores))
    if "scaling" not in args.skip:
        scaling(args.scaling_houses, args.episodes, args.repeats)
    if "memory" not in args.skip:
        memory(args.episodes, args.procthor)


if __name__ == "__main__":
    main()
