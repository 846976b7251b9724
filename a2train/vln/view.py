"""``a2train vln-view``: a VLN episode in Rerun, as the paper draws it.

Logged under ``world/<scene>/vln/<id>/`` beside the scene of :func:`a2data.viewer.log_scene`:
``reference_path`` (static), ``subtasks/<k>/goal_image`` (each sub-task's goal image
and its camera, static), ``trajectory/<k>`` (the agent's path during sub-task ``k``, one
colour per sub-task) and, on the ``step`` timeline, ``agent`` (camera pose and view)
and ``instruction`` (the instruction with the current sub-task in bold); the top-down
map gets the same paths under ``topdown/<scene>/level_<L>/vln/<id>/``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from a2data.errors import InputError

SUBTASK_COLORS = ((230, 60, 60), (60, 160, 230), (60, 190, 90), (230, 170, 40), (170, 80, 220), (40, 200, 200))
"""Trajectory colour of sub-task k (cycled)."""
REFERENCE_COLOR = (255, 140, 0)


@dataclass(frozen=True)
class VLNViewConfig:
    """What ``a2train vln-view`` shows."""

    episodes: Path
    """Dataset with vln episodes."""
    episode: str
    """``<scene>/<id>`` of the episode to show."""
    row: str = "expert"
    """Who walks it: ``expert``, ``random``, ``goto`` or ``a2nav`` (the last two need navigators)."""
    save: Path | None = None
    """Write the recording to this ``.rrd`` file (else spawn a viewer)."""
    observations: bool = True
    """Render the agent's view at each step."""


def instruction_markdown(instruction: str, spans, current: int) -> str:
    """The instruction with sub-task ``current``'s span in bold (``spans``: (start, end) per sub-task).

    >>> instruction_markdown("Exit the bedroom, then stop.", [(0, 16), (23, 27)], 0)
    '**Exit the bedroom**, then stop.'
    """
    if not 0 <= current < len(spans):
        return instruction
    a, b = spans[current]
    return instruction[:a] + "**" + instruction[a:b] + "**" + instruction[b:]


def log_vln_episode(rec, record, navmap, agent, trajectory, subtasks, renderer=None, observations: bool = True) -> int:
    """Log one played VLN episode (see the module docstring); returns the number of steps."""
    import rerun as rr

    from a2data.agent import quaternion_to_yaw
    from a2data.images import decode_png, encode_png
    from a2data.viewer import WORLD, TOPDOWN, STEP_TIMELINE, ViewConfig, _camera_transform, _pinhole, xz_to_pixels

    config = ViewConfig()
    episode = record.episode
    root = f"{WORLD}/{episode.scene_id}/vln/{episode.episode_id}"
    flat = f"{TOPDOWN}/{episode.scene_id}/level_{episode.level}/vln/{episode.episode_id}"
    lift = np.array([0.0, config.path_lift, 0.0])
    rec.log(f"{root}/reference_path", rr.LineStrips3D([episode.path + lift], radii=config.path_radius,
                                                      colors=REFERENCE_COLOR), static=True)
    rec.log(f"{flat}/reference_path", rr.LineStrips2D([xz_to_pixels(navmap, episode.path)], colors=REFERENCE_COLOR),
            static=True)
    for k, sub in enumerate(record.subtasks):
        color = SUBTASK_COLORS[k % len(SUBTASK_COLORS)]
        path = f"{root}/subtasks/{k}"
        yaw = float(quaternion_to_yaw(sub.goal_image_rotation))
        rec.log(f"{path}/goal_image", _camera_transform(sub.goal_image_position, yaw, agent),
                _pinhole(agent, config, color), static=True)
        rec.log(f"{path}/goal_image", rr.Image(decode_png(sub.goal_image)), static=True)
        rec.log(f"{path}/label", rr.TextDocument(f"{k + 1}. {sub.action} — {sub.landmark}"), static=True)
    positions = np.asarray(trajectory.positions)
    for k, segment in enumerate(trajectory.segments()):
        color = SUBTASK_COLORS[k % len(SUBTASK_COLORS)]
        rec.log(f"{root}/trajectory/{k}", rr.LineStrips3D([segment + lift], radii=config.path_radius / 2, colors=color),
                static=True)
        rec.log(f"{flat}/trajectory/{k}", rr.LineStrips2D([xz_to_pixels(navmap, segment)], colors=color), static=True)
    spans = [s.span for s in subtasks if getattr(s, "span", None) is not None]
    rec.log(f"{root}/agent", _pinhole(agent, config, SUBTASK_COLORS[0]), static=True)
    shown = None
    yaws = np.asarray(trajectory.yaws)
    for step in range(len(positions)):
        k = trajectory.subtask_of_step[step - 1] if step else 0
        rec.set_time(STEP_TIMELINE, sequence=step)
        rec.log(f"{root}/agent", _camera_transform(positions[step], yaws[step], agent))
        if renderer is not None and observations:
            rgb = renderer.render_agent(positions[step:step + 1], yaws[step:step + 1]).rgb[0]
            rec.log(f"{root}/agent", rr.EncodedImage(contents=encode_png(rgb), media_type="image/png"))
        if k != shown:
            rec.log(f"{root}/instruction", rr.TextDocument(instruction_markdown(record.instruction, spans, k),
                                                          media_type=rr.MediaType.MARKDOWN))
            shown = k
    rec.reset_time()
    return len(positions) - 1


def vln_view(view: VLNViewConfig, evaluator) -> int:
    """Play ``view.episode`` with ``evaluator`` (a :class:`~a2train.vln.evaluation.VLNEvaluator`) and log it."""
    from a2data.viewer import log_scene, recording

    scene_id, _, number = view.episode.rpartition("/")
    matches = [r for r in evaluator.records if r.episode.scene_id == scene_id and str(r.episode.episode_id) == number]
    if not matches:
        raise InputError(f"--episode {view.episode!r}: no such vln episode (expected SCENE/ID, e.g. procedural-3/0)")
    record = matches[0]
    trajectory, subtasks, _ = evaluator.play(record, view.row, evaluator.config.seed)
    maps = evaluator.dataset.scene_maps(scene_id)
    scene = evaluator.scene(scene_id)
    rec = recording(save=view.save, spawn=view.save is None)
    log_scene(rec, maps, np.zeros(3))
    steps = log_vln_episode(rec, record, scene.navmaps[record.episode.level], evaluator.dataset.agent, trajectory,
                            subtasks, scene.renderer, view.observations)
    rec.flush()
    return steps
