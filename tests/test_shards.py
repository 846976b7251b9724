"""Dataset layout, episode shards and meta tables (a2data.shards)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import fields, replace
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from a2data import shards
from a2data.agent import ACTION_NAMES, yaw_to_quaternion
from a2data.errors import DatasetError
from a2data.shards import (
    SCHEMA_VERSION,
    DatasetLayout,
    EpisodeRecord,
    ParquetFormat,
    iter_records,
    read_info,
    read_scenes_table,
    read_shard,
    read_shard_records,
    read_shards_table,
    sha256_file,
    verify_shard_against,
    write_info,
    write_scenes_table,
    write_shard,
    write_shards_table,
)

SCENE, ACTION = "procedural-3", "goInto"
IMAGE_HW = (24, 32)


def make_png(rng: np.random.Generator, hw: tuple[int, int] = IMAGE_HW) -> bytes:
    ok, buf = cv2.imencode(".png", rng.integers(0, 256, (*hw, 3), dtype=np.uint8))
    assert ok
    return buf.tobytes()


def make_record(rng: np.random.Generator, episode_id: int, seed: int = 1234) -> EpisodeRecord:
    """A valid episode with a random-walk path; some have empty lists or a one-point path."""
    n = int(rng.integers(1, 9))
    path = np.cumsum(rng.normal(scale=0.25, size=(n, 3)) * [1, 0, 1], axis=0) + [1.0, 0.1, -2.0]
    yaw = rng.uniform(-np.pi, np.pi, size=3)
    return EpisodeRecord(
        episode_id=episode_id,
        scene_id=SCENE,
        action=ACTION,
        level=int(rng.integers(0, 2)),
        region_id=int(rng.integers(-1, 5)),
        region_label=str(rng.choice(["", "kitchen", "bedroom"])),
        entrance_ids=rng.integers(0, 4, size=int(rng.integers(0, 3))),
        start_position=path[0],
        start_rotation=yaw_to_quaternion(yaw[0]),
        goal_position=path[-1],
        goal_rotation=yaw_to_quaternion(yaw[1]),
        goal_radius=1.0,
        goal_image_position=path[n // 2],
        goal_image_rotation=yaw_to_quaternion(yaw[2]),
        goal_image=make_png(rng),
        geodesic_distance=float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()),
        euclidean_distance=float(np.linalg.norm(path[-1] - path[0])),
        path=path,
        expert_actions=rng.integers(0, len(ACTION_NAMES), size=int(rng.integers(0, 12))),
        seed=seed,
    )


@pytest.fixture
def records() -> list[EpisodeRecord]:
    """11 episodes; the first has no expert actions, no entrances and a one-point path (edge cases)."""
    rng = np.random.default_rng(7)
    out = [make_record(rng, i) for i in range(11)]
    first = out[0]
    out[0] = replace(first, expert_actions=[], entrance_ids=[], path=first.path[:1], goal_position=first.path[0])
    return out


@pytest.fixture
def layout(tmp_path: Path) -> DatasetLayout:
    return DatasetLayout(tmp_path / "out")


def test_schema_and_record_fields_are_defined_once():
    assert [f.name for f in fields(EpisodeRecord)] == shards.EPISODE_SCHEMA.names
    meta = json.loads(shards.EPISODE_SCHEMA.metadata[b"huggingface"])["info"]["features"]
    assert list(meta) == shards.EPISODE_SCHEMA.names
    assert meta["goal_image"] == {"_type": "Image"}
    assert meta["path"]["feature"]["length"] == 3
    assert json.loads(shards.EPISODE_SCHEMA.metadata[b"a2data"])["schema_version"] == SCHEMA_VERSION


def test_round_trip_over_several_row_groups(layout, records):
    path = layout.shard_path(ACTION, SCENE, 0)
    info = write_shard(path, records, ParquetFormat(row_group_size=4))
    assert info.path == path and info.rows == len(records)
    assert pq.ParquetFile(path).metadata.num_row_groups == 3
    table = read_shard(path)
    assert table.schema.equals(shards.EPISODE_SCHEMA, check_metadata=False)
    back = list(iter_records(table, batch_rows=5))
    assert back == records
    assert read_shard_records(path) == records
    # types survive: read-only numpy arrays of the schema's dtypes
    r = back[0]
    assert r.path.dtype == np.float64 and r.path.shape[1] == 3 and not r.path.flags.writeable
    assert r.expert_actions.dtype == np.int8 and r.entrance_ids.dtype == np.int32
    assert any(len(x.path) == 1 for x in back) and any(len(x.expert_actions) == 0 for x in back)


def test_empty_shard_round_trips(layout):
    info = write_shard(layout.shard_path(ACTION, SCENE, 0), [])
    assert info.rows == 0 and read_shard_records(info.path) == []


def test_same_records_give_identical_bytes(tmp_path, records):
    a = write_shard(tmp_path / "a" / "shard-00000.parquet", records)
    b = write_shard(tmp_path / "b" / "shard-00000.parquet", list(records))
    assert a.path.read_bytes() == b.path.read_bytes()
    assert a.sha256 == b.sha256 == sha256_file(a.path) == hashlib.sha256(a.path.read_bytes()).hexdigest()
    # a different record changes the file
    rng = np.random.default_rng(99)
    c = write_shard(tmp_path / "c" / "shard-00000.parquet", [*records[:-1], make_record(rng, 10)])
    assert c.sha256 != a.sha256


def test_final_name_appears_only_after_a_complete_write(layout, records, monkeypatch):
    path = layout.shard_path(ACTION, SCENE, 0)
    real_write = pq.write_table
    seen = {}

    def watching_write(table, where, **kwargs):
        seen["tmp"] = Path(where)
        seen["final_existed"] = path.exists()
        real_write(table, where, **kwargs)

    monkeypatch.setattr(shards.pq, "write_table", watching_write)
    write_shard(path, records)
    assert seen["final_existed"] is False
    assert seen["tmp"].parent == path.parent and seen["tmp"].name.startswith(".") and not seen["tmp"].exists()
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]


def test_failed_write_leaves_no_file_and_keeps_the_old_one(layout, records, monkeypatch):
    path = layout.shard_path(ACTION, SCENE, 0)

    def half_write(table, where, **kwargs):
        Path(where).write_bytes(b"PAR1 half a shard")
        raise OSError("disk full")

    monkeypatch.setattr(shards.pq, "write_table", half_write)
    with pytest.raises(OSError, match="disk full"):
        write_shard(path, records)
    assert list(path.parent.iterdir()) == []

    monkeypatch.undo()
    old = write_shard(path, records[:3])
    monkeypatch.setattr(shards.pq, "write_table", half_write)
    with pytest.raises(OSError):
        write_shard(path, records)
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]
    assert sha256_file(path) == old.sha256 and len(read_shard_records(path)) == 3
    assert layout.stale_temp_files() == []


def _rewrite(dst: Path, table: pa.Table) -> Path:
    pq.write_table(table, dst)
    return dst


def test_schema_problems_name_the_file(tmp_path, records):
    good = write_shard(tmp_path / "good.parquet", records).path
    table = pq.read_table(good)

    plain = _rewrite(tmp_path / "plain.parquet", table.replace_schema_metadata(None))
    with pytest.raises(DatasetError, match=rf"{plain}.*not written by a2data"):
        read_shard(plain)

    missing = _rewrite(tmp_path / "missing.parquet", table.drop_columns(["goal_radius"]))
    with pytest.raises(DatasetError, match=rf"{missing}.*missing column 'goal_radius'"):
        read_shard(missing)

    cast = table.set_column(
        table.schema.get_field_index("level"), "level", table.column("level").cast(pa.int64())
    )
    wrong = _rewrite(tmp_path / "wrong.parquet", cast)
    with pytest.raises(DatasetError, match=rf"{wrong}.*column 'level' is int64, expected int32"):
        read_shard(wrong)

    truncated = tmp_path / "truncated.parquet"
    truncated.write_bytes(good.read_bytes()[:-100])
    with pytest.raises(DatasetError, match=rf"{truncated}.*not a readable Parquet file"):
        read_shard(truncated)

    with pytest.raises(DatasetError, match="no such file"):
        read_shard(tmp_path / "absent.parquet")


def test_other_schema_version_is_refused(tmp_path, layout, records):
    good = write_shard(tmp_path / "good.parquet", records).path
    table = pq.read_table(good)
    meta = dict(table.schema.metadata)
    meta[b"a2data"] = json.dumps({"schema_version": SCHEMA_VERSION + 1, "table": "episodes"}).encode()
    newer = _rewrite(tmp_path / "newer.parquet", table.replace_schema_metadata(meta))
    with pytest.raises(DatasetError, match=rf"{newer}.*schema version {SCHEMA_VERSION + 1}"):
        read_shard(newer)

    layout.meta_dir.mkdir(parents=True)
    layout.info_path.write_text(json.dumps({"schema_version": 0}))
    with pytest.raises(DatasetError, match=rf"dataset at {layout.root} has schema version 0, this a2data writes 1"):
        read_info(layout)


def test_huggingface_datasets_decodes_the_goal_image(tmp_path, records, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    import datasets
    from PIL import Image

    path = write_shard(tmp_path / "shard-00000.parquet", records).path
    ds = datasets.load_dataset("parquet", data_files=str(path), split="train", cache_dir=str(tmp_path / "cache"))
    assert len(ds) == len(records)
    assert isinstance(ds.features["goal_image"], datasets.Image)
    for row, rec in zip(ds, records):
        image = row["goal_image"]
        assert isinstance(image, Image.Image) and image.size == (IMAGE_HW[1], IMAGE_HW[0])
        decoded = cv2.imdecode(np.frombuffer(rec.goal_image, np.uint8), cv2.IMREAD_COLOR)
        assert np.array_equal(np.asarray(image.convert("RGB")), decoded[:, :, ::-1])
        assert row["episode_id"] == rec.episode_id and row["scene_id"] == SCENE and row["seed"] == rec.seed
        assert np.array_equal(np.array(row["path"]).reshape(-1, 3), rec.path)
        assert row["expert_actions"] == rec.expert_actions.tolist()
        assert row["start_rotation"] == rec.start_rotation.tolist()


def test_record_reports_every_bad_field(records):
    good = {f.name: getattr(records[0], f.name) for f in fields(EpisodeRecord)}
    bad = {
        **good,
        "start_position": [0.0, 1.0],
        "goal_rotation": [0.0, 0.0, 0.0, 2.0],
        "goal_image": b"not an image",
        "expert_actions": [1, 7],
        "path": np.full((2, 3), np.nan),
        "region_id": -3,
    }
    with pytest.raises(ValueError) as err:
        EpisodeRecord(**bad)
    message = str(err.value)
    for name in ("start_position", "goal_rotation", "goal_image", "expert_actions", "path", "region_id"):
        assert f"{name}:" in message
    assert "episode 0" in message and "goal_radius" not in message
    with pytest.raises(ValueError, match="scene_id"):
        EpisodeRecord(**{**good, "scene_id": "../escape"})


def test_write_shard_refuses_mixed_or_unordered_records(tmp_path, records):
    rng = np.random.default_rng(3)
    with pytest.raises(ValueError, match="mix seed"):
        write_shard(tmp_path / "s.parquet", [records[0], make_record(rng, 1, seed=5)])
    with pytest.raises(ValueError, match="strictly increasing"):
        write_shard(tmp_path / "s.parquet", [records[1], records[0]])
    assert not (tmp_path / "s.parquet").exists()


def test_layout_paths(layout, records):
    path = layout.shard_path(ACTION, SCENE, 12)
    assert path == layout.root / "data" / ACTION / SCENE / "shard-00012.parquet"
    assert layout.relative(path) == f"data/{ACTION}/{SCENE}/shard-00012.parquet"
    assert layout.resolve(layout.relative(path)) == path
    assert (layout.info_path, layout.scenes_path, layout.shards_path) == (
        layout.root / "meta" / "info.json", layout.root / "meta" / "scenes.parquet", layout.root / "meta" / "shards.parquet"
    )
    with pytest.raises(ValueError, match="folder name"):
        layout.shard_path("go/To", SCENE, 0)
    write_shard(path, records[:2])
    (path.parent / ".shard-00013.parquet.tmp-1-0").write_bytes(b"half")
    assert layout.shard_files() == [path]
    assert [p.name for p in layout.stale_temp_files()] == [".shard-00013.parquet.tmp-1-0"]


def test_info_round_trip(layout):
    info = {"seed": 3, "agent": {"radius": np.float64(0.1)}, "totals": {"episodes": np.int64(12)}}
    written = write_info(layout, info)
    back = read_info(layout)
    assert back == written and back["schema_version"] == SCHEMA_VERSION
    assert back["agent"]["radius"] == 0.1 and back["totals"]["episodes"] == 12
    assert isinstance(back["code_version"], str) and back["code_version"]
    assert [p.name for p in layout.meta_dir.iterdir()] == ["info.json"]
    with pytest.raises(DatasetError, match="no dataset at"):
        read_info(DatasetLayout(layout.root / "elsewhere"))
    layout.info_path.write_text("{not json")
    with pytest.raises(DatasetError, match=rf"{layout.info_path}.*not valid JSON"):
        read_info(layout)


def test_scenes_table_round_trip_and_rewrite(layout):
    rows = [
        {"scene_id": "b", "uri": "procedural:2", "source": "procedural", "action": "goTo", "status": "ok",
         "navigable_area_m2": 41.5, "num_regions": 5, "num_entrances": 7, "episodes": 20},
        {"scene_id": "a", "uri": "x.glb", "source": "mesh", "action": "goTo", "status": "failed",
         "error": "SceneError: no floor"},
    ]
    write_scenes_table(layout, rows)
    back = read_scenes_table(layout)
    assert [r["scene_id"] for r in back] == ["a", "b"]
    assert back[0]["navigable_area_m2"] is None and back[0]["error"] == "SceneError: no floor"
    assert back[1]["error"] == "" and back[1]["num_entrances"] == 7
    assert read_scenes_table(DatasetLayout(layout.root / "none"), missing_ok=True) == []

    # The table is rewritten whole: a resumed scene's row replaces the old one, rows stay sorted by key.
    resumed = {**back[0], "status": "ok", "error": "", "episodes": 4}
    added = {**back[1], "action": "exit", "episodes": 9}
    write_scenes_table(layout, [added, back[1], resumed])
    assert [(r["scene_id"], r["action"], r["status"]) for r in read_scenes_table(layout)] == [
        ("a", "goTo", "ok"), ("b", "exit", "ok"), ("b", "goTo", "ok")
    ]

    with pytest.raises(ValueError, match="status"):
        write_scenes_table(layout, [{**rows[0], "status": "done"}])
    with pytest.raises(ValueError, match="repeat the key"):
        write_scenes_table(layout, [rows[0], rows[0]])
    with pytest.raises(ValueError, match="missing"):
        write_scenes_table(layout, [{"scene_id": "c", "action": "goTo", "status": "ok"}])


def test_shards_table_and_verify(layout, records):
    path = layout.shard_path(ACTION, SCENE, 0)
    info = write_shard(path, records)
    row = info.as_row(layout, ACTION, SCENE, 0, seed=records[0].seed)
    write_shards_table(layout, [row])
    (back,) = read_shards_table(layout)
    assert back == row and back["path"] == f"data/{ACTION}/{SCENE}/shard-00000.parquet"
    assert verify_shard_against(back, layout) == []
    assert verify_shard_against(back, layout.root) == []

    assert verify_shard_against({**back, "rows": 3}, layout) == [f"{back['path']}: {len(records)} rows, expected 3"]
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    problems = verify_shard_against(back, layout)
    assert problems and "sha256" in problems[0]
    path.unlink()
    assert verify_shard_against(back, layout) == [f"{back['path']}: missing"]

    with pytest.raises(DatasetError, match=r"holds a 'shards' table, expected 'scenes'"):
        shards.read_table(layout.shards_path, shards.SCENES_SCHEMA, "scenes")
