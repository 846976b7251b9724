"""``a2train finetune``: fine-tune a ZSON navigator on one action's episodes.

One loop per algorithm, each readable top to bottom; they share the set-up of
:mod:`a2train.run` (policy, seeds, checkpoints, logs, progress bar):

``ppo`` — :func:`train_ppo` here: DD-PPO as ZSON/A²Nav train it. Every process
(``torchrun --nproc_per_node K``, or one plain process) steps its own ``num_envs``
simulator environments, collects ``ppo.num_steps``-step rollouts and runs the PPO
update; gradients are averaged over ranks (:mod:`a2train.ppo`), so all ranks keep the
same weights. Observation augmentation (:mod:`a2train.augment`) is applied when
acting and in the update, as ZSON does.

``bc`` — :func:`a2train.bc.train_bc`: behaviour cloning with teacher forcing on the
episodes' ``expert_actions``.

``dagger`` — :func:`a2train.dagger.train_dagger`: the learner drives, the expert labels
every state it visits (β-mixture roll-outs, a replay buffer, BC's loss).

PPO after imitation (the paper's recipe): ``--init`` a BC or DAgger checkpoint and
``critic_warmup`` value-only updates first, so that the untrained critic's advantages do
not wreck the imitated policy.

``resume`` continues from the newest checkpoint of ``<out>`` (weights, optimiser,
step and update count); environments start fresh episodes and the episode stream
is re-seeded from the update count, so a resumed run is reproducible but not
identical to an uninterrupted one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import torch
from torch import distributed as distrib

from a2data.errors import InputError
from a2data.jsontypes import to_json
from a2train.augment import AugmentConfig
from a2train.bc import BC_STATS, GOAL_POSE_STAT, BCConfig, train_bc
from a2train.dagger import DAGGER_STATS, DAggerConfig, train_dagger
from a2train.env import EnvConfig, GoalConfig, make_vec_env
from a2train.policy import LEARNED_GOAL_ENCODERS, PRESETS, to_torch
from a2train.ppo import PPO, PPOConfig, RolloutStorage, bootstrap_value, is_distributed
from a2train.run import PROBE_PRESET, SCRATCH, EpisodeStats, Run, init_distributed, latest_checkpoint

ALGOS = ("ppo", "bc", "dagger")
#: ``--preset`` values: the ZSON architectures, and the perception-free probe navigator.
PRESET_NAMES = (*PRESETS, PROBE_PRESET)
PPO_STATS = ("value_loss", "action_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm")

__all__ = ["ALGOS", "RECIPES", "FinetuneConfig", "finetune", "latest_checkpoint", "train_bc", "train_dagger", "train_ppo"]


@dataclass(frozen=True)
class FinetuneConfig:
    """Everything ``a2train finetune`` does; the CLI parses into this."""

    data: Path
    """Dataset directory (``a2data build``, then ``a2data embed`` for CLIP goals)."""
    action: str
    """Action whose episodes train the navigator."""
    out: Path = Path("runs/finetune")
    """Run directory (config, checkpoints, metrics.csv, tb/)."""
    algo: str = "ppo"
    """``ppo`` (DD-PPO), ``bc`` (behaviour cloning on expert actions) or ``dagger``."""
    init: str = SCRATCH
    """``scratch``, a checkpoint (ours, habitat's or ZSON's) or a run folder (its newest
    checkpoint) to start from; its critic is kept."""
    preset: str = "small"
    """Architecture for ``scratch`` or a file without model args: ``small`` or ``zson``, or ``probe``
    (:mod:`a2train.probe`: no perception, goal source ``pose``; trained by ``bc`` or ``dagger``)."""
    total_steps: int = 100_000_000
    """Environment steps (PPO, DAgger) or expert frames (BC) to train, over all ranks (A²Nav: 100M)."""
    num_envs: int = 4
    """Environments per process (ZSON: 32 per GPU)."""
    env_processes: bool = True
    """Run each environment in a worker process (False: step them in this process)."""
    split: str | None = None
    """Dataset split to train on (manifest stem, e.g. ``train``); None: all episodes of the action."""
    goal: GoalConfig = field(default_factory=GoalConfig)
    """The goal observation (CLIP embeddings, the goal image for a learned encoder, or the pixels stand-in)."""
    goal_encoder: str = "siamese"
    """Goal encoder of a new policy with ``goal.source="learned"``: ``siamese`` (the
    observation's visual encoder), ``separate`` (one of its own) or ``early_fusion``
    (goal and observation stacked as input channels); see :class:`~a2train.policy.PolicyConfig`."""
    seed: int = 0
    """Seed of weights, episode order, sampling and augmentation."""
    device: str = "auto"
    """``auto`` (cuda:LOCAL_RANK when available, else cpu), ``cpu`` or ``cuda``."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO / DD-PPO hyper-parameters (ZSON's by default)."""
    critic_warmup: int = 0
    """PPO: the first this many updates train the critic head only (after ``init`` from BC/DAgger)."""
    bc: BCConfig = field(default_factory=BCConfig)
    """Behaviour-cloning hyper-parameters."""
    dagger: DAggerConfig = field(default_factory=DAggerConfig)
    """DAgger hyper-parameters."""
    augment: AugmentConfig | None = field(default_factory=AugmentConfig)
    """Observation augmentation; None: off."""
    checkpoint_interval: int = 50
    """Save a checkpoint every this many updates (and after the last)."""
    log_interval: int = 1
    """Log every this many updates."""
    resume: bool = False
    """Continue from the newest checkpoint in ``out``."""
    progress: bool = True
    """tqdm progress bar (rank 0)."""
    debug_rank_hashes: bool = False
    """Each rank writes ``<out>/rank-<r>.sha256`` of its final weights (checks DD-PPO sync)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", Path(self.data))
        object.__setattr__(self, "out", Path(self.out))
        problems = []
        if self.algo not in ALGOS:
            problems.append(f"--algo must be one of {ALGOS}, got {self.algo!r}")
        if self.goal_encoder not in LEARNED_GOAL_ENCODERS:
            problems.append(f"--goal-encoder must be one of {LEARNED_GOAL_ENCODERS}, got {self.goal_encoder!r}")
        if self.preset not in PRESET_NAMES:
            problems.append(f"--preset must be one of {PRESET_NAMES}, got {self.preset!r}")
        if (self.preset == PROBE_PRESET) != (self.goal.source == "pose"):
            problems.append("a probe navigator reads the goal's pose: give --preset probe with --goal-source pose, "
                            f"and neither without the other (got --preset {self.preset}, --goal-source {self.goal.source})")
        if self.preset == PROBE_PRESET and self.algo == "ppo":
            problems.append("probe navigators train by imitation: --algo bc or dagger")
        for name in ("total_steps", "num_envs", "checkpoint_interval", "log_interval"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.critic_warmup < 0:
            problems.append(f"--critic-warmup must be >= 0, got {self.critic_warmup}")
        if self.critic_warmup and self.algo != "ppo":
            problems.append("--critic-warmup is for --algo ppo")
        if self.bc.goal_pose_weight and self.algo != "bc":
            problems.append("--goal-pose-weight is for --algo bc")
        if self.bc.demonstration != "recorded" and self.algo != "bc":
            problems.append("--demonstration is for --algo bc")
        if self.init != SCRATCH and not Path(self.init).exists():
            problems.append(f"--init {self.init}: no such checkpoint file or run folder (or 'scratch')")
        if self.algo == "ppo" and self.num_envs < self.ppo.num_minibatches:
            problems.append(f"--num-envs {self.num_envs} < {self.ppo.num_minibatches} PPO minibatches")
        if problems:
            raise InputError("; ".join(problems))

    def to_dict(self) -> dict:
        """The config as plain JSON types (:func:`a2data.jsontypes.to_json`)."""
        return to_json(self)

    def env_config(self, **overrides) -> EnvConfig:
        """The environments of this run (``overrides``: other :class:`EnvConfig` fields)."""
        return EnvConfig(self.data, self.action, split=self.split, goal=self.goal, **overrides)


#: Named training recipes for ``--preset``, beside the architectures of :data:`~a2train.policy.PRESETS`:
#: FinetuneConfig fields (``ppo`` as PPOConfig fields). ``paper``: A²Nav's fine-tuning (appendix): ZSON's
#: architecture and DD-PPO hyper-parameters (PPOConfig's defaults), ZSON's 32 environments per GPU,
#: A²Nav's 100M steps, CLIP goals; start it with ``--init`` ZSON's checkpoint.
RECIPES: dict[str, dict] = {
    "paper": {"preset": "zson", "algo": "ppo", "num_envs": 32, "total_steps": FinetuneConfig.total_steps,
              "ppo": {"num_steps": PPOConfig.num_steps, "lr": PPOConfig.lr}, "goal_source": "clip"},
}


# --------------------------------------------------------------------------- the run


def finetune(config: FinetuneConfig, report: Callable[[dict], None] | None = None) -> Path | None:
    """Train; returns the last checkpoint written (rank 0; None elsewhere). ``report`` (rank 0)
    gets :meth:`Run.summary` at the end: time, steps, speed and the last loss / accuracy."""
    ranks, device = init_distributed(config.device)
    try:
        pose_head = config.algo == "bc" and config.bc.goal_pose_weight > 0
        stats = {"ppo": PPO_STATS, "bc": BC_STATS, "dagger": DAGGER_STATS}[config.algo]
        run = Run(config, ranks, device, (*stats, GOAL_POSE_STAT) if pose_head else stats, pose_head)
        try:
            if config.algo == "ppo":
                optimizer = train_ppo(run, config.ppo, config.critic_warmup)
            elif config.algo == "bc":
                optimizer = train_bc(run, config.bc)
            else:
                optimizer = train_dagger(run, config.dagger)
            path = run.finish(optimizer)
            if report is not None and ranks.main:
                report(run.summary())
            return path
        finally:
            run.close()
    finally:
        if is_distributed():
            distrib.destroy_process_group()


def train_ppo(run: Run, cfg: PPOConfig, critic_warmup: int = 0) -> torch.optim.Optimizer:
    """DD-PPO: rollouts of ``cfg.num_steps`` steps in ``num_envs`` environments per rank, then an
    update; the first ``critic_warmup`` updates train the critic only."""
    config, policy, device = run.config, run.policy, run.device
    ppo = PPO(policy, cfg, run.augment)  # broadcasts rank 0's weights
    if run.resumed is not None and run.resumed.optimizer:
        ppo.optimizer.load_state_dict(run.resumed.optimizer)
    envs = make_vec_env(run.env_config, config.num_envs, config.env_processes,
                        offset=run.ranks.rank * config.num_envs, total=run.ranks.world * config.num_envs)
    try:
        observations = envs.reset()
        storage = RolloutStorage.for_policy(policy, cfg.num_steps, config.num_envs,
                                            observations["rgb"].shape[1:], device)
        storage.reset(to_torch(observations, device))
        steps_per_update = cfg.num_steps * config.num_envs * run.ranks.world
        policy.eval()
        episodes = EpisodeStats()  # since the last log row
        while not run.done:
            for _ in range(cfg.num_steps):
                act = policy.act(*storage.current(), generator=run.generator, augment=run.augment)
                observations, rewards, dones, infos = envs.step(act.actions.cpu().numpy())
                episodes.add(infos)
                storage.insert(to_torch(observations, device), act, torch.from_numpy(rewards).to(device),
                               torch.from_numpy(dones).to(device))
            storage.compute_returns(bootstrap_value(policy, storage, run.augment), cfg.gamma, cfg.tau)
            # the update count restarts with a fresh --init, so a resumed warm-up goes on where it stopped
            stats = ppo.update(storage, run.shuffle, value_only=run.update < critic_warmup)
            storage.after_update()
            run.advance(steps_per_update)
            if run.log_due():
                row = {**episodes.means(device), **stats}
                run.log(row, sr=f"{row['success']:.2f}", spl=f"{row['spl']:.2f}")
            run.checkpoint(ppo.optimizer)
    finally:
        envs.close()
    return ppo.optimizer

