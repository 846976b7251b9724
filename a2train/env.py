"""Image-goal navigation on the a2data simulator, one or many environments.

One :class:`NavEnv` plays the episodes of a dataset one after another: it places
the agent at the episode's start in an :class:`a2data.sim.Simulator`, which renders
its view and moves it with the motion model the expert was recorded with, measures the geodesic distance ``dtg`` and heading error ``atg`` to the goal
and scores the step with :class:`a2train.reward.RewardTracker` (ZSON
``SimpleReward``). The episode ends on STOP (a success when ``dtg`` is below the
success distance) or after ``max_steps`` actions; the environment then starts the
next episode by itself, as habitat's vectorised environments do.

Observation: ``{"rgb": (H, W, 3) uint8, "goal": (D,) float32}`` per environment,
stacked to ``(n, ...)`` by the vectorised environments.

Goals (:class:`GoalConfig`, ``EnvConfig.goal``)
    ``"clip"`` (training and evaluation): the CLIP embedding of the episode's goal
    image, read with :func:`a2data.embed.load_embeddings` — run ``a2data embed``
    on the dataset first. ``"pixels"`` (tests and development only, no CLIP at all):
    the goal image shrunk to 8×8, centred and multiplied by a fixed Gaussian random
    projection to ``pixel_dim`` values (:func:`pixel_goal_embedding`).
    ``"learned"`` (no CLIP weights needed): the goal image itself, ``(H, W, 3)`` uint8
    at the size of the RGB view (:func:`goal_image_observation`), for a policy that
    learns its own goal encoder (``PolicyConfig.goal_encoder``).
    ``"pose"`` (probe navigators, :mod:`a2train.probe`): no perception at all. Nothing
    is rendered; the goal is the goal image camera's world pose ``(3,)`` float32
    ``[x, z, yaw]`` and each step observes ``"probe"`` instead of ``"rgb"``: the packed
    egocentric map crop and the goal's relative pose (:mod:`a2train.egocentric`).

Episode order: deterministic given the seed (:func:`episode_order`). Environment
``g`` of ``G`` (over all DD-PPO ranks) plays its own share of scenes when there are
at least ``G`` scenes (else every ``G``-th episode), scene by scene, shuffled anew
each pass, so a worker keeps few scenes loaded.

:class:`VecEnv` runs each environment in a worker process behind a pipe;
:class:`InProcessVecEnv` has the same interface and steps them in the caller's
process (one environment, tests). This module does not import torch.
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple, Sequence

import numpy as np

from a2data.agent import STOP, AgentConfig, quaternion_to_yaw
from a2data.cache import LRUCache
from a2data.errors import InputError
from a2data.expert import ExpertConfig
from a2data.expert_query import CellGraph, ExpertQuery
from a2data.images import decode_png
from a2data.navmap import NavMap, NavMapConfig, scene_navmaps
from a2data.paths import PathConfig, PathFinder
from a2data.reader import Dataset, config_from_json, open_dataset
from a2data.render import RenderConfig, Renderer
from a2data.scenes import load_scene
from a2data.sim import Simulator, replay_actions
from a2train.goals import GoalKind, GoalSpec
from a2train.egocentric import ProbeViewConfig, probe_observation, probe_observations
from a2train.regions import RegionConfig, RegionTask, region_success, region_task
from a2train.reward import RewardConfig, RewardTracker, angle_to_goal
# goal_in_view and scan_demonstration lived here before the teachers had a module: still importable from here
from a2train.teachers import (DEMONSTRATIONS, ScanTeacher, SearchTeacher, Teacher, goal_in_view,  # noqa: F401
                              scan_demonstration, teach)

GOAL_SOURCES = ("clip", "pixels", "learned", "pose")
#: Per-step observation key: the rendered view, or (goal source ``pose``) the probe's packed observation.
VIEW_KEYS = ("rgb", "probe")
#: Side of the thumbnail the ``"pixels"`` goal embedding projects.
PIXEL_GOAL_THUMBNAIL = 8
#: Seed of the fixed random projection of the ``"pixels"`` goal embedding.
PIXEL_GOAL_SEED = 20240601

EpisodeKey = tuple[str, str, int]
"""``(scene_id, action, episode_id)``."""


@dataclass(frozen=True)
class GoalConfig:
    """What the goal observation is; one of these is nested in every command's config."""

    source: str = "clip"
    """``"clip"``: stored CLIP embeddings (``a2data embed``); ``"learned"``: the goal image, for a
    policy with its own goal encoder; ``"pixels"``: random projection of the goal image (tests/dev);
    ``"pose"``: the goal image camera's pose, for a probe navigator (no rendering at all)."""
    clip_model: str | None = None
    """CLIP model of the stored embeddings; None: the only one the dataset has."""
    pixel_dim: int = 32
    """Width of the ``"pixels"`` goal embedding."""

    def __post_init__(self) -> None:
        if self.source not in GOAL_SOURCES:
            raise InputError(f"--goal-source must be one of {GOAL_SOURCES}, got {self.source!r}")
        if self.pixel_dim < 1:
            raise InputError(f"--pixel-goal-dim must be >= 1, got {self.pixel_dim}")


