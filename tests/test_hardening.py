"""Hostile and careless use of the reading and building commands: names from data never
leave their folder, damaged meta is found, builds lock their folder, a dead worker or a
full disk costs no data, bad inputs are exit 2 with the input named."""

from __future__ import annotations

import dataclasses
import errno
import fcntl
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from a2data import shards as shards_module
from a2data.cli import main
from a2data.errors import InputError
from a2data.metadata import read_dataset_info, write_dataset_info, write_tables
from a2data.shards import DatasetLayout, read_scenes_table, read_shards_table

from dataset_fixtures import build_dataset

SCENES = ("procedural:11", "procedural:12?rooms=6")


def build(tmp: Path, out: Path, *extra: str, uris=SCENES, episodes=4, shard=2, name="m.txt") -> int:
    manifest = tmp / name
    manifest.write_text("\n".join(uris) + "\n")
    return main(["build", "--action", "goTo", "--scenes", str(manifest), "--out", str(out), "--episodes-per-scene",
                 str(episodes), "--shard-size", str(shard), "--no-progress", *extra])


def shard_bytes(out: Path) -> dict:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted((out / "data").rglob("shard-*.parquet"))}


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("hard"), SCENES, ("goTo",), episodes=4, shard_size=2)


@pytest.fixture()
def ds(pristine, tmp_path) -> Path:
    copy = tmp_path / "ds"
    shutil.copytree(pristine, copy)
    return copy


def raw_info(ds: Path) -> dict:
    return json.loads((ds / "meta" / "info.json").read_text())


def write_raw_info(ds: Path, info: dict) -> None:
    info.pop("info_sha256", None)  # as a crafted file would: no self-checksum
    (ds / "meta" / "info.json").write_text(json.dumps(info))


READERS = {
    "view": lambda ds, tmp: ["view", str(ds), "--save", str(tmp / "v.rrd"), "--no-observations", "--limit", "1"],
    "stats": lambda ds, tmp: ["stats", str(ds), "--out", str(tmp / "stats")],
    "export": lambda ds, tmp: ["export", "habitat", str(ds), "--out", str(tmp / "exp"), "--overwrite"],
    "embed": lambda ds, tmp: ["embed", str(ds), "--clip-pretrained", "none", "--no-progress"],
}


# -- 2. names from data ------------------------------------------------------------------


def test_split_from_info_cannot_leave_the_export_folder(ds, tmp_path, capsys):
    info = raw_info(ds)
    info["actions"]["goTo"]["manifest"] = str(tmp_path / "...txt")  # stem ".." = the parent of --out
    write_raw_info(ds, info)
    victim = tmp_path / "keep.txt"
    victim.write_text("mine")
    assert main(["export", "habitat", str(ds), "--out", str(tmp_path / "exp"), "--overwrite"]) == 2
    assert "'..'" in capsys.readouterr().err
    assert victim.read_text() == "mine"


@pytest.mark.parametrize("scene_id", ["../../evil", "/abs", "a\x00b", "tab\there"])
def test_scene_ids_from_meta_tables_are_refused_by_every_reader(ds, tmp_path, capsys, scene_id):
    layout = DatasetLayout(ds)
    rows = read_shards_table(layout)
    rows[0]["scene_id"] = scene_id
    shards_module.write_shards_table(layout, rows)
    info = raw_info(ds)
    info.pop("meta_sha256")
    write_raw_info(ds, info)
    for name, argv in READERS.items():
        assert main(argv(ds, tmp_path)) == 2, name
        assert "scene" in capsys.readouterr().err, name
    assert not (tmp_path / "evil").exists() and not list(tmp_path.glob("exp/**/evil*"))


def test_export_overwrite_removes_only_what_export_writes(ds, tmp_path):
    out = tmp_path / "exp"
    assert main(["export", "habitat", str(ds), "--out", str(out)]) == 0
    notes = out / "train" / "notes.txt"
    notes.write_text("mine")
    (out / "train" / "content" / "extra.md").write_text("mine too")
    assert main(["export", "habitat", str(ds), "--out", str(out), "--overwrite"]) == 0
    assert notes.read_text() == "mine" and (out / "train" / "content" / "extra.md").exists()
    assert (out / "train" / "train.json.gz").exists()


# -- 3. meta checksums -------------------------------------------------------------------


