"""How well each action's episodes are posed: can the goal image say where the episode ends?

Point success asks a navigator to STOP within 1 m of the episode's end point, but the
goal image does not always determine that point. Figures per action, from the stored
episodes and their scenes' maps (``a2data stats`` writes them into its README):

``determined``        exit / goThrough: share of episodes whose end entrance is determined:
                      the region has one entrance (exit) or exactly two (goThrough), or the
                      goal image stands at the end entrance (within ``door_distance`` of it
                      and nearer to it than to the region's other entrances: the ``door``
                      goal-image rule of :class:`a2data.sampling.SamplingConfig`).
``entrances``         exit / goThrough: median entrances of the episodes' regions.
``beyond_m``          goPast: arc length (m) of the path after the landmark (the goal
                      image's position) to the end; its spread is how far "past" is left open.
``goal_area_m2``      goInto: navigable area (m²) of the region; ``disc_share`` = π·r² / area,
                      the part of the room a 1 m success disc covers.
``image_to_end_m``    vln: geodesic distance (m) from the last sub-task's goal image camera
                      to the episode's end. The share within ``vln_success_distance`` (3 m,
                      VLN-CE's success) is how often going to the last goal image and
                      stopping is already a VLN success: the ceiling of a goTo-only agent with
                      perfect perception, and what any gain of an action-aware agent over it
                      must come out of.
``blocked_view``      every action: share of goal views that show mostly wall (or furniture):
                      the median free distance along three rays of the goal camera (centre,
                      ±¼ of the field of view) on the navigable map is under ``wall_distance``
                      m. The map is the agent's (eroded by its radius, furniture blocked), so
                      this is an upper bound on views of bare wall.

Pure functions over arrays (:func:`beyond_landmark`, :func:`free_distance`) and one
loop over the scenes (:func:`well_posedness`), which loads each scene's maps once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .agent import quaternion_to_yaw
from .errors import DatasetError
from .navmap import NavMap
from .paths import PathConfig, PathFinder, arc_length_at, polyline_length
from .vln.chain import VLN_ACTION


@dataclass(frozen=True)
class WellPosedConfig:
    """Thresholds of the well-posedness figures."""

    wall_distance: float = 1.0
    """A goal view is "mostly wall" when its median free ray distance (m) is below this."""
    max_ray: float = 5.0
    """Rays are traced this far (m) at most."""
    ray_step: float = 0.05
    """Step (m) along a ray."""
    success_distance: float = 1.0
    """Radius (m) of the point-success disc for ``disc_share``."""
    vln_success_distance: float = 3.0
    """VLN-CE's success radius (m) for the share of VLN episodes whose last goal image is that near the end."""
    door_distance: float = 1.0
    """A goal image this near (m, x-z) to the end entrance, and nearest to it of the region's
    entrances, names that entrance."""


@dataclass(frozen=True)
class ActionPosedness:
    """The figures of one action (arrays are per episode; NaN / empty where they do not apply)."""

    episodes: int
    entrances: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(n,) entrances of each episode's region (region actions)."""
    image_at_end_entrance: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    """(n,) region actions: the goal image stands at the episode's end entrance."""
    beyond_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(n,) goPast: path length after the landmark."""
    region_area_m2: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(n,) navigable area of each episode's region (region actions)."""
    view_free_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(n,) median free distance of the goal camera's three rays."""
    image_to_end_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(n,) vln: geodesic distance from the last goal image camera to the episode's end."""


def beyond_landmark(path_xz: np.ndarray, landmark_xz: np.ndarray) -> float:
    """Arc length (m) of ``path_xz`` (n, 2) after its point nearest ``landmark_xz``.

    >>> beyond_landmark(np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]), np.array([1.5, 0.1]))
    1.5
    >>> beyond_landmark(np.zeros((1, 2)), np.zeros(2))
    0.0
    """
    path_xz = np.asarray(path_xz, np.float64)
    return polyline_length(path_xz) - arc_length_at(path_xz, np.asarray(landmark_xz, np.float64))


