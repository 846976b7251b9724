"""DAgger, ``a2train finetune --algo dagger``: the learner drives, the expert labels.

Each iteration (one update of the run):

1. β = ``beta_start · beta_decay^iteration`` (floored at ``beta_min``). ``episodes``
   whole episodes are played in ``num_envs`` environments; at every step each
   environment's expert labels the state (:meth:`a2train.env.NavEnv.expert_action`:
   the recorded action on the episode's expert trajectory, else a re-plan from the
   current pose on the episode's distance field to the goal, see
   :mod:`a2data.expert_query`; it comes back in the reply of the step that reached the
   state, so a step costs one round trip to the environment workers), and the action executed is the expert's with
   probability β, else the learner's (sampled). β = 1 plays the recorded expert
   episodes, so the first iterations are behaviour cloning.
2. The episodes (views, executed previous actions, expert labels) join a replay buffer of
   at most ``buffer_frames`` frames (the oldest episodes leave first): the aggregated
   data set of DAgger, bounded in memory.
3. ``updates_per_iteration`` gradient steps on batches of ``batch_episodes`` episodes
   drawn from the buffer: the (inflection-weighted, as in BC) cross-entropy of the
   expert labels, whole episodes through the recurrent policy.

The buffer is not saved in checkpoints: a resumed run refills it, with β continuing
from the saved update count.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from a2data.errors import InputError
from a2train.bc import bc_batch, imitation_optimizer, imitation_step, selection_inflection_coefficient
from a2train.env import VIEW_KEYS, dataset_selection, make_vec_env, view_key
from a2train.policy import to_torch
from a2train.run import EpisodeStats, Run, all_ranks_sum

DAGGER_STATS = ("loss", "accuracy", "beta", "expert_agreement", "buffer_frames")


@dataclass(frozen=True)
class DAggerConfig:
    """DAgger hyper-parameters."""

    lr: float = 2.5e-4
    """Adam learning rate."""
    beta_start: float = 1.0
    """Probability of executing the expert's action in the first iteration."""
    beta_decay: float = 0.9
    """β is multiplied by this after every iteration."""
    beta_min: float = 0.0
    """β never falls below this."""
    episodes: int = 8
    """Episodes finished per iteration (over the ``num_envs`` environments of each rank; one
    may finish more when several end on the same step)."""
    buffer_frames: int = 40_000
    """Frames the replay buffer keeps (per rank; 64 px frames take 12 KiB each)."""
    batch_episodes: int = 8
    """Episodes per gradient step (per rank)."""
    updates_per_iteration: int = 4
    """Gradient steps per iteration."""
    inflection_weighting: bool = True
    """Weight label changes by the inverse inflection frequency of the dataset's expert actions, as BC."""
    max_grad_norm: float = 0.2
    """Global gradient-norm clip."""

    def __post_init__(self) -> None:
        problems = []
        if not 0 <= self.beta_min <= self.beta_start <= 1:
            problems.append(f"need 0 <= --beta-min <= --beta-start <= 1, got {self.beta_min} and {self.beta_start}")
        if not 0 <= self.beta_decay <= 1:
            problems.append(f"--beta-decay must be in [0, 1], got {self.beta_decay}")
        for name in ("episodes", "buffer_frames", "batch_episodes", "updates_per_iteration"):
            if getattr(self, name) < 1:
                problems.append(f"DAgger {name} must be >= 1, got {getattr(self, name)}")
        if not (self.lr > 0 and self.max_grad_norm > 0):
            problems.append(f"DAgger lr and max_grad_norm must be > 0, got {self.lr} and {self.max_grad_norm}")
        if problems:
            raise InputError("; ".join(problems))

    def beta(self, iteration: int) -> float:
        """β of iteration ``iteration`` (0-based)."""
        return max(self.beta_min, self.beta_start * self.beta_decay ** iteration)



@dataclass(frozen=True)
class LabelledEpisode:
    """One played episode: what the learner saw, did and should have done."""

    rgb: np.ndarray
    """(m, H, W, 3) uint8 views (or (m, P) probe observations) before each step."""
    goal: np.ndarray
    """(D,) float32."""
    labels: np.ndarray
    """(m,) int64 the expert's actions."""
    prev_actions: np.ndarray
    """(m,) int64 the action executed before each step (0 at the start)."""
    executed: np.ndarray
    """(m,) int64 the actions executed (expert's or learner's)."""
    key: tuple


