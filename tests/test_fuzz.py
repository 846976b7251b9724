"""Random damage to a small dataset's files: every reader gives exactly the pristine result
or a clear error (exit 1/2) — never a traceback, never silently different episodes.

Seeded: a few hundred single-byte flips and truncations of the meta files and shards, each
read back through ``open_dataset`` (index, every record, the scenes table) and
``a2data verify --files-only``; a sample also through ``a2data export habitat``.

Structural edits beside the byte flips: a value of ``info.json``, of a regions sidecar, of a
ProcTHOR house or a token of a ``.house`` record replaced by one of another type, sign or size
(or deleted); every reader gives the pristine result or an :class:`InputError`.
"""

from __future__ import annotations

import copy
import gzip
import json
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


# -- structural edits ---------------------------------------------------------------------

VALUES = ("128", -1, 0, -0.5, 10**15, -(10**19), 1e-9, 1e308, -1e308, None, True, [], {}, "x" * 300,
          [[[[[0]]]]], "\x1b[31m\x07", 0.5, [1, 2], {"a": 1}, "")
"""What an edit puts in place of a value: other types, signs, sizes."""
STRUCTURAL_EDITS = 50
"""Edits per file kind (each reads the file back once or twice: a few seconds in all)."""


def _paths(value, path=()):
    """Every path (tuple of keys / indices) below the root of a JSON document."""
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, child in items:
        yield path + (key,)
        yield from _paths(child, path + (key,))


def _kind(value) -> str:
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, (int, float)):
        return "number"
    return type(value).__name__


def edit_json(document, rng: np.random.Generator):
    """A copy of ``document`` with one value replaced (or deleted), what was done, and whether
    the edit kept the value's kind (a number for a number: the file may still be valid)."""
    changed = copy.deepcopy(document)
    paths = list(_paths(changed))
    path = paths[int(rng.integers(len(paths)))]
    parent = changed
    for key in path[:-1]:
        parent = parent[key]
    if rng.random() < 0.2:
        del parent[path[-1]]
        return changed, f"delete {list(path)}", True  # an optional key may go
    value = VALUES[int(rng.integers(len(VALUES)))]
    same = value is None or _kind(value) == _kind(parent[path[-1]])  # null: an optional field left out
    parent[path[-1]] = copy.deepcopy(value)
    return changed, f"{list(path)} = {value!r:.40}", same


def reader_view(root: Path):
    """What a reader sees of the episodes (entries, records, scenes table; not the info object)."""
    entries, records, scenes, _ = read_everything(root)
    return entries, records, scenes


def test_edited_info_values_give_the_pristine_episodes_or_a_clear_error(pristine, tmp_path, capsys):
    from a2train.cli import main as a2train_main

    work = tmp_path / "ds"
    shutil.copytree(pristine, work)
    info_path = work / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info.pop("info_sha256")  # as a crafted file would be: else every edit is a checksum error
    info_path.write_text(json.dumps(info))
    expected = reader_view(work)
    rng = np.random.default_rng(SEED + 1)
    outcomes = {"pristine": 0, "error": 0}
    for i in range(STRUCTURAL_EDITS):
        changed, how, _ = edit_json(info, rng)
        info_path.write_text(json.dumps(changed))
        where = f"info edit {i}: {how}"
        try:
            seen = reader_view(work)
        except InputError as error:
            assert str(error), where
            outcomes["error"] += 1
        else:
            if "manifest" in how or how.startswith("['actions', 'goTo'] ="):
                # the manifest is optional: without it the split is "" (the episodes are the same)
                seen = ([e[:5] + e[6:] for e in seen[0]], *seen[1:])
                compare = ([e[:5] + e[6:] for e in expected[0]], *expected[1:])
            else:
                compare = expected
            assert seen == compare, f"{where}: read back different episodes without an error"
            outcomes["pristine"] += 1
        assert main(["verify", str(work), "--files-only", "--no-scenes"]) in (0, 1), where
        if i % 10 == 0:
            assert a2train_main(["eval", "--policy", "random", "--data", str(work), "--episodes", "1"]) in (0, 2), where
        assert "Traceback" not in capsys.readouterr().err, where
    print(f"{STRUCTURAL_EDITS} info.json edits: {outcomes}")
    assert outcomes["error"] > STRUCTURAL_EDITS // 4


