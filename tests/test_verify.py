"""``a2data verify``: a fresh build passes; flipped bytes, truncated, deleted and unlisted
shards and rows that break an invariant are each reported with their file (and row)."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from a2data.metadata import read_dataset_info, write_tables
import pytest

from dataset_fixtures import build_dataset, run_command
from a2data.shards import (
    DatasetLayout,
    read_shard_records,
    read_shards_table,
    records_to_table,
    sha256_file,
    write_shard,
    write_shards_table,
)
from a2data.verify import VerifyConfig, verify_dataset

SCENES = ("procedural:51", "procedural:52")


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("verify"), SCENES, ("goTo", "exit"), episodes=4)


@pytest.fixture
def copy(built, tmp_path) -> Path:
    """A fresh copy of the built dataset to damage."""
    return Path(shutil.copytree(built, tmp_path / "ds"))


def shard(root: Path, action: str = "goTo", index: int = 1) -> tuple[str, Path]:
    layout = DatasetLayout(root)
    row = next(r for r in read_shards_table(layout) if r["action"] == action and r["shard_index"] == index)
    return row["path"], layout.resolve(row["path"])


def relist(root: Path, path: Path) -> None:
    """Record a rewritten shard's new sha256 and rows, so only its rows are wrong."""
    layout = DatasetLayout(root)
    rows = read_shards_table(layout)
    rel = layout.relative(path)
    footer = pq.read_metadata(path)
    for row in rows:
        if row["path"] == rel:
            row.update(sha256=sha256_file(path), rows=footer.num_rows)
    write_tables(layout, read_dataset_info(layout), shard_rows=rows)  # the table's new sha256 into info.json


def test_fresh_build_is_clean(built, capsys):
    report = verify_dataset(built)
    assert report.ok, [str(p) for p in report.problems]
    assert report.shards == 8 and report.rows == 16
    assert run_command("verify", [str(built)]) == 0
    assert "ok: 8 shards, 16 rows" in capsys.readouterr().out


def test_flipped_byte_is_caught(copy, capsys):
    rel, path = shard(copy)
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x01
    path.write_bytes(bytes(data))
    problems = verify_dataset(copy).problems
    assert any(p.file == rel and p.row is None and p.message.startswith("sha256") for p in problems)
    assert run_command("verify", [str(copy)]) == 1
    assert f"{rel}: sha256" in capsys.readouterr().out


def test_truncated_shard_is_caught(copy, capsys):
    rel, path = shard(copy)
    path.write_bytes(path.read_bytes()[:-100])
    messages = [p.message for p in verify_dataset(copy).problems if p.file == rel]
    assert any(m.startswith("sha256") for m in messages)
    assert any("not a readable Parquet file" in m for m in messages)
    assert run_command("verify", [str(copy), "--files-only"]) == 1
    assert f"{rel}: not a readable Parquet file" in capsys.readouterr().out


def test_deleted_and_unlisted_shards_are_caught(copy):
    rel, path = shard(copy, "exit", 0)
    path.unlink()
    extra = path.with_name("shard-00009.parquet")
    shutil.copy(shard(copy, "goTo", 0)[1], extra)
    problems = {str(p) for p in verify_dataset(copy).problems}
    assert f"{rel}: missing" in problems
    assert f"{DatasetLayout(copy).relative(extra)}: shard file not listed in meta/shards.parquet" in problems


def test_broken_rows_are_reported_with_file_and_row(copy):
    rel, path = shard(copy)
    records = read_shard_records(path)
    first, second = records
    shifted = second.path.copy()
    shifted[0, 0] += 0.5
    bad = [
        dataclasses.replace(first, expert_actions=first.expert_actions[:-1]),  # STOP removed
        dataclasses.replace(second, path=shifted, start_position=second.start_position + [100.0, 0.0, 0.0]),
    ]
    write_shard(path, bad)
    relist(copy, path)
    problems = [p for p in verify_dataset(copy).problems if p.file == rel]
    by_row = {0: [p.message for p in problems if p.row == 0], 1: [p.message for p in problems if p.row == 1]}
    assert any("ends with" in m and "expected STOP" in m for m in by_row[0])
    assert any(m.startswith("start_position") and "outside the scene bounds" in m for m in by_row[1])
    assert any(m.startswith("path starts") for m in by_row[1])
    assert any(m.startswith("geodesic_distance") for m in by_row[1])
    assert not verify_dataset(copy, VerifyConfig(rows=False)).problems  # the files match meta/


def test_rotations_and_ids_are_checked(copy):
    rel, path = shard(copy)
    table = records_to_table(read_shard_records(path))
    rotation = np.array(table.column("goal_rotation").to_pylist())
    rotation[1] *= 1.1
    ids = table.column("episode_id").to_numpy() + 5
    table = table.set_column(table.schema.get_field_index("goal_rotation"), table.schema.field("goal_rotation"),
                             pa.FixedSizeListArray.from_arrays(pa.array(rotation.ravel()), 4))
    table = table.set_column(0, table.schema.field("episode_id"), pa.array(ids, pa.int64()))
    pq.write_table(table, path, row_group_size=256)
    relist(copy, path)
    problems = [p for p in verify_dataset(copy).problems if p.file == rel]
    assert any(p.row == 1 and p.message.startswith("goal_rotation has length 1.1") for p in problems)
    assert {p.row for p in problems if p.message.startswith("episode_id")} == {0, 1}


def test_not_a_dataset_is_a_user_error(tmp_path):
    assert run_command("verify", [str(tmp_path)]) == 2
