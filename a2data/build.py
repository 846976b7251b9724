"""``a2data build``: scenes of a manifest → action-specific episodes → Parquet shards.

One task per (scene, action, shard). Each task's randomness comes from
``derive_seed(seed, scene_id, action, shard_index)``, so the shards are byte-identical
whatever the executor, the number of workers or the order tasks finish in. Shards
are written atomically; ``meta/shards.parquet`` is rewritten as shards complete, so
a killed build resumes (``--resume``) from the shards it finished.
"""

from __future__ import annotations

import dataclasses
import errno
import itertools
import json
import math
import os
import signal
import sys
import threading
import time
import traceback
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from .agent import AgentConfig
from .cache import LRUCache
from .entrances import EntranceConfig
from .errors import A2DataError, DatasetError, InputError, OutputError
from .executors import probe_ray, run_local, run_ray
from .expert import ExpertConfig
from .navmap import NavMapConfig, keep_navmaps, scene_navmaps
from .outputs import refuse_links
from .paths import PathConfig
from .provenance import differences, environment
from .buildlock import LOCK_NAME, build_lock
from .buildsettings import MAX_EPISODES_PER_SCENE, MAX_SEED, MAX_SHARD_SIZE, recorded_settings_problems, with_defaults
from .render import RenderConfig
from .rooms import RoomLabelConfig, label_rooms_clip
from .sampling import SamplingConfig, SceneContext, check_action, eligibility_problem, prepare_scene, sample_episodes
from .scenes import SceneURI, load_scene, read_manifest, scene_input_digests
from .seeds import derive_seed
from .metadata import (
    ActionInfo,
    ChecksumError,
    DatasetInfo,
    read_dataset_info,
    read_scene_rows,
    read_shard_rows,
    shard_row_problems,
    to_json,
    write_tables,
)
from .shards import (
    SHARD_NAME_PATTERN,
    DatasetLayout,
    read_scenes_table,
    read_shards_table,
    verify_shard_against,
    write_shard,
)
from .vln import VLN_ACTION, VLNConfig, sample_vln_episodes, write_vln_shard
from .vln.chain import eligibility_problem as vln_eligibility_problem

EXECUTORS = ("local", "ray")
MAX_WORKERS = 1024
"""Most worker processes one build starts."""
MAX_TASKS = 1_000_000
"""Largest number of shard tasks one build plans (scenes × shards per scene)."""
MAX_ERROR_CHARS = 2000
"""Longest error message kept per shard."""
OUTPUT_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM)
"""Errors of the output folder (full, over quota, read-only, no permission), not of a scene."""
INTERRUPTED = 130
"""Exit code of a build stopped by Ctrl-C (128 + SIGINT)."""


