"""Random damage to a small dataset's files: every reader gives exactly the pristine result
or a clear error (exit 1/2) — never a traceback, never silently different episodes.

Seeded: a few hundred single-byte flips and truncations of the meta files and shards, each
read back through ``open_dataset`` (index, every record, the scenes table) and
``a2data verify --files-only``; a sample also through ``a2data export habitat``.
"""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import numpy as np
import pytest

from a2data.cli import main
from a2data.errors import InputError
from a2data.reader import open_dataset

from dataset_fixtures import build_dataset

SEED = 20261215
MUTATIONS = 240
EXPORT_EVERY = 30
"""Every n-th mutation also goes through ``a2data export habitat`` (it regenerates the scene: slower)."""


def read_everything(root: Path):
    """What a reader sees: shard index, every record's fields, the scenes table."""
    dataset = open_dataset(root)
    entries = [(e.action, e.scene_id, e.shard_index, e.rows, e.first_episode_id, e.split, dict(e.rejections))
               for e in dataset.entries]
    records = []
    for record in dataset.records():
        records.append(tuple(v.tobytes() if isinstance(v, np.ndarray) else v for v in vars(record).values()))
    return entries, records, dataset.scenes_table(), dataset.info.to_dict()


def export_bytes(root: Path, out: Path) -> int | dict:
    code = main(["export", "habitat", str(root), "--out", str(out), "--overwrite"])
    if code != 0:
        return code
    return {p.relative_to(out).as_posix(): gzip.decompress(p.read_bytes()) if p.suffix == ".gz" else p.read_bytes()
            for p in sorted(out.rglob("*")) if p.is_file() and "scenes" not in p.parts}


def mutate(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    if len(data) and rng.random() < 0.75:
        offset = int(rng.integers(len(data)))
        bit = int(rng.integers(8))
        changed = bytearray(data)
        changed[offset] ^= 1 << bit
        return bytes(changed), f"flip bit {bit} of byte {offset}"
    size = int(rng.integers(len(data))) if len(data) else 0
    return data[:size], f"truncate to {size} of {len(data)} bytes"


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    root = build_dataset(tmp_path_factory.mktemp("fuzz"), ("procedural:11",), ("goTo",), episodes=4, shard_size=2)
    return root


def test_damage_gives_the_pristine_result_or_a_clear_error(pristine, tmp_path, capsys):
    work = tmp_path / "ds"
    shutil.copytree(pristine, work)
    expected = read_everything(work)
    expected_export = export_bytes(work, tmp_path / "export")
    assert isinstance(expected_export, dict) and expected_export
    files = sorted(p.relative_to(work) for p in work.rglob("*") if p.is_file() and p.name != "build.lock")
    assert len(files) == 5  # info.json, two meta tables, two shards
    rng = np.random.default_rng(SEED)
    outcomes = {"pristine": 0, "error": 0}
    for i in range(MUTATIONS):
        rel = files[int(rng.integers(len(files)))]
        original = (pristine / rel).read_bytes()
        damaged, how = mutate(original, rng)
        (work / rel).write_bytes(damaged)
        where = f"mutation {i}: {rel}: {how}"
        try:
            seen = read_everything(work)
        except InputError as error:  # DatasetError, SceneError...: a message, the CLI's exit 2
            assert str(error), where
            outcomes["error"] += 1
        else:
            assert seen == expected, f"{where}: read back different episodes without an error"
            outcomes["pristine"] += 1
        code = main(["verify", str(work), "--files-only", "--no-scenes"])
        printed = capsys.readouterr()
        assert code in (0, 1, 2), where
        assert "Traceback" not in printed.err, where
        if code == 0:
            assert damaged == original or seen == expected, f"{where}: verify passed a damaged dataset"
        if i % EXPORT_EVERY == 0:
            got = export_bytes(work, tmp_path / "export")
            assert got == expected_export or got in (1, 2), f"{where}: export gave other episodes"
            assert "Traceback" not in capsys.readouterr().err, where
        (work / rel).write_bytes(original)
    print(f"{MUTATIONS} mutations: {outcomes}")
    assert outcomes["error"] > MUTATIONS // 2
