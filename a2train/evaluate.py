"""``a2train eval``: success rate, SPL, angle success and distance to goal per action.

A policy plays a fixed set of a dataset's episodes (the first ``episodes`` of
each action, taken round-robin over scenes in episode-id order, so every scene
is represented) in the simulator environments of :mod:`a2train.env`, and the
metrics of :class:`a2train.reward.RewardTracker` are averaged per action, with
region success (:mod:`a2train.regions`: what the action means, beside point success's
one end point). A probe navigator (:mod:`a2train.probe`) plays with the ``pose`` goal
source: nothing is rendered.

Policies: ``checkpoint`` (a trained navigator, sampling its actions with a seeded
generator or taking the arg-max with ``deterministic``), and two references —
``random`` (uniform over the four actions) and ``expert`` (replays each episode's
``expert_actions``: the ceiling of the task as sampled).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from a2data.cache import LRUCache
from a2data.errors import InputError
from a2data.jsontypes import to_json
from a2data.reader import open_dataset
from a2train.checkpoint import CHECKPOINT_DIR
from a2train.env import EnvConfig, GoalConfig, goal_spec, make_vec_env

POLICIES = ("checkpoint", "random", "expert")
#: Metrics reported per action (means over episodes); ``region_success`` is :mod:`a2train.regions`'.
REPORTED = ("success", "region_success", "spl", "angle_success", "distance_to_goal", "soft_spl", "path_length",
            "num_steps")
#: Rendered size for the reference policies, which do not look at the images.
REFERENCE_IMAGE_SIZE = 32


@dataclass(frozen=True)
class EvalConfig:
    """What ``a2train eval`` does; the CLI parses into this."""

    data: Path
    """Dataset directory."""
    checkpoint: Path | None = None
    """Navigator checkpoint (needed for ``policy="checkpoint"``)."""
    policy: str = "checkpoint"
    """``checkpoint``, ``random`` or ``expert``."""
    split: str | None = None
    """Only this split (e.g. ``val``); None: every episode of the dataset."""
    actions: tuple[str, ...] = ()
    """Actions to evaluate; empty: every action in the selection."""
    episodes: int = 100
    """Episodes per action (fewer if the selection has fewer)."""
    num_envs: int = 1
    """Parallel environments."""
    env_processes: bool = False
    """Environments in worker processes."""
    deterministic: bool = False
    """Take the most likely action instead of sampling."""
    goal: GoalConfig = field(default_factory=GoalConfig)
    """The goal observation (must be what the policy was trained with)."""
    seed: int = 0
    """Seed of the sampled actions."""
    device: str = "cpu"
    """torch device of the policy."""
    shared_scene_cache: int = 32
    """Loaded scenes kept for the next action and row of one evaluation (in-process environments)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", Path(self.data))
        if self.policy not in POLICIES:
            raise InputError(f"--policy must be one of {POLICIES}, got {self.policy!r}")
        if self.policy == "checkpoint" and self.checkpoint is None:
            raise InputError("--checkpoint FILE is needed unless --policy is random or expert")
        if self.episodes < 1 or self.num_envs < 1 or self.shared_scene_cache < 1:
            raise InputError("--episodes, --num-envs and shared_scene_cache must be >= 1")


def select_episodes(keys: list[tuple[str, str, int]], count: int) -> list[tuple[str, str, int]]:
    """The first ``count`` keys in (episode id, scene) order: round-robin over scenes."""
    return sorted(keys, key=lambda k: (k[2], k[0]))[:count]