@dataclass(frozen=True)
class BuildConfig:
    """Everything ``a2data build`` does; the CLI parses into this."""

    action: str
    """One of goTo, goPast, goInto, goThrough, exit, or vln (chains of them with instructions)."""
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
    ray_timeout_s: float = 60.0
    """Seconds Ray gets to start or answer at ``ray_address`` before the build gives up."""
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
    vln: VLNConfig = field(default_factory=VLNConfig)
    """Chains and instructions of ``--action vln`` (recorded in the settings of vln only)."""
    room_labels: RoomLabelConfig | None = None
    """``--room-labels clip``: inferred rooms (``?regions=infer``/``auto``) named by CLIP
    zero-shot classification of rendered views; None keeps them ``room``. Recorded in the
    settings only when set."""

    def __post_init__(self) -> None:
        if self.action != VLN_ACTION:
            check_action(self.action)
        if not 1 <= self.episodes_per_scene <= MAX_EPISODES_PER_SCENE:
            raise InputError(f"--episodes-per-scene must be in 1..{MAX_EPISODES_PER_SCENE:,}, got {self.episodes_per_scene}")
        if not 1 <= self.shard_size <= MAX_SHARD_SIZE:
            raise InputError(f"--shard-size must be in 1..{MAX_SHARD_SIZE:,}, got {self.shard_size}")
        if not (self.ray_timeout_s > 0 and math.isfinite(self.ray_timeout_s)):
            raise InputError(f"--ray-timeout must be a positive number of seconds, got {self.ray_timeout_s}")
        if not 0 <= self.workers <= MAX_WORKERS:
            raise InputError(f"--workers must be in 0..{MAX_WORKERS} (0 = one per core), got {self.workers}")
        if self.executor not in EXECUTORS:
            raise InputError(f"--executor must be one of {', '.join(EXECUTORS)}, got {self.executor!r}")
        if self.resume and self.overwrite:
            raise InputError("--resume and --overwrite exclude each other")

    @property
    def num_workers(self) -> int:
        return self.workers or os.cpu_count() or 1

    def sampling_settings(self) -> dict:
        """What decides the episodes (recorded in info.json, compared on resume), as JSON types."""
        return to_json({
            "episodes_per_scene": self.episodes_per_scene,
            "shard_size": self.shard_size,
            "seed": self.seed,
            "navmap": self.navmap,
            "entrances": self.entrances,
            "paths": self.paths,
            "render": self.render,
            "sampling": self.sampling,
            "expert": self.expert,
            **({"vln": self.vln} if self.action == VLN_ACTION else {}),
            **({"room_labels": self.room_labels} if self.room_labels is not None else {}),
        })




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
    output_error: bool = False
    """The shard could not be written (disk full, read-only): the build stops, the scene is not to blame."""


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
_CONTEXTS: LRUCache[tuple[str, str], SceneContext] = LRUCache(_CONTEXT_CACHE_SIZE)


def _context(task: ShardTask, config: BuildConfig):
    c = config
    settings = (c.agent, c.navmap, c.entrances, c.paths, c.render, c.sampling)

    def prepare() -> SceneContext:
        scene = load_scene(task.uri)
        if c.room_labels is not None and any(r.inferred for r in scene.regions):
            navmaps = scene_navmaps(scene, c.agent, c.navmap)  # the maps the rooms were inferred on
            scene = label_rooms_clip(scene, c.room_labels, navmaps)
            keep_navmaps(scene, c.agent, c.navmap, navmaps)  # labels do not change the maps
        return prepare_scene(scene, *settings)

    # keyed by the settings too: a second build in the same process (a notebook, a one-worker
    # build after another) with other map or sampling settings must not reuse this scene's maps
    return _CONTEXTS.get_or_make((task.uri.text, json.dumps(to_json((*settings, c.room_labels)), sort_keys=True)), prepare)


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
        vln = task.action == VLN_ACTION
        problem = vln_eligibility_problem(context, config.vln) if vln else eligibility_problem(context, task.action)
        if problem is not None:
            return ShardResult(task, "skipped", problem, scene=scene_info, seconds=time.perf_counter() - started)
        if vln:
            records, rejections = sample_vln_episodes(context, task.count, task.first_episode_id, task.seed,
                                                      config.sampling, config.vln, config.expert, progress)
        else:
            records, rejections = sample_episodes(
                context, task.action, task.count, task.first_episode_id, task.seed, config.sampling, config.expert,
                progress)
        layout = DatasetLayout(out)
        try:
            write = write_vln_shard if vln else write_shard
            info = write(layout.shard_path(task.action, task.scene_id, task.shard_index), records)
        except OSError as error:
            if error.errno not in OUTPUT_ERRNOS:
                raise
            return ShardResult(task, "failed", f"{error.strerror} ({layout.root})", scene=scene_info,
                               seconds=time.perf_counter() - started, output_error=True)
        row = info.as_row(layout, task.action, task.scene_id, task.shard_index, task.seed, rejections)
        return ShardResult(task, "ok", row=row, rejections=dict(rejections), scene=scene_info,
                           seconds=time.perf_counter() - started)
    except (A2DataError, OSError) as error:
        message = str(error)
    except Exception as error:  # a bug: keep the traceback's last line for the record
        message = f"{type(error).__name__}: {error} ({traceback.format_exc().strip().splitlines()[-3].strip()})"
    return ShardResult(task, "failed", message[:MAX_ERROR_CHARS], scene=scene_info, seconds=time.perf_counter() - started)