def _load_or_error(uri: str, where: str):
    from a2data.scenes import load_scene

    try:
        return load_scene(uri)
    except InputError as error:
        assert str(error), where
        return None


def test_edited_sidecar_values_give_the_pristine_scene_or_a_clear_error(tmp_path):
    from a2data.scenes import load_scene, scenes_equal
    from a2data.scenes.mesh import export_scene

    glb, sidecar = export_scene(load_scene("procedural:2"), tmp_path / "meshes")
    expected = load_scene(str(glb))
    side = json.loads(sidecar.read_text())
    rng = np.random.default_rng(SEED + 2)
    errors = 0
    for i in range(STRUCTURAL_EDITS):
        changed, how, same_kind = edit_json(side, rng)
        sidecar.write_text(json.dumps(changed))
        scene = _load_or_error(str(glb), f"sidecar edit {i}: {how}")
        if scene is None:
            errors += 1
        else:  # another valid value (a box corner moved) may give another scene; another type never
            assert same_kind or scenes_equal(scene, expected), f"sidecar edit {i}: {how}: accepted without an error"
    assert errors > STRUCTURAL_EDITS // 4


def test_edited_procthor_values_are_read_back_or_a_clear_error(tmp_path):
    """The house file's parsing (rooms, walls, holes, objects): each edit reads back as the
    pristine house or is refused naming the file."""
    import formats
    from a2data.scenes import procthor

    house = formats.procthor_house()
    path = tmp_path / "house.json"

    def parsed():
        document = procthor.read_house(path)
        rooms = procthor._rooms(path, document)
        walls = procthor._walls(path, document)
        holes = procthor._holes(path, document, walls, {r.id for r in rooms})
        objects, _ = procthor.house_objects(document, rooms)
        return repr((rooms, walls, holes, objects))

    formats.write_procthor(path, house)
    expected = parsed()
    rng = np.random.default_rng(SEED + 3)
    errors = 0
    for i in range(STRUCTURAL_EDITS):
        changed, how, same_kind = edit_json(house, rng)
        path.write_text(json.dumps(changed))
        try:
            seen = parsed()
        except InputError as error:
            assert str(path) in str(error), f"procthor edit {i}: {how}: {error}"
            errors += 1
        else:
            # fields the loader does not read, and objects: one without a usable box is skipped (and counted)
            unread = any(k in how for k in ("metadata", "proceduralParameters", "aterial", "assetId", "objects"))
            assert same_kind or unread or seen == expected, f"procthor edit {i}: {how}: accepted without an error"
    assert errors > STRUCTURAL_EDITS // 4


HOUSE_TOKENS = ("-1", "nan", "inf", "1e308", "x", "1_0", "\u0663", "99999999", "-3.5")


def test_edited_house_records_give_the_pristine_scene_or_a_clear_error(tmp_path):
    import formats
    from a2data.scenes import scenes_equal

    text = formats.mp3d_house_text()
    house = formats.write_mp3d(tmp_path, text=text)
    expected = _load_or_error(str(house), "pristine")
    assert expected is not None
    lines = text.splitlines()
    rng = np.random.default_rng(SEED + 4)
    errors = 0
    for i in range(STRUCTURAL_EDITS):
        changed = list(lines)
        number = 1 + int(rng.integers(len(lines) - 1))
        tokens = changed[number].split()
        if rng.random() < 0.15 or len(tokens) < 2:
            del changed[number]
            how = f"delete line {number + 1}"
        else:
            k = 1 + int(rng.integers(len(tokens) - 1))
            tokens[k] = HOUSE_TOKENS[int(rng.integers(len(HOUSE_TOKENS)))]
            changed[number] = " ".join(tokens)
            how = f"line {number + 1} token {k} = {tokens[k]!r}"
        house.write_text("\n".join(changed) + "\n")
        scene = _load_or_error(str(house), f"house edit {i}: {how}")
        if scene is None:
            errors += 1
        elif not scenes_equal(scene, expected):
            # a changed value that is still a valid house (a box corner, a label) gives another
            # scene; what must not happen is a traceback or a non-finite value getting through
            assert all(np.isfinite(r.aabb_min).all() and np.isfinite(r.aabb_max).all() for r in scene.regions), how
    assert errors > STRUCTURAL_EDITS // 4