@dataclass(frozen=True)
class EnvConfig:
    """Which episodes the environments play and what they observe."""

    data: Path
    """Dataset directory (``a2data build``; for CLIP goals also ``a2data embed``)."""
    action: str
    """Action whose episodes are played (goTo, goPast, goInto, goThrough, exit)."""
    split: str | None = None
    """Only this split (manifest stem, e.g. ``train``); None: whatever the dataset holds."""
    goal: GoalConfig = field(default_factory=GoalConfig)
    """The goal observation."""
    image_size: int | None = None
    """Side (px) of the rendered RGB view; None: the dataset's camera (128). The field of view is kept."""
    seed: int = 0
    """Seed of the episode order."""
    scene_cache: int = 2
    """Scenes (maps, path finders, renderer) a worker keeps loaded."""
    reward: RewardConfig | None = None
    """Reward and thresholds; None: :meth:`RewardConfig.from_agent` of the dataset's agent."""
    probe_view: ProbeViewConfig = field(default_factory=ProbeViewConfig)
    """The probe observation (goal source ``pose``): crop and goal encoding, as the probe policy reads it."""
    region: RegionConfig = field(default_factory=RegionConfig)
    """Thresholds of region success (:mod:`a2train.regions`)."""
    teacher: str = "recorded"
    """Who :meth:`NavEnv.expert_action` asks (DAgger's labels), one of :data:`DEMONSTRATIONS`
    (:mod:`a2train.teachers`): the omniscient expert on the recorded trajectory, ``scan`` or
    ``search``, whose memory follows the episode."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", Path(self.data))
        if self.teacher not in DEMONSTRATIONS:
            raise InputError(f"--demonstration must be one of {DEMONSTRATIONS}, got {self.teacher!r}")
        if (self.image_size is not None and self.image_size < 1) or self.scene_cache < 1:
            raise InputError("EnvConfig: image_size and scene_cache must be >= 1")


# --------------------------------------------------------------------------- pure functions


def pixel_goal_embedding(images: np.ndarray, dim: int, seed: int = PIXEL_GOAL_SEED) -> np.ndarray:
    """(n, H, W, 3) uint8 goal images → (n, dim) float32 test/dev goal embedding.

    Area-averaged ``8×8`` thumbnail, scaled to [−½, ½], times a fixed Gaussian
    matrix (192, dim)/√192. Not a substitute for CLIP: it only makes goals differ.
    """
    import cv2

    images = np.asarray(images)
    side = PIXEL_GOAL_THUMBNAIL
    thumbs = np.stack([cv2.resize(im, (side, side), interpolation=cv2.INTER_AREA) for im in images]) if len(images) else \
        np.zeros((0, side, side, 3), np.uint8)
    flat = thumbs.reshape(len(images), -1).astype(np.float64) / 255.0 - 0.5
    projection = np.random.default_rng(seed).standard_normal((flat.shape[1], dim)) / np.sqrt(flat.shape[1])
    return (flat @ projection).astype(np.float32)


#: Metres per unit of the goal-pose targets' position terms (:func:`goal_pose_targets`).
GOAL_POSE_SCALE_M = 4.0


def goal_pose_targets(positions_xz: np.ndarray, yaws: np.ndarray, goal_xz: np.ndarray, goal_yaw: float) -> np.ndarray:
    """(m, 2) agent positions and (m,) yaws → (m, 4) float32: the goal in the agent's frame,
    ``(forward, right) / GOAL_POSE_SCALE_M`` (metres along the heading and to its right) and
    the sine and cosine of the goal heading minus the agent's.

    The targets of the auxiliary goal-pose head (``--goal-pose-weight``): what the goal image
    says about where the goal is, which the expert's actions show only one step at a time.

    >>> goal_pose_targets(np.zeros((1, 2)), np.zeros(1), np.array([1.0, -4.0]), 0.0).round(3).tolist()
    [[1.0, 0.25, 0.0, 1.0]]
    """
    d = np.asarray(goal_xz, np.float64)[None] - np.asarray(positions_xz, np.float64)
    yaws = np.asarray(yaws, np.float64)
    s, c = np.sin(yaws), np.cos(yaws)
    forward = -s * d[:, 0] - c * d[:, 1]  # heading_vector(yaw) = (-sin, -cos)
    right = c * d[:, 0] - s * d[:, 1]
    relative = goal_yaw - yaws
    return np.stack([forward / GOAL_POSE_SCALE_M, right / GOAL_POSE_SCALE_M, np.sin(relative), np.cos(relative)],
                    axis=1).astype(np.float32)


class ExpertFrames(NamedTuple):
    """Teacher-forcing data of one episode (:meth:`NavEnv.expert_frames`)."""

    rgb: np.ndarray
    """(m, H, W, 3) uint8 views before each expert action."""
    goal: np.ndarray
    """(D,) float32 embedding or (H, W, 3) uint8 goal image."""
    actions: np.ndarray
    """(m,) int64 expert actions."""
    goal_pose: np.ndarray
    """(m, 4) float32 :func:`goal_pose_targets` at those views."""


def goal_image_observation(image: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(h, w, 3) uint8 goal image → (H, W, 3) uint8 at the view's ``shape`` (area-averaged;
    the goal camera and the agent's share the field of view)."""
    import cv2

    height, width = shape
    if image.shape[:2] == (height, width):
        return np.ascontiguousarray(image)
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)