def failed_result(task: ShardTask, message: str) -> ShardResult:
    """The result of a task that could not run at all (its worker died, the build stopped)."""
    return ShardResult(task, "failed", message[:MAX_ERROR_CHARS])


def task_key(task: ShardTask) -> tuple[str, int]:
    return task.scene_id, task.shard_index


# --------------------------------------------------------------------------------------
# Executors
# --------------------------------------------------------------------------------------


def _jobs(tasks: list[ShardTask], workers: int) -> list[list[ShardTask]]:
    """Group shards by scene when there are enough scenes to keep every worker busy, else one
    job per shard, in lanes: scene k goes to lane ``k mod workers`` and the lanes take turns
    (lane 0's first shard, lane 1's first, …, lane 0's second, …). Workers take jobs in
    order as they free up, so with shards of similar cost worker k keeps to lane k and
    prepares only its scenes (in scene order, a worker would get shards of every scene)."""
    by_scene: dict[str, list[ShardTask]] = {}
    for task in tasks:
        by_scene.setdefault(task.scene_id, []).append(task)
    if len(by_scene) >= 2 * workers:
        return list(by_scene.values())
    lanes: list[list[ShardTask]] = [[] for _ in range(workers)]
    for k, shards in enumerate(by_scene.values()):
        lanes[k % workers].extend(shards)
    turns = itertools.zip_longest(*lanes)
    return [[task] for turn in turns for task in turn if task is not None]


def _run(todo: list[ShardTask], config: BuildConfig, out: Path, on_progress, on_result, stopping) -> None:
    if config.executor == "ray":
        run_ray(run_task, todo, config, out, on_progress, on_result, stopping)
    elif config.num_workers == 1:
        for task in todo:
            if stopping():
                return
            on_result(run_task(task, config, out, on_progress))
    else:
        run_local(run_task, _jobs(todo, config.num_workers), config, out, on_progress, on_result, task_key, failed_result,
                  stopping)


# --------------------------------------------------------------------------------------
# Orchestration (main process): lock, plan, resume, run, record metadata, summarise
# --------------------------------------------------------------------------------------


@contextmanager
def _ctrl_c():
    """First Ctrl-C: ``KeyboardInterrupt`` (the build stops and records what it has);
    a second one exits at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def second(signum, frame) -> None:
        os.write(2, b"\na2data build: interrupted again, exiting now\n")
        os._exit(INTERRUPTED)

    def first(signum, frame) -> None:
        signal.signal(signal.SIGINT, second)
        os.write(2, b"\na2data build: interrupted: stopping, keeping finished shards (Ctrl-C again to exit at once)\n")
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, first)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class _Meta:
    """The dataset's meta files as this build keeps them; every write failure is an :class:`OutputError`."""

    def __init__(self, layout: DatasetLayout, info: DatasetInfo):
        self.layout, self.info = layout, info

    def write(self, shard_rows=None, scene_rows=None) -> None:
        try:
            self.info = write_tables(self.layout, self.info, shard_rows, scene_rows)
        except OSError as error:
            raise OutputError(f"--out {self.layout.root}: cannot write {self.layout.meta_dir} ({error.strerror}); "
                              f"the files already there are intact: free space or fix permissions, then rerun "
                              f"with --resume") from None


def _settings_diff(old, new, prefix: str = "", removed_ok: bool = False) -> list[str]:
    """Dotted keys whose values differ between two settings dicts. ``removed_ok``: a key the
    old dict has and the new one lacks is a setting this version no longer has (configs read
    from JSON ignore it too), not a difference."""
    if isinstance(old, dict) and isinstance(new, dict):
        keys = sorted(set(new) if removed_ok else set(old) | set(new))
        return [d for k in keys for d in _settings_diff(old.get(k), new.get(k), f"{prefix}{k}.", removed_ok)]
    return [] if old == new else [f"{prefix.rstrip('.')} ({old!r} → {new!r})"]


