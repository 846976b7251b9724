"""``a2data verify``: check every file and every row of a dataset against its metadata.

Files (against ``meta/shards.parquet``): each listed shard exists, has the recorded
sha256 and row count, a readable footer and the episode schema, and lives at the
path its (action, scene, index) gives; shard files on disk that are not listed,
temporary files of interrupted writes and symbolic links anywhere in the dataset
(no command writes through one) are problems too. Totals in
``meta/info.json`` and ``meta/scenes.parquet`` must match the shard rows.

Rows (vectorised per shard): ``scene_id``/``action`` are the shard's; episode ids
are dense per (scene, action) from 0 in shard order; rotations have unit length;
positions and path points are finite and inside the scene's bounds (the scene is
loaded from its ``meta/scenes.parquet`` URI once; procedural scenes regenerate);
the region id exists with its label; expert actions are in 0..3, end with STOP
and hold no earlier STOP; the path starts at ``start_position`` and ends at
``goal_position``; ``geodesic_distance`` is the path's length and
``euclidean_distance`` the start–goal distance; the goal image decodes at the
agent's image size.

Every problem names its file (relative to the dataset root) and, for row checks,
the row.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
import pyarrow as pa

from .agent import ACTION_NAMES, STOP
from .errors import DatasetError, InputError
from .images import decode_png
from .metadata import (DatasetInfo, expected_shard_seed, read_dataset_info, shard_row_problems, shard_seed_problem,
                       table_checksum_problem)
from .outputs import links_under
from .records import ROTATION_NORM_TOLERANCE
from .shards import (
    INFO_NAME,
    META_DIR,
    SCENES_NAME,
    SHARDS_NAME,
    DatasetLayout,
    read_scenes_table,
    read_shard,
    read_shards_table,
    verify_shard_against,
)

INFO_FILE = f"{META_DIR}/{INFO_NAME}"
SCENES_FILE = f"{META_DIR}/{SCENES_NAME}"
SHARDS_FILE = f"{META_DIR}/{SHARDS_NAME}"


@dataclass(frozen=True)
class VerifyConfig:
    """What ``a2data verify`` checks and how strictly."""

    rows: bool = True
    """Check every row's invariants (not only files against the metadata)."""
    scenes: bool = True
    """Load each scene to check positions against its bounds and region ids against its regions."""
    bounds_margin: float = 0.05
    """Slack (m) around the scene's vertex bounds for positions."""
    position_tolerance: float = 1e-6
    """Largest gap (m) between the path ends and the start / goal positions, and between the
    recorded distances and the ones recomputed from the path."""
    rotation_tolerance: float = ROTATION_NORM_TOLERANCE
    """Largest accepted | |q| - 1 | of a rotation."""
    max_rows_per_check: int = 5
    """Rows listed per (file, check); further rows are counted in one line."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong: the ``file`` (relative to the dataset root), the ``row`` (None for
    file-level problems) and what is wrong."""

    file: str
    row: int | None
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.row}: {self.message}" if self.row is not None else f"{self.file}: {self.message}"


@dataclass(frozen=True)
class VerifyReport:
    """Outcome of :func:`verify_dataset`: the problems and what was checked."""

    problems: tuple[Problem, ...]
    shards: int
    rows: int
    environments: dict = field(default_factory=dict)
    """action → the versions its build recorded (``info.json``; none for older datasets)."""

    @property
    def ok(self) -> bool:
        return not self.problems


# --------------------------------------------------------------------------------------
# Arrow columns → numpy
# --------------------------------------------------------------------------------------


def _fixed(table: pa.Table, name: str, width: int) -> np.ndarray:
    """(n, width) float64 of a fixed-size-list column."""
    array = table.column(name).combine_chunks()
    return array.flatten().to_numpy(zero_copy_only=False).astype(np.float64).reshape(len(array), width)