def episode_order(keys: Sequence[EpisodeKey], seed: int, env_index: int, num_envs: int) -> Iterator[EpisodeKey]:
    """Endless episode stream of environment ``env_index`` of ``num_envs``.

    With at least ``num_envs`` scenes, environment g plays the scenes
    ``sorted(scenes)[g::num_envs]``; otherwise every ``num_envs``-th episode
    (sorted keys) from index g. Each pass shuffles the scene order and the
    episodes within each scene with ``default_rng([seed, g, pass])`` and yields
    them scene by scene.
    """
    if not 0 <= env_index < num_envs:
        raise ValueError(f"env_index {env_index} not in [0, {num_envs})")
    keys = sorted(keys)
    scenes = sorted({k[0] for k in keys})
    if len(scenes) >= num_envs:
        mine = set(scenes[env_index::num_envs])
        own = [k for k in keys if k[0] in mine]
    else:
        own = keys[env_index::num_envs]
    if not own:
        raise InputError(f"environment {env_index} of {num_envs} gets no episodes: the selection has only {len(keys)}")
    by_scene: dict[str, list[EpisodeKey]] = {}
    for k in own:
        by_scene.setdefault(k[0], []).append(k)
    names = sorted(by_scene)
    epoch = 0
    while True:
        rng = np.random.default_rng([seed, env_index, epoch])
        for s in rng.permutation(len(names)):
            group = by_scene[names[s]]
            for i in rng.permutation(len(group)):
                yield group[i]
        epoch += 1


# --------------------------------------------------------------------------- one environment


@dataclass(frozen=True)
class EpisodeSpec:
    """What an environment needs of one episode."""

    key: EpisodeKey
    level: int
    start_position: np.ndarray
    """(3,) float64."""
    start_yaw: float
    goal_xz: np.ndarray
    """(2,) float64 x-z of the goal position."""
    goal_yaw: float
    geodesic_distance: float
    expert_actions: np.ndarray
    """(m,) int8."""
    goal: np.ndarray
    """(D,) float32 goal embedding, (H, W, 3) uint8 goal image (``"learned"``) or (3,) float32
    ``[x, z, yaw]`` goal image camera pose (``"pose"``)."""
    goal_image_xz: np.ndarray | None = None
    """(2,) float64 x-z of the goal image camera."""
    goal_image_yaw: float = 0.0
    region: RegionTask | None = None
    """What region success checks for this episode (None: the action has no region rule)."""


