"""Goal-view checks: the samplers' early-stopping view test gives the whole image's answer."""

from __future__ import annotations

from collections import Counter

import dataclasses

import numpy as np
import pytest

from a2data.images import decode_png
from a2data.render import Renderer
from a2data.scenes.meshio import face_normals
from a2data.sampling import SamplingConfig, prepare_scene
from a2data.sampling.core import Rejected, render_goal_view, view_rejection
from a2data.scenes import load_scene


def whole_image_rejection(output, config: SamplingConfig) -> str | None:
    """The goal-view rule on a fully rendered image."""
    hit, depth = output.hit[0], output.depth[0]
    if 1.0 - hit.mean() > config.view_max_empty_fraction:
        return "view_empty"
    if (hit & (depth < config.view_near_depth)).mean() > config.view_max_near_fraction:
        return "view_near_wall"
    return None


@pytest.fixture(scope="module")
def context():
    return prepare_scene(load_scene("procedural:3"))


CONFIGS = (
    SamplingConfig(),
    SamplingConfig(view_near_depth=2.0, view_max_near_fraction=0.3),  # many near-wall rejections
    SamplingConfig(view_near_depth=0.8, view_max_near_fraction=0.2, view_max_empty_fraction=0.1),
)


def roofless(scene):
    """The scene without its downward faces (ceilings): rays that go up hit nothing."""
    normals, _ = face_normals(scene.vertices, scene.faces)
    keep = normals[:, 1] > -0.5
    return dataclasses.replace(
        scene, faces=scene.faces[keep], face_object_ids=scene.face_object_ids[keep],
        face_colors=None if scene.face_colors is None else scene.face_colors[keep],
        face_material=None if scene.face_material is None else scene.face_material[keep])


def test_view_rejection_equals_the_whole_image_rule(context):
    level = context.levels[0]
    rng = np.random.default_rng(0)
    open_top = Renderer(roofless(context.scene), context.agent)
    seen = Counter()
    for config in CONFIGS:
        reasons = Counter()
        for renderer in (context.renderer, open_top):
            for _ in range(30):
                xz = level.navmap.cells_to_xz(level.cells[rng.integers(len(level.cells))])
                position = np.array([xz[0], float(level.navmap.height_at(xz[None])[0]), xz[1]])
                yaw = float(rng.uniform(-np.pi, np.pi))
                whole = renderer.render_agent(position[None], np.array([yaw]))
                expected = whole_image_rejection(whole, config)
                trace = renderer.trace_agent(position, yaw)
                assert view_rejection(trace, config) == expected
                reasons[expected] += 1
                if expected is None:
                    np.testing.assert_array_equal(trace.rgb(), whole.rgb[0])
        assert reasons[None] > 0 and reasons["view_near_wall"] > 0, (config, reasons)
        seen.update(reasons)
    assert set(seen) == {None, "view_near_wall", "view_empty"}, seen


def test_render_goal_view_counts_rejected_headings_and_encodes_the_first_usable(context):
    level = context.levels[0]
    config = SamplingConfig()
    rng = np.random.default_rng(1)
    for _ in range(40):
        xz = level.navmap.cells_to_xz(level.cells[rng.integers(len(level.cells))])
        yaws = rng.uniform(-np.pi, np.pi, 4)
        position = np.array([xz[0], float(level.navmap.height_at(xz[None])[0]), xz[1]])
        whole = context.renderer.render_agent(np.repeat(position[None], 4, axis=0), yaws)
        reasons = [whole_image_rejection(type(whole)(*(a[i:i + 1] for a in (whole.rgb, whole.depth, whole.object_ids,
                                                                             whole.hit))), config) for i in range(4)]
        stats = Counter()
        if all(reasons):
            with pytest.raises(Rejected) as rejected:
                render_goal_view(context, level, xz, yaws, config, stats)
            assert rejected.value.reason == reasons[-1] and sum(stats.values()) == 3
            continue
        first = reasons.index(None)
        yaw, png = render_goal_view(context, level, xz, yaws, config, stats)
        assert yaw == yaws[first] and sum(stats.values()) == first
        np.testing.assert_array_equal(decode_png(png), whole.rgb[first])