def _ragged(table: pa.Table, name: str, width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Flat values ((N,) or (N, width)) and (n + 1,) offsets of a list column."""
    array = table.column(name).combine_chunks()
    offsets = array.offsets.to_numpy().astype(np.int64)
    child = array.flatten()
    if width is not None:
        flat = child.flatten().to_numpy(zero_copy_only=False).astype(np.float64).reshape(-1, width)
    else:
        flat = child.to_numpy(zero_copy_only=False)
    return flat, offsets - offsets[0]


def _report(file: str, bad: np.ndarray, message, limit: int) -> Iterator[Problem]:
    """Problems for the rows where ``bad`` (n,) is True; ``message(row)`` says what is wrong."""
    rows = np.flatnonzero(bad)
    for row in rows[:limit]:
        yield Problem(file, int(row), message(int(row)))
    if len(rows) > limit:
        yield Problem(file, int(rows[limit]), f"... and {len(rows) - limit} more rows with the same problem")


# --------------------------------------------------------------------------------------
# Row checks
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _SceneFacts:
    bounds: np.ndarray
    """(2, 3) min and max corner."""
    regions: dict
    """region id → label."""


def check_rows(table: pa.Table, file: str, action: str, scene_id: str, first_episode_id: int,
               scene: _SceneFacts | None, image_shape: tuple[int, int] | None,
               config: VerifyConfig = VerifyConfig(), expected_seed: int | None = None) -> list[Problem]:
    """Invariants of the rows of one shard (``table`` read with :func:`a2data.shards.read_shard`);
    ``expected_seed``: the seed every row must carry (derived from the dataset seed, scene and index)."""
    n = table.num_rows
    limit = config.max_rows_per_check
    tol = config.position_tolerance
    out: list[Problem] = []

    for name, expected in (("scene_id", scene_id), ("action", action)):
        values = np.asarray(table.column(name).to_pylist(), dtype=object)
        out += _report(file, values != expected, lambda r, v=values, c=name, e=expected: f"{c} {v[r]!r}, expected {e!r}", limit)

    if expected_seed is not None:
        seeds = table.column("seed").to_numpy()
        out += _report(file, seeds != expected_seed, lambda r: f"seed {seeds[r]}, expected {expected_seed} (derived from "
                                                               f"the dataset seed, scene and shard index)", limit)

    ids = table.column("episode_id").to_numpy()
    expected_ids = first_episode_id + np.arange(n)
    out += _report(file, ids != expected_ids,
                   lambda r: f"episode_id {ids[r]}, expected {expected_ids[r]} (ids dense per scene and action from 0)", limit)

    for name in ("start_rotation", "goal_rotation", "goal_image_rotation"):
        norm = np.linalg.norm(_fixed(table, name, 4), axis=1)
        bad = ~(np.abs(norm - 1.0) <= config.rotation_tolerance)
        out += _report(file, bad, lambda r, c=name, v=norm: f"{c} has length {v[r]:.6g}, expected 1", limit)

    positions = {name: _fixed(table, name, 3) for name in ("start_position", "goal_position", "goal_image_position")}
    path, offsets = _ragged(table, "path", 3)
    lengths = np.diff(offsets)
    path_row = np.repeat(np.arange(n), lengths)
    for name, values in [*positions.items(), ("path", path)]:
        rows = path_row if name == "path" else np.arange(n)
        finite = np.isfinite(values).all(axis=1)
        out += _report(file, np.bincount(rows[~finite], minlength=n) > 0, lambda r, c=name: f"{c} is not finite", limit)
        if scene is not None:
            lo, hi = scene.bounds[0] - config.bounds_margin, scene.bounds[1] + config.bounds_margin
            outside = finite & ((values < lo) | (values > hi)).any(axis=1)
            bad = np.bincount(rows[outside], minlength=n) > 0
            first = {int(r): values[i] for i, r in zip(np.flatnonzero(outside)[::-1], rows[outside][::-1])}
            out += _report(file, bad, lambda r, c=name, f=first: (
                f"{c} {np.round(f[r], 3).tolist()} outside the scene bounds "
                f"{np.round(lo, 3).tolist()}..{np.round(hi, 3).tolist()}"), limit)

    empty = lengths == 0
    out += _report(file, empty, lambda r: "path has no points", limit)
    has = ~empty
    start_gap = np.full(n, np.inf)
    end_gap = np.full(n, np.inf)
    start_gap[has] = np.linalg.norm(path[offsets[:-1][has]] - positions["start_position"][has], axis=1)
    end_gap[has] = np.linalg.norm(path[offsets[1:][has] - 1] - positions["goal_position"][has], axis=1)
    out += _report(file, has & ~(start_gap <= tol), lambda r: f"path starts {start_gap[r]:.3g} m from start_position", limit)
    out += _report(file, has & ~(end_gap <= tol), lambda r: f"path ends {end_gap[r]:.3g} m from goal_position", limit)

    segment = np.linalg.norm(np.diff(path, axis=0), axis=1) if len(path) > 1 else np.zeros(0)
    same_row = path_row[1:] == path_row[:-1] if len(path) > 1 else np.zeros(0, bool)
    path_length = np.bincount(path_row[1:][same_row], weights=segment[same_row], minlength=n) if len(path) > 1 else np.zeros(n)
    geodesic = table.column("geodesic_distance").to_numpy()
    euclidean = table.column("euclidean_distance").to_numpy()
    straight = np.linalg.norm(positions["goal_position"] - positions["start_position"], axis=1)
    out += _report(file, has & ~(np.abs(geodesic - path_length) <= tol),
                   lambda r: f"geodesic_distance {geodesic[r]:.6g} m, but the path is {path_length[r]:.6g} m long", limit)
    out += _report(file, ~(np.abs(euclidean - straight) <= tol),
                   lambda r: f"euclidean_distance {euclidean[r]:.6g} m, but start and goal are {straight[r]:.6g} m apart", limit)

    actions, action_offsets = _ragged(table, "expert_actions")
    counts = np.diff(action_offsets)
    action_row = np.repeat(np.arange(n), counts)
    out += _report(file, counts == 0, lambda r: "expert_actions is empty", limit)
    invalid = (actions < 0) | (actions >= len(ACTION_NAMES))
    out += _report(file, np.bincount(action_row[invalid], minlength=n) > 0,
                   lambda r: f"expert_actions holds ids outside 0..{len(ACTION_NAMES) - 1}", limit)
    last = np.full(n, STOP, dtype=np.int64)
    last[counts > 0] = actions[action_offsets[1:][counts > 0] - 1]
    out += _report(file, (counts > 0) & (last != STOP), lambda r: f"expert_actions ends with {last[r]}, expected STOP ({STOP})", limit)
    is_last = np.zeros(len(actions), bool)
    is_last[action_offsets[1:][counts > 0] - 1] = True
    early = (actions == STOP) & ~is_last
    out += _report(file, np.bincount(action_row[early], minlength=n) > 0, lambda r: "expert_actions has a STOP before the end", limit)

    if scene is not None:
        region_ids = table.column("region_id").to_numpy()
        labels = table.column("region_label").to_pylist()
        bad = np.array([rid != -1 and scene.regions.get(int(rid)) != label for rid, label in zip(region_ids, labels)], bool)
        out += _report(file, bad, lambda r: f"region {region_ids[r]} {labels[r]!r} is not a region of the scene", limit)

    images = table.column("goal_image").combine_chunks().field("bytes").to_pylist()
    bad_image: dict[int, str] = {}
    for row, data in enumerate(images):
        try:
            shape = decode_png(data or b"").shape[:2]
        except InputError as e:
            bad_image[row] = f"goal_image: {e}"
            continue
        if image_shape is not None and shape != image_shape:
            bad_image[row] = f"goal_image is {shape[1]}×{shape[0]}, the agent renders {image_shape[1]}×{image_shape[0]}"
    out += _report(file, np.isin(np.arange(n), list(bad_image)), lambda r: bad_image[r], limit)
    return out


# --------------------------------------------------------------------------------------
# Whole dataset
# --------------------------------------------------------------------------------------


def _file_problems(rel_prefixed: list[str], file: str) -> list[Problem]:
    """:func:`verify_shard_against` messages ("<path>: what") as problems of ``file``."""
    return [Problem(file, None, m.removeprefix(f"{file}: ")) for m in rel_prefixed]


def verify_dataset(path: Path | str, config: VerifyConfig = VerifyConfig(), log=None) -> VerifyReport:
    """Check a dataset directory; :class:`DatasetError` if it is not one at all."""
    layout = DatasetLayout(Path(path))
    if not layout.root.is_dir():
        raise DatasetError(f"{layout.root}: not a directory")
    if not layout.info_path.exists() and not layout.shards_path.exists():
        raise DatasetError(f"{layout.root}: not an a2data dataset (no {INFO_FILE} or {SHARDS_FILE})")
    problems: list[Problem] = []
    info = DatasetInfo()
    try:
        info = read_dataset_info(layout)
    except DatasetError as e:
        problems.append(Problem(INFO_FILE, None, str(e).removeprefix(f"{layout.info_path}: ")))
    for name, file in ((SHARDS_NAME, SHARDS_FILE), (SCENES_NAME, SCENES_FILE)):
        problem = table_checksum_problem(layout, info, name)
        if problem is not None:
            problems.append(Problem(file, None, problem))
    try:
        shard_rows = read_shards_table(layout)
    except DatasetError as e:
        problems.append(Problem(SHARDS_FILE, None, str(e).removeprefix(f"{layout.shards_path}: ")))
        return VerifyReport(tuple(problems), 0, 0, _environments(info))
    try:
        scene_rows = read_scenes_table(layout)
    except DatasetError as e:
        problems.append(Problem(SCENES_FILE, None, str(e).removeprefix(f"{layout.scenes_path}: ")))
        scene_rows = []
    problems += _meta_problems(info, shard_rows, scene_rows)

    listed = {layout.resolve(r["path"]).resolve() for r in shard_rows}
    for file in layout.shard_files():
        if file.resolve() not in listed:
            problems.append(Problem(layout.relative(file), None, f"shard file not listed in {SHARDS_FILE}"))
    for file in layout.stale_temp_files():
        problems.append(Problem(layout.relative(file), None, "temporary file of an interrupted write"))
    for link in links_under(layout.root):
        problems.append(Problem(layout.relative(link), None, f"symbolic link (to {os.readlink(link)}): a2data does "
                                                             f"not write or delete through links inside a dataset"))

    agent = info.agent
    try:
        image_shape = (int(agent["image_height"]), int(agent["image_width"])) if agent else None
    except (KeyError, TypeError, ValueError):
        problems.append(Problem(INFO_FILE, None, "agent: no image_height / image_width"))
        image_shape = None
    uris = {r["scene_id"]: r["uri"] for r in scene_rows if r.get("uri")}
    scenes: dict[str, _SceneFacts | None] = {}
    next_id: Counter = Counter()
    checked_rows = 0
    for row in sorted(shard_rows, key=lambda r: (r["action"], r["scene_id"], r["shard_index"])):
        file = row["path"]
        first = next_id[(row["scene_id"], row["action"])]
        next_id[(row["scene_id"], row["action"])] += int(row["rows"])
        row_problems = shard_row_problems(layout, row)
        if row_problems:  # a row naming another place is never followed there
            problems += [Problem(SHARDS_FILE, None, f"row for {file!r}: {p}") for p in row_problems]
            continue
        file_problems = verify_shard_against(row, layout)
        problems += _file_problems(file_problems, file)
        if row["action"] not in info.actions:
            problems.append(Problem(SHARDS_FILE, None, f"row for {file!r}: {INFO_FILE} records no {row['action']} build"))
        seed_problem = shard_seed_problem(info, row)
        if seed_problem is not None:
            problems.append(Problem(SHARDS_FILE, None, f"row for {file!r}: {seed_problem}"))
        if not config.rows or any(m.endswith(": missing") or "not a readable Parquet file" in m for m in file_problems):
            continue
        try:
            table = read_shard(layout.resolve(file))
        except DatasetError as e:
            problems.append(Problem(file, None, str(e).removeprefix(f"{layout.resolve(file)}: ")))
            continue
        scene = None
        if config.scenes:
            scene_id = row["scene_id"]
            if scene_id not in scenes:
                scenes[scene_id] = _load_scene_facts(scene_id, uris.get(scene_id), problems)
            scene = scenes[scene_id]
        problems += check_rows(table, file, row["action"], row["scene_id"], first, scene, image_shape, config,
                               expected_seed=expected_shard_seed(info, row))
        checked_rows += table.num_rows
        if log is not None:
            log(f"  checked {file} ({table.num_rows} rows)")
    return VerifyReport(tuple(problems), len(shard_rows), checked_rows, _environments(info))


def _environments(info: DatasetInfo) -> dict:
    return {name: dict(action.environment) for name, action in sorted(info.actions.items()) if action.environment}


def _load_scene_facts(scene_id: str, uri: str | None, problems: list[Problem]) -> _SceneFacts | None:
    from .scenes import load_scene

    if uri is None:
        problems.append(Problem(SCENES_FILE, None, f"no URI for scene {scene_id!r}; its positions are not checked"))
        return None
    try:
        scene = load_scene(uri)
    except InputError as e:
        problems.append(Problem(SCENES_FILE, None, f"scene {scene_id!r} ({uri}) does not load: {e}"))
        return None
    return _SceneFacts(scene.bounds, {r.id: r.label for r in scene.regions})


def _meta_problems(info: dict, shard_rows: list[dict], scene_rows: list[dict]) -> list[Problem]:
    """Totals of info.json and scenes.parquet against the shard rows."""
    problems = []
    per_action = Counter()
    per_scene = Counter()
    for row in shard_rows:
        per_action[row["action"]] += int(row["rows"])
        per_scene[(row["scene_id"], row["action"])] += int(row["rows"])
        try:
            json.loads(row["rejections"] or "{}")
        except ValueError:
            problems.append(Problem(SHARDS_FILE, None, f"row for {row['path']}: rejections is not JSON"))
    totals = info.totals
    if totals:
        for action in sorted(set(totals) | set(per_action)):
            if int(totals.get(action, 0)) != per_action.get(action, 0):
                problems.append(Problem(INFO_FILE, None, f"totals[{action!r}] = {totals.get(action, 0)}, "
                                                         f"but the shards hold {per_action.get(action, 0)} episodes"))
    for row in scene_rows:
        key = (row["scene_id"], row["action"])
        if row.get("episodes") is not None and row["status"] == "ok" and int(row["episodes"]) != per_scene.get(key, 0):
            problems.append(Problem(SCENES_FILE, None, f"{key[0]}/{key[1]} records {row['episodes']} episodes, "
                                                       f"the shards hold {per_scene.get(key, 0)}"))
    return problems
