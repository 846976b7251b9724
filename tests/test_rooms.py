"""Rooms from geometry (a2data.rooms): splits at framed doorways and narrow passages
between walls, not at furniture; inferred regions through URIs, the scene CLI (with
CLIP labels from random weights), and goInto / goThrough / exit built on a plain mesh
with no sidecar."""

from __future__ import annotations

import dataclasses
import gc
import json

import numpy as np
import pytest
import trimesh

from a2data import build, navmap, polygons, rooms
from a2data.agent import AgentConfig
from a2data.cli import main
from a2data.entrances import find_entrances, region_mask
from a2data.errors import InputError
from a2data.navmap import NavMapConfig, build_navmaps
from a2data.render import RenderConfig
from a2data.rooms import ROOM_VOCABULARY, RoomConfig, infer_rooms, with_inferred_rooms
from a2data.sampling import prepare_scene
from a2data.scenes import Level, Scene, load_scene, parse_uri
from a2data.scenes.mesh import export_scene, sidecar_path
from a2data.shards import DatasetLayout, read_scenes_table, read_shard_records

HOUSE = "procedural:5?rooms=5&open_plan=0"


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def two_rooms(gap: float, divider_height: float = 2.5) -> Scene:
    """Two 4 × 4 m rooms side by side, no ceiling, joined by a gap of ``gap`` m in the
    dividing wall (x in [4, 4.15]); the divider is ``divider_height`` tall (a low one is
    furniture, not a wall). The gap has no header: only the clearance field can split."""
    t, h = 0.15, 2.5
    parts = [
        _box([-t, -0.1, -t], [8.15 + t, 0.0, 4 + t]),
        _box([-t, 0, -t], [0, h, 4 + t]),
        _box([8.15, 0, -t], [8.15 + t, h, 4 + t]),
        _box([-t, 0, -t], [8.15 + t, h, 0]),
        _box([-t, 0, 4], [8.15 + t, h, 4 + t]),
        _box([4, 0, 0], [4.15, divider_height, 2 - gap / 2]),
        _box([4, 0, 2 + gap / 2], [4.15, divider_height, 4]),
    ]
    mesh = trimesh.util.concatenate(parts)
    return Scene("two-rooms", "test", mesh.vertices, mesh.faces, np.full(len(mesh.faces), -1), levels=(Level(0, 0.0),))


def room_and_closet(gap: float) -> Scene:
    """A 4 × 4 m room and a 1.1 × 1.1 m closet beside it, no ceiling, joined by a gap of
    ``gap`` m in full-height walls (no header: only the jambs close the closet off)."""
    t, h, c = 0.15, 2.5, 1.1
    x1 = 4 + t + c
    parts = [
        _box([-t, -0.1, -t], [4 + t, 0.0, 4 + t]),
        _box([4 + t, -0.1, -t], [x1 + t, 0.0, c + t]),
        _box([-t, 0, -t], [0, h, 4 + t]),
        _box([-t, 0, -t], [x1 + t, h, 0]),
        _box([-t, 0, 4], [4 + t, h, 4 + t]),
        _box([4, 0, c], [4 + t, h, 4]),
        _box([4, 0, 0], [4 + t, h, c / 2 - gap / 2]),
        _box([4, 0, c / 2 + gap / 2], [4 + t, h, c]),
        _box([4, 0, c], [x1 + t, h, c + t]),
        _box([x1, 0, 0], [x1 + t, h, c + t]),
    ]
    mesh = trimesh.util.concatenate(parts)
    return Scene("room-and-closet", "test", mesh.vertices, mesh.faces, np.full(len(mesh.faces), -1), levels=(Level(0, 0.0),))


def _navigable_iou(a, b, navmap) -> float:
    ma = region_mask(a, navmap, True) & navmap.navigable
    mb = region_mask(b, navmap, True) & navmap.navigable
    return np.count_nonzero(ma & mb) / np.count_nonzero(ma | mb)


@pytest.fixture(scope="module")
def house():
    scene = load_scene(HOUSE)
    navmaps = build_navmaps(scene)
    return scene, navmaps, infer_rooms(scene, navmaps)