def _input_digests(uris: list[SceneURI]) -> dict[str, dict[str, str]]:
    """scene id → {file: sha256} of each file-based scene's input files (generated houses have none)."""
    digests = {u.scene_id: scene_input_digests(u) for u in uris}
    return {scene: files for scene, files in digests.items() if files}


def _resume_problems(config: BuildConfig, ours: ActionInfo, uris: list[SceneURI], old_shards, old_scenes,
                     inputs: dict) -> list[str]:
    """What differs between the earlier build of this action and this one (empty: --resume may go on)."""
    problems = [f"setting {d}" for d in _settings_diff(with_defaults(ours.settings), config.sampling_settings(),
                                                       removed_ok=True)]
    # The CPU level is recorded, not compared: no result should depend on it (a2data.hitrefine).
    versions = differences({k: v for k, v in ours.environment.items() if k != "cpu"})
    if versions:
        problems.append(f"versions {'; '.join(versions)} (shards of two environments may differ in their bytes: "
                        f"install the recorded versions, as requirements/lock.txt pins them)")
    for scene_id, before in sorted(ours.inputs.items()):  # datasets older than this record have none to match
        now = inputs.get(scene_id, {})
        changed = sorted(set(before) | set(now), key=str)
        changed = [f for f in changed if before.get(f) != now.get(f)]
        if changed:
            problems.append(f"scene {scene_id}: input file {changed[0]} " + (
                "changed since the earlier build" if changed[0] in now and changed[0] in before else
                "is new" if changed[0] in now else "is gone") + (f" (+{len(changed) - 1} more)" if len(changed) > 1 else ""))
    recorded = dict(ours.uris) or {
        **{r["scene_id"]: None for r in old_shards if r["action"] == config.action},
        **{r["scene_id"]: r["uri"] for r in old_scenes if r["action"] == config.action},
    }
    now = {u.scene_id: u.canonical for u in uris}
    gone = sorted(set(recorded) - set(now))
    added = sorted(set(now) - set(recorded))
    moved = sorted(s for s in set(recorded) & set(now) if recorded[s] and recorded[s] != now[s])
    if gone:
        problems.append(f"scenes of the earlier build missing from {config.scenes}: {', '.join(gone[:10])}"
                        + (f" (+{len(gone) - 10} more)" if len(gone) > 10 else ""))
    if added:
        problems.append(f"scenes new in {config.scenes}: {', '.join(added[:10])}" + (f" (+{len(added) - 10} more)" if len(added) > 10 else ""))
    problems += [f"scene {s}: URI {recorded[s]} → {now[s]}" for s in moved[:10]]
    split = Path(config.scenes).stem
    if ours.manifest and ours.split != split:
        problems.append(f"split {ours.split!r} (manifest {ours.manifest}) → {split!r}")
    return problems


class _Earlier(NamedTuple):
    """What the output folder holds before the build: its info and meta rows (empty for a new dataset)."""

    info: DatasetInfo
    shards: list[dict]
    scenes: list[dict]
    shards_checked: bool
    """The shard rows were read through the checksum info.json records, and so checked row
    by row (:func:`a2data.metadata.read_shard_rows`); False: read past a stale checksum
    (:func:`_old_rows`), each row still to check."""


