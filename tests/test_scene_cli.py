"""`a2data scene` end to end, the mesh source round trip and bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from a2data.agent import AgentConfig
from a2data.cli import main
from a2data.navmap import build_navmaps
from a2data.scenes import load_scene, parse_uri, read_manifest, scenes_equal
from a2data.scenes.mesh import export_scene

STRUCTURE = {"wall", "floor", "ceiling"}


def test_scene_json_and_png(tmp_path, capsys):
    png = tmp_path / "map.png"
    npz = tmp_path / "nav.npz"
    assert main(["scene", "procedural:3", "--json", "--png", str(png), "--save-navmap", str(npz)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["scene_id"] == "procedural-3" and summary["source"] == "procedural"
    assert set(summary) == {"scene_id", "source", "levels", "regions", "entrances", "doors"}
    level = summary["levels"][0]
    assert set(level) == {"index", "floor_y", "navigable_area_m2", "islands", "largest_island_m2"}
    assert level["navigable_area_m2"] > 10 and level["islands"] >= 1
    assert {"id", "label", "level", "aabb_min", "aabb_max"} == set(summary["regions"][0])
    assert {"id", "region_id", "center", "width", "normal_xz", "other_region_id"} == set(summary["entrances"][0])
    assert {"center", "width", "region_ids"} == set(summary["doors"][0])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    data = np.load(npz)
    assert data["level0_navigable"].dtype == bool and data["level0_resolution"] == 0.05


def test_png_is_announced(tmp_path, capsys):
    png = tmp_path / "maps" / "map.png"
    assert main(["scene", "procedural:3", "--png", str(png)]) == 0
    assert f"top-down map → {png}" in capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_resolution_override(capsys):
    assert main(["scene", "procedural:3", "--json", "--resolution", "0.1"]) == 0
    coarse = json.loads(capsys.readouterr().out)["levels"][0]["navigable_area_m2"]
    assert main(["scene", "procedural:3", "--json"]) == 0
    fine = json.loads(capsys.readouterr().out)["levels"][0]["navigable_area_m2"]
    assert abs(coarse - fine) / fine < 0.2


def test_same_seed_same_scene_and_map():
    a, b = load_scene("procedural:7"), load_scene("procedural:7")
    assert scenes_equal(a, b)
    ma, mb = build_navmaps(a)[0], build_navmaps(b)[0]
    assert np.array_equal(ma.navigable, mb.navigable) and np.array_equal(ma.islands, mb.islands)
    assert not scenes_equal(a, load_scene("procedural:8"))


def test_export_and_load_back_gives_same_regions_and_navigable_map(tmp_path, capsys):
    assert main(["scene", "procedural:3", "--export", str(tmp_path)]) == 0
    original = load_scene("procedural:3")
    loaded = load_scene(str(tmp_path / "procedural-3.glb"))
    assert loaded.source == "mesh"
    key = lambda r: (r.id, r.label, r.level, r.aabb_min.tolist(), r.aabb_max.tolist(), r.floor_polygon.tolist())
    assert [key(r) for r in loaded.regions] == [key(r) for r in original.regions]
    assert loaded.levels == original.levels and len(loaded.doors) == len(original.doors)
    assert sorted(set(loaded.face_object_ids.tolist())) == sorted(set(original.face_object_ids.tolist()))
    assert loaded.textures and loaded.uv is not None
    for a, b in zip(build_navmaps(original), build_navmaps(loaded)):
        assert (a.x0, a.z0, a.shape) == (b.x0, b.z0, b.shape)
        assert np.array_equal(a.navigable, b.navigable)


def _distance_to_triangles_xz(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(n, 2) points, (m, 3, 2) triangles → (n,) distance to the union of the triangles."""
    best = np.full(len(points), np.inf)
    p = points[:, None, :]
    for i in range(3):
        a, b = triangles[None, :, i], triangles[None, :, (i + 1) % 3]
        ab = b - a
        t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
        best = np.minimum(best, np.linalg.norm(p - (a + t[..., None] * ab), axis=-1).min(axis=1))
    # inside a triangle (same side of all three edges) → 0
    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    cross = [cross(triangles[None, :, (i + 1) % 3] - triangles[None, :, i], p - triangles[None, :, i]) for i in range(3)]
    inside = ((cross[0] >= 0) & (cross[1] >= 0) & (cross[2] >= 0)) | ((cross[0] <= 0) & (cross[1] <= 0) & (cross[2] <= 0))
    best[inside.any(axis=1)] = 0.0
    return best