def test_generated_house_rooms_match_the_generator(house):
    scene, navmaps, rooms = house
    navmap = navmaps[0]
    assert len(rooms) == len(scene.regions)
    for truth in scene.regions:
        best = max(_navigable_iou(truth, r, navmap) for r in rooms)
        assert best >= 0.9, (truth.label, best)
    for room in rooms:
        assert room.inferred and room.label == "room" and room.score is None and room.level == 0
        assert room.floor_polygon.shape[1] == 2 and np.all(room.aabb_min <= room.aabb_max)
        assert room.aabb_max[1] - room.aabb_min[1] > 2.0  # up to the ceiling seen above
    # The same scene gives the same rooms.
    again = infer_rooms(scene, navmaps)
    assert [r.floor_polygon.tolist() for r in again] == [r.floor_polygon.tolist() for r in rooms]


def test_every_door_becomes_an_entrance_of_both_inferred_rooms(house):
    scene, navmaps, rooms = house
    entrances = find_entrances(scene, navmaps, regions=rooms)
    for door in scene.doors:
        near = {e.region_id for e in entrances if np.linalg.norm(e.center[[0, 2]] - door.center[[0, 2]]) <= 0.5}
        assert len(near) == 2, door


def test_narrow_gap_between_walls_splits_a_wide_opening_does_not():
    for gap, expected in ((0.9, 2), (3.0, 1)):
        scene = two_rooms(gap)
        rooms = infer_rooms(scene)
        assert len(rooms) == expected, (gap, len(rooms))
    # Header cue off: the clearance field alone still finds the doorway.
    assert len(infer_rooms(two_rooms(0.9), config=RoomConfig(use_headers=False))) == 2
    # Passage cue off, no header: nothing says where a room ends.
    assert len(infer_rooms(two_rooms(0.9), config=RoomConfig(use_passages=False))) == 1


def test_a_closet_behind_a_jamb_pair_is_a_room_whatever_its_area():
    # 0.7 m between full-height jambs closes the closet (0.6 m² navigable) off; a 1.0 m
    # opening is wider than a door less the agent's margins: a nook of the room.
    closet = infer_rooms(room_and_closet(0.7))
    assert len(closet) == 2
    assert min(np.ptp(r.floor_polygon, axis=0).max() for r in closet) < 1.6
    assert len(infer_rooms(room_and_closet(1.0))) == 1


REAL_HOUSE = "procedural:1022?layout=real"


def test_small_rooms_and_en_suites_of_real_layouts():
    """Closets, pantries and WCs (< 2 m²) are rooms; an en-suite bathroom keeps both of its doors."""
    scene = load_scene(REAL_HOUSE)
    navmaps = build_navmaps(scene)
    found = infer_rooms(scene, navmaps)
    navmap = navmaps[0]
    small = [r for r in scene.regions if polygons.signed_area(r.floor_polygon) < 2.0]
    assert len(small) >= 3 and {"closet", "pantry", "wc"} <= {r.label for r in small}
    for truth in small:
        assert max(_navigable_iou(truth, r, navmap) for r in found) >= 0.8, truth.label
    doors_of = {r.id: [d for d in scene.doors if r.id in d.region_ids] for r in scene.regions}
    assert any(r.label == "bathroom" and len(doors_of[r.id]) == 2 for r in scene.regions)
    entrances = find_entrances(scene, navmaps, regions=found)
    for door in scene.doors:
        near = {e.region_id for e in entrances if np.linalg.norm(e.center[[0, 2]] - door.center[[0, 2]]) <= 0.5}
        assert len(near) == 2, door


def test_furniture_narrowing_a_room_is_not_a_doorway():
    # The same gap, but between pieces 0.8 m tall: no full-height structure at its ends.
    rooms = infer_rooms(two_rooms(0.9, divider_height=0.8))
    assert len(rooms) == 1


