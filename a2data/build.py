"""``a2data build``: scenes of a manifest → action-specific episodes → Parquet shards.

One task per (scene, action, shard). Each task's randomness comes from
``derive_seed(seed, scene_id, action, shard_index)``, so the shards are byte-identical
whatever the executor, the number of workers or the order tasks finish in. Shards
are written atomically; ``meta/shards.parquet`` is rewritten as shards complete, so
a killed build resumes (``--resume``) from the shards it finished.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
import traceback
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .agent import AgentConfig
from .cache import LRUCache
from .entrances import EntranceConfig
from .errors import A2DataError, DatasetError, InputError
from .expert import ExpertConfig
from .navmap import NavMapConfig
from .paths import PathConfig
from .render import RenderConfig
from .sampling import SamplingConfig, SceneContext, check_action, eligibility_problem, prepare_scene, sample_episodes
from .scenes import SceneURI, load_scene, read_manifest
from .seeds import derive_seed
from .shards import (
    DatasetLayout,
    read_info,
    read_scenes_table,
    read_shards_table,
    verify_shard_against,
    write_info,
    write_scenes_table,
    write_shard,
    write_shards_table,
)

EXECUTORS = ("local", "ray")


@dataclass(frozen=True)
class BuildConfig:
    """Everything ``a2data build`` does; the CLI parses into this."""

    action: str
    """One of goTo, goPast, goInto, goThrough, exit."""
    scenes: Path
    """Manifest of scene URIs (one per line)."""
    out: Path = Path("a2nav-dataset")
    """Dataset directory (created; other actions already in it are kept)."""
    episodes_per_scene: int = 200
    """Episodes per scene and action (the paper collects 9,000)."""
    shard_size: int = 100
    """Episodes per shard file; also the unit of work and of resuming."""
    workers: int = 0
    """Worker processes (local executor); 0 = one per CPU core."""
    seed: int = 0
    """Global seed; task seeds derive from it, the scene id, the action and the shard index."""
    resume: bool = False
    """Keep complete, intact shards of an earlier run with the same settings; redo the rest."""
    overwrite: bool = False
    """Replace this action's shards if the dataset already has them."""
    executor: str = "local"
    """``local`` (process pool) or ``ray``."""
    ray_address: str | None = None
    """Ray cluster address (``auto`` for a running cluster); None starts a local Ray."""
    data_root: Path | None = None
    """Folder relative manifest entries resolve against (default: the manifest's folder)."""
    progress: bool = True
    """Show a progress bar."""
    agent: AgentConfig = field(default_factory=AgentConfig)
    navmap: NavMapConfig = field(default_factory=NavMapConfig)
    entrances: EntranceConfig = field(default_factory=EntranceConfig)
    paths: PathConfig = field(default_factory=PathConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)

    def __post_init__(self) -> None:
        check_action(self.action)
        if self.episodes_per_scene < 1:
            raise InputError(f"--episodes-per-scene must be >= 1, got {self.episodes_per_scene}")
        if self.shard_size < 1:
            raise InputError(f"--shard-size must be >= 1, got {self.shard_size}")
        if self.workers < 0:
            raise InputError(f"--workers must be >= 0, got {self.workers}")
        if self.executor not in EXECUTORS:
            raise InputError(f"--executor must be one of {', '.join(EXECUTORS)}, got {self.executor!r}")
        if self.resume and self.overwrite:
            raise InputError("--resume and --overwrite exclude each other")

    @property
    def num_workers(self) -> int:
        return self.workers or os.cpu_count() or 1

    def sampling_settings(self) -> dict:
        """What decides the episodes (recorded in info.json, compared on resume), as JSON types."""
        return json.loads(json.dumps({
            "episodes_per_scene": self.episodes_per_scene,
            "shard_size": self.shard_size,
            "seed": self.seed,
            "navmap": asdict(self.navmap),
            "entrances": asdict(self.entrances),
            "paths": asdict(self.paths),
            "render": asdict(self.render),
            "sampling": asdict(self.sampling),
            "expert": asdict(self.expert),
        }))