@dataclass
class _SceneSim:
    levels: dict[int, tuple[NavMap, PathFinder]]
    renderer: Renderer | None
    """None with the ``pose`` goal source: nothing is rendered."""
    embeddings: np.ndarray | None
    scene: object = None
    """The loaded :class:`a2data.scenes.model.Scene` (regions for region success)."""
    entrances: tuple | None = None
    """The scene's entrances, found on the first episode that needs them."""
    cell_graphs: dict[int, CellGraph] = field(default_factory=dict)
    """Per level, built on the first expert query (DAgger)."""


def dataset_selection(config: EnvConfig) -> Dataset:
    """The dataset filtered to the config's action (and split)."""
    dataset = open_dataset(config.data)
    return dataset.filter(action=config.action, split=config.split)


def goal_dim(config: EnvConfig) -> int | None:
    """Width of the goal embedding of these environments; None when the goal is an image (``"learned"``)
    or a pose (``"pose"``: see :func:`goal_spec`)."""
    if config.goal.source in ("learned", "pose"):
        return None
    if config.goal.source == "pixels":
        return config.goal.pixel_dim
    from a2data.embed import embedding_info

    return int(embedding_info(config.data, config.goal.clip_model)["dim"])


def goal_spec(config: EnvConfig) -> GoalSpec:
    """What the environments give as goals (:class:`a2train.goals.GoalSpec`), as
    :func:`a2train.checkpoint.load_policy` checks it."""
    if config.goal.source == "pose":
        return GoalSpec(GoalKind.POSE)
    width = goal_dim(config)
    return GoalSpec(GoalKind.IMAGE) if width is None else GoalSpec.embedding(width)


def view_key(config: EnvConfig) -> str:
    """Key of the per-step observation: ``"probe"`` for the ``pose`` goal source, else ``"rgb"``."""
    return VIEW_KEYS[1] if config.goal.source == "pose" else VIEW_KEYS[0]


def image_shape(config: EnvConfig, dataset: Dataset | None = None) -> tuple[int, int, int]:
    """(H, W, 3) of the RGB observation."""
    agent = render_agent_config((dataset or open_dataset(config.data)).agent, config)
    return agent.image_height, agent.image_width, 3


def render_agent_config(agent: AgentConfig, config: EnvConfig) -> AgentConfig:
    """The dataset's agent with the rendered image size of the config."""
    if config.image_size is None:
        return agent
    return replace(agent, image_width=config.image_size, image_height=config.image_size)


