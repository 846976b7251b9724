"""Mesh scenes' regions sidecar: a round trip keeps every region, object, level and
door, and a bad file is reported with every bad field in one error."""

from __future__ import annotations

import json

import numpy as np
import pytest

from a2data.errors import SceneError
from a2data.scenes import load_scene
from a2data.scenes.mesh import read_sidecar, sidecar_dict


def test_sidecar_round_trip_keeps_the_semantics(tmp_path):
    scene = load_scene("procedural:2?floors=2&furniture=0")
    path = tmp_path / "house.regions.json"
    path.write_text(json.dumps(sidecar_dict(scene)))
    back = read_sidecar(path)
    assert [(r.id, r.label, r.level) for r in back["regions"]] == [(r.id, r.label, r.level) for r in scene.regions]
    assert all(np.allclose(a.floor_polygon, b.floor_polygon) for a, b in zip(back["regions"], scene.regions))
    assert [(o.id, o.category, o.region_id) for o in back["objects"]] == [(o.id, o.category, o.region_id) for o in scene.objects]
    assert back["levels"] == scene.levels
    assert [d.region_ids for d in back["doors"]] == [d.region_ids for d in scene.doors]


def test_every_bad_field_is_reported_in_one_error(tmp_path):
    path = tmp_path / "bad.regions.json"
    path.write_text(json.dumps({
        "version": 9,
        "levels": [{"index": 0}],
        "regions": [
            {"id": 0, "label": "hall", "aabb_min": [0, 0, 0], "aabb_max": [1, 2, 1]},
            {"id": 0, "label": "den", "aabb_min": [0, 0, 0], "aabb_max": [1, 2, 1]},
            {"id": 2, "label": 3, "aabb_min": [0, 0, 0], "aabb_max": [-1, 2, 1], "floor_polygon": [[0, 0]]},
        ],
        "objects": [{"id": "x", "category": "chair", "aabb_min": [0, 0], "aabb_max": [1, 1, 1]}],
        "doors": [{"center": [0, 0, 0], "width": 1.0, "region_ids": [0, 7]}, {"center": [0, 0, 0], "width": 1.0}],
    }))
    with pytest.raises(SceneError) as error:
        read_sidecar(path)
    message = str(error.value)
    assert message.startswith(f"regions file {path}: ")
    for expected in ("version", "levels[0].floor_y", "regions[2].label", "regions[2].floor_polygon", "regions[2].aabb_max",
                     "region ids must be unique", "objects[0].id", "objects[0].aabb_min", "doors[0].region_ids",
                     "unknown region(s) [7]", "doors[1].region_ids"):
        assert expected in message, expected
    path.write_text("[1, 2]")
    with pytest.raises(SceneError, match="expected a JSON object"):
        read_sidecar(path)
