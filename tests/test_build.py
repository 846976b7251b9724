"""`a2data build` end to end on generated houses: dataset contents, determinism across
executors, crash safety with --resume, per-action rules and bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from a2data.agent import STOP, AgentConfig, quaternion_to_yaw, wrap_angle
from a2data.cli import main
from a2data.entrances import find_entrances, region_mask
from a2data.navmap import build_navmaps
from a2data.scenes import load_scene
from a2data.shards import DatasetLayout, EPISODE_SCHEMA, read_info, read_scenes_table, read_shard_records, read_shards_table
from a2data.sim import Simulator

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("procedural:11", "procedural:12?rooms=6")


def manifest(tmp_path: Path, uris=SCENES, name="m.txt") -> Path:
    path = tmp_path / name
    path.write_text("# test scenes\n\n" + "\n".join(uris) + "\n")
    return path


def build(tmp_path, out, action, *extra, uris=SCENES, episodes=6, shard=3) -> int:
    args = ["build", "--action", action, "--scenes", str(manifest(tmp_path, uris)), "--out", str(out),
            "--episodes-per-scene", str(episodes), "--shard-size", str(shard), "--no-progress", *extra]
    return main(args)


def shard_bytes(out: Path) -> dict:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted((out / "data").rglob("shard-*.parquet"))}


@pytest.fixture(scope="module")
def contexts():
    """Scene, navigable maps and entrances per scene id (built once)."""
    cache = {}
    for uri in SCENES:
        scene = load_scene(uri)
        navmaps = build_navmaps(scene)
        cache[scene.scene_id] = (scene, navmaps, find_entrances(scene, navmaps))
    return cache


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    """One dataset holding all five actions (workers 2)."""
    tmp = tmp_path_factory.mktemp("build")
    out = tmp / "ds"
    for action in ("goTo", "goPast", "goInto", "goThrough", "exit"):
        assert build(tmp, out, action, "--workers", "2") == 0
    return out


def records(out: Path, action: str):
    rows = []
    for path in sorted((out / "data" / action).rglob("shard-*.parquet")):
        rows.extend(read_shard_records(path))
    return rows


def test_dataset_layout_counts_and_schema(datasets):
    layout = DatasetLayout(datasets)
    info = read_info(layout)
    assert info["schema_version"] == 1
    assert set(info["actions"]) == {"goTo", "goPast", "goInto", "goThrough", "exit"}
    shards = read_shards_table(layout)
    assert len(shards) == 5 * 2 * 2
    scenes = read_scenes_table(layout)
    assert {(r["status"], r["episodes"]) for r in scenes} == {("ok", 6)}
    for row in shards:
        table = pq.read_table(datasets / row["path"])
        assert table.schema.remove_metadata().equals(EPISODE_SCHEMA.remove_metadata())
        assert b"huggingface" in table.schema.metadata
        assert table.num_rows == row["rows"] == 3
    for action in info["actions"]:
        ids = {}
        for rec in records(datasets, action):
            ids.setdefault(rec.scene_id, []).append(rec.episode_id)
        assert all(sorted(v) == list(range(6)) for v in ids.values()), "episode ids dense per scene and action"


def check_paths_and_experts(out: Path, actions, maps) -> int:
    """Every path on navigable cells and of its recorded length; every expert list ends
    with STOP and replays in the simulator to the goal (within the success distance,
    heading within 15° of the goal rotation). ``maps(scene_id)`` → navigable maps."""
    agent = AgentConfig()
    checked = 0
    for action in actions:
        for rec in records(out, action):
            navmap = maps(rec.scene_id)[rec.level]
            xz = rec.path[:, [0, 2]]
            assert navmap.segment_free(xz[:-1], xz[1:]).all(), f"{action} path leaves navigable cells"
            assert abs(np.linalg.norm(np.diff(xz, axis=0), axis=1).sum() - rec.geodesic_distance) < 1e-6
            sim = Simulator(navmap, agent)
            sim.reset(rec.start_position, float(quaternion_to_yaw(rec.start_rotation)))
            for a in rec.expert_actions:
                result = sim.step(int(a))
            assert rec.expert_actions[-1] == STOP
            final = result.state
            assert np.linalg.norm(final.position[[0, 2]] - rec.goal_position[[0, 2]]) < agent.success_distance
            heading_error = abs(wrap_angle(final.yaw - quaternion_to_yaw(rec.goal_rotation)))
            assert np.degrees(heading_error) <= 15.0 + 1e-6
            checked += 1
    return checked


def test_paths_on_navigable_cells_and_expert_replays(datasets, contexts):
    actions = ("goTo", "goPast", "goInto", "goThrough", "exit")
    assert check_paths_and_experts(datasets, actions, lambda scene_id: contexts[scene_id][1]) == 5 * 2 * 6


def test_goal_images_decode_and_are_not_blank(datasets):
    for action in ("goTo", "goInto", "exit"):
        for rec in records(datasets, action):
            image = cv2.imdecode(np.frombuffer(rec.goal_image, np.uint8), cv2.IMREAD_COLOR)
            assert image.shape == (128, 128, 3)
            assert image.std() > 5.0, "goal image is blank"
            assert len(np.unique(image.reshape(-1, 3), axis=0)) > 20


def test_gopast_image_mid_path_facing_travel(datasets):
    for rec in records(datasets, "goPast"):
        xz = rec.path[:, [0, 2]]
        seg = np.diff(xz, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        cum = np.concatenate([[0], np.cumsum(lengths)])
        half = cum[-1] / 2
        i = min(np.searchsorted(cum, half, side="right") - 1, len(seg) - 1)
        mid = xz[i] + seg[i] * (half - cum[i]) / lengths[i]
        assert np.linalg.norm(rec.goal_image_position[[0, 2]] - mid) < 1e-6
        travel = np.arctan2(-seg[i, 0], -seg[i, 1])
        image_yaw = quaternion_to_yaw(rec.goal_image_rotation)
        assert np.degrees(abs(wrap_angle(image_yaw - travel))) <= 45.0 + 1e-6
        assert rec.geodesic_distance > 1.5


def _inside(scene, navmap, region_id, xz):
    mask = region_mask(scene.region(region_id), navmap, use_polygon=True)
    r, c = navmap.xz_to_cells(np.atleast_2d(xz)).T
    return mask[r, c]


def test_gointo_and_exit_rules(datasets, contexts):
    for action in ("goInto", "exit"):
        for rec in records(datasets, action):
            scene, navmaps, entrances = contexts[rec.scene_id]
            navmap = navmaps[rec.level]
            (entrance_id,) = rec.entrance_ids
            entrance = entrances[entrance_id]
            assert entrance.region_id == rec.region_id
            outside_point, inside_point = (rec.start_position, rec.goal_position)
            if action == "exit":
                outside_point, inside_point = inside_point, outside_point
            assert np.linalg.norm(outside_point[[0, 2]] - entrance.center[[0, 2]]) <= 1.5
            assert not _inside(scene, navmap, rec.region_id, outside_point[[0, 2]])[0]
            assert _inside(scene, navmap, rec.region_id, inside_point[[0, 2]])[0]
            if action == "exit":  # goal image at the start, inside the region
                assert np.allclose(rec.goal_image_position, rec.start_position)


def test_gothrough_crosses_region_between_two_entrances(datasets, contexts):
    for rec in records(datasets, "goThrough"):
        scene, navmaps, entrances = contexts[rec.scene_id]
        navmap = navmaps[rec.level]
        a, b = rec.entrance_ids
        assert a != b and entrances[a].region_id == entrances[b].region_id == rec.region_id
        assert np.linalg.norm(rec.start_position[[0, 2]] - entrances[a].center[[0, 2]]) <= 1.5
        assert np.linalg.norm(rec.goal_position[[0, 2]] - entrances[b].center[[0, 2]]) <= 1.5
        xz = rec.path[:, [0, 2]]
        t = np.linspace(0, 1, 50)[:, None]
        dense = np.concatenate([p + (q - p) * t for p, q in zip(xz[:-1], xz[1:])])
        assert _inside(scene, navmap, rec.region_id, dense).any(), "goThrough path never enters its region"
        assert not _inside(scene, navmap, rec.region_id, xz[[0, -1]]).any()


def test_same_shards_for_one_or_two_workers_and_ray(tmp_path):
    outs = {}
    for name, extra in (("w1", ["--workers", "1"]), ("w2", ["--workers", "2"]), ("ray", ["--executor", "ray", "--workers", "2"])):
        out = tmp_path / name
        assert build(tmp_path, out, "goPast", *extra, episodes=4, shard=2) == 0
        outs[name] = out
    reference = shard_bytes(outs["w1"])
    assert len(reference) == 4
    for name in ("w2", "ray"):
        assert shard_bytes(outs[name]) == reference, name
        for meta in ("shards.parquet", "scenes.parquet", "info.json"):
            assert (outs[name] / "meta" / meta).read_bytes() == (outs["w1"] / "meta" / meta).read_bytes()


def test_sigkill_then_resume_is_byte_identical(tmp_path):
    uris = ("procedural:21", "procedural:22", "procedural:23")
    reference = tmp_path / "reference"
    assert build(tmp_path, reference, "goTo", "--workers", "1", uris=uris, episodes=8, shard=2) == 0
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "a2data.cli", "build", "--action", "goTo", "--scenes", str(manifest(tmp_path, uris)),
           "--out", str(out), "--episodes-per-scene", "8", "--shard-size", "2", "--workers", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    seen_final_names = set()
    while time.monotonic() < deadline:
        done = sorted((out / "data").rglob("shard-*.parquet")) if (out / "data").exists() else []
        for path in done:  # every shard visible under its final name is complete
            if path not in seen_final_names:
                pq.read_metadata(path)
                seen_final_names.add(path)
        if len(done) >= 3:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = len(list((out / "data").rglob("shard-*.parquet")))
    assert 3 <= finished < 12, "the build was not killed part-way"
    assert build(tmp_path, out, "goTo", "--workers", "2", "--resume", uris=uris, episodes=8, shard=2) == 0
    assert shard_bytes(out) == shard_bytes(reference)
    assert not list(out.rglob(".*.tmp-*"))
    for meta in ("shards.parquet", "scenes.parquet", "info.json"):
        assert (out / "meta" / meta).read_bytes() == (reference / "meta" / meta).read_bytes()


def test_resume_redoes_a_corrupted_shard(tmp_path):
    out = tmp_path / "ds"
    assert build(tmp_path, out, "goTo", "--workers", "1", uris=SCENES[:1], episodes=4, shard=2) == 0
    before = shard_bytes(out)
    victim = out / sorted(before)[0]
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    assert build(tmp_path, out, "goTo", "--workers", "1", "--resume", uris=SCENES[:1], episodes=4, shard=2) == 0
    assert shard_bytes(out) == before


def test_resume_past_a_stale_shards_table_checks_each_of_its_rows(tmp_path):
    """A build killed between writing meta/shards.parquet and info.json leaves a table its
    recorded checksum no longer matches: --resume reads its rows unchecked, so it checks each
    one itself. Here row 0 names shard 1's intact file: shard 0 is redone, not kept under it."""
    from a2data.shards import write_shards_table

    out = tmp_path / "ds"
    assert build(tmp_path, out, "goTo", "--workers", "1", uris=SCENES[:1], episodes=4, shard=2) == 0
    before = shard_bytes(out)
    table = (out / "meta" / "shards.parquet").read_bytes()
    layout = DatasetLayout(out)
    rows = read_shards_table(layout)
    assert [r["shard_index"] for r in rows] == [0, 1]
    rows[0] = {**rows[0], "path": rows[1]["path"], "sha256": rows[1]["sha256"]}
    write_shards_table(layout, rows)  # info.json still records the old table's checksum
    assert build(tmp_path, out, "goTo", "--workers", "1", "--resume", uris=SCENES[:1], episodes=4, shard=2) == 0
    assert shard_bytes(out) == before
    assert (out / "meta" / "shards.parquet").read_bytes() == table


