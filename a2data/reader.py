"""Reading a built dataset: :func:`open_dataset` → :class:`Dataset` → :class:`Episode`.

A :class:`Dataset` is a thin cache over the files of :mod:`a2data.shards`: an index
of shards (``meta/shards.parquet``) and the Parquet files and row groups it has
opened. It never imports torch.

Selection
    ``dataset.filter(action=..., scene=..., split=...)`` keeps the shards that
    match (each argument a name or a list of names). The *split* of an action is
    the stem of the manifest its build read, as recorded in
    ``meta/info.json`` (:attr:`a2data.metadata.ActionInfo.split`): ``train.txt`` → ``"train"``,
    ``splits/val.txt`` → ``"val"``. A dataset holds one build per action, so every
    episode of an action has the same split.

Random access
    Episode ids are dense per (scene, action), from 0, in shard order. The index
    keeps, per (scene, action), the first episode id of each shard (cumulative
    row counts); ``dataset.episode(scene, action, id)`` finds the shard with a
    binary search, the row group from the footer, reads that row group once
    (kept in a small LRU cache) and converts one row.

Example::

    >>> ds = open_dataset("a2nav-dataset").filter(action="goTo", split="train")
    >>> len(ds), ds.scene_ids                                  # doctest: +SKIP
    >>> ep = ds.episode("procedural-1", "goTo", 3)             # doctest: +SKIP
    >>> ep.goal_image_rgb.shape                                # doctest: +SKIP
    (128, 128, 3)
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .agent import AgentConfig, quaternion_to_yaw
from .cache import LRUCache
from .errors import DatasetError, InputError
from .images import decode_png
from .jsontypes import config_from_json
from .metadata import VERIFY_HINT, DatasetInfo, DatasetMeta, read_meta, read_scene_rows
from .names import check_path_name
from .shards import EPISODE_SCHEMA, DatasetLayout, EpisodeRecord, iter_records, read_shard, sha256_file

__all__ = ["Dataset", "Episode", "ReaderConfig", "SceneMaps", "ShardEntry", "config_from_json", "open_dataset"]


# --------------------------------------------------------------------------------------
# Episodes
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class Episode(EpisodeRecord):
    """An :class:`~a2data.shards.EpisodeRecord` with its goal image decoded.

    goal_image_rgb : (H, W, 3) uint8, read-only — ``goal_image`` decoded (PNG).
    """

    goal_image_rgb: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        super().__post_init__()
        image = self.goal_image_rgb
        if image is None:
            try:
                image = decode_png(self.goal_image)
            except InputError as e:
                raise ValueError(f"episode {self.episode_id}: goal_image: {e}") from None
        image = np.asarray(image, dtype=np.uint8)
        image.setflags(write=False)
        object.__setattr__(self, "goal_image_rgb", image)

    @classmethod
    def from_record(cls, record: EpisodeRecord) -> Episode:
        """The episode of a stored record (decodes the goal image)."""
        return cls(*(getattr(record, f.name) for f in fields(EpisodeRecord)))

    @property
    def key(self) -> tuple[str, str, int]:
        """``(scene_id, action, episode_id)``: what :meth:`Dataset.episode` takes."""
        return self.scene_id, self.action, self.episode_id

    @property
    def start_yaw(self) -> float:
        """Heading (rad) of ``start_rotation`` (yaw 0 looks along −Z)."""
        return float(quaternion_to_yaw(self.start_rotation))

    @property
    def goal_yaw(self) -> float:
        """Heading (rad) of ``goal_rotation``."""
        return float(quaternion_to_yaw(self.goal_rotation))

    @property
    def goal_image_yaw(self) -> float:
        """Heading (rad) of ``goal_image_rotation``."""
        return float(quaternion_to_yaw(self.goal_image_rotation))

    def __repr__(self) -> str:
        return (
            f"Episode({self.scene_id}/{self.action}/{self.episode_id}: geodesic {self.geodesic_distance:.2f} m, "
            f"{len(self.expert_actions)} expert actions, region {self.region_id} {self.region_label!r})"
        )


# --------------------------------------------------------------------------------------
# Index
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ShardEntry:
    """One shard in a dataset's index.

    ``first_episode_id`` is the id of its first row: the sum of the rows of the
    earlier shards of the same (scene, action).
    """

    path: Path
    action: str
    scene_id: str
    shard_index: int
    rows: int
    first_episode_id: int
    split: str
    rejections: Mapping[str, int] = field(default_factory=dict)
    sha256: str | None = None
    """sha256 of the file recorded in ``meta/shards.parquet`` (None for a lone shard): checked
    before the file is first read."""


def split_of_manifest(manifest: str | None) -> str:
    """Split name of a manifest path: its stem (``"data/val.txt"`` → ``"val"``); "" if none."""
    return Path(manifest).stem if manifest else ""


def _names(value: str | Iterable[str] | None) -> frozenset[str] | None:
    if value is None:
        return None
    return frozenset([value] if isinstance(value, str) else value)


def _entries(layout: DatasetLayout, meta: DatasetMeta) -> tuple[ShardEntry, ...]:
    """Shard index of a dataset from its checked ``meta/shards.parquet`` rows."""
    rows = sorted(meta.shards, key=lambda r: (r["action"], r["scene_id"], r["shard_index"]))
    entries, next_id = [], {}
    for row in rows:
        key = (row["scene_id"], row["action"])
        first = next_id.get(key, 0)
        next_id[key] = first + int(row["rows"])
        entries.append(ShardEntry(
            layout.resolve(row["path"]), row["action"], row["scene_id"], int(row["shard_index"]), int(row["rows"]),
            first, meta.info.action(row["action"]).split, json.loads(row["rejections"] or "{}"), row["sha256"],
        ))
    return tuple(entries)


def _lone_shard_entry(path: Path) -> ShardEntry:
    """Index entry of a shard file outside any dataset (read from its own rows)."""
    table = read_shard(path).select(["episode_id", "scene_id", "action"])
    if table.num_rows == 0:
        raise DatasetError(f"{path}: shard has no rows")
    ids = table.column("episode_id").to_numpy()
    index = int(path.stem.split("-")[-1]) if path.stem.startswith("shard-") else 0
    action, scene_id = table.column("action")[0].as_py(), table.column("scene_id")[0].as_py()
    check_path_name(action, f"{path}: action")
    check_path_name(scene_id, f"{path}: scene_id")
    return ShardEntry(path, action, scene_id, index, table.num_rows, int(ids[0]), "")


@dataclass(frozen=True)
class SceneMaps:
    """A scene rebuilt as the dataset's build saw it: the scene, one navigable map per level
    and the region entrances."""

    scene: Any
    navmaps: tuple
    entrances: tuple

    def navmap(self, level: int):
        """The navigable map of floor ``level``."""
        for navmap in self.navmaps:
            if navmap.level == level:
                return navmap
        raise DatasetError(f"scene {self.scene.scene_id}: no navigable map for level {level}")


@dataclass
class _Caches:
    """What every view of one opened dataset shares (filters included)."""

    files: LRUCache
    """path → open ``pq.ParquetFile``."""
    groups: LRUCache
    """(path, row group) → decoded Arrow table."""
    offsets: dict = field(default_factory=dict)
    """path → (g + 1,) first row of each row group, then the row count."""
    checked: set = field(default_factory=set)
    """Paths whose bytes matched their recorded sha256 (checked once per open dataset)."""
    damaged: dict = field(default_factory=dict)
    """path → why it cannot be trusted, for shards found missing or damaged."""
    scenes_table: list | None = None
    """Rows of ``meta/scenes.parquet`` once read."""
    scenes: dict = field(default_factory=dict)
    """scene id → loaded :class:`~a2data.scenes.Scene`."""
    maps: dict = field(default_factory=dict)
    """scene id → :class:`SceneMaps`."""


@dataclass(frozen=True)
class ReaderConfig:
    """Cache sizes of a :class:`Dataset`."""

    open_files: int = 64
    """Parquet files kept open (footer parsed) at once."""
    row_groups: int = 16
    """Row groups kept decoded to Arrow (≤ 256 rows each, mostly goal-image bytes)."""


# --------------------------------------------------------------------------------------
# Dataset
# --------------------------------------------------------------------------------------


class Dataset:
    """Episodes of a dataset directory (or of one shard file), with cached random access.

    Build one with :func:`open_dataset`; :meth:`filter` gives a view on a subset of
    shards that shares the caches.
    """

    def __init__(self, root: Path, info: DatasetInfo, entries: Sequence[ShardEntry],
                 config: ReaderConfig = ReaderConfig(), _shared: _Caches | None = None):
        self.root = Path(root)
        self.layout = DatasetLayout(self.root)
        self.info = info
        self.entries = tuple(entries)
        self.config = config
        self._shared = _shared if _shared is not None else _Caches(LRUCache(config.open_files), LRUCache(config.row_groups))
        index: dict[tuple[str, str], list[ShardEntry]] = {}
        for entry in self.entries:
            index.setdefault((entry.scene_id, entry.action), []).append(entry)
        self._by_path = {e.path: e for e in self.entries}
        self._index = {k: (v, np.array([e.first_episode_id for e in v], dtype=np.int64)) for k, v in index.items()}

    # -- what is in it ------------------------------------------------------------------
    def __len__(self) -> int:
        return sum(e.rows for e in self.entries)

    def __repr__(self) -> str:
        return f"Dataset({self.root}: {len(self)} episodes, actions {self.actions}, {len(self.scene_ids)} scenes)"

    @property
    def actions(self) -> tuple[str, ...]:
        return tuple(sorted({e.action for e in self.entries}))

    @property
    def scene_ids(self) -> tuple[str, ...]:
        return tuple(sorted({e.scene_id for e in self.entries}))

    @property
    def splits(self) -> tuple[str, ...]:
        return tuple(sorted({e.split for e in self.entries}))

    @property
    def shard_paths(self) -> list[Path]:
        """Shard files of this selection, in index order (e.g. for ``datasets.load_dataset``)."""
        return [e.path for e in self.entries]

    @property
    def agent(self) -> AgentConfig:
        """The agent the dataset was built with (``info.json``; defaults for a lone shard)."""
        return config_from_json(AgentConfig, self.info.agent)

    def settings(self, action: str) -> dict:
        """Sampling settings recorded for ``action`` (:attr:`ActionInfo.settings`)."""
        return dict(self.info.action(action).settings)

    def scenes_table(self) -> list[dict]:
        """Rows of ``meta/scenes.parquet``, checked against ``info.json`` (empty for a lone shard)."""
        if self._shared.scenes_table is None:
            self._shared.scenes_table = read_scene_rows(self.layout, self.info, missing_ok=True) if self.info.actions else []
        return self._shared.scenes_table

    def scene_uri(self, scene_id: str) -> str:
        """URI the scene was built from (``meta/scenes.parquet``); procedural URIs regenerate the scene."""
        for row in self.scenes_table():
            if row["scene_id"] == scene_id and row["uri"]:
                return row["uri"]
        raise DatasetError(f"dataset at {self.root}: no URI recorded for scene {scene_id!r} in meta/scenes.parquet")

    def load_scene(self, scene_id: str):
        """The :class:`~a2data.scenes.Scene` an episode's scene id names, loaded from its recorded
        URI once and cached (procedural scenes regenerate deterministically)."""
        from .scenes import load_scene

        cache = self._shared.scenes
        if scene_id not in cache:
            uri = self.scene_uri(scene_id)
            try:
                cache[scene_id] = load_scene(uri)
            except InputError as e:
                raise DatasetError(f"dataset at {self.root}: scene {scene_id!r} ({uri}) does not load: {e}") from None
        return cache[scene_id]

    def scene_maps(self, scene_id: str) -> SceneMaps:
        """Scene, navigable maps and entrances of a scene, with the configs the dataset recorded; cached."""
        from .entrances import EntranceConfig, find_entrances
        from .navmap import NavMapConfig, build_navmaps

        cache = self._shared.maps
        if scene_id not in cache:
            scene = self.load_scene(scene_id)
            actions = [e.action for e in self.entries if e.scene_id == scene_id] or list(self.info.actions)
            settings = self.settings(actions[0]) if actions else {}
            navmaps = build_navmaps(scene, self.agent, config_from_json(NavMapConfig, settings.get("navmap", {})))
            entrances = find_entrances(scene, navmaps, config_from_json(EntranceConfig, settings.get("entrances", {})))
            cache[scene_id] = SceneMaps(scene, tuple(navmaps), tuple(entrances))
        return cache[scene_id]

    # -- selection ----------------------------------------------------------------------
    def filter(self, action: str | Iterable[str] | None = None, scene: str | Iterable[str] | None = None,
               split: str | Iterable[str] | None = None) -> Dataset:
        """The shards whose action, scene and split are among the given names (None: any).

        Raises :class:`DatasetError` for a name the dataset does not hold at all.
        """
        wanted = {"action": _names(action), "scene_id": _names(scene), "split": _names(split)}
        for attribute, names in wanted.items():
            if names is None:
                continue
            have = {getattr(e, attribute) for e in self.entries}
            unknown = sorted(names - have)
            if unknown:
                label = attribute.replace("_id", "")
                raise DatasetError(f"dataset at {self.root} has no {label} {', '.join(map(repr, unknown))} "
                                   f"(it has {', '.join(sorted(map(repr, have))) or 'none'})")
        kept = [e for e in self.entries if all(n is None or getattr(e, a) in n for a, n in wanted.items())]
        return Dataset(self.root, self.info, kept, self.config, self._shared)

    # -- integrity ----------------------------------------------------------------------
    def _entry_problem(self, entry: ShardEntry, read: bool = True) -> str | None:
        """Why ``entry``'s file cannot be trusted (missing, other bytes than recorded); None if it can.
        ``read=False``: only whether it is missing (or already found damaged); its bytes are not read."""
        if entry.path in self._shared.checked:
            return None
        if entry.path in self._shared.damaged:
            return self._shared.damaged[entry.path]
        problem = None
        if not entry.path.is_file():
            problem = f"{entry.path}: shard file missing"
        elif not read:
            return None
        elif entry.sha256 is not None:
            try:
                digest = sha256_file(entry.path)
            except OSError as e:
                digest, problem = None, f"{entry.path}: unreadable ({e.strerror or e})"
            if digest is not None and digest != entry.sha256:
                problem = f"{entry.path}: sha256 {digest[:12]}…, meta/shards.parquet records {entry.sha256[:12]}…"
        if problem is None:
            self._shared.checked.add(entry.path)
        else:
            self._shared.damaged[entry.path] = problem
        return problem

    def _check(self, path: Path) -> None:
        entry = self._by_path.get(path)
        problem = self._entry_problem(entry) if entry is not None else None
        if problem is not None:
            raise DatasetError(f"{problem}: the shard is damaged or was changed; {VERIFY_HINT}")

    def damaged(self, read: bool = True) -> dict[Path, str]:
        """Shards of this selection that are missing or whose bytes differ from their recorded
        sha256: path → what is wrong (empty when every shard is intact). Reads every file once;
        with ``read=False`` only looks for missing files (and those already found damaged)."""
        return {e.path: p for e in self.entries if (p := self._entry_problem(e, read)) is not None}

    def without(self, paths: Iterable[Path]) -> Dataset:
        """This selection less the shards at ``paths`` (e.g. :meth:`damaged`); shares the caches."""
        drop = set(paths)
        return Dataset(self.root, self.info, [e for e in self.entries if e.path not in drop], self.config, self._shared)

    # -- reading ------------------------------------------------------------------------
    def _file(self, path: Path) -> pq.ParquetFile:
        def open_file() -> pq.ParquetFile:
            self._check(path)
            try:
                return pq.ParquetFile(path)
            except (pa.ArrowException, OSError) as e:
                raise DatasetError(f"{path}: not a readable Parquet file ({e})") from None

        return self._shared.files.get_or_make(path, open_file)

    def _row_group(self, path: Path, group: int) -> pa.Table:
        def read() -> pa.Table:
            try:
                return self._file(path).read_row_group(group)
            except (pa.ArrowException, OSError) as e:
                raise DatasetError(f"{path}: row group {group} unreadable ({e})") from None

        return self._shared.groups.get_or_make((path, group), read)

    def _group_offsets(self, path: Path) -> np.ndarray:
        """(g + 1,) int64 first row of each row group of a shard, then its row count."""
        cache = self._shared.offsets
        if path not in cache:
            meta = self._file(path).metadata
            sizes = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
            cache[path] = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        return cache[path]

    def _record_at(self, path: Path, row: int) -> EpisodeRecord:
        offsets = self._group_offsets(path)
        if not 0 <= row < offsets[-1]:
            raise DatasetError(f"{path}: row {row} beyond its {offsets[-1]} rows")
        group = int(np.searchsorted(offsets, row, side="right") - 1)
        table = self._row_group(path, group).slice(row - int(offsets[group]), 1)
        try:
            return next(iter_records(table))
        except ValueError as e:
            raise DatasetError(f"{path}: row {row}: {e}") from None

    def record(self, scene_id: str, action: str, episode_id: int) -> EpisodeRecord:
        """The stored record of one episode (goal image still encoded)."""
        found = self._index.get((scene_id, action))
        if found is None:
            raise DatasetError(f"dataset at {self.root}: no {action} episodes of scene {scene_id!r} in this selection")
        entries, firsts = found
        episode_id = int(episode_id)
        i = int(np.searchsorted(firsts, episode_id, side="right") - 1)
        if i < 0 or episode_id >= firsts[i] + entries[i].rows:
            total = int(firsts[-1] + entries[-1].rows)
            raise DatasetError(f"dataset at {self.root}: {scene_id}/{action} has episode ids 0..{total - 1}, not {episode_id}")
        entry = entries[i]
        record = self._record_at(entry.path, episode_id - entry.first_episode_id)
        if record.episode_id != episode_id:
            raise DatasetError(
                f"{entry.path}: row {episode_id - entry.first_episode_id} holds episode {record.episode_id}, "
                f"expected {episode_id} (episode ids are not dense; run a2data verify)"
            )
        return record

    def episode(self, scene_id: str, action: str, episode_id: int) -> Episode:
        """One episode by key, goal image decoded."""
        return Episode.from_record(self.record(scene_id, action, episode_id))

    def keys(self) -> Iterator[tuple[str, str, int]]:
        """``(scene_id, action, episode_id)`` of every episode, in iteration order (reads nothing)."""
        for e in self.entries:
            for i in range(e.first_episode_id, e.first_episode_id + e.rows):
                yield e.scene_id, e.action, i

    def records(self) -> Iterator[EpisodeRecord]:
        """Every stored record, shard by shard, one row group at a time."""
        for entry in self.entries:
            offsets = self._group_offsets(entry.path)
            for group in range(len(offsets) - 1):
                try:
                    yield from iter_records(self._row_group(entry.path, group))
                except ValueError as e:
                    raise DatasetError(f"{entry.path}: row group {group}: {e}") from None

    def __iter__(self) -> Iterator[Episode]:
        for record in self.records():
            yield Episode.from_record(record)

    def table(self, columns: Sequence[str] | None = None) -> pa.Table:
        """Arrow table of the given columns (all by default) over the selection, plus ``split``.

        Reads whole shards with ``pq.read_table`` (column projection): the way to
        compute figures over many episodes without building records.
        """
        columns = list(columns) if columns is not None else list(EPISODE_SCHEMA.names)
        unknown = [c for c in columns if c not in EPISODE_SCHEMA.names]
        if unknown:
            raise InputError(f"Dataset.table: unknown columns {unknown} (episode columns: {EPISODE_SCHEMA.names})")
        parts = []
        for entry in self.entries:
            self._check(entry.path)
            try:
                part = pq.read_table(entry.path, columns=columns)
            except (pa.ArrowException, OSError) as e:
                raise DatasetError(f"{entry.path}: not a readable Parquet file ({e})") from None
            parts.append(part.append_column("split", pa.array([entry.split] * part.num_rows, pa.string())))
        if not parts:
            schema = pa.schema([EPISODE_SCHEMA.field(c) for c in columns] + [pa.field("split", pa.string())])
            return schema.empty_table()
        return pa.concat_tables(parts)


def open_dataset(path: str | Path, config: ReaderConfig = ReaderConfig()) -> Dataset:
    """Open a dataset directory, or one shard file (inside a dataset or alone).

    A shard inside a dataset gives the dataset filtered to that shard (its
    episode ids and split come from the dataset's meta); a shard outside any
    dataset is indexed from its own rows.
    """
    path = Path(path)
    if path.is_dir():
        layout = DatasetLayout(path)
        meta = read_meta(layout, scenes_missing_ok=True)
        dataset = Dataset(path, meta.info, _entries(layout, meta), config)
        dataset._shared.scenes_table = list(meta.scenes)
        return dataset
    if path.is_file() and path.suffix == ".parquet":
        root = path.resolve().parents[3] if len(path.resolve().parents) > 3 else None
        if root is not None and DatasetLayout(root).info_path.is_file():
            dataset = open_dataset(root, config)
            kept = [e for e in dataset.entries if e.path.resolve() == path.resolve()]
            if not kept:
                raise DatasetError(f"{path}: shard not listed in {DatasetLayout(root).shards_path}")
            return Dataset(dataset.root, dataset.info, kept, config, dataset._shared)
        return Dataset(path.parent, DatasetInfo(), [_lone_shard_entry(path)], config)
    raise DatasetError(f"{path}: neither a dataset directory (with meta/info.json) nor a .parquet shard")