@dataclass(frozen=True)
class ShardTask:
    uri: SceneURI
    scene_id: str
    action: str
    shard_index: int
    first_episode_id: int
    count: int
    seed: int


@dataclass(frozen=True)
class ShardResult:
    task: ShardTask
    status: str
    """ok, failed or skipped."""
    error: str = ""
    row: dict | None = None
    rejections: dict = field(default_factory=dict)
    scene: dict = field(default_factory=dict)
    """source, navigable_area_m2, num_regions, num_entrances, regions_inferred (when the scene loaded)."""
    seconds: float = 0.0


def plan_tasks(config: BuildConfig, uris: list[SceneURI]) -> list[ShardTask]:
    tasks = []
    for uri in uris:
        for index, first in enumerate(range(0, config.episodes_per_scene, config.shard_size)):
            count = min(config.shard_size, config.episodes_per_scene - first)
            seed = derive_seed(config.seed, uri.scene_id, config.action, index)
            tasks.append(ShardTask(uri, uri.scene_id, config.action, index, first, count, seed))
    return tasks


# --------------------------------------------------------------------------------------
# Worker side
# --------------------------------------------------------------------------------------

_CONTEXT_CACHE_SIZE = 2
"""Prepared scenes a worker keeps: its tasks come scene by scene, so two cover a change of scene."""
_CONTEXTS: LRUCache[str, SceneContext] = LRUCache(_CONTEXT_CACHE_SIZE)
_PROGRESS = None  # queue of accepted-episode counts, set in pool workers


def _init_worker(queue) -> None:
    import cv2

    global _PROGRESS
    _PROGRESS = queue
    cv2.setNumThreads(1)  # one core per worker: the pool is the parallelism


def _context(task: ShardTask, config: BuildConfig):
    def prepare() -> SceneContext:
        c = config
        return prepare_scene(load_scene(task.uri), c.agent, c.navmap, c.entrances, c.paths, c.render, c.sampling)

    return _CONTEXTS.get_or_make(task.uri.text, prepare)


def run_task(task: ShardTask, config: BuildConfig, out: Path, progress=None) -> ShardResult:
    """Sample and write one shard; ``progress(n)`` is told of accepted episodes.
    Never raises: failures come back as results."""
    started = time.perf_counter()
    scene_info: dict = {}
    try:
        context = _context(task, config)
        scene_info = {
            "source": context.scene.source,
            "navigable_area_m2": round(context.navigable_area, 3),
            "num_regions": len(context.scene.regions),
            "num_entrances": len(context.entrances),
            "regions_inferred": bool(context.scene.metadata.get("regions_inferred", False)),
        }
        problem = eligibility_problem(context, task.action)
        if problem is not None:
            return ShardResult(task, "skipped", problem, scene=scene_info, seconds=time.perf_counter() - started)
        records, rejections = sample_episodes(
            context, task.action, task.count, task.first_episode_id, task.seed, config.sampling, config.expert, progress
        )
        layout = DatasetLayout(out)
        info = write_shard(layout.shard_path(task.action, task.scene_id, task.shard_index), records)
        row = info.as_row(layout, task.action, task.scene_id, task.shard_index, task.seed, rejections)
        return ShardResult(task, "ok", row=row, rejections=dict(rejections), scene=scene_info,
                           seconds=time.perf_counter() - started)
    except (A2DataError, OSError) as error:
        message = str(error)
    except Exception as error:  # a bug: keep the traceback's last line for the record
        message = f"{type(error).__name__}: {error} ({traceback.format_exc().strip().splitlines()[-3].strip()})"
    return ShardResult(task, "failed", message, scene=scene_info, seconds=time.perf_counter() - started)


# --------------------------------------------------------------------------------------
# Executors
# --------------------------------------------------------------------------------------


def _pool_job(tasks: list[ShardTask], config: BuildConfig, out: Path) -> list[ShardResult]:
    """Shards of one scene in one pool worker (the scene is prepared once), reporting
    accepted episodes through the shared queue."""
    queue = _PROGRESS
    return [run_task(task, config, out, queue.put if queue is not None else None) for task in tasks]


