"""The on-disk dataset: layout, episode schema, Parquet shards and meta tables.

Everything about where files live and what columns they hold is defined here,
once. The layout (schema version :data:`SCHEMA_VERSION`)::

    <out>/meta/info.json        schema + code version, agent/camera/sampling config, seed, totals
    <out>/meta/scenes.parquet   one row per (scene, action): status, error, map figures, episodes
    <out>/meta/shards.parquet   one row per shard: path, action, scene, index, rows, sha256, seed
    <out>/data/<action>/<scene>/shard-00000.parquet

A shard holds one row per episode (:data:`EPISODE_SCHEMA`, the columns of
:class:`~a2data.records.EpisodeRecord`). Every file is written through
:func:`~a2data.atomic.atomic_write`, so a reader never sees a half-written file
under a final name. The same records give a
byte-identical shard: the Parquet options are fixed (:class:`ParquetFormat`) and
no timestamp is stored.

Images are HF ``datasets``-style ``struct{bytes, path}`` and every Parquet file
carries the ``huggingface`` schema metadata, so
``datasets.load_dataset("parquet", data_files=...)`` decodes ``goal_image`` as a
PIL image and the list columns with their lengths.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from a2data.arrow import arrow_array
from a2data.atomic import atomic_write, sha256_file
from a2data.errors import DatasetError
from a2data.jsontypes import parse_json, to_json
from a2data.names import UnsafeNameError, check_path_name
# EpisodeRecord is also reachable here, its documented name (a2data.shards.EpisodeRecord).
from a2data.records import PATH_COMPONENT, EpisodeRecord

SCHEMA_VERSION = 1
"""Version of this layout and of every schema below; bump on any incompatible change."""

A2DATA_METADATA_KEY = b"a2data"
"""Parquet schema-metadata key holding ``{"schema_version": ..., "table": ...}``."""
HF_METADATA_KEY = b"huggingface"
"""Parquet schema-metadata key read by HF ``datasets`` (``{"info": {"features": ...}}``)."""

META_DIR = "meta"
DATA_DIR = "data"
EMBEDDINGS_DIR = "embeddings"
"""Folder under the dataset root holding one sub-folder per CLIP model (``a2data embed``)."""
INFO_NAME = "info.json"
SCENES_NAME = "scenes.parquet"
SHARDS_NAME = "shards.parquet"
SHARD_NAME = "shard-{index:05d}.parquet"
"""File name of shard ``index`` inside ``data/<action>/<scene>/``."""
SHARD_NAME_PATTERN = re.compile(r"shard-(\d{5,})\.parquet")

SCENE_STATUSES = ("ok", "failed", "skipped")

# --- Schemas ---

POSITION = pa.list_(pa.float64(), 3)
"""(3,) float64 world-frame point (+Y up)."""
ROTATION = pa.list_(pa.float64(), 4)
"""(4,) float64 quaternion ``[x, y, z, w]``."""
IMAGE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
"""HF ``datasets`` Image storage: encoded bytes (PNG) and an optional path (null here)."""
_NUMPY_OF = {pa.int8(): np.int8, pa.int32(): np.int32}
"""numpy dtype of an empty list column's values (entrance ids, expert actions)."""

_EPISODE_FIELDS = [
    pa.field("episode_id", pa.int64()),
    pa.field("scene_id", pa.string()),
    pa.field("action", pa.string()),
    pa.field("level", pa.int32()),
    pa.field("region_id", pa.int32()),
    pa.field("region_label", pa.string()),
    pa.field("entrance_ids", pa.list_(pa.int32())),
    pa.field("start_position", POSITION),
    pa.field("start_rotation", ROTATION),
    pa.field("goal_position", POSITION),
    pa.field("goal_rotation", ROTATION),
    pa.field("goal_radius", pa.float64()),
    pa.field("goal_image_position", POSITION),
    pa.field("goal_image_rotation", ROTATION),
    pa.field("goal_image", IMAGE),
    pa.field("geodesic_distance", pa.float64()),
    pa.field("euclidean_distance", pa.float64()),
    pa.field("path", pa.list_(POSITION)),
    pa.field("expert_actions", pa.list_(pa.int8())),
    pa.field("seed", pa.int64()),
]
IMAGE_COLUMNS = ("goal_image",)
"""Columns stored as HF images."""

