"""Every bad scene input is exit 2 naming the input and what was expected — never a
traceback, never accepted silently (``a2data scene`` and ``a2data build``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from a2data.cli import main
from a2data.scenes.mesh import export_scene

import formats
from scenes import box_room


def scene_cli(capsys, *argv) -> tuple[int, str]:
    code = main(["scene", *map(str, argv)])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def write_mesh(path: Path, vertices, faces) -> Path:
    trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False).export(path)
    return path


@pytest.fixture(scope="module")
def room_glb(tmp_path_factory) -> tuple[Path, Path]:
    """A 5 × 4 m room as a GLB with its regions sidecar."""
    return export_scene(box_room(5.0, 4.0), tmp_path_factory.mktemp("room"))


def test_nan_vertices(tmp_path, capsys):
    mesh = box_room(5.0, 4.0)
    vertices = np.array(mesh.vertices, float)
    vertices[3] = np.nan
    path = tmp_path / "nan.obj"
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in vertices)
                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in mesh.faces))
    code, err = scene_cli(capsys, path)
    assert code == 2 and "not finite" in err and "nan.obj" in err


@pytest.mark.parametrize("scale", [1000.0, 1e6])
def test_wrong_scale_is_refused_before_the_map_is_allocated(tmp_path, capsys, scale):
    mesh = box_room(5.0, 4.0)
    path = write_mesh(tmp_path / "big.ply", np.asarray(mesh.vertices) * scale, mesh.faces)
    code, err = scene_cli(capsys, path)
    assert code == 2 and "millimetres" in err and "cells" in err


def test_walls_without_a_floor(tmp_path, capsys):
    boxes = [trimesh.creation.box(extents=e, transform=trimesh.transformations.translation_matrix(c))
             for e, c in (((0.2, 2.6, 4.0), (0, 1.3, 2)), ((0.2, 2.6, 4.0), (5, 1.3, 2)),
                          ((5.0, 2.6, 0.2), (2.5, 1.3, 0)), ((5.0, 2.6, 0.2), (2.5, 1.3, 4)))]
    walls = trimesh.util.concatenate(boxes)
    code, err = scene_cli(capsys, write_mesh(tmp_path / "walls.ply", walls.vertices, walls.faces))
    assert code == 2 and "no floor" in err


def test_house_file_cut_mid_way(tmp_path, capsys):
    text = formats.mp3d_house_text()
    lines = text.splitlines()
    cut = "\n".join(line for line in lines if not line.startswith("O ")) + "\n"  # the object records are lost
    house = formats.write_mp3d(tmp_path / "scan", text=cut)
    code, err = scene_cli(capsys, house)
    assert code == 2 and "declares 2 O records" in err and "cut short" in err


def test_repeated_uri_options(capsys):
    code, err = scene_cli(capsys, "procedural:3?rooms=3&rooms=5")
    assert code == 2 and "'rooms' given more than once" in err


@pytest.mark.parametrize("change, expected", [
    (lambda s: s.update(levels=[{"index": 0, "floor_y": float("nan")}]) or s, "levels[0].floor_y: expected a finite number"),
    (lambda s: s["regions"][0].update(level=7) or s.update(levels=[{"index": 0, "floor_y": 0.0}]) or s,
     "regions[0].level: level 7 is not one of the declared levels"),
    (lambda s: s.update(doors=[{"center": [1, 0, 1], "width": -0.9, "region_ids": [0]}]) or s,
     "doors[0].width: expected a width > 0 m"),
])
def test_bad_sidecar_fields(room_glb, tmp_path, capsys, change, expected):
    glb, sidecar = room_glb
    data = json.loads(sidecar.read_text())
    data.setdefault("levels", [])
    target = tmp_path / glb.name
    target.write_bytes(glb.read_bytes())
    target.with_name(sidecar.name).write_text(json.dumps(change(data)))
    code, err = scene_cli(capsys, target)
    assert code == 2 and expected in err


def test_text_inputs_that_are_not_utf8(room_glb, tmp_path, capsys):
    manifest = tmp_path / "latin1.txt"
    manifest.write_bytes("procedural:1\n# caf\xe9\n".encode("latin-1"))
    code = main(["build", "--action", "goTo", "--scenes", str(manifest), "--out", str(tmp_path / "ds"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "line 2: not UTF-8" in err and "latin1.txt" in err
    glb, sidecar = room_glb
    target = tmp_path / glb.name
    target.write_bytes(glb.read_bytes())
    target.with_name(sidecar.name).write_bytes(sidecar.read_bytes().replace(b'"', b'"', 1) + b"\xff")
    code, err = scene_cli(capsys, target)
    assert code == 2 and "not UTF-8" in err
    house = formats.write_mp3d(tmp_path / "scan")
    house.write_bytes(house.read_bytes().replace(b"house", "h\xf6use".encode("latin-1"), 1))
    code, err = scene_cli(capsys, house)
    assert code == 2 and "line 2: not UTF-8" in err


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0"])
def test_resolution_must_be_a_positive_number(capsys, value):
    code, err = scene_cli(capsys, "procedural:1", "--resolution", value)
    assert code == 2 and "--resolution must be a finite number > 0" in err