def test_bad_inputs_give_clear_errors(tmp_path, capsys):
    out = tmp_path / "ds"
    assert build(tmp_path, out, "goInot") == 2
    assert "goTo, goPast, goInto, goThrough, exit" in capsys.readouterr().err
    empty = tmp_path / "empty.txt"
    empty.write_text("# nothing\n\n")
    assert main(["build", "--action", "goTo", "--scenes", str(empty), "--out", str(out)]) == 2
    assert "empty.txt" in capsys.readouterr().err
    # another schema in --out
    other = tmp_path / "other"
    (other / "meta").mkdir(parents=True)
    (other / "meta" / "info.json").write_text('{"schema_version": 99}')
    assert build(tmp_path, other, "goTo") == 2
    assert "schema version 99" in capsys.readouterr().err


def test_missing_scene_and_scene_without_regions_do_not_stop_the_others(tmp_path, capsys):
    from a2data.scenes.mesh import export_scene
    from scenes import box_room
    import dataclasses

    bare = dataclasses.replace(box_room(5.0, 4.0), regions=(), scene_id="no-regions")
    glb, sidecar = export_scene(bare, tmp_path / "meshes")
    uris = ("procedural:11", str(tmp_path / "missing.glb"), str(glb))
    out = tmp_path / "ds"
    code = build(tmp_path, out, "goInto", uris=uris, episodes=2, shard=2)
    assert code == 1  # the missing scene failed
    rows = {r["scene_id"]: r for r in read_scenes_table(DatasetLayout(out))}
    assert rows["procedural-11"]["status"] == "ok" and rows["procedural-11"]["episodes"] == 2
    assert rows["missing"]["status"] == "failed" and "does not exist" in rows["missing"]["error"]
    assert rows["no-regions"]["status"] == "skipped" and "no regions" in rows["no-regions"]["error"]
    printed = capsys.readouterr().out
    assert "FAILED missing" in printed and "skipped no-regions" in printed


