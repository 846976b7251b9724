"""Typed dataset metadata: ``meta/info.json`` as :class:`DatasetInfo`, checked meta tables.

``info.json`` is read once, into frozen dataclasses validated on load (every bad
field reported in one error, unknown keys kept and written back untouched), and
written from them with one JSON helper (:func:`to_json`). It records the sha256 of
each meta table (``meta_sha256``) and of its own content (``info_sha256``, over the
canonical JSON of every other key), so a flipped byte in any meta file is found
before anything is read from it: :func:`read_meta` is the one way every reader
(``open_dataset``, view, stats, export, embed, a2train) gets at the meta files.

Datasets written before these checksums existed have none; they are read as
before (their rows still validated).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping


from .errors import DatasetError, InputError
from .jsontypes import config_from_json, to_json
from .names import check_path_name
from .shards import (
    SCENE_STATUSES,
    SCENES_NAME,
    SCHEMA_VERSION,
    SHARDS_NAME,
    DatasetLayout,
    read_info,
    read_scenes_table,
    read_shards_table,
    sha256_file,
    write_info,
    write_scenes_table,
    write_shards_table,
)

VERIFY_HINT = "run `a2data verify` on it for the full list of problems"
"""How every integrity error ends: the command that says what else is wrong."""
META_TABLES = (SHARDS_NAME, SCENES_NAME)
"""Meta tables whose sha256 ``info.json`` records."""
_HEX64 = re.compile(r"[0-9a-f]{64}")


class ChecksumError(DatasetError):
    """A meta file's bytes differ from the sha256 recorded for them."""


# --------------------------------------------------------------------------------------
# info.json
# --------------------------------------------------------------------------------------


def _expect(problems: list[str], where: str, value: Any, kind, what: str, optional: bool = False) -> Any:
    if value is None and optional:
        return None
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        problems.append(f"{where}: expected {what}, got {type(value).__name__} {str(value)[:60]!r}")
        return None
    return value


@dataclass(frozen=True)
class ActionInfo:
    """``info.json`` ``actions[<action>]``: how one action's episodes were built."""

    manifest: str | None = None
    """Absolute path of the manifest the build read; its stem is the split."""
    data_root: str | None = None
    """Folder relative manifest entries resolved against (None: the manifest's folder)."""
    settings: dict = field(default_factory=dict)
    """Everything that decides the episodes (``BuildConfig.sampling_settings``)."""
    complete: bool = False
    """True once a build finished with no failed scene."""
    episodes: int | None = None
    """Episodes of this action (set when the build ends)."""
    scenes: dict = field(default_factory=dict)
    """scene id → ``{"status", "episodes"}`` (set when the build ends)."""
    uris: dict = field(default_factory=dict)
    """scene id → canonical URI of every scene of the manifest (set when the build starts)."""
    environment: dict = field(default_factory=dict)
    """Versions that shaped the bytes (:func:`a2data.provenance.environment`: the packages,
    python, zlib and the CPU level), recorded when the build starts; empty for datasets
    built before they were recorded."""
    inputs: dict = field(default_factory=dict)
    """scene id → {absolute path: sha256} of the files the scene is read from (none for generated
    houses); ``--resume`` refuses when one changed (an edited sidecar would mix old and new labels)."""
    extra: dict = field(default_factory=dict)
    """Keys this version does not know, written back unchanged."""

    @property
    def split(self) -> str:
        """Split name: the manifest's stem (``train.txt`` → ``train``); "" when none is recorded."""
        return Path(self.manifest).stem if self.manifest else ""

    @classmethod
    def from_dict(cls, values: Any, where: str, problems: list[str]) -> ActionInfo:
        if not isinstance(values, Mapping):
            problems.append(f"{where}: expected an object, got {type(values).__name__}")
            return cls()
        known = {f.name for f in fields(cls)} - {"extra"}
        manifest = _expect(problems, f"{where}.manifest", values.get("manifest"), str, "a path", optional=True)
        if manifest:
            try:
                check_path_name(Path(manifest).stem, f"{where}.manifest stem (the split)")
            except DatasetError as e:
                problems.append(str(e))
        data_root = _expect(problems, f"{where}.data_root", values.get("data_root"), str, "a path", optional=True)
        settings = _expect(problems, f"{where}.settings", values.get("settings", {}), dict, "an object") or {}
        if settings:
            from .buildsettings import recorded_settings_problems  # the build's own config classes and bounds

            problems += recorded_settings_problems(settings, f"{where}.settings")
        complete = _expect(problems, f"{where}.complete", values.get("complete", False), bool, "true or false")
        episodes = _expect(problems, f"{where}.episodes", values.get("episodes"), int, "an int", optional=True)
        if episodes is not None and episodes < 0:
            problems.append(f"{where}.episodes: expected >= 0, got {episodes}")
        scenes = _expect(problems, f"{where}.scenes", values.get("scenes", {}), dict, "an object") or {}
        uris = _expect(problems, f"{where}.uris", values.get("uris", {}), dict, "an object") or {}
        for key in [*scenes, *uris]:
            try:
                check_path_name(key, f"{where} scene id")
            except DatasetError as e:
                problems.append(str(e))
        for key, uri in uris.items():
            _expect(problems, f"{where}.uris[{key!r}]", uri, str, "a URI")
        environment = _expect(problems, f"{where}.environment", values.get("environment", {}), dict, "an object") or {}
        for key, version in environment.items():
            _expect(problems, f"{where}.environment[{key!r}]", version, str, "a version string")
        inputs = _expect(problems, f"{where}.inputs", values.get("inputs", {}), dict, "an object") or {}
        for key, files in inputs.items():
            if not isinstance(files, dict) or not all(isinstance(d, str) and _HEX64.fullmatch(d) for d in files.values()):
                problems.append(f"{where}.inputs[{key!r}]: expected an object of file path → sha256")
        return cls(manifest, data_root, settings, bool(complete), episodes, scenes, uris, environment, inputs,
                   {k: v for k, v in values.items() if k not in known})

    def to_dict(self) -> dict:
        out = {f.name: to_json(getattr(self, f.name)) for f in fields(self) if f.name != "extra"}
        for name in ("episodes",):
            if out[name] is None:
                del out[name]
        for name in ("scenes", "uris", "environment", "inputs"):
            if not out[name]:
                del out[name]
        return {**to_json(self.extra), **out}