_SCENE_FIELDS = [
    pa.field("scene_id", pa.string()),
    pa.field("uri", pa.string()),
    pa.field("source", pa.string()),
    pa.field("action", pa.string()),
    pa.field("status", pa.string()),
    pa.field("error", pa.string()),
    pa.field("navigable_area_m2", pa.float64()),
    pa.field("num_regions", pa.int32()),
    pa.field("num_entrances", pa.int32()),
    pa.field("episodes", pa.int64()),
    pa.field("regions_inferred", pa.bool_()),  # regions from a2data.rooms (URI option regions=)
]
SCENES_KEY = ("scene_id", "action")
"""Unique key of a scenes-table row; rows are stored sorted by it."""
SCENES_OPTIONAL = ("error", "navigable_area_m2", "num_regions", "num_entrances", "episodes", "regions_inferred")
"""Scenes-table columns that may be left out of a row (a failed scene has no map)."""

_SHARD_FIELDS = [
    pa.field("path", pa.string()),
    pa.field("action", pa.string()),
    pa.field("scene_id", pa.string()),
    pa.field("shard_index", pa.int32()),
    pa.field("rows", pa.int64()),
    pa.field("sha256", pa.string()),
    pa.field("seed", pa.int64()),
    pa.field("rejections", pa.string()),  # JSON {reason: count} of the sampling run
]
SHARDS_KEY = ("action", "scene_id", "shard_index")
"""Unique key of a shards-table row; rows are stored sorted by it."""

_HF_DTYPES = {
    pa.bool_(): "bool", pa.int8(): "int8", pa.int16(): "int16", pa.int32(): "int32",
    pa.int64(): "int64", pa.float32(): "float32", pa.float64(): "float64",
    pa.string(): "string", pa.binary(): "binary",
}


def _hf_feature(arrow_type: pa.DataType, image: bool = False) -> dict:
    """HF ``datasets`` feature JSON of one arrow type (``Sequence`` is read by datasets 2.x–5.x)."""
    if image:
        return {"_type": "Image"}
    if pa.types.is_fixed_size_list(arrow_type):
        return {"_type": "Sequence", "feature": _hf_feature(arrow_type.value_type), "length": arrow_type.list_size}
    if pa.types.is_list(arrow_type):
        return {"_type": "Sequence", "feature": _hf_feature(arrow_type.value_type)}
    return {"_type": "Value", "dtype": _HF_DTYPES[arrow_type]}


def _schema(table: str, columns: list[pa.Field], image_columns: Sequence[str] = ()) -> pa.Schema:
    features = {f.name: _hf_feature(f.type, f.name in image_columns) for f in columns}
    metadata = {
        A2DATA_METADATA_KEY: json.dumps({"schema_version": SCHEMA_VERSION, "table": table}).encode(),
        HF_METADATA_KEY: json.dumps({"info": {"features": features}}).encode(),
    }
    return pa.schema(columns, metadata=metadata)


EPISODE_SCHEMA = _schema("episodes", _EPISODE_FIELDS, IMAGE_COLUMNS)
"""One row per episode; the columns of every shard."""
SCENES_SCHEMA = _schema("scenes", _SCENE_FIELDS)
"""``meta/scenes.parquet``: one row per (scene, action)."""
SHARDS_SCHEMA = _schema("shards", _SHARD_FIELDS)
"""``meta/shards.parquet``: one row per shard."""

# A shard row is an EpisodeRecord: same names, same order (checked once, at import).
assert tuple(f.name for f in fields(EpisodeRecord)) == tuple(EPISODE_SCHEMA.names)


@dataclass(frozen=True)
class ParquetFormat:
    """Fixed Parquet writer options: the same table always gives the same bytes."""

    compression: str = "zstd"
    """Codec of every column."""
    compression_level: int = 3
    """zstd level (3 = zstd's default: fast, images are PNG already)."""
    row_group_size: int = 256
    """Rows per row group: a reader decodes ~256 goal images at a time."""
    data_page_size: int = 1 << 20
    """Target data page size (bytes)."""
    parquet_version: str = "2.6"
    """Parquet format version written."""


PARQUET_FORMAT = ParquetFormat()


def _statistics_columns(schema: pa.Schema) -> list[str]:
    """Scalar numeric/string columns get min/max statistics; images and lists none."""
    return [f.name for f in schema if not pa.types.is_nested(f.type) and not pa.types.is_binary(f.type)]


def _dictionary_columns(schema: pa.Schema) -> list[str]:
    return [f.name for f in schema if pa.types.is_string(f.type)]