class EpisodeCollector:
    """Plays ``envs`` with a learner and labels every state with the expert.

    The environments, recurrent states and unfinished episodes carry over from one
    :meth:`collect` to the next, so no rendered frame is thrown away.
    """

    def __init__(self, envs, policy, device: torch.device):
        self.envs, self.policy, self.device = envs, policy, device
        n = envs.num_envs
        self.observations = envs.reset()
        # the first states' labels; each step's reply brings the next ones
        self.labels = envs.expert_actions()
        self.view_key = next(k for k in VIEW_KEYS if k in self.observations)
        self.hidden = policy.initial_hidden(n, device)
        self.prev = torch.zeros(n, dtype=torch.long, device=device)
        self.masks = torch.zeros(n, dtype=torch.bool, device=device)
        self.running = [self._empty(i) for i in range(n)]

    def _empty(self, i: int) -> dict:
        return {"rgb": [], "labels": [], "prev": [], "executed": [], "goal": self.observations["goal"][i].copy()}

    def collect(self, count: int, beta: float, rng: np.random.Generator, generator: torch.Generator,
                stats: EpisodeStats | None = None) -> list[LabelledEpisode]:
        """Step until ``count`` episodes have ended; each step executes the expert's label
        with probability β (``rng``), else the learner's sampled action (``generator``)."""
        n, done = self.envs.num_envs, []
        self.policy.eval()
        while len(done) < count:
            labels = self.labels
            with torch.no_grad():
                act = self.policy.act(to_torch(self.observations, self.device), self.hidden, self.prev, self.masks,
                                      generator=generator)
            executed = np.where(rng.random(n) < beta, labels, act.actions.cpu().numpy())
            for i, ep in enumerate(self.running):
                ep["rgb"].append(self.observations[self.view_key][i])
                ep["labels"].append(labels[i])
                ep["prev"].append(int(self.prev[i]))
                ep["executed"].append(int(executed[i]))
            self.observations, _, dones, infos = self.envs.step(executed, expert=True)
            self.labels = np.array([info["expert_action"] for info in infos], np.int64)
            if stats is not None:
                stats.add(infos)
            self.hidden = act.hidden
            self.prev = torch.from_numpy(executed).to(self.device)
            self.masks = torch.from_numpy(~dones).to(self.device)
            for i in np.nonzero(dones)[0]:
                if infos[i].get("exhausted"):
                    raise RuntimeError("DAgger environments ran out of episodes")
                ep = self.running[i]
                done.append(LabelledEpisode(np.stack(ep["rgb"]), ep["goal"], np.array(ep["labels"], np.int64),
                                            np.array(ep["prev"], np.int64), np.array(ep["executed"], np.int64),
                                            tuple(infos[i]["key"])))
                self.running[i] = self._empty(i)
        return done


class ReplayBuffer:
    """The aggregated DAgger data set, bounded to ``max_frames`` frames (oldest out first)."""

    def __init__(self, max_frames: int):
        self.max_frames, self.frames = max_frames, 0
        self.episodes: deque[LabelledEpisode] = deque()

    def add(self, episodes: list[LabelledEpisode]) -> None:
        for episode in episodes:
            self.episodes.append(episode)
            self.frames += len(episode.labels)
        while self.frames > self.max_frames and len(self.episodes) > 1:
            self.frames -= len(self.episodes.popleft().labels)

    def sample(self, count: int, rng: np.random.Generator) -> list[LabelledEpisode]:
        picks = rng.choice(len(self.episodes), size=min(count, len(self.episodes)), replace=False)
        return [self.episodes[i] for i in sorted(picks.tolist())]


def train_dagger(run: Run, cfg: DAggerConfig) -> torch.optim.Optimizer:
    """Iterations of roll-out (β-mixture), labelling, aggregation and updates until ``total_steps`` frames."""
    config = run.config
    optimizer = imitation_optimizer(run, cfg.lr)
    coef = selection_inflection_coefficient(dataset_selection(run.env_config)) if cfg.inflection_weighting else None
    buffer = ReplayBuffer(cfg.buffer_frames)
    rng = np.random.default_rng([config.seed, run.ranks.rank, run.update])  # β coins and batch draws
    envs = make_vec_env(run.env_config, config.num_envs, config.env_processes,
                        offset=run.ranks.rank * config.num_envs, total=run.ranks.world * config.num_envs)
    stats = EpisodeStats()
    try:
        collector = EpisodeCollector(envs, run.policy, run.device)
        while not run.done:
            beta = cfg.beta(run.update)
            episodes = collector.collect(cfg.episodes, beta, rng, run.generator, stats)
            buffer.add(episodes)
            agreement = float(np.mean(np.concatenate([e.labels == e.executed for e in episodes])))
            run.policy.train()
            losses, accuracies = [], []
            for _ in range(cfg.updates_per_iteration):
                batch = buffer.sample(cfg.batch_episodes, rng)
                tensors = bc_batch([(e.rgb, e.goal, e.labels) for e in batch], coef, run.device,
                                   prev_actions=[e.prev_actions for e in batch], view_key=view_key(run.env_config))
                loss, accuracy, *_ = imitation_step(run, optimizer, tensors, cfg.max_grad_norm)
                losses.append(loss)
                accuracies.append(accuracy)
            run.policy.eval()
            frames = int(sum(len(e.labels) for e in episodes))
            run.advance(int(all_ranks_sum([float(frames)], run.device)[0]))
            if run.log_due():
                row = {**stats.means(run.device), "loss": float(np.mean(losses)), "accuracy": float(np.mean(accuracies)),
                       "beta": beta, "expert_agreement": agreement, "buffer_frames": buffer.frames}
                run.log(row, loss=f"{row['loss']:.3f}", beta=f"{beta:.2f}", sr=f"{row['success']:.2f}")
            run.checkpoint(optimizer)
    finally:
        envs.close()
    return optimizer