def _jobs(tasks: list[ShardTask], workers: int) -> list[list[ShardTask]]:
    """Group shards by scene when there are enough scenes to keep every worker busy,
    else one job per shard."""
    by_scene: dict[str, list[ShardTask]] = {}
    for task in tasks:
        by_scene.setdefault(task.scene_id, []).append(task)
    if len(by_scene) >= 2 * workers:
        return list(by_scene.values())
    return [[task] for task in tasks]


def _run_local(tasks, config: BuildConfig, out: Path, on_progress, on_result) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    if config.num_workers == 1:
        for task in tasks:
            on_result(run_task(task, config, out, on_progress))
        return
    # forkserver: workers fork from a clean server that imported a2data once (fast
    # start, no threads inherited from this process). trimesh and scipy.ndimage are
    # imported on a worker's first scene otherwise: once in the server, not per worker.
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["a2data.build", "trimesh", "scipy.ndimage"])
    queue = ctx.Queue()
    with ProcessPoolExecutor(config.num_workers, mp_context=ctx, initializer=_init_worker, initargs=(queue,)) as pool:
        pending = {pool.submit(_pool_job, job, config, out) for job in _jobs(tasks, config.num_workers)}
        while pending:
            done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            while not queue.empty():
                on_progress(queue.get())
            for future in done:
                for result in future.result():
                    on_result(result)
        while not queue.empty():
            on_progress(queue.get())


def _run_ray(tasks, config: BuildConfig, out: Path, on_progress, on_result) -> None:
    try:
        import ray
    except ImportError:
        raise InputError('--executor ray needs Ray: pip install "a2nav-toolkit[ray]"') from None
    started_here = not ray.is_initialized()
    if started_here:
        if config.ray_address:
            ray.init(address=config.ray_address, log_to_driver=False)
        else:
            ray.init(num_cpus=config.num_workers, log_to_driver=False, include_dashboard=False)
    try:
        remote = ray.remote(num_cpus=1)(run_task)
        config_ref = ray.put(config)
        pending = [remote.remote(task, config_ref, out) for task in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=0.5)
            for ref in done:
                result = ray.get(ref)
                on_progress(result.row["rows"] if result.row else 0)
                on_result(result)
    finally:
        if started_here:
            ray.shutdown()


# --------------------------------------------------------------------------------------
# Orchestration (main process): plan, resume, run, record metadata, summarise
# --------------------------------------------------------------------------------------


def _prepare_out(config: BuildConfig, layout: DatasetLayout) -> dict | None:
    """Check the output directory; returns its info.json (None for a new dataset)."""
    root = layout.root
    if root.exists() and not root.is_dir():
        raise InputError(f"--out {root}: exists and is not a directory")
    if not root.exists() or not any(root.iterdir()):
        return None
    if not layout.meta_dir.is_dir():
        raise DatasetError(f"--out {root}: not empty and not an a2data dataset (no meta/); choose another directory")
    info = read_info(layout) if layout.info_path.exists() else {}
    ours = info.get("actions", {}).get(config.action)
    has_shards = any((layout.data_dir / config.action).glob("*/shard-*.parquet"))
    if (ours or has_shards) and not (config.resume or config.overwrite):
        raise DatasetError(
            f"dataset at {root} already holds {config.action} episodes; pass --resume to continue that build "
            f"or --overwrite to replace them"
        )
    if info.get("agent") and info["agent"] != json.loads(json.dumps(asdict(config.agent))):
        raise DatasetError(f"dataset at {root} was built with another agent configuration; use another --out")
    if config.resume and ours and ours.get("settings") != config.sampling_settings():
        raise DatasetError(
            f"dataset at {root}: --resume needs the same settings as the earlier {config.action} build "
            f"(episodes per scene, shard size, seed and configs differ)"
        )
    return info


