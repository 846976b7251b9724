"""``a2train finetune``: fine-tune a ZSON navigator on one action's episodes.

Two algorithms share the set-up (policy, checkpoints, logs):

``ppo`` — DD-PPO as ZSON/A²Nav train it. Every process (``torchrun
--nproc_per_node K``, or one plain process) steps its own ``num_envs`` simulator
environments, collects ``ppo.num_steps``-step rollouts and runs the PPO update;
gradients are averaged over ranks (:mod:`a2train.ppo`), so all ranks keep the
same weights. Observation augmentation (:mod:`a2train.augment`) is applied when
acting and in the update, as ZSON does.

``bc`` — behaviour cloning with teacher forcing on the episodes' ``expert_actions``:
the views along the expert trajectory are rendered by the simulator (one
renderer call per episode), kept in memory up to ``bc_cache_frames`` frames and
re-used by later epochs; whole episodes go through the recurrent policy with the
expert's previous actions; the loss is the (optionally inflection-weighted)
cross-entropy of the expert actions. Episodes are split over ranks.

Run layout (only rank 0 writes)::

    <out>/config.json                 the FinetuneConfig of the run
    <out>/checkpoints/ckpt-000010.pt  every checkpoint_interval updates and at the end
    <out>/metrics.csv                 one row per logged update
    <out>/tb/                         TensorBoard events

``resume`` continues from the newest checkpoint of ``<out>`` (weights, optimiser,
step and update count); environments start fresh episodes and the episode stream
is re-seeded from the update count, so a resumed run is reproducible but not
identical to an uninterrupted one.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import re
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import distributed as distrib

from a2data.errors import InputError
from a2train.augment import AugmentConfig, ImageAugment
from a2train.checkpoint import load_policy, save_checkpoint
from a2train.env import EnvConfig, NavEnv, dataset_selection, goal_dim, make_vec_env
from a2train.policy import GOAL_ENCODERS, PRESETS, ZSONPolicy, goal_overrides, to_torch
from a2train.ppo import PPO, PPOConfig, RolloutStorage, all_reduce_gradients, bootstrap_value, is_distributed

ALGOS = ("ppo", "bc")
SCRATCH = "scratch"
CHECKPOINT_DIR = "checkpoints"
CHECKPOINT_NAME = "ckpt-{update:06d}.pt"
CHECKPOINT_PATTERN = re.compile(r"ckpt-(\d+)\.pt")
#: Episode metrics averaged into the logs (keys of RewardTracker metrics).
EPISODE_METRICS = ("success", "angle_success", "spl", "soft_spl", "distance_to_goal", "num_steps", "return")
PPO_STATS = ("value_loss", "action_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm")
BC_STATS = ("loss", "accuracy")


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
    """``ppo`` (DD-PPO) or ``bc`` (behaviour cloning on expert actions)."""
    init: str = SCRATCH
    """``scratch`` or a checkpoint (ours, habitat's or ZSON's) to start from; its critic is kept."""
    preset: str = "small"
    """Architecture for ``scratch`` or a file without model args: ``small`` or ``zson``."""
    total_steps: int = 100_000_000
    """Environment steps (PPO) or expert frames (BC) to train, over all ranks (A²Nav: 100M)."""
    num_envs: int = 4
    """Environments per process (ZSON: 32 per GPU)."""
    env_processes: bool = True
    """Run each environment in a worker process (False: step them in this process)."""
    split: str | None = None
    """Dataset split to train on (manifest stem, e.g. ``train``); None: all episodes of the action."""
    goal_source: str = "clip"
    """``clip`` (stored embeddings), ``learned`` (goal images, encoded by the policy and
    trained with it) or ``pixels`` (random projection; tests/dev only)."""
    goal_encoder: str = "siamese"
    """Goal encoder of a new policy with ``goal_source="learned"``: ``siamese`` (the
    observation's visual encoder) or ``separate`` (one of its own)."""
    clip_model: str | None = None
    """CLIP model of the stored embeddings; None: the only one there."""
    pixel_goal_dim: int = 32
    """Goal width with ``goal_source="pixels"``."""
    seed: int = 0
    """Seed of weights, episode order, sampling and augmentation."""
    device: str = "auto"
    """``auto`` (cuda:LOCAL_RANK when available, else cpu), ``cpu`` or ``cuda``."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO / DD-PPO hyper-parameters (ZSON's by default)."""
    augment: AugmentConfig | None = field(default_factory=AugmentConfig)
    """Observation augmentation; None: off."""
    bc_lr: float = 2.5e-4
    """Adam learning rate of behaviour cloning."""
    bc_batch_episodes: int = 4
    """Episodes per BC batch (per rank)."""
    bc_inflection_weighting: bool = True
    """Weight steps whose action differs from the previous one by the inverse inflection
    frequency (VLN-CE's inflection weighting)."""
    bc_cache_frames: int = 200_000
    """Rendered expert frames kept in memory between epochs (per rank); the rest is re-rendered."""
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
        if self.goal_encoder not in GOAL_ENCODERS[1:]:
            problems.append(f"--goal-encoder must be one of {GOAL_ENCODERS[1:]}, got {self.goal_encoder!r}")
        if self.preset not in PRESETS:
            problems.append(f"--preset must be one of {tuple(PRESETS)}, got {self.preset!r}")
        for name in ("total_steps", "num_envs", "bc_batch_episodes", "checkpoint_interval", "log_interval"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.init != SCRATCH and not Path(self.init).is_file():
            problems.append(f"--init {self.init}: no such checkpoint file (or 'scratch')")
        if self.algo == "ppo" and self.num_envs < self.ppo.num_minibatches:
            problems.append(f"--num-envs {self.num_envs} < {self.ppo.num_minibatches} PPO minibatches")
        if problems:
            raise InputError("; ".join(problems))

    def to_dict(self) -> dict:
        d = asdict(self)
        return json.loads(json.dumps(d, default=str))


# --------------------------------------------------------------------------- set-up helpers


@dataclass(frozen=True)
class Ranks:
    rank: int
    world: int
    local_rank: int

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_distributed(device_name: str) -> tuple[Ranks, torch.device]:
    """Read torchrun's RANK/WORLD_SIZE/LOCAL_RANK; join the process group (gloo on CPU, nccl on GPU)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank, local_rank = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    if device_name == "auto":
        device_name = f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu"
    elif device_name == "cuda":
        device_name = f"cuda:{local_rank}"
    device = torch.device(device_name)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if world > 1 and not distrib.is_initialized():
        distrib.init_process_group("nccl" if device.type == "cuda" else "gloo")
        if device.type == "cpu":
            torch.set_num_threads(max(1, (os.cpu_count() or 1) // int(os.environ.get("LOCAL_WORLD_SIZE", world))))
    return Ranks(rank, world, local_rank), device


def latest_checkpoint(out: Path) -> Path | None:
    """Newest ``ckpt-N.pt`` of a run directory (highest N), None if there is none."""
    found = [(int(m.group(1)), p) for p in (out / CHECKPOINT_DIR).glob("ckpt-*.pt")
             if (m := CHECKPOINT_PATTERN.fullmatch(p.name))]
    return max(found)[1] if found else None


def build_policy(config: FinetuneConfig, env_goal_dim: int | None, device: torch.device):
    """Policy from scratch, from ``init``, or from the newest checkpoint when resuming.

    Returns (policy, checkpoint or None, step, update)."""
    resume_from = latest_checkpoint(config.out) if config.resume else None
    source = resume_from or (None if config.init == SCRATCH else Path(config.init))
    torch.manual_seed(config.seed)
    default_cfg = PRESETS[config.preset](**goal_overrides(env_goal_dim, config.goal_encoder))
    if source is None:
        return ZSONPolicy(default_cfg).to(device), None, 0, 0
    # strict: actor, critic and normaliser all come from the checkpoint
    policy, ckpt = load_policy(source, default_cfg=default_cfg, goal_dim=env_goal_dim, goal_image=env_goal_dim is None)
    if resume_from is None:
        return policy.to(device), None, 0, 0
    return policy.to(device), ckpt, ckpt.step, ckpt.update


def weights_sha256(policy: ZSONPolicy) -> str:
    """sha256 over every parameter and buffer (sorted names), to compare ranks."""
    h = hashlib.sha256()
    for name, tensor in sorted(policy.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def all_ranks_sum(values: list[float], device: torch.device) -> list[float]:
    """Element-wise sum over ranks (identity in one process)."""
    if not is_distributed():
        return list(values)
    t = torch.tensor(values, dtype=torch.float64, device=device)
    distrib.all_reduce(t)
    return t.tolist()


class RunLog:
    """metrics.csv + TensorBoard, written by rank 0 only."""

    def __init__(self, out: Path, columns: list[str], enabled: bool):
        self.enabled, self.columns = enabled, columns
        if not enabled:
            return
        from torch.utils.tensorboard import SummaryWriter

        path = out / "metrics.csv"
        new = not path.exists()
        self.file = open(path, "a", newline="")
        self.csv = csv.DictWriter(self.file, fieldnames=columns, extrasaction="ignore")
        if new:
            self.csv.writeheader()
        self.tb = SummaryWriter(str(out / "tb"))

    def write(self, row: dict) -> None:
        if not self.enabled:
            return
        self.csv.writerow({k: row.get(k, "") for k in self.columns})
        self.file.flush()
        for k, v in row.items():
            if k not in ("update", "step") and isinstance(v, (int, float)) and np.isfinite(v):
                self.tb.add_scalar(k, v, row["step"])

    def close(self) -> None:
        if self.enabled:
            self.file.close()
            self.tb.close()


# --------------------------------------------------------------------------- BC helpers


def inflection_weights(actions: np.ndarray, coef: float) -> np.ndarray:
    """(m,) expert actions → (m,) weights: ``coef`` where the action differs from the
    previous one (step 0 counts as a change), 1 elsewhere.

    >>> inflection_weights(np.array([1, 1, 2, 2, 0]), 3.0).tolist()
    [3.0, 1.0, 3.0, 1.0, 3.0]
    """
    changed = np.ones(len(actions), bool)
    changed[1:] = actions[1:] != actions[:-1]
    return np.where(changed, coef, 1.0)


def inflection_coefficient(action_lists: list[np.ndarray]) -> float:
    """Steps per inflection over a set of episodes (VLN-CE's ``inflection_weight_coef``)."""
    total = sum(len(a) for a in action_lists)
    changes = sum(int(inflection_weights(a, 2.0).sum() - len(a)) for a in action_lists)
    return total / max(changes, 1)


def bc_batch(episodes: list[tuple[np.ndarray, np.ndarray, np.ndarray]], coef: float | None, device: torch.device):
    """B episodes (rgb (m, H, W, 3), goal (D,) or (H, W, 3), actions (m,)) → time-major T·B tensors padded to T = max m.

    Returns (observations, prev_actions, masks, targets, weights); padded rows weigh 0."""
    b, t_max = len(episodes), max(len(e[2]) for e in episodes)
    h, w, _ = episodes[0][0].shape[1:]
    rgb = np.zeros((t_max, b, h, w, 3), np.uint8)
    goal = np.zeros((t_max, b, *episodes[0][1].shape), episodes[0][1].dtype)
    actions = np.zeros((t_max, b), np.int64)
    weights = np.zeros((t_max, b), np.float32)
    for i, (frames, g, acts) in enumerate(episodes):
        m = len(acts)
        rgb[:m, i], goal[:, i], actions[:m, i] = frames, g, acts
        weights[:m, i] = inflection_weights(acts, coef) if coef else 1.0
    prev = np.zeros_like(actions)
    prev[1:] = actions[:-1]
    masks = np.ones((t_max, b), bool)
    masks[0] = False

    def flat(x):
        return torch.from_numpy(x.reshape(t_max * b, *x.shape[2:])).to(device)

    return {"rgb": flat(rgb), "goal": flat(goal)}, flat(prev), flat(masks), flat(actions), flat(weights)


# --------------------------------------------------------------------------- the run


def finetune(config: FinetuneConfig) -> Path | None:
    """Train; returns the last checkpoint written (rank 0; None elsewhere)."""
    ranks, device = init_distributed(config.device)
    try:
        return _finetune(config, ranks, device)
    finally:
        if is_distributed():
            distrib.destroy_process_group()


def _finetune(config: FinetuneConfig, ranks: Ranks, device: torch.device) -> Path | None:
    # -- policy, environments, run directory ------------------------------------------------
    env_probe = EnvConfig(config.data, config.action, config.split, config.goal_source, config.clip_model,
                          config.pixel_goal_dim)
    policy, resumed, step, update = build_policy(config, goal_dim(env_probe), device)
    # a resumed run draws new episode streams and samples: seeds derive from (seed, rank, update)
    seeds = np.random.SeedSequence([config.seed, ranks.rank, update]).generate_state(3)
    env_config = EnvConfig(config.data, config.action, config.split, config.goal_source, config.clip_model,
                           config.pixel_goal_dim, image_size=policy.cfg.image_size,
                           seed=int(np.random.SeedSequence([config.seed, update]).generate_state(1)[0]))
    if ranks.main:
        config.out.mkdir(parents=True, exist_ok=True)
        (config.out / "config.json").write_text(json.dumps(config.to_dict(), indent=1) + "\n")
    generator = torch.Generator(device=device).manual_seed(int(seeds[0]))  # action sampling, on the policy's device
    shuffle = torch.Generator().manual_seed(int(seeds[2]))  # PPO minibatch split (randperm runs on the CPU)
    augment = ImageAugment(config.augment, torch.Generator(device=device).manual_seed(int(seeds[1]))) \
        if config.augment is not None else None
    stats_names = PPO_STATS if config.algo == "ppo" else BC_STATS
    log = RunLog(config.out, ["update", "step", "time_s", "steps_per_s", "episodes", *EPISODE_METRICS, *stats_names, "epoch"],
                 ranks.main)
    from tqdm import tqdm

    bar = tqdm(total=config.total_steps, initial=min(step, config.total_steps), unit="step", dynamic_ncols=True,
               disable=not (ranks.main and config.progress), desc=f"{config.algo} {config.action}")
    last_path = None

    def checkpoint(optimizer) -> Path | None:
        if not ranks.main:
            return None
        path = config.out / CHECKPOINT_DIR / CHECKPOINT_NAME.format(update=update)
        return save_checkpoint(path, policy, config=config, optimizer=optimizer, step=step, update=update)

    started, start_step = time.perf_counter(), step
    try:
        if config.algo == "ppo":
            # -- DD-PPO -----------------------------------------------------------------
            ppo = PPO(policy, config.ppo, augment)  # broadcasts rank 0's weights
            if resumed is not None and resumed.optimizer:
                ppo.optimizer.load_state_dict(resumed.optimizer)
            envs = make_vec_env(env_config, config.num_envs, config.env_processes,
                                offset=ranks.rank * config.num_envs, total=ranks.world * config.num_envs)
            try:
                observations = envs.reset()
                storage = RolloutStorage.for_policy(policy, config.ppo.num_steps, config.num_envs,
                                                    observations["rgb"].shape[1:], device)
                storage.reset(to_torch(observations, device))
                steps_per_update = config.ppo.num_steps * config.num_envs * ranks.world
                policy.eval()
                finished, episodes = dict.fromkeys(EPISODE_METRICS, 0.0), 0  # since the last log row
                while step < config.total_steps:
                    for _ in range(config.ppo.num_steps):
                        act = policy.act(*storage.current(), generator=generator, augment=augment)
                        observations, rewards, dones, infos = envs.step(act.actions.cpu().numpy())
                        for info in infos:
                            if "metrics" in info:
                                episodes += 1
                                for k in EPISODE_METRICS:
                                    finished[k] += info["metrics"][k]
                        storage.insert(to_torch(observations, device), act, torch.from_numpy(rewards).to(device),
                                       torch.from_numpy(dones).to(device))
                    storage.compute_returns(bootstrap_value(policy, storage, augment), config.ppo.gamma, config.ppo.tau)
                    stats = ppo.update(storage, shuffle)
                    storage.after_update()
                    step += steps_per_update
                    update += 1
                    bar.update(steps_per_update)
                    if update % config.log_interval == 0:
                        sums = all_ranks_sum([episodes, *finished.values()], device)
                        row = {k: sums[i + 1] / sums[0] if sums[0] else float("nan") for i, k in enumerate(EPISODE_METRICS)}
                        elapsed = time.perf_counter() - started
                        row.update(stats, update=update, step=step, episodes=int(sums[0]), time_s=round(elapsed, 2),
                                   steps_per_s=(step - start_step) / elapsed)
                        log.write(row)
                        bar.set_postfix(sr=f"{row['success']:.2f}", spl=f"{row['spl']:.2f}")
                        finished, episodes = dict.fromkeys(EPISODE_METRICS, 0.0), 0
                    if update % config.checkpoint_interval == 0:
                        last_path = checkpoint(ppo.optimizer)
            finally:
                envs.close()
            optimizer = ppo.optimizer
        else:
            # -- behaviour cloning ----------------------------------------------------------
            optimizer = torch.optim.Adam([p for p in policy.parameters() if p.requires_grad], lr=config.bc_lr)
            if resumed is not None and resumed.optimizer:
                optimizer.load_state_dict(resumed.optimizer)
            if is_distributed():
                from a2train.ppo import broadcast_module

                broadcast_module(policy)
            simulator = NavEnv(env_config)
            keys = sorted(dataset_selection(env_config).keys())
            per_rank = len(keys) // ranks.world
            if per_rank < config.bc_batch_episodes:
                raise InputError(f"{len(keys)} episodes over {ranks.world} rank(s) make no batch of {config.bc_batch_episodes}")
            coef = inflection_coefficient([simulator.dataset.record(*k).expert_actions for k in keys]) \
                if config.bc_inflection_weighting else None
            cache: dict = {}
            cached_frames = 0
            epoch = update  # a resumed run re-seeds its shuffle from the update count
            # render the first epoch's episodes scene by scene into the cache: in shuffled
            # order nearly every episode would load its scene anew (a worker keeps two)
            first = np.random.default_rng([config.seed, epoch]).permutation(len(keys))
            for key in sorted(keys[i] for i in first[ranks.rank * per_rank:(ranks.rank + 1) * per_rank]):
                length = len(simulator.dataset.record(*key).expert_actions)
                if cached_frames + length > config.bc_cache_frames:
                    break
                cache[key] = simulator.expert_frames(key)
                cached_frames += length
            policy.train()
            while step < config.total_steps:
                order = np.random.default_rng([config.seed, epoch]).permutation(len(keys))
                mine = [keys[i] for i in order[ranks.rank * per_rank:(ranks.rank + 1) * per_rank]]
                for start in range(0, per_rank - config.bc_batch_episodes + 1, config.bc_batch_episodes):
                    batch = []
                    for key in mine[start:start + config.bc_batch_episodes]:
                        if key in cache:
                            batch.append(cache[key])
                            continue
                        item = simulator.expert_frames(key)
                        if cached_frames + len(item[2]) <= config.bc_cache_frames:
                            cache[key] = item
                            cached_frames += len(item[2])
                        batch.append(item)
                    obs, prev, masks, targets, weights = bc_batch(batch, coef, device)
                    hidden = policy.initial_hidden(len(batch), device)
                    dist, _, _ = policy(obs, hidden, prev, masks, augment)
                    loss = -(dist.log_prob(targets) * weights).sum() / weights.sum()
                    optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    if is_distributed():
                        all_reduce_gradients([p for p in policy.parameters() if p.requires_grad])
                    torch.nn.utils.clip_grad_norm_(policy.parameters(), config.ppo.max_grad_norm)
                    optimizer.step()
                    valid = weights > 0
                    frames = int(all_ranks_sum([float(valid.sum())], device)[0])
                    step += frames
                    update += 1
                    bar.update(frames)
                    if update % config.log_interval == 0:
                        accuracy = (dist.probs.argmax(-1) == targets)[valid].float().mean().item()
                        elapsed = time.perf_counter() - started
                        log.write({"update": update, "step": step, "time_s": round(elapsed, 2), "epoch": epoch,
                                   "steps_per_s": (step - start_step) / elapsed, "loss": loss.item(), "accuracy": accuracy})
                        bar.set_postfix(loss=f"{loss.item():.3f}", acc=f"{accuracy:.2f}")
                    if update % config.checkpoint_interval == 0:
                        last_path = checkpoint(optimizer)
                    if step >= config.total_steps:
                        break
                epoch += 1
            policy.eval()
        # -- the end: final checkpoint, rank hashes ---------------------------------------------
        if ranks.main and (last_path is None or last_path.name != CHECKPOINT_NAME.format(update=update)):
            last_path = checkpoint(optimizer)
        if config.debug_rank_hashes:
            config.out.mkdir(parents=True, exist_ok=True)
            (config.out / f"rank-{ranks.rank}.sha256").write_text(weights_sha256(policy) + "\n")
    finally:
        bar.close()
        log.close()
    return last_path