@pytest.mark.parametrize("table", ["shards.parquet", "scenes.parquet", "info.json"])
def test_flipped_meta_byte_is_caught_by_every_reader(ds, tmp_path, capsys, table):
    path = ds / "meta" / table
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    for name, argv in READERS.items():
        assert main(argv(ds, tmp_path)) == 2, name
        assert "a2data verify" in capsys.readouterr().err, name
    assert main(["verify", str(ds), "--files-only"]) == 1
    from a2train.cli import main as a2train_main

    assert a2train_main(["eval", "--policy", "random", "--data", str(ds), "--episodes", "1"]) == 2
    assert "a2data verify" in capsys.readouterr().err


def test_shard_reassigned_to_another_scene_is_caught(ds, tmp_path, capsys):
    layout = DatasetLayout(ds)
    rows = read_shards_table(layout)
    rows[0]["scene_id"], rows[2]["scene_id"] = rows[2]["scene_id"], rows[0]["scene_id"]  # both shard 0
    write_tables(layout, read_dataset_info(layout), shard_rows=rows)  # checksums re-recorded: only the rows lie
    assert main(READERS["export"](ds, tmp_path)) == 2
    assert "expected 'data/goTo/" in capsys.readouterr().err


def test_damaged_shard_is_caught_on_open(ds, tmp_path, capsys):
    from a2data.reader import open_dataset
    from a2data.errors import DatasetError

    shard = sorted((ds / "data").rglob("shard-*.parquet"))[0]
    data = bytearray(shard.read_bytes())
    data[len(data) // 3] ^= 0x10
    shard.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="a2data verify"):
        list(open_dataset(ds).records())


# -- 4. resume with other inputs ---------------------------------------------------------


def test_resume_with_a_scene_missing_from_the_manifest_refuses_and_deletes_nothing(tmp_path, capsys):
    out = tmp_path / "ds"
    assert build(tmp_path, out, "--workers", "1") == 0
    before = shard_bytes(out)
    assert build(tmp_path, out, "--workers", "1", "--resume", uris=SCENES[:1]) == 2
    err = capsys.readouterr().err
    assert "missing from" in err and "procedural-12-rooms6" in err
    assert shard_bytes(out) == before
    assert build(tmp_path, out, "--workers", "1", "--resume", "--episodes-per-scene", "6") == 2
    assert "episodes_per_scene (4 → 6)" in capsys.readouterr().err
    assert shard_bytes(out) == before


def test_resume_ignores_settings_this_version_no_longer_has(tmp_path, capsys):
    """A dataset written by a version with a since-removed setting resumes: the setting can
    no longer decide anything. A setting that changed value still refuses."""
    out = tmp_path / "ds"
    assert build(tmp_path, out, "--workers", "1", "--episodes-per-scene", "2") == 0
    layout = DatasetLayout(out)
    info = read_dataset_info(layout)
    settings = info.actions["goTo"].settings
    settings["paths"]["max_points_per_batch"] = 4096  # a field older versions wrote
    write_dataset_info(layout, info)
    before = shard_bytes(out)
    assert build(tmp_path, out, "--workers", "1", "--episodes-per-scene", "2", "--resume") == 0
    assert shard_bytes(out) == before
    settings["paths"]["wall_margin"] = settings["paths"]["wall_margin"] + 0.05
    write_dataset_info(layout, info)
    assert build(tmp_path, out, "--workers", "1", "--episodes-per-scene", "2", "--resume") == 2
    assert "setting paths.wall_margin" in capsys.readouterr().err


# -- 5. one build per folder -------------------------------------------------------------