class NavEnv:
    """One image-goal navigation environment over a stream of episode keys.

    ``episodes``: keys to play in order (finite: eval) or None for the endless
    :func:`episode_order` of environment ``env_index`` of ``num_envs``.
    """

    def __init__(self, config: EnvConfig, env_index: int = 0, num_envs: int = 1,
                 episodes: Iterable[EpisodeKey] | None = None, shared_scenes: LRUCache | None = None):
        self.config = config
        self.dataset = dataset_selection(config)
        self.agent = self.dataset.agent
        self.render_agent = render_agent_config(self.agent, config)
        self.reward_config = config.reward or RewardConfig.from_agent(self.agent)
        settings = self.dataset.settings(config.action)
        self._navmap_config = config_from_json(NavMapConfig, settings.get("navmap", {}))
        self._path_config = config_from_json(PathConfig, settings.get("paths", {}))
        self._render_config = config_from_json(RenderConfig, settings.get("render", {}))
        self._expert_config = config_from_json(ExpertConfig, settings.get("expert", {}))
        self._entrance_mode = settings.get("entrances", {}).get("mode", "auto")  # region cells as entrances see them
        self._expert: Teacher | None = None  # the current episode's, built on the first query
        self._keys = iter(episodes) if episodes is not None else \
            episode_order(list(self.dataset.keys()), config.seed, env_index, num_envs)
        self._scenes: LRUCache[str, _SceneSim] = LRUCache(config.scene_cache)
        # ``shared_scenes``: loaded scenes shared with other environments of this process (an
        # evaluation's rows and actions), keyed by the scene's URI and everything a loaded
        # scene depends on; the environment's own cache then holds the ones in use
        self._shared = shared_scenes
        self._scene_key = repr((self.agent, self._navmap_config, self._path_config, self._expert_config,
                                settings.get("entrances", {}),
                                None if config.goal.source == "pose" else (self.render_agent, self._render_config),
                                (str(config.data), config.action, config.goal.clip_model)
                                if config.goal.source == "clip" else config.goal.source == "pose"))
        self.tracker = RewardTracker(1, self.reward_config)
        self.episode: EpisodeSpec | None = None
        self.exhausted = False
        self.sim: Simulator | None = None  # the current episode's agent on its level
        self.dtg = self.atg = 0.0
        h, w, _ = image_shape(config, self.dataset)
        self._view_shape = (h, w)
        self._pose = config.goal.source == "pose"
        self._positions: list[np.ndarray] = []  # x-z of the current episode's poses, for region success
        width = goal_dim(config)
        # an exhausted environment shows a black view and a unit goal (a zero goal has no direction)
        if self._pose:
            self._blank = {"probe": np.zeros(config.probe_view.num_bytes, np.uint8), "goal": np.zeros(3, np.float32)}
        else:
            blank_goal = np.zeros((h, w, 3), np.uint8) if width is None else np.full(width, width ** -0.5, np.float32)
            self._blank = {"rgb": np.zeros((h, w, 3), np.uint8), "goal": blank_goal}

    # -- scenes and episodes ------------------------------------------------------------
    def _scene(self, scene_id: str) -> _SceneSim:
        if self._shared is None:
            return self._scenes.get_or_make(scene_id, lambda: self._load_scene(scene_id))
        key = (self.dataset.scene_uri(scene_id), self._scene_key)
        return self._scenes.get_or_make(scene_id, lambda: self._shared.get_or_make(key, lambda: self._load_scene(scene_id)))

    def _load_scene(self, scene_id: str) -> _SceneSim:
        # loaded here, not through Dataset.load_scene, so that only ``scene_cache`` scenes stay in memory
        scene = load_scene(self.dataset.scene_uri(scene_id))
        renderer = None if self._pose else Renderer(scene, self.render_agent, self._render_config)
        shared = None if self._render_config.robust or renderer is None else renderer.caster
        navmaps = scene_navmaps(scene, self.agent, self._navmap_config, raycaster=shared)
        levels = {m.level: (m, PathFinder(m, self._path_config)) for m in navmaps if m.navigable.any()}
        embeddings = None
        if self.config.goal.source == "clip":
            from a2data.embed import load_embeddings

            embeddings = load_embeddings(self.config.data, self.config.action, scene_id, self.config.goal.clip_model)
        return _SceneSim(levels, renderer, embeddings, scene)

    def _entrances(self, scene_id: str) -> tuple:
        from a2data.entrances import EntranceConfig, find_entrances

        sim = self._scenes[scene_id]
        if sim.entrances is None:
            config = config_from_json(EntranceConfig, self.dataset.settings(self.config.action).get("entrances", {}))
            sim.entrances = find_entrances(sim.scene, tuple(m for m, _ in sim.levels.values()), config)
        return sim.entrances

    def _spec(self, key: EpisodeKey) -> EpisodeSpec:
        scene_id, action, episode_id = key
        record = self.dataset.record(scene_id, action, episode_id)
        sim = self._scene(scene_id)
        image_xz = np.asarray(record.goal_image_position, np.float64)[[0, 2]]
        image_yaw = float(quaternion_to_yaw(record.goal_image_rotation))
        if sim.embeddings is not None:
            goal = sim.embeddings[episode_id]
        elif self._pose:
            goal = np.array([image_xz[0], image_xz[1], image_yaw], np.float32)
        elif self.config.goal.source == "learned":
            goal = goal_image_observation(decode_png(record.goal_image), self._view_shape)
        else:
            goal = pixel_goal_embedding(decode_png(record.goal_image)[None], self.config.goal.pixel_dim)[0]
        navmap = sim.levels[record.level][0]
        region = region_task(action, record.region_id, record.level, image_xz, np.asarray(record.path)[:, [0, 2]],
                             sim.scene, navmap, lambda: self._entrances(scene_id), self.config.region,
                             use_polygon=self._entrance_mode != "box")
        return EpisodeSpec(key, record.level, np.asarray(record.start_position, np.float64),
                           float(quaternion_to_yaw(record.start_rotation)), np.asarray(record.goal_position)[[0, 2]],
                           float(quaternion_to_yaw(record.goal_rotation)), float(record.geodesic_distance),
                           np.asarray(record.expert_actions), goal if goal.dtype == np.uint8 else np.asarray(goal, np.float32),
                           image_xz, image_yaw, region)

    def _view(self, rgb: np.ndarray | None) -> dict[str, np.ndarray]:
        """The observation at the agent's current pose: the rendered view, or the probe's."""
        if not self._pose:
            return {"rgb": rgb, "goal": self.episode.goal}
        spec, state = self.episode, self.sim.state
        probe = probe_observation(self.sim.navmap, state.position_xz, state.yaw, spec.goal_image_xz, spec.goal_image_yaw,
                                  self.config.probe_view)
        return {"probe": probe, "goal": spec.goal}

    # -- the task -----------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        """(3,) feet position of the agent in the current episode."""
        return self.sim.state.position

    @property
    def yaw(self) -> float:
        return self.sim.state.yaw

    def _measure(self) -> tuple[float, float]:
        return self.sim.geodesic_distance(self.episode.goal_xz), float(angle_to_goal(self.yaw, self.episode.goal_yaw))

    def reset(self) -> dict[str, np.ndarray]:
        """Start the next episode; its first observation (zeros once a finite list is used up)."""
        key = next(self._keys, None)
        if key is None:
            self.exhausted, self.episode = True, None
            return dict(self._blank)
        self.episode = self._spec(key)
        self._expert = None
        scene = self._scenes[key[0]]
        navmap, pathfinder = scene.levels[self.episode.level]
        self.sim = Simulator(navmap, self.agent, scene.renderer, pathfinder)
        rgb = self.sim.reset(self.episode.start_position, self.episode.start_yaw)
        self.dtg, self.atg = self._measure()
        self.tracker.reset(np.array([True]), np.array([self.dtg]), np.array([self.atg]), self.position[None],
                           shortest_path=np.array([self.episode.geodesic_distance]))
        self._positions = [self.sim.state.position_xz.copy()]
        return self._view(rgb)

    def expert_action(self) -> int:
        """The teacher's action from the agent's current pose (``EnvConfig.teacher``, built on the
        episode's first query; ask once per step: ``scan`` and ``search`` remember what they saw).
        ``recorded`` (:mod:`a2data.expert_query`): the recorded action on the episode's expert
        trajectory, else a re-plan on the episode's distance field to the goal. STOP once exhausted."""
        if self.episode is None:
            return 0
        if self._expert is None:
            self._expert = self._teacher(self.episode, self.config.teacher)
        return self._expert.action(self.sim.state.position_xz, self.sim.state.yaw)

    def _teacher(self, spec: EpisodeSpec, demonstration: str) -> Teacher:
        """A fresh teacher of ``demonstration`` (:data:`DEMONSTRATIONS`) for an episode."""
        query = self._expert_query(spec)
        if demonstration == "recorded":
            return query.with_trajectory(spec.start_position[[0, 2]], spec.start_yaw, spec.expert_actions)
        if demonstration == "scan":
            return ScanTeacher(query, self.agent)
        if demonstration == "search":
            return SearchTeacher(query, spec.goal_image_xz, self.agent, expert=self._expert_config)
        raise ValueError(f"demonstration must be one of {DEMONSTRATIONS}, got {demonstration!r}")

    def _expert_query(self, spec: EpisodeSpec) -> ExpertQuery:
        """The expert of an episode from any pose: a distance field to its goal on the level's
        cell graph (built once per level and scene)."""
        scene = self._scenes[spec.key[0]]
        if spec.level not in scene.cell_graphs:
            scene.cell_graphs[spec.level] = CellGraph(scene.levels[spec.level][0])
        return ExpertQuery.build(scene.cell_graphs[spec.level], spec.goal_xz, spec.goal_yaw, self.agent,
                                 self._expert_config)

    def expert_frames(self, key: EpisodeKey, demonstration: str = "recorded") -> ExpertFrames:
        """Teacher-forcing data of one episode: the views before each expert action.

        ``demonstration``: ``recorded``, the episode's ``expert_actions`` (a shortest path);
        ``scan`` (turn on the spot until the goal is in view, then the expert from there) or
        ``search`` (explore what it has seen until the goal image's pose is in view, then the
        expert), rolled out from the start pose (:func:`a2train.teachers.teach`). Replays the actions (m,) with :func:`a2data.sim.replay_actions`
        from the start pose and renders all m poses in one renderer call. Does not touch the
        current episode.
        """
        spec = self._spec(key)
        scene = self._scenes[key[0]]
        navmap, _ = scene.levels[spec.level]
        if demonstration == "recorded":
            actions = spec.expert_actions.astype(np.int64)
        else:
            actions = teach(self._teacher(spec, demonstration), navmap, spec.start_position[[0, 2]], spec.start_yaw,
                            self.agent)
        positions, yaws, _ = replay_actions(navmap, spec.start_position[[0, 2]], spec.start_yaw, actions, self.agent)
        if self._pose:
            rgb = probe_observations(navmap, positions[:-1, [0, 2]], yaws[:-1], spec.goal_image_xz, spec.goal_image_yaw,
                                     self.config.probe_view)
        else:
            rgb = scene.renderer.render_agent(positions[:-1], yaws[:-1]).rgb
        pose = goal_pose_targets(positions[:-1, [0, 2]], yaws[:-1], spec.goal_xz, spec.goal_yaw)
        return ExpertFrames(rgb, spec.goal, actions, pose)

    def step(self, action: int, auto_reset: bool = True,
             expert: bool = False) -> tuple[dict[str, np.ndarray], float, bool, dict]:
        """Apply ``action`` → (observation, reward, done, info).

        ``info``: ``key`` of the episode the action was taken in, ``collided``,
        ``dtg``/``atg`` after the action and, when ``done``, ``metrics`` (success,
        angle_success, spl, soft_spl, distance_to_goal, path_length, num_steps,
        return, and region_success: :mod:`a2train.regions`' rule of the action over the
        episode's poses). With ``auto_reset`` the observation of a done step is the next
        episode's first. An exhausted environment returns zeros, done and
        ``exhausted: True``. ``expert``: ``info`` also holds ``expert_action``, the
        :meth:`expert_action` from the pose the observation shows (DAgger's next label).
        """
        observation, reward, done, info = self._step(action, auto_reset)
        if expert:
            info["expert_action"] = self.expert_action()
        return observation, reward, done, info

    def _step(self, action: int, auto_reset: bool) -> tuple[dict[str, np.ndarray], float, bool, dict]:
        if self.episode is None:
            return dict(self._blank), 0.0, True, {"exhausted": True}
        result = self.sim.step(int(action))
        collided = result.collided
        dtg, atg = self._measure()
        unreachable = not np.isfinite(dtg)
        if unreachable:  # cannot happen on one island; keep the reward finite if a map has a pinch
            dtg = self.dtg
        self.dtg, self.atg = dtg, atg
        out = self.tracker.step(np.array([action]), np.array([dtg]), np.array([atg]), self.position[None])
        self._positions.append(self.sim.state.position_xz.copy())
        done = bool(out.done[0])
        info = {"key": self.episode.key, "collided": bool(collided), "dtg": dtg, "atg": atg, "unreachable": unreachable}
        if done:
            info["metrics"] = {k: float(v[0]) for k, v in out.metrics.items()}
            # region success: the action's own rule (goTo, which has none, takes its point success)
            stopped = int(action) == STOP
            info["metrics"]["region_success"] = info["metrics"]["success"] if self.episode.region is None else \
                float(region_success(self.episode.region, np.asarray(self._positions), stopped))
        if done and auto_reset:
            observation = self.reset()
            info["exhausted"] = self.exhausted
        else:
            observation = self._view(result.observation)
        return observation, float(out.reward[0]), done, info