def _prepare_out(config: BuildConfig, layout: DatasetLayout, uris: list[SceneURI], inputs: dict) -> _Earlier:
    """Check the output folder against this build; returns what it holds."""
    root = layout.root
    if not layout.info_path.exists():
        if any(p.name != LOCK_NAME for p in layout.meta_dir.iterdir()) or any(root.glob(f"{layout.data_dir.name}/*")):
            raise DatasetError(f"--out {root}: holds files but no {layout.info_path.name}; not a dataset this build can "
                               f"add to: choose another directory")
        return _Earlier(DatasetInfo(), [], [], True)
    info = read_dataset_info(layout)
    ours = info.actions.get(config.action)
    has_shards = any(layout.data_dir.joinpath(config.action).glob("*/shard-*.parquet"))
    if (ours or has_shards) and not (config.resume or config.overwrite):
        raise DatasetError(
            f"dataset at {root} already holds {config.action} episodes; pass --resume to continue that build "
            f"or --overwrite to replace them"
        )
    if info.agent and info.agent != to_json(config.agent):
        raise DatasetError(f"dataset at {root} was built with another agent configuration "
                           f"({'; '.join(_settings_diff(info.agent, to_json(config.agent)))}); use another --out")
    old_shards, shards_checked = _old_rows(read_shard_rows, read_shards_table, layout, info, config)
    old_scenes, _ = _old_rows(read_scene_rows, read_scenes_table, layout, info, config)
    if config.resume and ours:
        problems = _resume_problems(config, ours, uris, old_shards, old_scenes, inputs)
        if problems:
            raise DatasetError(f"dataset at {root}: --resume needs the inputs of the earlier {config.action} build; "
                               f"these differ: " + "; ".join(problems) +
                               ". Nothing was changed: use --overwrite to replace that build, or another --out")
    return _Earlier(info, old_shards, old_scenes, shards_checked)


def _old_rows(checked, raw, layout: DatasetLayout, info: DatasetInfo, config: BuildConfig) -> tuple[list[dict], bool]:
    """Rows of a meta table, and whether ``checked`` read them (True) or ``raw``. A table whose
    checksum no longer matches (a build killed between writing it and info.json) is accepted
    only for this action's rows, which are re-checked shard by shard; rows of other actions
    would be copied on unchecked, so they must match."""
    try:
        return checked(layout, info, missing_ok=True), True
    except ChecksumError:
        rows = raw(layout, missing_ok=True)
        if not config.resume or any(r["action"] != config.action for r in rows):
            raise
        return rows, False


def _remove_action_shards(layout: DatasetLayout, action: str) -> int:
    """--overwrite: delete the shard files of ``action`` (and emptied folders), nothing else."""
    removed = 0
    folder = layout.data_dir / action
    for path in sorted(folder.glob("*/*")):
        if path.is_file() and SHARD_NAME_PATTERN.fullmatch(path.name):
            path.unlink()
            removed += 1
    for sub in sorted(folder.glob("*")):
        if sub.is_dir() and not any(sub.iterdir()):
            sub.rmdir()
    if folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()
    return removed