def test_region_uri_options(tmp_path):
    assert parse_uri("procedural:3?regions=infer").region_mode == "infer"
    assert parse_uri("procedural:3?rooms=4&regions=auto").source_uri().options == {"rooms": "4"}
    with pytest.raises(InputError, match="regions='guess', expected one of infer, auto"):
        parse_uri("procedural:3?regions=guess")
    annotated = load_scene("procedural:3?rooms=4")
    auto = load_scene("procedural:3?rooms=4&regions=auto")
    assert [r.label for r in auto.regions] == [r.label for r in annotated.regions]
    assert not auto.metadata["regions_inferred"]
    inferred = load_scene("procedural:3?rooms=4&regions=infer")
    assert inferred.metadata["regions_inferred"] and all(r.inferred for r in inferred.regions)
    assert inferred.scene_id == "procedural-3-regionsinfer-rooms4" and inferred.uri == "procedural:3?rooms=4&regions=infer"
    assert inferred.doors == () and all(o.region_id == -1 for o in inferred.objects)
    # A plain mesh without a sidecar has no regions: auto infers them.
    bare = dataclasses.replace(two_rooms(0.9), regions=())
    glb, side = export_scene(bare, tmp_path)
    side.unlink()
    assert len(load_scene(f"{glb}?regions=auto").regions) == 2
    with pytest.raises(InputError, match="regions="):
        with_inferred_rooms(bare, "sometimes")