# --------------------------------------------------------------------------- vectorised


def _stack(observations: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.stack([o[k] for o in observations]) for k in observations[0]}


class InProcessVecEnv:
    """N :class:`NavEnv` stepped one after the other in this process."""

    def __init__(self, envs: Sequence[NavEnv]):
        self.envs = list(envs)
        self.num_envs = len(self.envs)

    def reset(self) -> dict[str, np.ndarray]:
        """(n, ...) first observations."""
        return _stack([env.reset() for env in self.envs])

    def step(self, actions: Sequence[int],
             expert: bool = False) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, list[dict]]:
        """actions (n,) → (observations (n, ...), rewards (n,), dones (n,) bool, infos);
        ``expert``: each info holds the next ``expert_action`` (:meth:`NavEnv.step`)."""
        results = [env.step(int(a), expert=expert) for env, a in zip(self.envs, actions)]
        return _unzip(results)

    def current_episodes(self) -> list[EpisodeSpec | None]:
        return [env.episode for env in self.envs]

    def expert_actions(self) -> np.ndarray:
        """(n,) the expert's action from each environment's current pose."""
        return np.array([env.expert_action() for env in self.envs], np.int64)

    def close(self) -> None:
        pass


def _unzip(results):
    observations, rewards, dones, infos = zip(*results)
    return _stack(list(observations)), np.array(rewards, np.float32), np.array(dones, bool), list(infos)