def test_generated_house_navigable_cells_keep_radius_from_furniture():
    """Distance from every navigable cell centre to the real furniture geometry in the
    agent's height band (faces projected to x-z) is at least the radius."""
    agent = AgentConfig()
    for seed in (3, 4):
        scene = load_scene(f"procedural:{seed}")
        navmap = build_navmaps(scene, agent)[0]
        xz = navmap.cells_to_xz(np.argwhere(navmap.navigable))
        tri = scene.vertices[scene.faces].astype(np.float64)
        in_band = (tri[:, :, 1].max(axis=1) > agent.max_climb) & (tri[:, :, 1].min(axis=1) < agent.height)
        checked = 0
        for obj in scene.objects:
            if obj.category in STRUCTURE:
                continue
            faces = (scene.face_object_ids == obj.id) & in_band
            if not faces.any():
                continue
            near = np.all((xz > obj.aabb_min[[0, 2]] - 0.3) & (xz < obj.aabb_max[[0, 2]] + 0.3), axis=1)
            if near.any():
                distance = _distance_to_triangles_xz(xz[near], tri[faces][:, :, [0, 2]])
                assert distance.min() >= agent.radius, f"{obj.category} {obj.id} in house {seed}"
            checked += 1
        assert checked >= 5


@pytest.mark.parametrize(
    "uri, message",
    [
        ("foo:3", "unknown scheme 'foo'"),
        ("procedural:x", "seed must be an integer"),
        ("procedural:3?rooms=99", "rooms"),
        ("/nonexistent/house.glb", "does not exist"),
        ("scene.xyz", "cannot tell the scene source"),
    ],
)
def test_bad_uris_exit_2_with_a_message(uri, message, capsys):
    assert main(["scene", uri]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_malformed_regions_json_names_the_field(tmp_path, capsys):
    glb, sidecar = export_scene(load_scene("procedural:3?rooms=3"), tmp_path)
    data = json.loads(sidecar.read_text())
    data["regions"][1]["aabb_min"] = [0, 1]
    del data["regions"][0]["label"]
    sidecar.write_text(json.dumps(data))
    assert main(["scene", str(glb)]) == 2
    err = capsys.readouterr().err
    assert "regions[1].aabb_min" in err and "regions[0].label: missing" in err and str(sidecar) in err
    sidecar.write_text("{not json")
    assert main(["scene", str(glb)]) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_mesh_without_floor(tmp_path, capsys):
    import trimesh

    wall = trimesh.creation.box(extents=[0.1, 2.5, 4.0])
    path = tmp_path / "wall.ply"
    wall.export(path)
    assert main(["scene", str(path)]) == 2
    err = capsys.readouterr().err
    assert "no floor" in err and "wall.ply" in err


def test_empty_manifest_and_bad_line(tmp_path):
    empty = tmp_path / "empty.txt"
    empty.write_text("# only a comment\n\n")
    with pytest.raises(Exception, match="empty.txt: no scene URIs"):
        read_manifest(empty)
    bad = tmp_path / "bad.txt"
    bad.write_text("procedural:1\n\nbogus:2\n")
    with pytest.raises(Exception, match=r"bad.txt, line 3: .*unknown scheme"):
        read_manifest(bad)


def test_manifest_relative_paths_and_comments(tmp_path):
    (tmp_path / "sub").mkdir()
    manifest = tmp_path / "sub" / "m.txt"
    manifest.write_text("# houses\nprocedural:1  # first\n\nscenes/a.glb?up=z\n")
    uris = read_manifest(manifest)
    assert [u.scheme for u in uris] == ["procedural", "mesh"]
    assert uris[1].path == tmp_path / "sub" / "scenes" / "a.glb" and uris[1].options == {"up": "z"}
    assert read_manifest(manifest, data_root=tmp_path)[1].path == tmp_path / "scenes" / "a.glb"
    assert parse_uri("procedural:3?rooms=8&floors=2").scene_id == "procedural-3-floors2-rooms8"


def test_console_script_no_traceback(tmp_path):
    result = subprocess.run([sys.executable, "-m", "a2data.cli", "scene", "nope:1"], capture_output=True, text=True)
    assert result.returncode == 2 and "Traceback" not in result.stderr and "nope" in result.stderr