def split_by_scene(keys: list[tuple[str, str, int]], parts: int) -> list[list[tuple[str, str, int]]]:
    """``keys`` sorted by scene, cut into ``parts`` contiguous runs of near-equal length,
    so that each environment loads each of its few scenes once.

    >>> split_by_scene([("b", "goTo", 0), ("a", "goTo", 1), ("a", "goTo", 0)], 2)
    [[('a', 'goTo', 0), ('a', 'goTo', 1)], [('b', 'goTo', 0)]]
    """
    ordered = sorted(keys)
    bounds = np.linspace(0, len(ordered), parts + 1).round().astype(int)
    return [ordered[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def _policy_actor(config: EvalConfig, num_envs: int, goals, policy=None):
    """→ (environment overrides (image size, probe view), act(observations, dones, episodes) -> actions (n,));
    ``goals`` what the environments give (:func:`a2train.env.goal_spec`); ``policy`` the
    checkpoint's navigator, loaded once for every action (None: loaded here)."""
    reference = {"image_size": REFERENCE_IMAGE_SIZE}
    if config.policy == "random":
        rng = np.random.default_rng(config.seed)
        return reference, lambda obs, dones, specs, t: rng.integers(0, 4, size=num_envs)
    if config.policy == "expert":
        def expert(obs, dones, specs, t):
            return np.array([s.expert_actions[min(ti, len(s.expert_actions) - 1)] if s is not None else 0
                             for s, ti in zip(specs, t)])
        return reference, expert

    import torch

    from a2train.checkpoint import policy_goal_mismatch
    from a2train.policy import to_torch

    policy = policy if policy is not None else load_navigator(config)
    problem = policy_goal_mismatch(policy.cfg, goals)
    if problem:
        raise InputError(f"{config.checkpoint}: {problem}")
    device = torch.device(config.device)
    generator = torch.Generator(device=device).manual_seed(config.seed)
    state = {"hidden": policy.initial_hidden(num_envs, device), "prev": torch.zeros(num_envs, dtype=torch.long, device=device)}

    def act(obs, dones, specs, t):
        masks = torch.from_numpy(~dones).to(device)
        result = policy.act(to_torch(obs, device), state["hidden"], state["prev"], masks, config.deterministic, generator)
        state["hidden"], state["prev"] = result.hidden, result.actions
        return result.actions.cpu().numpy()

    overrides = {"image_size": policy.cfg.image_size}
    if hasattr(policy.cfg, "view"):  # a probe navigator: the environments pack what it reads
        overrides["probe_view"] = policy.cfg.view
    return overrides, act


def scene_shelf(config: EvalConfig) -> LRUCache:
    """The loaded scenes an evaluation's actions and rows share (:func:`evaluate`'s ``scenes``)."""
    return LRUCache(config.shared_scene_cache)


def load_navigator(config: EvalConfig):
    """The navigator of ``config.checkpoint`` on ``config.device``, in eval mode (its weights
    do not change while it plays, so one load serves every action)."""
    from a2train.checkpoint import load_policy

    policy, _ = load_policy(config.checkpoint, map_location=config.device)
    return policy.to(config.device).eval()


def evaluate_action(config: EvalConfig, action: str, policy=None, scenes: LRUCache | None = None) -> dict:
    """Metrics of one action: ``{"episodes": n, "success": ..., ...}`` (means); ``policy``:
    the checkpoint's navigator if already loaded (:func:`load_navigator`); ``scenes``: loaded
    scenes shared with other evaluations in this process (:func:`scene_shelf`)."""
    dataset = open_dataset(config.data).filter(action=action, split=config.split)
    keys = select_episodes(list(dataset.keys()), config.episodes)
    num_envs = min(config.num_envs, len(keys))
    base = EnvConfig(config.data, action, split=config.split, goal=config.goal)
    overrides, act = _policy_actor(config, num_envs, goal_spec(base), policy)
    env_config = replace(base, **overrides)
    envs = make_vec_env(env_config, num_envs, config.env_processes, episodes=split_by_scene(keys, num_envs),
                        shared_scenes=scenes)
    finished: list[dict] = []
    try:
        obs = envs.reset()
        specs = envs.current_episodes()
        dones = np.ones(num_envs, bool)  # True: the next step starts an episode (mask False, start token)
        t = np.zeros(num_envs, np.int64)
        while len(finished) < len(keys):
            actions = act(obs, dones, specs, t)
            obs, _, step_dones, infos = envs.step(actions)
            t += 1
            for i, info in enumerate(infos):
                if "metrics" in info:
                    finished.append({"key": list(info["key"]), **info["metrics"]})
                    t[i] = 0
            dones = step_dones
            if dones.any():
                specs = envs.current_episodes()
    finally:
        envs.close()
    result = {"episodes": len(finished)}
    for name in REPORTED:
        result[name] = float(np.mean([f[name] for f in finished])) if finished else float("nan")
    result["per_episode"] = finished
    return result


def evaluate(config: EvalConfig, scenes: LRUCache | None = None) -> dict:
    """Every requested action → ``{"policy", "checkpoint", "split", "actions": {action: metrics}}``;
    the actions share loaded scenes through ``scenes`` (a new :func:`scene_shelf` when None)."""
    dataset = open_dataset(config.data)
    if config.split is not None:
        dataset = dataset.filter(split=config.split)
    actions = config.actions or dataset.actions
    unknown = sorted(set(actions) - set(dataset.actions))
    if unknown:
        raise InputError(f"dataset at {config.data} has no {', '.join(unknown)} episodes"
                         + (f" in split {config.split!r}" if config.split else ""))
    report = {"policy": config.policy, "checkpoint": str(config.checkpoint) if config.checkpoint else None,
              "split": config.split, "config": to_json(config), "actions": {}}
    scenes = scene_shelf(config) if scenes is None else scenes
    policy = load_navigator(config) if config.policy == "checkpoint" else None
    for action in actions:
        report["actions"][action] = evaluate_action(config, action, policy, scenes)
    return report


def run_name(checkpoint: str | Path) -> str:
    """What a checkpoint is called in a table: its run folder (``runs/goTo/checkpoints/ckpt-000010.pt``
    → ``goTo``), or the file name of a checkpoint outside a run.

    >>> run_name("runs/goTo/checkpoints/ckpt-000010.pt"), run_name("zson.pth")
    ('goTo', 'zson.pth')
    """
    path = Path(checkpoint)
    return path.parent.parent.name if path.parent.name == CHECKPOINT_DIR and path.parent.parent.name else path.name


def format_table(report: dict) -> str:
    """Plain-text table: one row per action (soft SPL: SPL with success replaced by progress
    towards the goal, so a near miss counts)."""
    name = report["policy"] if report["policy"] != "checkpoint" else run_name(report["checkpoint"])
    lines = [f"{'policy':<22} {'action':<10} {'episodes':>8} {'SR':>6} {'regionSR':>8} {'SPL':>6} {'softSPL':>8} "
             f"{'angleSR':>8} {'DTG(m)':>7}"]
    for action, m in report["actions"].items():
        lines.append(f"{name:<22} {action:<10} {m['episodes']:>8d} {m['success']:>6.3f} {m['region_success']:>8.3f} "
                     f"{m['spl']:>6.3f} {m['soft_spl']:>8.3f} {m['angle_success']:>8.3f} {m['distance_to_goal']:>7.2f}")
    return "\n".join(lines)