@dataclass(frozen=True)
class DatasetInfo:
    """``meta/info.json``: schema and code version, agent, per-action builds, totals, checksums."""

    schema_version: int = SCHEMA_VERSION
    code_version: str | None = None
    """a2data version that wrote the dataset (stamped on write when None)."""
    agent: dict = field(default_factory=dict)
    """``AgentConfig`` as JSON (empty for a lone shard)."""
    camera: dict = field(default_factory=dict)
    """``{"intrinsics": 3×3}`` of the agent's camera."""
    actions: dict = field(default_factory=dict)
    """action → :class:`ActionInfo`."""
    totals: dict = field(default_factory=dict)
    """action → episodes in the shards."""
    meta_sha256: dict = field(default_factory=dict)
    """Meta table file name → sha256 of its bytes; empty for datasets older than checksums."""
    extra: dict = field(default_factory=dict)
    """Keys this version does not know, written back unchanged."""

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], where: str = "info.json") -> DatasetInfo:
        """Validated info; :class:`DatasetError` listing every bad field. Unknown keys are kept."""
        problems: list[str] = []
        known = {f.name for f in fields(cls)} - {"extra"} | {"info_sha256"}
        version = _expect(problems, f"{where}: schema_version", values.get("schema_version"), int, "an int")
        code = _expect(problems, f"{where}: code_version", values.get("code_version"), str, "a string", optional=True)
        agent = _expect(problems, f"{where}: agent", values.get("agent", {}), dict, "an object") or {}
        if agent:
            from .agent import AgentConfig

            try:  # the same class and bounds the CLI builds it with, so a reader can trust it
                config_from_json(AgentConfig, agent, f"{where}: agent")
            except InputError as error:
                problems.append(str(error))
        camera = _expect(problems, f"{where}: camera", values.get("camera", {}), dict, "an object") or {}
        raw_actions = _expect(problems, f"{where}: actions", values.get("actions", {}), dict, "an object") or {}
        actions = {}
        for name, action in raw_actions.items():
            try:
                check_path_name(name, f"{where}: action")
            except DatasetError as e:
                problems.append(str(e))
                continue
            actions[name] = ActionInfo.from_dict(action, f"{where}: actions[{name!r}]", problems)
        totals = _expect(problems, f"{where}: totals", values.get("totals", {}), dict, "an object") or {}
        for name, count in totals.items():
            if not isinstance(count, int) or isinstance(count, bool) or count < 0:
                problems.append(f"{where}: totals[{name!r}]: expected an int >= 0, got {count!r}")
        sums = _expect(problems, f"{where}: meta_sha256", values.get("meta_sha256", {}), dict, "an object") or {}
        for name, digest in sums.items():
            if name not in META_TABLES or not isinstance(digest, str) or not _HEX64.fullmatch(digest):
                problems.append(f"{where}: meta_sha256[{name!r}]: expected the sha256 of one of {', '.join(META_TABLES)}")
        if problems:
            raise DatasetError("; ".join(problems))
        return cls(version, code, agent, camera, actions, totals, sums,
                   {k: v for k, v in values.items() if k not in known})

    def to_dict(self) -> dict:
        """The JSON object written (without ``info_sha256``, which :func:`write_dataset_info` adds)."""
        out = {
            "schema_version": self.schema_version, "agent": to_json(self.agent), "camera": to_json(self.camera),
            "actions": {a: info.to_dict() for a, info in sorted(self.actions.items())},
            "totals": to_json(self.totals),
        }
        if self.code_version is not None:
            out["code_version"] = self.code_version
        if self.meta_sha256:
            out["meta_sha256"] = dict(sorted(self.meta_sha256.items()))
        return {**to_json(self.extra), **out}

    def action(self, name: str) -> ActionInfo:
        """The build record of ``name`` (an empty one when the dataset has none)."""
        return self.actions.get(name, ActionInfo())

    def replace(self, **changes) -> DatasetInfo:
        return dataclasses.replace(self, **changes)