def _worker(conn, config: EnvConfig, env_index: int, num_envs: int, episodes) -> None:
    try:
        import cv2

        cv2.setNumThreads(1)
        env = NavEnv(config, env_index, num_envs, episodes)
        conn.send(("ok", None))
        while True:
            command, arg = conn.recv()
            if command == "reset":
                conn.send(("ok", env.reset()))
            elif command == "step":  # arg: (action, expert)
                conn.send(("ok", env.step(arg[0], expert=arg[1])))
            elif command == "episode":
                conn.send(("ok", env.episode))
            elif command == "expert":
                conn.send(("ok", env.expert_action()))
            elif command == "close":
                conn.send(("ok", None))
                return
            else:  # answer, so that the parent waiting on this pipe is not left blocked
                conn.send(("error", (ValueError(f"unknown environment command {command!r}"), "")))
    except (KeyboardInterrupt, EOFError):
        return
    except BaseException as e:  # report to the parent, which raises it
        try:
            conn.send(("error", (e, traceback.format_exc())))
        except Exception:
            pass


@dataclass
class _Remote:
    process: mp.process.BaseProcess
    conn: object
    closed: bool = field(default=False)


class VecEnv:
    """N :class:`NavEnv` in worker processes (one each), talking over pipes.

    Environment ``i`` is global environment ``offset + i`` of ``total`` (DD-PPO:
    ``offset = rank · num_envs``, ``total = world_size · num_envs``) for the episode
    order. ``episodes[i]`` (optional) gives environment i a finite key list instead.
    """

    def __init__(self, config: EnvConfig, num_envs: int, offset: int = 0, total: int | None = None,
                 episodes: Sequence[Sequence[EpisodeKey]] | None = None, start_method: str = "forkserver"):
        total = total or num_envs
        context = mp.get_context(start_method)
        self.num_envs = num_envs
        self._remotes: list[_Remote] = []
        try:
            for i in range(num_envs):
                parent, child = context.Pipe()
                keys = list(episodes[i]) if episodes is not None else None
                process = context.Process(target=_worker, args=(child, config, offset + i, total, keys), daemon=True)
                process.start()
                child.close()
                self._remotes.append(_Remote(process, parent))
            for remote in self._remotes:
                self._receive(remote)
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _receive(remote: _Remote):
        status, value = remote.conn.recv()
        if status == "error":
            error, text = value
            if isinstance(error, InputError):
                raise error
            raise RuntimeError(f"environment worker failed: {error}\n{text}") from error
        return value

    def _call(self, command: str, args: Sequence | None = None) -> list:
        for i, remote in enumerate(self._remotes):
            remote.conn.send((command, None if args is None else args[i]))
        return [self._receive(remote) for remote in self._remotes]

    def reset(self) -> dict[str, np.ndarray]:
        return _stack(self._call("reset"))

    def step(self, actions: Sequence[int],
             expert: bool = False) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, list[dict]]:
        """As :meth:`InProcessVecEnv.step`; the expert's labels come in the same reply."""
        return _unzip(self._call("step", [(int(a), expert) for a in actions]))

    def current_episodes(self) -> list[EpisodeSpec | None]:
        return self._call("episode")

    def expert_actions(self) -> np.ndarray:
        """(n,) the expert's action from each environment's current pose."""
        return np.array(self._call("expert"), np.int64)

    def close(self) -> None:
        for remote in self._remotes:
            if remote.closed:
                continue
            try:
                if remote.process.is_alive():
                    remote.conn.send(("close", None))
                    remote.conn.recv()
            except (OSError, EOFError, BrokenPipeError):
                pass
            remote.process.join(timeout=5)
            if remote.process.is_alive():
                remote.process.terminate()
            remote.closed = True

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def make_vec_env(config: EnvConfig, num_envs: int, processes: bool, offset: int = 0, total: int | None = None,
                 episodes: Sequence[Sequence[EpisodeKey]] | None = None,
                 shared_scenes: LRUCache | None = None) -> VecEnv | InProcessVecEnv:
    """Worker processes (``processes``) or the in-process variant, same episode streams;
    in-process environments load each scene once into ``shared_scenes`` when given."""
    total = total or num_envs
    if processes:
        return VecEnv(config, num_envs, offset, total, episodes)
    return InProcessVecEnv([NavEnv(config, offset + i, total, None if episodes is None else episodes[i], shared_scenes)
                            for i in range(num_envs)])