def test_scene_cli_draws_and_labels_inferred_rooms(tmp_path, capsys):
    png = tmp_path / "map.png"
    uri = "procedural:3?rooms=4&regions=infer"
    assert main(["scene", uri, "--png", str(png), "--room-labels", "clip", "--clip-model", "ViT-S-32",
                 "--clip-pretrained", "none", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert png.stat().st_size > 10_000
    assert len(summary["regions"]) == 4
    for region in summary["regions"]:
        assert region["inferred"] and region["label"] in ROOM_VOCABULARY and 0 < region["score"] <= 1
    assert main(["scene", "procedural:3?rooms=4", "--room-labels", "clip", "--clip-pretrained", "none"]) == 2
    assert "add ?regions=infer" in capsys.readouterr().err
    assert main(["scene", "procedural:3?regions=maybe"]) == 2
    assert "expected one of infer, auto" in capsys.readouterr().err


def test_build_labels_inferred_rooms_with_clip(tmp_path):
    manifest = tmp_path / "m.txt"
    manifest.write_text("procedural:3?rooms=4&regions=infer\n")
    out = tmp_path / "ds"
    assert main(["build", "--action", "goInto", "--scenes", str(manifest), "--out", str(out), "--episodes-per-scene", "3",
                 "--shard-size", "3", "--workers", "1", "--no-progress", "--room-labels", "clip", "--clip-model", "ViT-S-32",
                 "--clip-pretrained", "none"]) == 0
    episodes = read_shard_records(next((out / "data" / "goInto").rglob("shard-*.parquet")))
    assert len(episodes) == 3 and all(e.region_label in ROOM_VOCABULARY for e in episodes)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["actions"]["goInto"]["settings"]["room_labels"]["clip_model"] == "ViT-S-32"


def test_region_actions_build_on_a_mesh_without_sidecar(tmp_path):
    glb, side = export_scene(load_scene(HOUSE), tmp_path / "meshes")
    side.unlink()
    assert not sidecar_path(glb).exists()
    manifest = tmp_path / "m.txt"
    manifest.write_text(f"meshes/{glb.name}?regions=infer\n")
    out = tmp_path / "ds"
    for action in ("goInto", "goThrough", "exit"):
        assert main(["build", "--action", action, "--scenes", str(manifest), "--out", str(out),
                     "--episodes-per-scene", "3", "--shard-size", "3", "--workers", "1", "--no-progress"]) == 0
    rows = read_scenes_table(DatasetLayout(out))
    assert len(rows) == 3
    for row in rows:
        assert row["status"] == "ok" and row["episodes"] == 3 and row["regions_inferred"] is True
        assert row["num_regions"] == 5
    for action in ("goInto", "goThrough", "exit"):
        shard = next((out / "data" / action).rglob("shard-*.parquet"))
        episodes = read_shard_records(shard)
        assert len(episodes) == 3 and all(e.region_label == "room" and e.region_id >= 0 for e in episodes)


def _count_map_builds(monkeypatch) -> list[NavMapConfig]:
    """Patch build_navmaps where it is called; returns the config of every build."""
    built, real = [], navmap.build_navmaps

    def counted(scene, agent=AgentConfig(), config=NavMapConfig(), raycaster=None):
        built.append(config)
        return real(scene, agent, config, raycaster)

    monkeypatch.setattr(navmap, "build_navmaps", counted)
    monkeypatch.setattr(rooms, "build_navmaps", counted)
    return built


def _same_context(a, b) -> bool:
    """Equal maps, entrances and region cells of two prepared scenes."""
    fields = ("navigable", "islands", "surface_y")
    return (len(a.levels) == len(b.levels)
            and all(np.array_equal(getattr(x.navmap, f), getattr(y.navmap, f), equal_nan=f == "surface_y")
                    for x, y in zip(a.levels, b.levels) for f in fields)
            and [e.to_json() for e in a.entrances] == [e.to_json() for e in b.entrances]
            and len(a.regions) == len(b.regions)
            and all(np.array_equal(x.inside_cells, y.inside_cells) for x, y in zip(a.regions, b.regions)))


def test_prepare_scene_reuses_the_maps_rooms_were_inferred_on(monkeypatch):
    built = _count_map_builds(monkeypatch)
    scene = load_scene("procedural:3?rooms=4&regions=infer")
    assert len(built) == 1
    context = prepare_scene(scene)
    prepare_scene(scene, render_config=RenderConfig(robust=True))
    assert len(built) == 1
    # the same maps, entrances and regions as maps built anew, with the renderer's Embree
    # scene and (robust renderer) with one of their own
    copy = dataclasses.replace(scene)  # another scene object: nothing kept with it
    assert _same_context(context, prepare_scene(copy))
    assert _same_context(context, prepare_scene(copy, render_config=RenderConfig(robust=True)))
    assert len(built) == 3
    # other settings build their own maps
    coarse = prepare_scene(scene, navmap_config=NavMapConfig(resolution=0.1))
    wide = prepare_scene(scene, agent=AgentConfig(radius=0.2))
    assert built[3:] == [NavMapConfig(resolution=0.1), NavMapConfig()]
    assert coarse.levels[0].navmap.resolution == 0.1
    assert wide.levels[0].navmap.navigable.sum() < context.levels[0].navmap.navigable.sum()
    # regions=auto on a scene with regions infers nothing and keeps no maps
    prepare_scene(load_scene("procedural:3?rooms=4&regions=auto"))
    assert len(built) == 6


def test_kept_maps_go_with_their_scene():
    before = len(navmap._KEPT)
    scene = with_inferred_rooms(two_rooms(0.9), "infer")
    assert len(navmap._KEPT) == before + 1
    assert navmap.scene_navmaps(scene) is navmap._KEPT[id(scene)][2]
    del scene
    gc.collect()
    assert len(navmap._KEPT) == before


def test_a_build_of_inferred_rooms_builds_each_scene_s_maps_once(tmp_path, monkeypatch):
    built = _count_map_builds(monkeypatch)
    manifest = tmp_path / "m.txt"
    manifest.write_text("procedural:3?rooms=4&regions=infer\n")

    def build_shards(out):
        monkeypatch.setattr(build, "_CONTEXTS", build.LRUCache(build._CONTEXT_CACHE_SIZE))
        assert main(["build", "--action", "goInto", "--scenes", str(manifest), "--out", str(out),
                     "--episodes-per-scene", "2", "--shard-size", "2", "--workers", "1", "--no-progress"]) == 0
        return [f.read_bytes() for f in sorted((out / "data").rglob("shard-*.parquet"))]

    reused = build_shards(tmp_path / "reused")
    assert len(built) == 1
    monkeypatch.setattr(rooms, "keep_navmaps", lambda *args: None)
    assert build_shards(tmp_path / "rebuilt") == reused and len(reused) == 1
    assert len(built) == 3


def test_scenes_table_written_before_the_regions_inferred_column_still_reads(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from a2data import shards

    layout = DatasetLayout(tmp_path)
    layout.meta_dir.mkdir(parents=True)
    old_schema = pa.schema([f for f in shards.SCENES_SCHEMA if f.name != "regions_inferred"],
                           metadata=shards.SCENES_SCHEMA.metadata)
    row = {"scene_id": "a", "uri": "procedural:1", "source": "procedural", "action": "goTo", "status": "ok",
           "error": "", "navigable_area_m2": 40.0, "num_regions": 4, "num_entrances": 6, "episodes": 3}
    pq.write_table(pa.Table.from_pylist([row], schema=old_schema), layout.scenes_path)
    assert read_scenes_table(layout) == [{**row, "regions_inferred": None}]