def build(config: BuildConfig, log=print) -> int:
    """Run a build; returns the exit code (0: all scenes ok or skipped, 1: some failed)."""
    started = time.perf_counter()
    uris = read_manifest(config.scenes, config.data_root)
    layout = DatasetLayout(Path(config.out))
    info = _prepare_out(config, layout) or {}
    if config.overwrite and layout.data_dir.joinpath(config.action).exists():
        shutil.rmtree(layout.data_dir / config.action)
    for stale in layout.stale_temp_files():
        stale.unlink()
    layout.meta_dir.mkdir(parents=True, exist_ok=True)

    tasks = plan_tasks(config, uris)
    old_shards = read_shards_table(layout, missing_ok=True)
    old_scenes = read_scenes_table(layout, missing_ok=True)
    other_shards = [r for r in old_shards if r["action"] != config.action]
    other_scenes = [r for r in old_scenes if r["action"] != config.action]
    by_key = {(t.scene_id, t.shard_index): t for t in tasks}
    kept: dict = {}
    if config.resume:
        for row in old_shards:
            task = by_key.get((row["scene_id"], row["shard_index"]))
            if row["action"] == config.action and task and row["seed"] == task.seed and row["rows"] == task.count:
                if not verify_shard_against(row, layout):
                    kept[(task.scene_id, task.shard_index)] = row
    # Files of this action no task will write (or re-write) again are stale.
    wanted = {layout.shard_path(t.action, t.scene_id, t.shard_index) for t in tasks}
    for path in sorted(layout.data_dir.joinpath(config.action).glob("*/shard-*.parquet")):
        if path not in wanted:
            path.unlink()
    todo = [t for t in tasks if (t.scene_id, t.shard_index) not in kept]

    actions_info = dict(info.get("actions", {}))
    actions_info[config.action] = {
        "manifest": str(Path(config.scenes).resolve()),
        "data_root": str(Path(config.data_root).resolve()) if config.data_root is not None else None,
        "settings": config.sampling_settings(),
        "complete": False,
    }
    base_info = {"agent": asdict(config.agent), "camera": {"intrinsics": config.agent.intrinsics().tolist()},
                 "actions": actions_info}
    write_info(layout, {**info, **base_info})

    results: list[ShardResult] = []
    shard_rows = dict(kept)
    last_flush = [0.0]

    def flush(force: bool = False) -> None:
        if force or time.monotonic() - last_flush[0] > 1.0:
            write_shards_table(layout, other_shards + list(shard_rows.values()))
            last_flush[0] = time.monotonic()

    total = sum(t.count for t in todo)
    bar = None
    if config.progress:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="ep", desc=f"{config.action}", dynamic_ncols=True, file=sys.stderr)

    def on_progress(n: int) -> None:
        if bar is not None and n:
            bar.update(n)

    def on_result(result: ShardResult) -> None:
        results.append(result)
        if result.row is not None:
            shard_rows[(result.task.scene_id, result.task.shard_index)] = result.row
            flush()
        if result.status == "failed" and bar is not None:
            bar.write(f"  {result.task.scene_id} shard {result.task.shard_index}: failed: {result.error}")

    log(
        f"a2data build: {config.action}, {len(uris)} scenes × {config.episodes_per_scene} episodes, "
        f"{len(tasks)} shards ({len(kept)} kept from an earlier run), "
        f"{config.executor} executor, {config.num_workers} worker(s) → {layout.root}"
    )
    try:
        if todo:
            runner = _run_ray if config.executor == "ray" else _run_local
            runner(todo, config, layout.root, on_progress, on_result)
    finally:
        if bar is not None:
            bar.close()
        flush(force=True)

    scene_rows = _scene_rows(config, uris, results, kept, old_scenes)
    write_scenes_table(layout, other_scenes + scene_rows)
    episodes = {r["scene_id"]: r["episodes"] for r in scene_rows}
    actions_info[config.action].update(
        complete=all(r["status"] != "failed" for r in scene_rows),
        episodes=int(sum(episodes.values())),
        scenes={s: {"status": r["status"], "episodes": r["episodes"]} for s, r in ((r["scene_id"], r) for r in scene_rows)},
    )
    all_shards = other_shards + list(shard_rows.values())
    totals = Counter()
    for row in all_shards:
        totals[row["action"]] += row["rows"]
    write_info(layout, {**info, **base_info, "actions": actions_info, "totals": dict(sorted(totals.items()))})
    return _summarise(config, scene_rows, results, time.perf_counter() - started, log)