def _check_plan(config: BuildConfig, uris: list[SceneURI]) -> None:
    shards_per_scene = -(-config.episodes_per_scene // config.shard_size)
    if len(uris) * shards_per_scene > MAX_TASKS:
        raise InputError(f"{len(uris)} scenes × {shards_per_scene:,} shards is more than the {MAX_TASKS:,} tasks one "
                         f"build plans; raise --shard-size or split the manifest")


def build(config: BuildConfig, log=print) -> int:
    """Run a build; returns the exit code (0: all scenes ok or skipped, 1: some failed, 130: interrupted)."""
    started = time.perf_counter()
    uris = read_manifest(config.scenes, config.data_root)
    _check_plan(config, uris)
    layout = DatasetLayout(Path(config.out))
    if layout.root.exists() and not layout.root.is_dir():
        raise InputError(f"--out {layout.root}: exists and is not a directory")
    if layout.root.is_dir() and any(layout.root.iterdir()) and not layout.meta_dir.is_dir():
        raise DatasetError(f"--out {layout.root}: not empty and not an a2data dataset (no meta/); choose another directory")
    refuse_links(layout.root, "the dataset")  # before the lock file: meta/ itself may be the link
    probe_ray(config)
    with build_lock(layout), _ctrl_c():
        return _build(config, uris, layout, started, log)


def manifest_note(config: BuildConfig, info: DatasetInfo) -> str | None:
    """What a build from another manifest than the dataset's other actions does to the
    dataset, said before anything is written (None: same manifest, or no other action):
    a new split beside theirs (``export habitat`` then needs ``--split``), or the same
    split name from another file."""
    mine = Path(config.scenes).resolve()
    others = {a: Path(i.manifest) for a, i in sorted(info.actions.items())
              if a != config.action and i.manifest and Path(i.manifest) != mine}
    if not others:
        return None
    held = ", ".join(f"{a} from {m}" for a, m in others.items())
    split, theirs = mine.stem, sorted({m.stem for m in others.values()})
    effect = (f"the dataset gets split {split!r} beside {', '.join(map(repr, theirs))}: `a2data export habitat` and "
              f"`a2train eval` then need --split" if split not in theirs else
              f"its episodes join split {split!r}, which other actions took from another file")
    return (f"a2data build: note: {config.out} holds {held}; this {config.action} build reads {mine}, so "
            f"{effect} (to keep them apart, build into another --out)")


def _build(config: BuildConfig, uris: list[SceneURI], layout: DatasetLayout, started: float, log) -> int:
    inputs = _input_digests(uris)
    earlier = _prepare_out(config, layout, uris, inputs)
    note = manifest_note(config, earlier.info)
    if note is not None:
        log(note)
    _clear_out(config, layout)
    tasks = plan_tasks(config, uris)
    kept = _kept_shards(config, layout, tasks, earlier) if config.resume else {}
    _note_foreign_shards(config, layout, tasks, log)
    todo = [t for t in tasks if task_key(t) not in kept]
    action_info = ActionInfo(
        manifest=str(Path(config.scenes).resolve()),
        data_root=str(Path(config.data_root).resolve()) if config.data_root is not None else None,
        settings=config.sampling_settings(), complete=False, uris={u.scene_id: u.canonical for u in uris},
        environment=environment(),
        inputs=inputs,
    )
    meta = _Meta(layout, earlier.info.replace(
        agent=to_json(config.agent), camera={"intrinsics": config.agent.intrinsics().tolist()},
        actions={**earlier.info.actions, config.action: action_info},
    ))
    meta.write()
    other_shards = [r for r in earlier.shards if r["action"] != config.action]
    written = _ShardsWritten(config, meta, other_shards, kept, total=sum(t.count for t in todo))
    log(
        f"a2data build: {config.action}, {len(uris)} scenes × {config.episodes_per_scene} episodes, "
        f"{len(tasks)} shards ({len(kept)} kept from an earlier run), "
        f"{config.executor} executor, {config.num_workers} worker(s) → {layout.root}"
    )
    interrupted = written.run(todo, layout.root)
    scene_rows = _scene_rows(config, uris, written.results, kept, earlier.scenes)
    _record_action(config, meta, action_info, scene_rows, other_shards + list(written.rows.values()),
                   [r for r in earlier.scenes if r["action"] != config.action])
    code = _summarise(config, scene_rows, written.results, time.perf_counter() - started, log)
    if interrupted:
        log(f"interrupted: {len(written.rows)} of {len(tasks)} shards are written; rerun with --resume to finish")
        return INTERRUPTED
    return code


def _clear_out(config: BuildConfig, layout: DatasetLayout) -> None:
    """Remove what no build will finish: temporary files of killed builds and, with
    --overwrite, this action's earlier shards."""
    try:
        for stale in layout.stale_temp_files():  # safe: the lock says no other build writes here
            stale.unlink()
        if config.overwrite:
            _remove_action_shards(layout, config.action)
    except OSError as error:
        raise OutputError(f"--out {layout.root}: cannot write there ({error.strerror})") from None


def _kept_shards(config: BuildConfig, layout: DatasetLayout, tasks: list[ShardTask], earlier: "_Earlier") -> dict:
    """--resume: task key → shards-table row of each earlier shard this build keeps: one of
    its tasks (same seed and episode count) whose row is sound and whose file is intact."""
    by_key = {task_key(t): t for t in tasks}
    kept = {}
    for row in earlier.shards:
        task = by_key.get((row["scene_id"], row["shard_index"]))
        if row["action"] != config.action or not task or row["seed"] != task.seed or row["rows"] != task.count:
            continue
        # rows read through their recorded checksum were checked on reading
        if (earlier.shards_checked or not shard_row_problems(layout, row)) and not verify_shard_against(row, layout):
            kept[task_key(task)] = row
    return kept


def _note_foreign_shards(config: BuildConfig, layout: DatasetLayout, tasks: list[ShardTask], log) -> None:
    """Say which of this action's shard files no task writes (they stay; ``a2data verify`` lists them)."""
    wanted = {layout.shard_path(t.action, t.scene_id, t.shard_index) for t in tasks}
    foreign = [p for p in sorted(layout.data_dir.joinpath(config.action).glob("*/shard-*.parquet")) if p not in wanted]
    if foreign:
        log(f"  left in place: {len(foreign)} {config.action} shard file(s) no task of this build writes, e.g. "
            f"{layout.relative(foreign[0])} (a2data verify lists them)")


class _ShardsWritten:
    """The shards of a running build as the main process learns of them: the results, the
    shards-table rows (kept ones first), the progress bar, and the first error of the output
    folder, which stops the build. The table is rewritten at most once a second while shards
    come in, so a killed build resumes from nearly all it finished."""

    FLUSH_EVERY_S = 1.0

    def __init__(self, config: BuildConfig, meta: _Meta, other_shards: list[dict], kept: dict, total: int):
        self.config, self.meta, self.other_shards = config, meta, other_shards
        self.results: list[ShardResult] = []
        self.rows = dict(kept)
        self.output_errors: list[str] = []
        self._last_flush = 0.0
        self.bar = None
        if config.progress:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="ep", desc=f"{config.action}", dynamic_ncols=True, file=sys.stderr)

    def flush(self, force: bool = False) -> None:
        if force or time.monotonic() - self._last_flush > self.FLUSH_EVERY_S:
            self.meta.write(shard_rows=self.other_shards + list(self.rows.values()))
            self._last_flush = time.monotonic()

    def on_progress(self, n: int) -> None:
        if self.bar is not None and n:
            self.bar.update(n)

    def on_result(self, result: ShardResult) -> None:
        if result.output_error:
            self.output_errors.append(result.error)
            return
        self.results.append(result)
        if result.row is not None:
            self.rows[task_key(result.task)] = result.row
            self.flush()
        if result.status == "failed" and self.bar is not None:
            self.bar.write(f"  {result.task.scene_id} shard {result.task.shard_index}: failed: {result.error}")

    def run(self, todo: list[ShardTask], out: Path) -> bool:
        """Run ``todo`` and record every shard; returns whether Ctrl-C stopped it (the tasks
        it left count as failed). An output error raises :class:`OutputError` once the
        table holds every shard written."""
        interrupted = False
        try:
            if todo:
                _run(todo, self.config, out, self.on_progress, self.on_result, lambda: bool(self.output_errors))
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if self.bar is not None:
                self.bar.close()
        if self.output_errors:
            try:
                self.flush(force=True)
            except OutputError:
                pass
            raise OutputError(f"--out {out}: cannot write shards ({self.output_errors[0]}); the shards and meta "
                              f"files already there are intact: free space or fix permissions, then rerun with --resume")
        self.flush(force=True)
        if interrupted:
            finished = {task_key(r.task) for r in self.results}
            self.results += [failed_result(t, "interrupted before this shard was written; rerun with --resume")
                             for t in todo if task_key(t) not in finished]
        return interrupted


def _record_action(config: BuildConfig, meta: _Meta, action_info: ActionInfo, scene_rows: list[dict],
                   all_shards: list[dict], other_scenes: list[dict]) -> None:
    """The build's closing meta files: the action complete or not, its episodes per scene,
    the totals per action over every shard."""
    action_info = dataclasses.replace(
        action_info,
        complete=all(r["status"] != "failed" for r in scene_rows),
        episodes=int(sum({r["scene_id"]: r["episodes"] for r in scene_rows}.values())),
        scenes={r["scene_id"]: {"status": r["status"], "episodes": r["episodes"]} for r in scene_rows},
    )
    totals = Counter()
    for row in all_shards:
        totals[row["action"]] += row["rows"]
    meta.info = meta.info.replace(actions={**meta.info.actions, config.action: action_info}, totals=dict(sorted(totals.items())))
    meta.write(shard_rows=all_shards, scene_rows=other_scenes + scene_rows)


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