def _write_parquet(table: pa.Table, path: Path, fmt: ParquetFormat) -> None:
    pq.write_table(
        table,
        path,
        row_group_size=fmt.row_group_size,
        compression=fmt.compression,
        compression_level=fmt.compression_level,
        data_page_size=fmt.data_page_size,
        version=fmt.parquet_version,
        use_dictionary=_dictionary_columns(table.schema),
        write_statistics=_statistics_columns(table.schema),
        write_page_index=False,
        store_schema=True,
    )


# --- Layout ---


def _check_component(kind: str, value: str) -> None:
    check_path_name(value, kind)
    if not PATH_COMPONENT.fullmatch(value):
        raise UnsafeNameError(f"{kind} {value!r} is not a folder name (letters, digits, '-', '_', '.', not leading '.')")


@dataclass(frozen=True)
class DatasetLayout:
    """Where every file of a dataset rooted at ``root`` lives."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def meta_dir(self) -> Path:
        return self.root / META_DIR

    @property
    def data_dir(self) -> Path:
        return self.root / DATA_DIR

    @property
    def info_path(self) -> Path:
        return self.meta_dir / INFO_NAME

    @property
    def scenes_path(self) -> Path:
        return self.meta_dir / SCENES_NAME

    @property
    def shards_path(self) -> Path:
        return self.meta_dir / SHARDS_NAME

    def shard_dir(self, action: str, scene_id: str) -> Path:
        _check_component("action", action)
        _check_component("scene id", scene_id)
        return self.data_dir / action / scene_id

    def shard_path(self, action: str, scene_id: str, shard_index: int) -> Path:
        if int(shard_index) < 0:
            raise ValueError(f"shard index must be >= 0, got {shard_index}")
        return self.shard_dir(action, scene_id) / SHARD_NAME.format(index=int(shard_index))

    def relative(self, path: Path | str) -> str:
        """``path`` relative to the root, POSIX separators (as stored in ``shards.parquet``)."""
        path = Path(path)
        if not path.is_absolute():
            path = Path.cwd() / path
        root = self.root if self.root.is_absolute() else Path.cwd() / self.root
        try:
            return path.relative_to(root).as_posix()
        except ValueError:
            raise ValueError(f"{path} is not inside the dataset at {self.root}") from None

    def resolve(self, relative: str) -> Path:
        """Inverse of :meth:`relative`."""
        return self.root / Path(relative)

    def shard_files(self) -> list[Path]:
        """Every final shard file under ``data/``, sorted (temporary files are hidden, so left out)."""
        if not self.data_dir.is_dir():
            return []
        return sorted(p for p in self.data_dir.glob("*/*/shard-*.parquet") if SHARD_NAME_PATTERN.fullmatch(p.name))

    def stale_temp_files(self) -> list[Path]:
        """Temporary files left by an interrupted write (safe to delete when no build runs)."""
        found = [*self.meta_dir.glob(".*.tmp-*"), *self.data_dir.glob("*/*/.*.tmp-*")]
        return sorted(p for p in found if p.is_file())


# --- Records <-> arrow ---


def _column_to_arrow(values: list, arrow_type: pa.DataType) -> pa.Array:
    """One column from per-record values, vectorised over records (:mod:`a2data.arrow`:
    no pandas import)."""
    n = len(values)
    if arrow_type == IMAGE:
        return pa.StructArray.from_arrays(
            [arrow_array(values, pa.binary()), pa.nulls(n, pa.string())], fields=list(IMAGE)
        )
    if pa.types.is_fixed_size_list(arrow_type):
        k = arrow_type.list_size
        flat = np.stack(values).reshape(-1) if n else np.empty(0)
        return pa.FixedSizeListArray.from_arrays(arrow_array(flat, arrow_type.value_type), k)
    if pa.types.is_list(arrow_type):
        inner = arrow_type.value_type
        lengths = np.fromiter((len(v) for v in values), dtype=np.int64, count=n)
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
        if pa.types.is_fixed_size_list(inner):
            flat = np.concatenate([v.reshape(-1) for v in values]) if n else np.empty(0)
            child = pa.FixedSizeListArray.from_arrays(arrow_array(flat, inner.value_type), inner.list_size)
        else:
            flat = np.concatenate(values) if n else np.empty(0, _NUMPY_OF[inner])
            child = arrow_array(flat, inner)
        return pa.ListArray.from_arrays(arrow_array(offsets, pa.int32()), child)
    return arrow_array(values, arrow_type)


def records_to_table(records: Sequence[EpisodeRecord]) -> pa.Table:
    """Arrow table of :data:`EPISODE_SCHEMA` with one row per record, in order."""
    columns = [
        _column_to_arrow([getattr(r, f.name) for r in records], f.type) for f in EPISODE_SCHEMA
    ]
    return pa.Table.from_arrays(columns, schema=EPISODE_SCHEMA)


def _column_from_arrow(column: pa.ChunkedArray | pa.Array, arrow_type: pa.DataType) -> list:
    """Inverse of :func:`_column_to_arrow`: per-row Python/numpy values."""
    array = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    if arrow_type == IMAGE:
        return array.field("bytes").to_pylist()
    if pa.types.is_fixed_size_list(arrow_type):
        flat = array.flatten().to_numpy(zero_copy_only=False)
        return list(flat.reshape(len(array), arrow_type.list_size))
    if pa.types.is_list(arrow_type):
        offsets = array.offsets.to_numpy()
        inner = arrow_type.value_type
        child = array.flatten()
        if pa.types.is_fixed_size_list(inner):
            flat = child.flatten().to_numpy(zero_copy_only=False).reshape(-1, inner.list_size)
        else:
            flat = child.to_numpy(zero_copy_only=False)
        offsets = offsets - offsets[0]
        return [flat[a:b] for a, b in zip(offsets[:-1], offsets[1:])]
    return array.to_pylist()


def iter_records(table: pa.Table, batch_rows: int = PARQUET_FORMAT.row_group_size) -> Iterator[EpisodeRecord]:
    """Episode records of a table read with :func:`read_shard`, in row order.

    Columns are converted ``batch_rows`` rows at a time, so memory stays bounded.
    """
    for batch in table.to_batches(max_chunksize=batch_rows):
        columns = [_column_from_arrow(batch.column(f.name), f.type) for f in EPISODE_SCHEMA]
        for values in zip(*columns):
            yield EpisodeRecord(*values)


# --- Shards ---


@dataclass(frozen=True)
class ShardInfo:
    """A written shard: final ``path``, number of ``rows`` and ``sha256`` of the file bytes."""

    path: Path
    rows: int
    sha256: str

    def as_row(
        self, layout: DatasetLayout, action: str, scene_id: str, shard_index: int, seed: int,
        rejections: Mapping[str, int] | None = None,
    ) -> dict:
        """The ``meta/shards.parquet`` row of this shard (``rejections``: reason → count)."""
        return {
            "path": layout.relative(self.path), "action": action, "scene_id": scene_id,
            "shard_index": int(shard_index), "rows": int(self.rows), "sha256": self.sha256, "seed": int(seed),
            "rejections": json.dumps(dict(sorted((rejections or {}).items()))),
        }


def write_shard(path: Path | str, records: Sequence[EpisodeRecord], fmt: ParquetFormat = PARQUET_FORMAT) -> ShardInfo:
    """Write ``records`` (one scene, one action, one shard seed) atomically to ``path``.

    The same records give byte-identical files. Episode ids must increase.
    """
    path = Path(path)
    records = list(records)
    for name in ("scene_id", "action", "seed"):
        values = sorted({getattr(r, name) for r in records})
        if len(values) > 1:
            raise ValueError(f"shard {path}: records mix {name} values {values[:5]}")
    return write_episode_table(path, records_to_table(records), [r.episode_id for r in records], fmt)


def write_episode_table(path: Path | str, table: pa.Table, episode_ids: Sequence[int],
                        fmt: ParquetFormat = PARQUET_FORMAT) -> ShardInfo:
    """Write one shard's episode ``table`` (rows in ``episode_ids`` order) atomically to
    ``path``: the one writer of every shard kind (episodes, VLN episodes).

    The same table gives byte-identical files. Episode ids must increase.
    """
    path = Path(path)
    ids = np.asarray(episode_ids, dtype=np.int64)
    if np.any(np.diff(ids) <= 0):
        raise ValueError(f"shard {path}: episode ids must be strictly increasing")
    digest = atomic_write(path, lambda tmp: _write_parquet(table, tmp, fmt))
    return ShardInfo(path=path, rows=table.num_rows, sha256=digest)


ADDED_COLUMNS = {"scenes": ("regions_inferred",)}
"""Columns added to a table within its schema version: files written before read them as null."""


def _schema_problems(schema: pa.Schema, expected: pa.Schema, table: str) -> list[str]:
    """What is wrong with a file schema against ``expected`` (empty if it matches)."""
    raw = (schema.metadata or {}).get(A2DATA_METADATA_KEY)
    if raw is None:
        return [f"no {A2DATA_METADATA_KEY.decode()!r} schema metadata (not written by a2data)"]
    try:
        meta = json.loads(raw)
        version, kind = meta["schema_version"], meta.get("table")
    except (ValueError, KeyError, TypeError, RecursionError):
        return [f"unreadable {A2DATA_METADATA_KEY.decode()!r} schema metadata {raw[:80]!r}"]
    if version != SCHEMA_VERSION:
        return [f"schema version {version}, this a2data reads {SCHEMA_VERSION}"]
    problems = [] if kind == table else [f"holds a {kind!r} table, expected {table!r}"]
    for f in expected:
        index = schema.get_field_index(f.name)
        if index < 0 and f.name in ADDED_COLUMNS.get(table, ()):
            continue
        if index < 0:
            problems.append(f"missing column {f.name!r} ({f.type})")
        elif schema.field(index).type != f.type:
            problems.append(f"column {f.name!r} is {schema.field(index).type}, expected {f.type}")
    return problems


def read_table(path: Path, expected: pa.Schema, table: str) -> pa.Table:
    """A Parquet file checked against ``expected`` (schema version, table kind, columns);
    :class:`DatasetError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such file")
    try:
        data = pq.read_table(path)
    except (pa.ArrowException, OSError, UnicodeDecodeError, ValueError) as e:
        raise DatasetError(f"{path}: not a readable Parquet file ({e})") from None
    problems = _schema_problems(data.schema, expected, table)
    if problems:
        raise DatasetError(f"{path}: " + "; ".join(problems))
    return data


def read_shard(path: Path | str) -> pa.Table:
    """Read a shard, checking schema version and columns; raise :class:`DatasetError` naming the file."""
    return read_table(Path(path), EPISODE_SCHEMA, "episodes")


def read_shard_records(path: Path | str) -> list[EpisodeRecord]:
    """All episode records of one shard."""
    path = Path(path)
    try:
        return list(iter_records(read_shard(path)))
    except ValueError as e:
        raise DatasetError(f"{path}: {e}") from None


def verify_shard_against(shard_row: Mapping[str, Any], layout: DatasetLayout | Path | str) -> list[str]:
    """Problems of the file a ``shards.parquet`` row describes (empty list: the file is intact).

    Checks that it exists, its sha256, its schema and its row count (from the footer).
    """
    layout = layout if isinstance(layout, DatasetLayout) else DatasetLayout(Path(layout))
    path = layout.resolve(shard_row["path"])
    if not path.is_file():
        return [f"{shard_row['path']}: missing"]
    problems = []
    digest = sha256_file(path)
    if digest != shard_row["sha256"]:
        problems.append(f"{shard_row['path']}: sha256 {digest[:12]}…, expected {shard_row['sha256'][:12]}…")
    try:
        footer = pq.ParquetFile(path).metadata
        schema = pq.read_schema(path)
    except (pa.ArrowException, OSError) as e:
        return [*problems, f"{shard_row['path']}: not a readable Parquet file ({e})"]
    problems += [f"{shard_row['path']}: {p}" for p in _schema_problems(schema, EPISODE_SCHEMA, "episodes")]
    if footer.num_rows != shard_row["rows"]:
        problems.append(f"{shard_row['path']}: {footer.num_rows} rows, expected {shard_row['rows']}")
    return problems


# --- Meta: info.json, scenes.parquet, shards.parquet ---


def code_version() -> str:
    """The toolkit version stamped into ``info.json`` (``a2data.__version__``)."""
    import a2data

    return a2data.__version__


def write_info(layout: DatasetLayout, info: Mapping[str, Any]) -> dict:
    """Write ``meta/info.json`` atomically; stamps ``schema_version`` and (unless given) ``code_version``.

    Returns the dict written. Keys are sorted so equal dicts give equal bytes.
    """
    info = dict(info)
    if info.setdefault("schema_version", SCHEMA_VERSION) != SCHEMA_VERSION:
        raise ValueError(f"info schema_version {info['schema_version']} != {SCHEMA_VERSION}")
    info.setdefault("code_version", code_version())
    text = json.dumps(to_json(info), indent=2, sort_keys=True) + "\n"
    atomic_write(layout.info_path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return info


def read_info(layout: DatasetLayout) -> dict:
    """``meta/info.json``; :class:`DatasetError` if missing, unreadable or of another schema version."""
    path = layout.info_path
    if not path.is_file():
        raise DatasetError(f"no dataset at {layout.root} ({META_DIR}/{INFO_NAME} missing)")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise DatasetError(f"{path}: not UTF-8 text ({e})") from None
    info = parse_json(text, str(path), DatasetError)
    if not isinstance(info, dict) or "schema_version" not in info:
        raise DatasetError(f"{path}: expected a JSON object with a 'schema_version' key")
    if info["schema_version"] != SCHEMA_VERSION:
        raise DatasetError(
            f"dataset at {layout.root} has schema version {info['schema_version']}, this a2data writes {SCHEMA_VERSION}"
        )
    return info


def _rows_table(rows: Iterable[Mapping], schema: pa.Schema, key: Sequence[str], optional: Sequence[str] = ()) -> pa.Table:
    names = set(schema.names)
    rows = [dict(r) for r in rows]
    for i, row in enumerate(rows):
        missing = names - set(optional) - set(row)
        unknown = set(row) - names
        if missing or unknown:
            raise ValueError(f"row {i} {row}: missing {sorted(missing)}, unknown {sorted(unknown)}")
    keys = [tuple(r[k] for k in key) for r in rows]
    if len(set(keys)) != len(keys):
        duplicates = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"rows repeat the key {tuple(key)}: {duplicates[:5]}")
    rows = [rows[i] for i in sorted(range(len(rows)), key=keys.__getitem__)]
    columns = [arrow_array([row.get(f.name) for row in rows], f.type) for f in schema]
    return pa.Table.from_arrays(columns, schema=schema)


def write_scenes_table(layout: DatasetLayout, rows: Iterable[Mapping], fmt: ParquetFormat = PARQUET_FORMAT) -> None:
    """Write ``meta/scenes.parquet`` (the full list of rows) atomically, sorted by (scene_id, action).

    A row needs ``scene_id, uri, source, action, status``; ``error`` defaults to ""
    and the map figures to null (a failed scene has none).
    """
    rows = [{"error": "", **r} for r in rows]
    bad = [r for r in rows if r.get("status") not in SCENE_STATUSES]
    if bad:
        raise ValueError(f"scene status must be one of {SCENE_STATUSES}, got {bad[0].get('status')!r} in {bad[0]}")
    table = _rows_table(rows, SCENES_SCHEMA, SCENES_KEY, SCENES_OPTIONAL)
    atomic_write(layout.scenes_path, lambda tmp: _write_parquet(table, tmp, fmt))


def write_shards_table(layout: DatasetLayout, rows: Iterable[Mapping], fmt: ParquetFormat = PARQUET_FORMAT) -> None:
    """Write ``meta/shards.parquet`` (the full list of rows, see :meth:`ShardInfo.as_row`) atomically."""
    table = _rows_table(rows, SHARDS_SCHEMA, SHARDS_KEY)
    atomic_write(layout.shards_path, lambda tmp: _write_parquet(table, tmp, fmt))


def _read_rows(path: Path, schema: pa.Schema, table: str, missing_ok: bool) -> list[dict]:
    if missing_ok and not path.exists():
        return []
    data = read_table(path, schema, table)
    for name in ADDED_COLUMNS.get(table, ()):
        if data.schema.get_field_index(name) < 0:
            data = data.append_column(schema.field(name), pa.nulls(len(data), schema.field(name).type))
    try:
        return data.select(schema.names).to_pylist()
    except (pa.ArrowException, UnicodeDecodeError, ValueError, OverflowError) as e:
        raise DatasetError(f"{path}: unreadable values ({type(e).__name__}: {str(e)[:120]})") from None


def read_scenes_table(layout: DatasetLayout, missing_ok: bool = False) -> list[dict]:
    """Rows of ``meta/scenes.parquet`` (``[]`` if absent and ``missing_ok``)."""
    return _read_rows(layout.scenes_path, SCENES_SCHEMA, "scenes", missing_ok)


def read_shards_table(layout: DatasetLayout, missing_ok: bool = False) -> list[dict]:
    """Rows of ``meta/shards.parquet`` (``[]`` if absent and ``missing_ok``)."""
    return _read_rows(layout.shards_path, SHARDS_SCHEMA, "shards", missing_ok)