def _scene_rows(config, uris, results, kept, old_scenes) -> list[dict]:
    old = {r["scene_id"]: r for r in old_scenes if r["action"] == config.action}
    by_scene: dict[str, list[ShardResult]] = {}
    for result in results:
        by_scene.setdefault(result.task.scene_id, []).append(result)
    rows = []
    for uri in uris:
        mine = sorted(by_scene.get(uri.scene_id, []), key=lambda r: r.task.shard_index)
        kept_rows = [row for (scene, _), row in kept.items() if scene == uri.scene_id]
        if not mine and uri.scene_id in old:
            rows.append(old[uri.scene_id])
            continue
        scene = next((r.scene for r in mine if r.scene), {})
        failed = [r for r in mine if r.status == "failed"]
        skipped = [r for r in mine if r.status == "skipped"]
        status = "failed" if failed else "skipped" if skipped else "ok"
        error = failed[0].error if failed else skipped[0].error if skipped else ""
        episodes = sum(r.row["rows"] for r in mine if r.row) + sum(row["rows"] for row in kept_rows)
        if not scene and uri.scene_id in old:
            scene = {k: old[uri.scene_id].get(k)
                     for k in ("source", "navigable_area_m2", "num_regions", "num_entrances", "regions_inferred")}
        rows.append(
            {
                "scene_id": uri.scene_id,
                "uri": uri.canonical,
                "source": scene.get("source") or uri.scheme,
                "action": config.action,
                "status": status,
                "error": error,
                "navigable_area_m2": scene.get("navigable_area_m2"),
                "num_regions": scene.get("num_regions"),
                "num_entrances": scene.get("num_entrances"),
                "regions_inferred": scene.get("regions_inferred"),
                "episodes": int(episodes),
            }
        )
    return rows


def _summarise(config, scene_rows, results, seconds, log) -> int:
    rejections = Counter()
    for result in results:
        rejections.update(result.rejections)
    episodes = sum(r["episodes"] for r in scene_rows)
    made = sum(r.row["rows"] for r in results if r.row)
    ok = [r for r in scene_rows if r["status"] == "ok"]
    failed = [r for r in scene_rows if r["status"] == "failed"]
    skipped = [r for r in scene_rows if r["status"] == "skipped"]
    per_scene = [r["episodes"] for r in ok]
    log(
        f"done in {seconds:.1f} s: {episodes} {config.action} episodes in {len(ok)} scenes "
        f"({made} sampled now, {made / max(seconds, 1e-9):.1f} episodes/s)"
    )
    if per_scene:
        log(f"  episodes per scene: min {min(per_scene)}, max {max(per_scene)}")
    if rejections:
        tried = made + sum(rejections.values())
        log("  rejections (`a2data build --help` explains each): "
            + ", ".join(f"{k} {v} ({100 * v / tried:.0f}%)" for k, v in rejections.most_common()))
    for row in skipped:
        log(f"  skipped {row['scene_id']}: {row['error']}")
    for row in failed:
        log(f"  FAILED {row['scene_id']}: {row['error']}")
    if ok:
        _next_steps(config, ok[0]["scene_id"], episodes, log)
    return 1 if failed else 0


def _next_steps(config: BuildConfig, scene_id: str, episodes: int, log) -> None:
    """The dataset's size on disk and the commands that look at it and prepare training."""
    import shlex

    from .humanize import format_bytes

    root = Path(config.out)
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    out = shlex.quote(str(config.out))
    log(f"  {out}: {format_bytes(size)} on disk")
    steps = [
        (f"a2data view {out} --scene {scene_id} --action {config.action} --limit 5",
         "look at episodes in Rerun (no display: --save ep.rrd)"),
        (f"a2data stats {out} --out stats/", "figures and a summary"),
        (f"a2data embed {out}", f"CLIP goal embeddings for a2train ({episodes} images; prints its estimate)"),
    ]
    width = max(len(command) for command, _ in steps)
    for i, (command, what) in enumerate(steps):
        log(f"  {'next:' if i == 0 else '     '} {command:<{width}}  # {what}")