def test_second_build_in_the_same_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "ds"
    (out / "meta").mkdir(parents=True)
    with open(out / "meta" / "build.lock", "a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert build(tmp_path, out, "--workers", "1") == 2
        assert "another a2data build" in capsys.readouterr().err
    assert not (out / "data").exists()


# -- 6. / 7. dead workers, Ctrl-C, SIGKILL -----------------------------------------------


def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def _workers(pid: int) -> set[int]:
    """Pool workers below build ``pid``: its forked children (same command line), or the
    forkserver's children."""
    out = set()
    try:
        own = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return out
    for child in _descendants(pid):
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"forkserver" in cmdline:
            out |= _descendants(child)
        elif cmdline == own:
            out.add(child)
    return out


def _build_cmd(tmp: Path, out: Path, uris, episodes: int, shard: int, workers: int = 2) -> list[str]:
    manifest = tmp / "m.txt"
    manifest.write_text("\n".join(uris) + "\n")
    return [sys.executable, "-m", "a2data.cli", "build", "--action", "goTo", "--scenes", str(manifest), "--out", str(out),
            "--episodes-per-scene", str(episodes), "--shard-size", str(shard), "--workers", str(workers), "--no-progress"]


def _wait_for(condition, seconds: float = 120.0) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError("timed out")


def _kill_one_worker(proc: subprocess.Popen) -> bool:
    """SIGKILL one pool worker of the running build ``proc``; False if the build ended first."""
    while proc.poll() is None:
        for pid in sorted(_workers(proc.pid)):
            try:
                os.kill(pid, signal.SIGKILL)
                return True
            except ProcessLookupError:
                continue
        time.sleep(0.01)
    return False


def test_killed_worker_is_retried_and_the_build_is_unchanged(tmp_path):
    uris = ("procedural:21", "procedural:22")
    episodes, shard = 40, 2  # 40 tasks: the build is still running when the first shard lands
    reference = tmp_path / "reference"
    assert build(tmp_path, reference, "--workers", "1", uris=uris, episodes=episodes, shard=shard) == 0
    out = tmp_path / "out"
    proc = subprocess.Popen(_build_cmd(tmp_path, out, uris, episodes, shard), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: proc.poll() is not None or len(list(out.glob("data/goTo/*/shard-*.parquet"))) >= 1)
    assert _kill_one_worker(proc), "the build ended before a worker could be killed"
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert "Traceback" not in stderr and "done in" in stdout
    assert shard_bytes(out) == shard_bytes(reference)


def test_worker_killed_on_every_try_fails_its_scene_and_the_build_ends(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen(_build_cmd(tmp_path, out, ("procedural:21",), 2, 1), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    while proc.poll() is None:  # the OOM killer at its worst: every worker dies as it starts
        for pid in _workers(proc.pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.05)
    stdout, stderr = proc.communicate()
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr and "FAILED procedural-21" in stdout and "SIGKILL" in stdout
    rows = read_scenes_table(DatasetLayout(out))
    assert rows[0]["status"] == "failed" and "SIGKILL" in rows[0]["error"]


def test_ctrl_c_stops_quickly_keeps_shards_and_resume_finishes(tmp_path):
    uris = ("procedural:21", "procedural:22", "procedural:23")
    reference = tmp_path / "reference"
    assert build(tmp_path, reference, "--workers", "1", uris=uris, episodes=12, shard=1) == 0
    out = tmp_path / "out"
    proc = subprocess.Popen(_build_cmd(tmp_path, out, uris, 12, 1), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: len(list(out.glob("data/goTo/*/shard-*.parquet"))) >= 2)
    proc.send_signal(signal.SIGINT)
    sent = time.monotonic()
    stdout, stderr = proc.communicate(timeout=60)
    waited = time.monotonic() - sent
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stdout
    print(f"Ctrl-C to exit: {waited:.1f} s")
    assert (out / "meta" / "scenes.parquet").exists()
    kept = len(read_shards_table(DatasetLayout(out)))
    assert 1 <= kept < 36 and kept <= len(list(out.glob("data/goTo/*/shard-*.parquet")))
    assert build(tmp_path, out, "--workers", "2", "--resume", uris=uris, episodes=12, shard=1) == 0
    assert shard_bytes(out) == shard_bytes(reference)


def test_workers_exit_when_the_build_is_sigkilled(tmp_path):
    proc = subprocess.Popen(_build_cmd(tmp_path, tmp_path / "out", ("procedural:21", "procedural:22"), 40, 1),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(lambda: proc.poll() is not None or len(_workers(proc.pid)) >= 2)
    assert proc.poll() is None, "the build ended before its workers were seen"
    workers = _workers(proc.pid) | _descendants(proc.pid)
    proc.kill()
    proc.wait()

    def gone() -> bool:
        alive = []
        for pid in workers:
            try:
                state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            except OSError:
                continue
            if state != "Z":
                alive.append(pid)
        return not alive

    _wait_for(gone, 30.0)


# -- 8. disk full ------------------------------------------------------------------------


def test_disk_full_is_a_clear_error_and_resume_completes(tmp_path, capsys, monkeypatch):
    reference = tmp_path / "reference"
    assert build(tmp_path, reference, "--workers", "1") == 0
    out = tmp_path / "out"
    real = shards_module._write_parquet
    written = []

    def full_after_two(table, path, fmt):
        if "data" in Path(path).parts:
            if len(written) >= 2:
                raise OSError(errno.ENOSPC, "No space left on device", str(path))
            written.append(path)
        real(table, path, fmt)

    monkeypatch.setattr(shards_module, "_write_parquet", full_after_two)
    assert build(tmp_path, out, "--workers", "1") == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and str(out) in err and "Traceback" not in err
    assert len(read_shards_table(DatasetLayout(out))) == 2  # what was written is recorded and intact
    assert main(["verify", str(out), "--files-only"]) in (0, 1)
    monkeypatch.setattr(shards_module, "_write_parquet", real)
    assert build(tmp_path, out, "--workers", "1", "--resume") == 0
    assert shard_bytes(out) == shard_bytes(reference)


def test_meta_write_failure_names_the_folder_and_keeps_the_old_meta(ds, tmp_path, capsys, monkeypatch):
    before = {p.name: p.read_bytes() for p in (ds / "meta").iterdir() if p.is_file() and p.name != "build.lock"}

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(shards_module, "atomic_write", read_only)
    manifest = tmp_path / "train.txt"
    manifest.write_text("\n".join(SCENES) + "\n")
    code = main(["build", "--action", "goPast", "--scenes", str(manifest), "--out", str(ds), "--episodes-per-scene", "2",
                 "--workers", "1", "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err
    assert "Read-only file system" in err and str(ds) in err and "Traceback" not in err
    after = {p.name: p.read_bytes() for p in (ds / "meta").iterdir() if p.is_file() and p.name != "build.lock"}
    assert after == before


# -- 9. unbounded requests ---------------------------------------------------------------


def test_huge_episode_counts_are_refused(tmp_path, capsys):
    assert build(tmp_path, tmp_path / "ds", "--workers", "1", episodes=10**15) == 2
    assert "--episodes-per-scene must be in 1..10,000,000" in capsys.readouterr().err
    assert build(tmp_path, tmp_path / "ds", "--workers", "1", episodes=10**7, shard=1) == 2
    assert "tasks one build plans" in capsys.readouterr().err
    assert build(tmp_path, tmp_path / "ds", "--workers", "100000") == 2
    assert "--workers must be in 0..1024" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()


def test_unbounded_or_nan_reader_options_are_refused(ds, tmp_path, capsys):
    assert main(["stats", str(ds), "--out", str(tmp_path / "s"), "--bins", str(10**9)]) == 2
    assert "--bins must be in 1..10000" in capsys.readouterr().err
    assert main(["verify", str(ds), "--bounds-margin", "nan"]) == 2
    assert "--bounds-margin must be a finite number" in capsys.readouterr().err


def test_ray_address_that_never_answers_times_out(tmp_path, capsys):
    pytest.importorskip("ray")
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(1)  # accepts connections, never says a word
    address = f"127.0.0.1:{silent.getsockname()[1]}"
    started = time.monotonic()
    assert build(tmp_path, tmp_path / "ds", "--executor", "ray", "--ray-address", address, "--ray-timeout", "3") == 2
    assert time.monotonic() - started < 60
    assert f"--ray-address {address}: no answer within 3 s" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()
    silent.close()


# -- 11. view and stats with a damaged shard ---------------------------------------------


def test_view_and_stats_report_a_missing_shard_and_show_the_rest(ds, tmp_path, capsys):
    victim = sorted((ds / "data").rglob("shard-*.parquet"))[0]
    victim.unlink()
    assert main(["stats", str(ds), "--out", str(tmp_path / "stats")]) == 1
    err = capsys.readouterr().err
    assert victim.name in err and "missing" in err
    assert "6 episodes" in (tmp_path / "stats" / "README.md").read_text()
    assert main(["view", str(ds), "--save", str(tmp_path / "v.rrd"), "--no-observations", "--limit", "2"]) == 1
    assert "missing" in capsys.readouterr().err
    assert (tmp_path / "v.rrd").stat().st_size > 0


def test_pool_workers_fork_until_this_process_has_used_embree():
    probe = ("from a2data.executors import start_method; print(start_method()); "
             "import trimesh; from a2data.raycast import RayCaster; box = trimesh.creation.box(); "
             "RayCaster(box.vertices, box.faces).cast([[0, 0, 0]], [[1, 0, 0]]); print(start_method())")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["fork", "forkserver"]


def test_opencv_pool_stopped_ends_its_threads_and_sets_the_count_back():
    import cv2

    from a2data.executors import opencv_pool_stopped

    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(4)
        image = np.random.default_rng(0).random((2000, 2000), np.float32)
        cv2.GaussianBlur(image, (31, 31), 5)  # starts the pool's threads (an all-zero image would not)
        running = len(os.listdir("/proc/self/task"))
        with opencv_pool_stopped():
            assert cv2.getNumThreads() == 1
            assert len(os.listdir("/proc/self/task")) < running
        assert cv2.getNumThreads() == 4
    finally:
        cv2.setNumThreads(before)


def test_a_forked_two_worker_build_after_opencv_ran_here_finishes(tmp_path):
    """OpenCV's pool threads of this process are not inherited half-alive by forked workers
    (they would hang in their first cv2.setNumThreads); the thread count is set back after."""
    manifest = tmp_path / "m.txt"
    manifest.write_text("procedural:31\nprocedural:32\n")
    probe = ("import cv2, numpy as np; cv2.setNumThreads(4); "
             "cv2.GaussianBlur(np.random.default_rng(0).random((2000, 2000), np.float32), (31, 31), 5); "  # pool runs
             "from a2data.cli import main; from a2data.executors import start_method; "
             f"code = main(['build', '--action', 'goTo', '--scenes', {str(manifest)!r}, '--out', {str(tmp_path / 'ds')!r}, "
             "'--episodes-per-scene', '2', '--shard-size', '1', '--workers', '2', '--no-progress']); "
             "print(start_method(), code, cv2.getNumThreads())")
    try:
        done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300)
    except subprocess.TimeoutExpired:
        pytest.fail("a two-worker build after OpenCV ran in its process did not finish in 300 s")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-3:] == ["fork", "0", "4"]
    assert len(list((tmp_path / "ds" / "data" / "goTo").rglob("shard-*.parquet"))) == 4


# -- 12. links inside a dataset ------------------------------------------------------------


def _victim(tmp: Path) -> Path:
    victim = tmp / "victim"
    victim.mkdir()
    (victim / "shard-00000.parquet").write_text("mine")
    (victim / ".x.tmp-1-2").write_text("mine too")
    return victim


def test_build_overwrite_refuses_a_link_in_the_dataset_and_deletes_nothing(ds, tmp_path, capsys):
    victim = _victim(tmp_path)
    (ds / "data" / "goTo" / "evil").symlink_to(victim)
    assert build(tmp_path, ds, "--workers", "1", "--overwrite") == 2
    err = capsys.readouterr().err
    assert "data/goTo/evil" in err and "symbolic link" in err and "Traceback" not in err
    assert sorted(p.name for p in victim.iterdir()) == [".x.tmp-1-2", "shard-00000.parquet"]
    assert main(["verify", str(ds), "--files-only"]) == 1
    assert "data/goTo/evil: symbolic link" in capsys.readouterr().out


def test_resume_refuses_a_scene_folder_that_is_a_link(ds, tmp_path, capsys):
    victim = tmp_path / "victim"
    scene_dir = ds / "data" / "goTo" / "procedural-11"
    shutil.copytree(scene_dir, victim)
    shutil.rmtree(scene_dir)
    scene_dir.symlink_to(victim)
    before = {p.name: p.read_bytes() for p in victim.iterdir()}
    assert build(tmp_path, ds, "--workers", "1", "--resume") == 2
    assert "procedural-11: a symbolic link" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in victim.iterdir()} == before
    assert main(["verify", str(ds), "--files-only"]) == 1
    assert "symbolic link" in capsys.readouterr().out


def test_embed_refuses_an_embeddings_folder_that_is_a_link(ds, tmp_path, capsys):
    target = tmp_path / "elsewhere"
    target.mkdir()
    (ds / "embeddings").symlink_to(target)
    assert main(READERS["embed"](ds, tmp_path)) == 2
    assert "embeddings: a symbolic link" in capsys.readouterr().err
    assert not any(target.iterdir())


# -- 13. nothing of the user's replaced ------------------------------------------------------


def _tree(root: Path) -> dict:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_export_keeps_a_users_scene_file_and_a_damaged_dataset_leaves_the_old_export(ds, tmp_path, capsys):
    out = tmp_path / "exp"
    mine = out / "scenes" / "procedural-11.glb"
    mine.parent.mkdir(parents=True)
    mine.write_text("mine")
    assert main(["export", "habitat", str(ds), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "procedural-11.glb exists with other content" in err and "nothing was written" in err
    assert _tree(out) == {"scenes/procedural-11.glb": b"mine"}
    mine.unlink()
    assert main(["export", "habitat", str(ds), "--out", str(out)]) == 0
    before = _tree(out)
    shard = sorted((ds / "data").rglob("shard-*.parquet"))[-1]
    shard.write_bytes(shard.read_bytes()[:-10])
    assert main(["export", "habitat", str(ds), "--out", str(out), "--overwrite"]) == 2
    assert "a2data verify" in capsys.readouterr().err
    assert _tree(out) == before  # the damage was found before anything was replaced


def test_stats_never_replaces_a_readme_it_did_not_write_nor_writes_into_the_dataset(ds, tmp_path, capsys):
    out = tmp_path / "notes"
    out.mkdir()
    (out / "README.md").write_text("my notes")
    assert main(["stats", str(ds), "--out", str(out)]) == 2
    assert "is not an a2data stats report" in capsys.readouterr().err
    assert _tree(out) == {"README.md": b"my notes"}
    assert main(["stats", str(ds), "--out", str(ds / "meta" / "stats")]) == 2
    assert "inside the dataset's own meta/ folder" in capsys.readouterr().err
    assert not (ds / "meta" / "stats").exists()
    report = tmp_path / "report"
    assert main(["stats", str(ds), "--out", str(report), "--max-topdown", "0"]) == 0
    (report / "mine.png").write_bytes(b"mine")
    assert main(["stats", str(ds), "--out", str(report), "--max-topdown", "0"]) == 0  # its own earlier report is replaced, nothing else
    assert (report / "mine.png").read_bytes() == b"mine" and not list(report.glob(".a2data-staging-*"))


# -- 14. flags and outputs checked before the work ----------------------------------------


@pytest.mark.parametrize("extra, expected", [
    (["--seed", "-1"], "--seed must be in 0..2**63-1"),
    (["--device", "bogus"], "--device 'bogus': expected cpu, cuda or cuda:N"),
    (["--json", "afile/x.json"], "afile is not a folder"),
    (["--csv", "/proc/nope/x.csv"], "--csv /proc/nope/x.csv"),
])
def test_eval_flags_and_outputs_are_refused_before_the_evaluation(ds, tmp_path, capsys, monkeypatch, extra, expected):
    from a2train.cli import main as a2train_main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("")
    assert a2train_main(["eval", "--policy", "random", "--data", str(ds), "--episodes", "1", *extra]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err


@pytest.mark.parametrize("extra, expected", [
    (["--lr", "nan"], "--lr must be a finite number > 0"),
    (["--lr", "inf"], "--lr must be a finite number > 0"),
    (["--goal-pose-weight", "nan"], "--goal-pose-weight must be a finite number"),
    (["--seed", "-1"], "--seed must be in"),
    (["--device", "cuda:99"], "--device cuda:99"),
])
def test_finetune_flags_are_refused_before_training(ds, tmp_path, capsys, extra, expected):
    from a2train.cli import main as a2train_main

    out = tmp_path / "run"
    assert a2train_main(["finetune", "--data", str(ds), "--action", "goTo", "--out", str(out), *extra]) == 2
    assert expected in capsys.readouterr().err
    assert not out.exists()


def test_eval_of_an_unfinished_build_says_so(ds, capsys):
    from a2train.cli import main as a2train_main

    layout = DatasetLayout(ds)
    info = read_dataset_info(layout)
    info = info.replace(actions={"goTo": dataclasses.replace(info.actions["goTo"], complete=False)})
    write_dataset_info(layout, info)
    assert a2train_main(["eval", "--policy", "random", "--data", str(ds), "--episodes", "1"]) == 0
    assert "did not finish" in capsys.readouterr().err


def test_resume_after_a_sidecar_edit_refuses(tmp_path, capsys):
    from a2data.scenes import load_scene
    from a2data.scenes.mesh import export_scene

    glb, sidecar = export_scene(load_scene("procedural:11"), tmp_path / "meshes")
    out = tmp_path / "ds"
    assert build(tmp_path, out, "--workers", "1", uris=(str(glb),), episodes=2, shard=1) == 0
    before = shard_bytes(out)
    assert build(tmp_path, out, "--workers", "1", "--resume", uris=(str(glb),), episodes=2, shard=1) == 0
    side = json.loads(sidecar.read_text())
    side["regions"][0]["label"] = "edited"
    sidecar.write_text(json.dumps(side))
    assert build(tmp_path, out, "--workers", "1", "--resume", uris=(str(glb),), episodes=2, shard=1) == 2
    err = capsys.readouterr().err
    assert f"input file {sidecar.resolve()} changed since the earlier build" in err
    assert shard_bytes(out) == before


def test_a_manifest_of_many_houses_is_read_in_one_pass(tmp_path):
    from a2data.scenes import read_manifest

    manifest = tmp_path / "big.txt"
    manifest.write_text("".join(f"procedural:{i}\n" for i in range(50_000)))
    assert len(read_manifest(manifest)) == 50_000  # the duplicate check counts once (it was quadratic: ~30 s here)
    manifest.write_text("procedural:1\nprocedural:01\n")
    with pytest.raises(InputError, match="more than once: procedural-1"):
        read_manifest(manifest)


# -- 15. output paths checked up front -------------------------------------------------------


@pytest.mark.parametrize("flag, value, expected", [
    ("--png", ".", "names a folder"),
    ("--png", "afile/x.png", "afile is not a folder"),
    ("--png", "/proc/nope/x.png", "--png /proc/nope/x.png"),
    ("--save-navmap", "afile/x.npz", "afile is not a folder"),
    ("--export", "afile", "exists and is not a folder"),
])
def test_scene_outputs_are_checked_before_the_scene_loads(tmp_path, capsys, monkeypatch, flag, value, expected):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("")
    assert main(["scene", "procedural:1", flag, value]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err


def test_scene_prints_the_names_it_writes(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["scene", "procedural:1", "--png", "map", "--save-navmap", "grid"]) == 0
    out = capsys.readouterr().out
    assert "→ map.png" in out and "→ grid.npz" in out
    assert (tmp_path / "map.png").is_file() and (tmp_path / "grid.npz").is_file() and not (tmp_path / ".png").exists()


# -- 16. values read from files -----------------------------------------------------------------


@pytest.mark.parametrize("edit, expected", [
    (lambda i: i["agent"].update(image_width="128"), "agent: image_width: expected an int, got str '128'"),
    (lambda i: i["agent"].update(height=-1.5), "AgentConfig.height must be a finite number > 0"),
    (lambda i: i["agent"].update(image_width=20000), "AgentConfig.image_width must be in 1..4096"),
    (lambda i: i["actions"]["goTo"]["settings"]["navmap"].update(resolution=1e-9), "resolution must be a number in"),
    (lambda i: i["actions"]["goTo"]["settings"]["navmap"].update(resolution="0.05"), "resolution: expected a finite number"),
    (lambda i: i["actions"]["goTo"]["settings"].update(episodes_per_scene=10**15), "settings.episodes_per_scene: expected"),
])
def test_info_settings_are_checked_by_the_cli_config_classes_on_every_load(ds, tmp_path, capsys, edit, expected):
    from a2train.cli import main as a2train_main

    info = raw_info(ds)
    edit(info)
    write_raw_info(ds, info)
    assert main(["verify", str(ds), "--files-only"]) == 1
    assert expected in capsys.readouterr().out
    assert a2train_main(["eval", "--policy", "random", "--data", str(ds), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err


def test_deeply_nested_json_is_refused_with_the_file_named(ds, tmp_path, capsys):
    deep = "[" * 5000 + "]" * 5000
    (ds / "meta" / "info.json").write_text(deep)
    assert main(["verify", str(ds), "--files-only"]) == 1
    assert "info.json: JSON nested deeper than 100 levels" in capsys.readouterr().out
    house = tmp_path / "house.json"
    house.write_text('{"rooms": ' + deep + ', "walls": []}')
    assert main(["scene", str(house)]) == 2
    assert f"{house}: JSON nested deeper" in capsys.readouterr().err
    from a2data.scenes import load_scene
    from a2data.scenes.mesh import export_scene

    glb, sidecar = export_scene(load_scene("procedural:1"), tmp_path / "meshes")
    sidecar.write_text('{"regions": ' + deep + "}")
    assert main(["scene", str(glb)]) == 2
    assert f"regions file {sidecar}: JSON nested deeper" in capsys.readouterr().err


def test_a_foreign_shard_with_re_recorded_checksums_is_caught(ds, tmp_path, capsys):
    from a2data.atomic import sha256_file

    other = tmp_path / "seed7"
    assert build(tmp_path, other, "--workers", "1", "--seed", "7", uris=SCENES[:1]) == 0
    layout = DatasetLayout(ds)
    rows = read_shards_table(layout)
    foreign = {r["path"]: r for r in read_shards_table(DatasetLayout(other))}
    for with_its_seed in (False, True):  # the foreign row with its seed rewritten to ours, or as it was
        row = rows[0]
        shutil.copy(other / row["path"], ds / row["path"])
        changed = {**row, "sha256": sha256_file(ds / row["path"]), "rows": foreign[row["path"]]["rows"],
                   "seed": foreign[row["path"]]["seed"] if with_its_seed else row["seed"]}
        write_tables(layout, read_dataset_info(layout), shard_rows=[changed, *rows[1:]])
        assert main(["verify", str(ds), "--no-scenes"]) == 1
        out = capsys.readouterr().out
        assert ("a shard of another build" if with_its_seed else "(derived from the dataset seed") in out, out
    assert main(READERS["export"](ds, tmp_path)) == 2  # the reader refuses a row of another seed on open
    assert "a shard of another build" in capsys.readouterr().err


def test_stats_on_straight_paths_and_on_a_flipped_shard_reports_instead_of_crashing(ds, tmp_path, capsys):
    from a2data.shards import read_shard_records, write_shard

    layout = DatasetLayout(ds)
    rows = read_shards_table(layout)
    for row in rows:  # every path straight: tortuosity 1.0 and 0.9999999999999998
        records = [dataclasses.replace(r, geodesic_distance=r.euclidean_distance * (1 - 2e-16 * (i % 2)))
                   for i, r in enumerate(read_shard_records(ds / row["path"]))]
        row["sha256"] = write_shard(ds / row["path"], records).sha256
    write_tables(layout, read_dataset_info(layout), shard_rows=rows)
    assert main(["stats", str(ds), "--out", str(tmp_path / "straight"), "--no-progress", "--max-topdown", "0"]) == 0
    assert (tmp_path / "straight" / "geodesic_ratio.png").stat().st_size > 0
    shard = ds / rows[0]["path"]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0x04
    shard.write_bytes(bytes(data))
    assert main(["stats", str(ds), "--out", str(tmp_path / "flipped"), "--no-progress", "--max-topdown", "0"]) == 1
    err = capsys.readouterr().err
    assert "left out" in err and "Traceback" not in err
    assert "6 episodes" in (tmp_path / "flipped" / "README.md").read_text()


@pytest.fixture(scope="module")
def exported_scene(tmp_path_factory):
    from a2data.scenes import load_scene
    from a2data.scenes.mesh import export_scene

    glb, sidecar = export_scene(load_scene("procedural:1"), tmp_path_factory.mktemp("meshes"))
    return glb, sidecar, json.loads(sidecar.read_text())


def _region(side, **values):
    side["regions"][0].update(values)


@pytest.mark.parametrize("edit, expected", [
    (lambda s: _region(s, aabb_min=[100, 0, 100], aabb_max=[101, 2, 101]), "lies outside the mesh"),
    (lambda s: _region(s, floor_polygon=[[0, 0], [2, 2], [2, 0], [0, 2]]), "floor_polygon intersects itself"),
    (lambda s: _region(s, floor_polygon=[[0, 0], [1, 1], [2, 2]]), "floor_polygon has area 0"),
    (lambda s: s["objects"][0].update(region_id=999), "object 0: region_id 999 names no region"),
    (lambda s: s["doors"][0].update(center=[1e308, 0, 0]), "lies outside the mesh"),
    (lambda s: _region(s, label="bed\x1b[31mroom\x07"), "holds control characters"),
    (lambda s: _region(s, level=7), "level 7"),
])
def test_scene_semantics_that_cannot_be_true_are_refused(exported_scene, tmp_path, capsys, edit, expected):
    glb, sidecar, pristine = exported_scene
    side = json.loads(json.dumps(pristine))
    edit(side)
    mesh = tmp_path / glb.name
    shutil.copy(glb, mesh)
    (tmp_path / sidecar.name).write_text(json.dumps(side))
    assert main(["scene", str(mesh), "--json"]) == 2
    err = capsys.readouterr().err
    assert expected in err and str(tmp_path / "procedural-1.") in err and "\x1b" not in err and "Traceback" not in err


@pytest.mark.parametrize("record, index, token, expected", [
    ("H", 10, "-3", "field 'num_regions' must be a count >= 0"),
    ("R", 9, "nan", "field 'xlo' must be a number, got 'nan'"),
    ("R", 1, "1_0", "field 'region_index' must be an integer"),
])
def test_house_records_with_negative_counts_or_nan_boxes_are_refused(tmp_path, capsys, record, index, token, expected):
    import formats

    lines = formats.mp3d_house_text().splitlines()
    number = next(i for i, line in enumerate(lines) if line.startswith(f"{record} "))
    tokens = lines[number].split()
    tokens[index] = token
    lines[number] = " ".join(tokens)
    house = formats.write_mp3d(tmp_path, text="\n".join(lines) + "\n")
    assert main(["scene", str(house), "--json"]) == 2
    err = capsys.readouterr().err
    assert f"line {number + 1}" in err and expected in err


def test_exports_are_never_written_into_the_datasets_own_folders(ds, capsys):
    for out in (ds / "data" / "exp", ds / "meta"):
        assert main(["export", "habitat", str(ds), "--out", str(out)]) == 2
        assert "inside the dataset's own" in capsys.readouterr().err
    assert not (ds / "data" / "exp").exists() and not (ds / "meta" / "train").exists()
