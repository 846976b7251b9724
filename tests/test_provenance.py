"""What made a dataset: a build records the versions that shape its bytes, ``a2data verify``
prints them and names what differs here, ``build --resume`` refuses another environment."""

from __future__ import annotations

import shutil
import zlib
from importlib import metadata

import pytest

from a2data.metadata import read_dataset_info, write_dataset_info
from a2data.provenance import PACKAGES, describe, differences, environment
from a2data.shards import DatasetLayout
from dataset_fixtures import build_dataset, run_command

SCENES = ("procedural:61",)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return build_dataset(tmp_path_factory.mktemp("provenance"), SCENES, ("goTo",), episodes=3)


def _with_recorded(dataset, **versions):
    """Rewrite the goTo build's recorded environment with ``versions`` changed (checksums kept valid)."""
    layout = DatasetLayout(dataset)
    info = read_dataset_info(layout)
    action = info.actions["goTo"]
    changed = action.__class__(**{**action.__dict__, "environment": {**action.environment, **versions}})
    write_dataset_info(layout, info.replace(actions={**info.actions, "goTo": changed}))


def test_environment_names_the_installed_versions():
    recorded = environment()
    assert recorded["numpy"] == metadata.version("numpy")
    assert recorded["pyarrow"] == metadata.version("pyarrow")
    assert recorded["zlib"] == zlib.ZLIB_RUNTIME_VERSION
    assert set(PACKAGES) <= set(recorded)
    assert recorded["opencv"] != "absent"  # found under whichever opencv distribution is installed


def test_a_build_records_its_environment(built):
    info = read_dataset_info(DatasetLayout(built))
    assert info.actions["goTo"].environment == environment()


def test_verify_prints_the_versions_and_names_a_difference(built, tmp_path, capsys):
    assert run_command("verify", [str(built), "--no-scenes"]) == 0
    out = capsys.readouterr().out
    assert f"built with (goTo): {describe(environment())}" in out
    assert "differs on this machine" not in out

    copy = shutil.copytree(built, tmp_path / "ds")
    _with_recorded(copy, numpy="1.26.4", zlib="1.2.11")
    assert run_command("verify", [str(copy), "--no-scenes"]) == 0  # a version difference is no damage
    out = capsys.readouterr().out
    here = environment()
    assert f"differs on this machine: numpy 1.26.4 there, {here['numpy']} here; zlib 1.2.11 there, {here['zlib']} here" in out


def test_resume_refuses_another_environment_naming_the_package(built, tmp_path, capsys):
    copy = shutil.copytree(built, tmp_path / "ds")
    _with_recorded(copy, pyarrow="14.0.2", cpu="x86_64 X86_V4")
    before = sorted(p.read_bytes() for p in copy.rglob("*.parquet"))
    manifest = tmp_path / "train.txt"
    manifest.write_text("\n".join(SCENES) + "\n")
    code = run_command("build", ["--action", "goTo", "--scenes", str(manifest), "--out", str(copy),
                                 "--episodes-per-scene", "3", "--shard-size", "2", "--workers", "1", "--no-progress",
                                 "--resume"])
    err = capsys.readouterr().err
    assert code != 0
    assert f"pyarrow 14.0.2 there, {environment()['pyarrow']} here" in err
    assert "cpu" not in err  # the CPU level is recorded, never a reason to refuse
    assert sorted(p.read_bytes() for p in copy.rglob("*.parquet")) == before


def test_differences_skip_entries_one_side_lacks():
    assert differences({"numpy": "2.4.6", "gone": "1"}, {"numpy": "2.4.6", "new": "2"}) == []
    assert differences({"numpy": "2.4.5"}, {"numpy": "2.4.6"}) == ["numpy 2.4.5 there, 2.4.6 here"]