def free_distance(navmap: NavMap, origin_xz: np.ndarray, yaws: np.ndarray, max_distance: float,
                  step: float) -> np.ndarray:
    """(k,) yaws → (k,) distance (m) from ``origin_xz`` along each heading to the first
    non-navigable sample (``max_distance`` when none)."""
    yaws = np.asarray(yaws, np.float64)
    t = np.arange(step, max_distance + step / 2, step)
    heading = np.stack([-np.sin(yaws), -np.cos(yaws)], axis=1)  # yaw 0 looks along −Z
    points = np.asarray(origin_xz, np.float64)[None, None] + t[None, :, None] * heading[:, None]
    free = navmap.is_navigable(points.reshape(-1, 2)).reshape(len(yaws), len(t))
    blocked = ~free
    first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), len(t))
    return np.where(first < len(t), t[np.minimum(first, len(t) - 1)] - step, max_distance)


def image_at_entrance(image_xz: np.ndarray, entrance_xz: np.ndarray, end: int, distance: float) -> bool:
    """Whether the point ``image_xz`` names entrance ``end`` of the region's entrance centres
    ``entrance_xz`` (k, 2): within ``distance`` of it and nearer to it than to any other.

    >>> image_at_entrance(np.array([0.5, 0.0]), np.array([[0.0, 0.0], [4.0, 0.0]]), 0, 1.0)
    True
    >>> image_at_entrance(np.array([0.5, 0.0]), np.array([[0.0, 0.0], [4.0, 0.0]]), 1, 1.0)
    False
    """
    gaps = np.linalg.norm(np.asarray(entrance_xz, np.float64) - np.asarray(image_xz, np.float64), axis=1)
    return bool(gaps[end] <= distance and int(np.argmin(gaps)) == end)


def _region_cells(scene, navmaps, region_id: int, use_polygon: bool) -> float:
    from .entrances import region_mask

    region = next((r for r in scene.regions if r.id == region_id), None)
    navmap = next((m for m in navmaps if region is not None and m.level == region.level), None)
    if navmap is None:
        return float("nan")
    mask = region_mask(region, navmap, use_polygon and region.floor_polygon is not None) & navmap.navigable
    return float(mask.sum()) * navmap.resolution ** 2


def well_posedness(dataset, config: WellPosedConfig = WellPosedConfig(), progress: bool = False,
                   problems: list[str] | None = None) -> dict[str, ActionPosedness]:
    """Per action, the figures of the module docstring over every episode of ``dataset``
    (an :class:`a2data.reader.Dataset`). A scene whose maps cannot be rebuilt is skipped and
    its error appended to ``problems`` (raised without it)."""
    agent = dataset.agent
    quarter = np.radians(agent.hfov_deg) / 4
    values: dict[str, dict[str, list]] = {a: {"entrances": [], "at_door": [], "beyond": [], "area": [], "view": [],
                                              "to_end": []} for a in dataset.actions}
    counts = {a: 0 for a in dataset.actions}
    scenes = list(dataset.scene_ids)
    if progress:
        from tqdm import tqdm

        scenes = tqdm(scenes, unit="scene", desc="well-posedness", leave=False)
    for scene_id in scenes:
        try:
            maps = dataset.scene_maps(scene_id)
        except DatasetError as error:
            if problems is None:
                raise
            problems.append(str(error))
            continue
        per_region: dict[int, list] = {}
        for e in maps.entrances:
            per_region.setdefault(e.region_id, []).append(e)
        areas: dict[int, float] = {}
        finders: dict[int, PathFinder] = {}  # per level, for the VLN figure
        subset = dataset.filter(scene=scene_id)
        for record in subset.records():
            figures = values[record.action]
            counts[record.action] += 1
            navmap = maps.navmap(record.level)
            image_xz = np.asarray(record.goal_image_position, np.float64)[[0, 2]]
            yaw = float(quaternion_to_yaw(record.goal_image_rotation))
            rays = free_distance(navmap, image_xz, np.array([yaw - quarter, yaw, yaw + quarter]), config.max_ray,
                                 config.ray_step)
            figures["view"].append(float(np.median(rays)))
            if record.region_id >= 0:
                entrances = per_region.get(record.region_id, [])
                figures["entrances"].append(len(entrances))
                ids = [e.id for e in entrances]
                end = ids.index(record.entrance_ids[-1]) if len(record.entrance_ids) and record.entrance_ids[-1] in ids else -1
                figures["at_door"].append(end >= 0 and image_at_entrance(
                    image_xz, np.array([e.center[[0, 2]] for e in entrances]), end, config.door_distance))
                if record.region_id not in areas:
                    areas[record.region_id] = _region_cells(maps.scene, maps.navmaps, record.region_id, True)
                figures["area"].append(areas[record.region_id])
            if record.action == "goPast":
                figures["beyond"].append(beyond_landmark(np.asarray(record.path)[:, [0, 2]], image_xz))
            if record.action == VLN_ACTION:
                if record.level not in finders:
                    finders[record.level] = PathFinder(navmap, paths_config(dataset, record.action))
                end_xz = np.asarray(record.goal_position, np.float64)[[0, 2]]
                figures["to_end"].append(float(finders[record.level].geodesic_distance(image_xz, end_xz[None])[0]))
    return {a: ActionPosedness(counts[a], np.array(v["entrances"], np.float64), np.array(v["at_door"], bool),
                               np.array(v["beyond"], np.float64), np.array(v["area"], np.float64),
                               np.array(v["view"], np.float64), np.array(v["to_end"], np.float64))
            for a, v in values.items()}