def _content_sha256(values: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON of ``values`` without ``info_sha256``."""
    body = {k: v for k, v in values.items() if k != "info_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def read_dataset_info(layout: DatasetLayout) -> DatasetInfo:
    """``meta/info.json`` checked against its own checksum and validated."""
    try:
        raw = read_info(layout)
    except DatasetError as error:
        if not layout.info_path.is_file():
            raise
        raise DatasetError(f"{error}; {VERIFY_HINT}") from None
    recorded = raw.get("info_sha256")
    if recorded is not None:
        try:
            actual = _content_sha256(raw)
        except ValueError:  # NaN or infinity written into the file
            actual = None
        if recorded != actual:
            raise ChecksumError(f"{layout.info_path}: content does not match its recorded checksum (info_sha256): "
                               f"the file was changed or damaged; {VERIFY_HINT}")
    try:
        return DatasetInfo.from_dict(raw, str(layout.info_path))
    except DatasetError as error:
        raise DatasetError(f"{error}; {VERIFY_HINT}") from None


def write_dataset_info(layout: DatasetLayout, info: DatasetInfo) -> DatasetInfo:
    """Write ``meta/info.json`` atomically with its ``info_sha256``; returns the info written."""
    values = info.to_dict()
    values.setdefault("schema_version", SCHEMA_VERSION)
    if "code_version" not in values:
        from .shards import code_version

        values["code_version"] = code_version()
    values["info_sha256"] = _content_sha256(values)
    written = write_info(layout, values)
    return DatasetInfo.from_dict(written, str(layout.info_path))


# --------------------------------------------------------------------------------------
# Meta tables
# --------------------------------------------------------------------------------------


def table_checksum_problem(layout: DatasetLayout, info: DatasetInfo, name: str) -> str | None:
    """Why meta table ``name`` does not match the sha256 ``info`` records (None: it matches, or none is recorded)."""
    path = layout.meta_dir / name
    recorded = info.meta_sha256.get(name)
    if recorded is None or not path.is_file():
        return None
    if sha256_file(path) != recorded:
        return (f"sha256 differs from the one {layout.info_path.name} records: the table was changed or damaged "
                f"(or a build was interrupted: finish it with --resume)")
    return None


def _check_table_sha(layout: DatasetLayout, info: DatasetInfo, name: str) -> None:
    problem = table_checksum_problem(layout, info, name)
    if problem is not None:
        raise ChecksumError(f"{layout.meta_dir / name}: {problem}; {VERIFY_HINT}")


def shard_row_problems(layout: DatasetLayout, row: Mapping[str, Any]) -> list[str]:
    """What is wrong with one ``meta/shards.parquet`` row on its own (empty: nothing)."""
    problems = []
    try:
        expected = layout.relative(layout.shard_path(row["action"], row["scene_id"], row["shard_index"]))
    except (ValueError, TypeError) as e:
        return [str(e)]
    if row["path"] != expected:
        problems.append(f"path {row['path']!r}, expected {expected!r} for its action, scene and index")
    if not isinstance(row["rows"], int) or row["rows"] < 0:
        problems.append(f"rows {row['rows']!r}, expected an int >= 0")
    if not isinstance(row["sha256"], str) or not _HEX64.fullmatch(row["sha256"]):
        problems.append(f"sha256 {str(row['sha256'])[:70]!r} is not a sha256")
    try:
        rejections = json.loads(row["rejections"] or "{}")
        if not isinstance(rejections, dict) or not all(isinstance(v, int) for v in rejections.values()):
            raise ValueError
    except (ValueError, TypeError):
        problems.append("rejections is not a JSON object of counts")
    return problems


def expected_shard_seed(info: DatasetInfo, row: Mapping[str, Any]) -> int | None:
    """The seed a shard's episodes were sampled with, derived from the dataset seed its action
    records, its scene and its index (None when ``info`` records no seed for the action)."""
    from .seeds import derive_seed

    seed = info.action(row["action"]).settings.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool) or row["shard_index"] is None:
        return None
    return derive_seed(seed, row["scene_id"], row["action"], int(row["shard_index"]))


def shard_seed_problem(info: DatasetInfo, row: Mapping[str, Any]) -> str | None:
    """Why a shards-table row's seed is not the one its dataset seed, scene and index give
    (a shard of another build, copied in with its checksums re-recorded); None if it is."""
    expected = expected_shard_seed(info, row)
    if expected is None or row["seed"] == expected:
        return None
    return (f"seed {row['seed']}, but the dataset seed {info.action(row['action']).settings['seed']} gives {expected} "
            f"for {row['scene_id']} {row['action']} shard {row['shard_index']}: a shard of another build")


def _checked_shard_rows(layout: DatasetLayout, rows: list[dict], info: DatasetInfo | None = None) -> list[dict]:
    problems, keys = [], set()
    for i, row in enumerate(rows):
        problems += [f"row {i}: {p}" for p in shard_row_problems(layout, row)]
        seed_problem = shard_seed_problem(info, row) if info is not None else None
        if seed_problem is not None:
            problems.append(f"row {i}: {seed_problem}")
        if info is not None and row["action"] not in info.actions:
            problems.append(f"row {i}: {row['action']} shards, but {layout.info_path.name} records no {row['action']} build")
        key = (row["action"], row["scene_id"], row["shard_index"])
        if key in keys:
            problems.append(f"row {i}: {key} listed twice")
        keys.add(key)
    if problems:
        raise DatasetError(f"{layout.shards_path}: " + "; ".join(problems[:5]) + f"; {VERIFY_HINT}")
    return rows


def _checked_scene_rows(layout: DatasetLayout, rows: list[dict]) -> list[dict]:
    problems = []
    for i, row in enumerate(rows):
        for name in ("scene_id", "action"):
            try:
                check_path_name(row[name], name)
            except DatasetError as e:
                problems.append(f"row {i}: {e}")
        if row["status"] not in SCENE_STATUSES:
            problems.append(f"row {i}: status {row['status']!r}, expected one of {', '.join(SCENE_STATUSES)}")
    if problems:
        raise DatasetError(f"{layout.scenes_path}: " + "; ".join(problems[:5]) + f"; {VERIFY_HINT}")
    return rows


def read_shard_rows(layout: DatasetLayout, info: DatasetInfo, missing_ok: bool = False) -> list[dict]:
    """Rows of ``meta/shards.parquet``, its sha256 checked against ``info`` and every row's names,
    path and counts validated; :class:`DatasetError` pointing at ``a2data verify`` otherwise."""
    _check_table_sha(layout, info, SHARDS_NAME)
    return _checked_shard_rows(layout, read_shards_table(layout, missing_ok=missing_ok), info)


def read_scene_rows(layout: DatasetLayout, info: DatasetInfo, missing_ok: bool = False) -> list[dict]:
    """Rows of ``meta/scenes.parquet``, checked like :func:`read_shard_rows`."""
    _check_table_sha(layout, info, SCENES_NAME)
    return _checked_scene_rows(layout, read_scenes_table(layout, missing_ok=missing_ok))


@dataclass(frozen=True)
class DatasetMeta:
    """Every meta file of a dataset, checked: the info and the rows of both tables."""

    info: DatasetInfo
    shards: tuple[dict, ...]
    scenes: tuple[dict, ...]


def read_meta(layout: DatasetLayout, scenes_missing_ok: bool = True) -> DatasetMeta:
    """``info.json`` and both meta tables, each checked against the checksums it records."""
    info = read_dataset_info(layout)
    shards = read_shard_rows(layout, info)
    scenes = read_scene_rows(layout, info, missing_ok=scenes_missing_ok)
    return DatasetMeta(info, tuple(shards), tuple(scenes))


def write_tables(layout: DatasetLayout, info: DatasetInfo, shard_rows=None, scene_rows=None) -> DatasetInfo:
    """Write the given meta tables, then ``info.json`` recording their sha256; returns the info written.

    Tables not given keep their file and recorded checksum.
    """
    sums = dict(info.meta_sha256)
    if shard_rows is not None:
        write_shards_table(layout, shard_rows)
        sums[SHARDS_NAME] = sha256_file(layout.shards_path)
    if scene_rows is not None:
        write_scenes_table(layout, scene_rows)
        sums[SCENES_NAME] = sha256_file(layout.scenes_path)
    return write_dataset_info(layout, info.replace(meta_sha256=sums))