def test_readme_main_command_builds_a_valid_dataset(tmp_path):
    """The README's first command, on the full train manifest (fewer episodes), read
    back and validated: schema, counts, paths, expert replays, goal images."""
    head = (ROOT / "README.md").read_text().splitlines()[:6]
    assert any(line.startswith("pip install -c requirements/lock.txt -e . && "
                               "a2data build --action goInto --scenes manifests/train.txt") for line in head)
    assert (ROOT / "requirements" / "lock.txt").is_file()
    out = tmp_path / "main"
    code = main(["build", "--action", "goInto", "--scenes", str(ROOT / "manifests/train.txt"), "--out", str(out),
                 "--episodes-per-scene", "2", "--shard-size", "2", "--no-progress"])
    assert code == 0
    layout = DatasetLayout(out)
    scenes = read_scenes_table(layout)
    assert len(scenes) == 40 and all(r["status"] == "ok" for r in scenes)
    shards = read_shards_table(layout)
    assert sum(r["rows"] for r in shards) == 80
    for row in shards:
        assert pq.read_schema(out / row["path"]).remove_metadata().equals(EPISODE_SCHEMA.remove_metadata())
    maps = {}

    def navmaps(scene_id):
        if scene_id not in maps:
            maps[scene_id] = build_navmaps(load_scene("procedural:" + scene_id.split("-")[1]))
        return maps[scene_id]

    assert check_paths_and_experts(out, ("goInto",), navmaps) == 80
    for rec in records(out, "goInto"):
        image = cv2.imdecode(np.frombuffer(rec.goal_image, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (128, 128, 3) and image.std() > 5.0


def test_summary_gives_the_size_on_disk_and_what_to_do_next(tmp_path, capsys):
    from a2data.humanize import format_bytes

    out = tmp_path / "ds"
    assert build(tmp_path, out, "goInto", uris=SCENES[:1], episodes=2, shard=2) == 0
    printed = capsys.readouterr().out
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    assert f"  {out}: {format_bytes(size)} on disk" in printed
    for command in (f"next: a2data view {out} --scene procedural-11 --action goInto --limit 5",
                    f"a2data stats {out} --out stats/", f"a2data embed {out} "):
        assert command in printed


def test_every_rejection_reason_is_explained_in_help_and_readme(capsys):
    import re

    from a2data.sampling import REJECTION_REASONS

    source = "".join(p.read_text() for p in (ROOT / "a2data" / "sampling").glob("*.py"))
    raised = set(re.findall(r'Rejected\("(\w+)"\)', source)) | set(re.findall(r'"(view_[a-z_]+)"', source))
    assert raised == set(REJECTION_REASONS)
    with pytest.raises(SystemExit):
        main(["build", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())  # --help wraps the lines
    readme = (ROOT / "README.md").read_text()
    for reason, text in REJECTION_REASONS.items():
        assert f"{reason} {text}" in help_text
        assert f"| `{reason}` | {text} |" in readme


def test_shard_jobs_keep_scenes_together_or_in_lanes(tmp_path):
    from a2data.build import BuildConfig, _jobs, plan_tasks
    from a2data.scenes import read_manifest

    def jobs(scenes: int, workers: int):
        path = manifest(tmp_path, [f"procedural:{i}" for i in range(scenes)])
        tasks = plan_tasks(BuildConfig("goTo", path, episodes_per_scene=6, shard_size=2), read_manifest(path))
        planned = _jobs(tasks, workers)
        assert sorted((t.scene_id, t.shard_index) for job in planned for t in job) == sorted(
            (t.scene_id, t.shard_index) for t in tasks)
        return [[(t.scene_id[-1], t.shard_index) for t in job] for job in planned]

    # enough scenes: one job per scene
    assert [len(job) for job in jobs(4, 2)] == [3, 3, 3, 3]
    # fewer: one job per shard, lanes of scenes taking turns (worker k keeps to lane k)
    assert jobs(3, 2) == [[("0", 0)], [("1", 0)], [("0", 1)], [("1", 1)], [("0", 2)], [("1", 2)],
                          [("2", 0)], [("2", 1)], [("2", 2)]]
    assert jobs(1, 2) == [[("0", 0)], [("0", 1)], [("0", 2)]]


def test_builds_in_one_process_with_other_settings_prepare_the_scene_anew(tmp_path):
    """One-worker builds run in this process and keep prepared scenes: a second build of the
    same scene with a wider agent must get its own, narrower navigable map."""
    from a2data.build import BuildConfig
    from a2data.build import build as run_build

    scenes = manifest(tmp_path, uris=("procedural:11",))
    areas = []
    for radius in (0.1, 0.25, 0.1):
        out = tmp_path / f"r{len(areas)}"
        config = BuildConfig("goTo", scenes, out, episodes_per_scene=2, shard_size=2, workers=1, progress=False,
                             agent=AgentConfig(radius=radius))
        assert run_build(config, log=lambda *_: None) == 0
        areas.append(read_scenes_table(DatasetLayout(out))[0]["navigable_area_m2"])
    assert areas[1] < areas[0] - 1.0 and areas[2] == areas[0]


def test_a_build_of_generated_houses_imports_neither_trimesh_nor_pandas(tmp_path):
    """The serial start-up of every build process: generated houses need no trimesh (stored
    primitives, own cross-sections) and shards no pandas (arrays built from buffers)."""
    manifest = tmp_path / "m.txt"
    manifest.write_text("procedural:4?rooms=3\n")
    script = ("import sys\nfrom a2data.cli import main\n"
              f"code = main(['build', '--action', 'goTo', '--scenes', {str(manifest)!r}, '--out', "
              f"{str(tmp_path / 'out')!r}, '--episodes-per-scene', '2', '--workers', '1', '--no-progress'])\n"
              "print('exit', code, 'imported', *sorted({'trimesh', 'pandas'} & set(sys.modules)))")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert result.stdout.splitlines()[-1] == "exit 0 imported", result.stderr[-2000:]
    assert list((tmp_path / "out" / "data" / "goTo").rglob("*.parquet"))


def test_a_build_from_another_manifest_says_what_it_does_to_the_dataset_before_writing(tmp_path, capsys):
    """The README's scan example once built into the main dataset and made its export need --split:
    a build whose manifest differs from the other actions' says so first."""
    out = tmp_path / "ds"
    assert build(tmp_path, out, "goTo", uris=SCENES[:1], episodes=2, shard=2) == 0
    assert "note:" not in capsys.readouterr().out
    assert build(tmp_path, out, "goInto", uris=SCENES[:1], episodes=2, shard=2) == 0  # the same manifest: no note
    assert "note:" not in capsys.readouterr().out
    scans = manifest(tmp_path, ["missing.glb"], name="scans.txt")
    code = main(["build", "--action", "exit", "--scenes", str(scans), "--out", str(out), "--episodes-per-scene", "2",
                 "--no-progress"])
    assert code == 1  # the scan is missing
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"a2data build: note: {out} holds goInto from {tmp_path / 'm.txt'}, goTo from ")
    assert "gets split 'scans' beside 'm'" in lines[0] and "need --split" in lines[0] and "another --out" in lines[0]


def test_build_takes_the_papers_entrance_rule(tmp_path):
    """--entrance-mode box (the region's bounding box, as the paper) is recorded and used."""
    out = tmp_path / "box"
    assert build(tmp_path, out, "goInto", "--entrance-mode", "box", uris=SCENES[:1], episodes=2, shard=2) == 0
    assert read_info(DatasetLayout(out))["actions"]["goInto"]["settings"]["entrances"]["mode"] == "box"
    with pytest.raises(SystemExit):
        main(["build", "--action", "goInto", "--scenes", "m.txt", "--entrance-mode", "door"])