def paths_config(dataset, action: str):
    """The path settings ``action``'s build recorded (the geodesic distances its episodes have)."""
    from .jsontypes import config_from_json

    return config_from_json(PathConfig, dataset.settings(action).get("paths", {}))


def determined_end(action: str, figures: ActionPosedness) -> np.ndarray:
    """(n,) exit / goThrough: whether the episode's end entrance is determined (module docstring)."""
    by_count = figures.entrances == (1 if action == "exit" else 2)
    return by_count | figures.image_at_end_entrance if len(figures.image_at_end_entrance) else by_count


def _share(mask: np.ndarray) -> str:
    return f"{float(np.mean(mask)):.0%}" if len(mask) else "–"


def _spread(values: np.ndarray, unit: str = "m") -> str:
    if not len(values):
        return "–"
    lo, mid, hi = np.percentile(values, [10, 50, 90])
    return f"{mid:.2f} {unit} (10–90 %: {lo:.2f}–{hi:.2f})"


def markdown(figures: Mapping[str, ActionPosedness], config: WellPosedConfig = WellPosedConfig()) -> str:
    """The README section: one row per action."""
    lines = [
        "## Well-posedness",
        "",
        "Can the goal image say where the episode ends? *Determined end entrance*: exit episodes whose "
        "region has one entrance, goThrough episodes whose region has exactly two, or whose goal image stands "
        f"at the end entrance (within {config.door_distance:g} m, nearest of the region's; the `door` goal-image "
        "rule); else the end's entrance is left open. *Beyond the landmark*: goPast path length after the goal image's position (how far "
        f"\"past\" is left open). *1 m disc / region*: the part of a goInto region a {config.success_distance:g} m "
        f"success disc covers. *Blocked view*: goal views whose median free distance along three rays (centre, "
        f"±¼ field of view) on the navigable map is under {config.wall_distance:g} m (mostly wall or furniture; "
        "the map is eroded by the agent's radius, so an upper bound on views of bare wall).",
        "",
        "| action | episodes | determined end entrance | region entrances (median) | beyond the landmark | "
        "1 m disc / region (median) | blocked view |",
        "|---|---:|---:|---:|---|---:|---:|",
    ]
    for action, f in figures.items():
        determined = "–"
        if action in ("exit", "goThrough") and len(f.entrances):
            determined = _share(determined_end(action, f))
        entrances = f"{np.median(f.entrances):.0f}" if len(f.entrances) else "–"
        disc = "–"
        if action == "goInto" and len(f.region_area_m2):
            disc = f"{np.nanmedian(np.pi * config.success_distance ** 2 / np.maximum(f.region_area_m2, 1e-9)):.0%}"
        beyond = _spread(f.beyond_m) if action == "goPast" else "–"
        lines.append(f"| {action} | {f.episodes} | {determined} | {entrances} | {beyond} | {disc} | "
                     f"{_share(f.view_free_m < config.wall_distance)} |")
    vln = figures.get(VLN_ACTION)
    if vln is not None and len(vln.image_to_end_m):
        radius = config.vln_success_distance
        lines += ["", f"VLN: the last sub-task's goal image lies within {radius:g} m (geodesic; VLN-CE's success radius) "
                      f"of the episode's end in {_share(vln.image_to_end_m <= radius)} of {len(vln.image_to_end_m)} "
                      f"episodes ({_spread(vln.image_to_end_m)}). Going to the last goal image and stopping is a VLN "
                      "success that often: the ceiling of a goTo-only agent with perfect perception."]
    return "\n".join(lines) + "\n"
