"""Behaviour cloning, ``a2train finetune --algo bc``: teacher forcing on the episodes'
``expert_actions``.

The views along the expert trajectory are rendered by the simulator (one renderer
call per episode), kept in memory up to ``BCConfig.cache_frames`` frames and re-used by
later epochs; whole episodes go through the recurrent policy with the expert's
previous actions; the loss is the (optionally inflection-weighted) cross-entropy of
the expert actions. Episodes are split over ranks; gradients are averaged over them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from a2data.errors import InputError
from a2train.env import DEMONSTRATIONS, NavEnv, view_key
from a2train.ppo import all_reduce_gradients, broadcast_module, is_distributed
from a2train.run import Run, all_ranks_sum

BC_STATS = ("loss", "accuracy")
#: The column a run with the goal-pose loss logs as well (runs without it keep the older columns, so they resume).
GOAL_POSE_STAT = "goal_pose_loss"


@dataclass(frozen=True)
class BCConfig:
    """Behaviour-cloning hyper-parameters."""

    lr: float = 2.5e-4
    """Adam learning rate."""
    batch_episodes: int = 4
    """Episodes per batch (per rank)."""
    inflection_weighting: bool = True
    """Weight steps whose action differs from the previous one by the inverse inflection
    frequency (VLN-CE's inflection weighting)."""
    cache_frames: int = 200_000
    """Rendered expert frames kept in memory between epochs (per rank); the rest is re-rendered."""
    max_grad_norm: float = 0.2
    """Global gradient-norm clip."""
    demonstration: str = "recorded"
    """Expert actions to imitate: ``recorded`` (the episodes' shortest paths) or ``scan``
    (look around on the spot until the goal is in view, then the expert;
    :func:`a2train.env.scan_demonstration`)."""
    goal_pose_weight: float = 0.0
    """Weight of the auxiliary goal-pose loss (smooth L1 of the policy's ``goal_pose`` head
    against :func:`a2train.env.goal_pose_targets` along the expert trajectory); 0: none, and
    a new policy gets no head."""

    def __post_init__(self) -> None:
        if self.demonstration not in DEMONSTRATIONS:
            raise InputError(f"--demonstration must be one of {DEMONSTRATIONS}, got {self.demonstration!r}")
        if self.goal_pose_weight < 0:
            raise InputError(f"--goal-pose-weight must be >= 0, got {self.goal_pose_weight}")
        if self.lr <= 0 or self.max_grad_norm <= 0:
            raise InputError(f"BC lr and max_grad_norm must be > 0, got {self.lr} and {self.max_grad_norm}")
        if self.batch_episodes < 1 or self.cache_frames < 0:
            raise InputError(f"--bc-batch-episodes must be >= 1 and cache_frames >= 0, got "
                             f"{self.batch_episodes} and {self.cache_frames}")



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


def selection_inflection_coefficient(dataset) -> float:
    """:func:`inflection_coefficient` of the recorded expert actions of every episode of
    ``dataset`` (a :class:`~a2data.reader.Dataset` selection, e.g. :func:`a2train.env.dataset_selection`);
    BC and DAgger weigh by it. Reads that one column, not whole records."""
    column = dataset.table(["expert_actions"]).column("expert_actions")
    return inflection_coefficient([np.asarray(actions, np.int64) for actions in column.to_pylist()])


class ImitationBatch(NamedTuple):
    """B padded episodes, flattened time-major (T·B rows)."""

    observations: dict[str, torch.Tensor]
    prev_actions: torch.Tensor
    masks: torch.Tensor
    """False at t = 0 (episode start)."""
    targets: torch.Tensor
    """The expert's actions."""
    weights: torch.Tensor
    """Inflection weights; 0 on padding."""
    num_episodes: int
    goal_pose: torch.Tensor | None = None
    """(T·B, 4) goal-pose targets (:func:`a2train.env.goal_pose_targets`), None: no auxiliary loss."""


def bc_batch(episodes: list[tuple[np.ndarray, ...]], coef: float | None, device: torch.device,
             prev_actions: list[np.ndarray] | None = None, goal_pose: bool = False, view_key: str = "rgb"):
    """B episodes (views (m, H, W, 3) or probe observations (m, P), goal (D,), (H, W, 3) or (3,),
    actions (m,)[, goal pose (m, 4)]) → time-major T·B tensors padded to T = max m; the views
    go under ``view_key`` (:func:`a2train.env.view_key`).

    ``prev_actions`` (m,) per episode: the action taken before each step (DAgger: the
    learner's); None: the target actions shifted by one (teacher forcing). ``goal_pose``:
    batch each episode's fourth item, the goal-pose targets. Padded rows weigh 0."""
    b, t_max = len(episodes), max(len(e[2]) for e in episodes)
    rgb = np.zeros((t_max, b, *episodes[0][0].shape[1:]), episodes[0][0].dtype)
    goal = np.zeros((t_max, b, *episodes[0][1].shape), episodes[0][1].dtype)
    actions = np.zeros((t_max, b), np.int64)
    weights = np.zeros((t_max, b), np.float32)
    prev = np.zeros_like(actions)
    pose = np.zeros((t_max, b, 4), np.float32) if goal_pose else None
    for i, (frames, g, acts, *rest) in enumerate(episodes):
        m = len(acts)
        rgb[:m, i], goal[:, i], actions[:m, i] = frames, g, acts
        if pose is not None:
            pose[:m, i] = rest[0]
        weights[:m, i] = inflection_weights(acts, coef) if coef else 1.0
        if prev_actions is None:
            prev[1:m, i] = acts[:-1]
        else:
            prev[:m, i] = prev_actions[i]
    masks = np.ones((t_max, b), bool)
    masks[0] = False

    def flat(x):
        return torch.from_numpy(x.reshape(t_max * b, *x.shape[2:])).to(device)

    return ImitationBatch({view_key: flat(rgb), "goal": flat(goal)}, flat(prev), flat(masks), flat(actions),
                          flat(weights), b, None if pose is None else flat(pose))


class ImitationStats(NamedTuple):
    """What one imitation step reports."""

    loss: float
    """Weighted cross-entropy of the expert actions."""
    accuracy: float
    """Arg-max agreement with the expert on the valid rows."""
    frames: int
    """Valid rows over all ranks."""
    goal_pose_loss: float
    """Smooth L1 of the goal-pose head (NaN without targets)."""


def imitation_step(run: Run, optimizer: torch.optim.Optimizer, batch: ImitationBatch,
                   max_grad_norm: float, goal_pose_weight: float = 0.0) -> ImitationStats:
    """One weighted cross-entropy step, plus ``goal_pose_weight`` × the goal-pose loss when the
    batch has targets."""
    policy, targets, weights = run.policy, batch.targets, batch.weights
    hidden = policy.initial_hidden(batch.num_episodes, run.device)
    dist, pose = policy.imitate(batch.observations, hidden, batch.prev_actions, batch.masks, run.augment)
    valid = weights > 0
    loss = -(dist.log_prob(targets) * weights).sum() / weights.sum()
    total, pose_loss = loss, float("nan")
    if goal_pose_weight > 0 and batch.goal_pose is not None:
        if pose is None:
            raise InputError("--goal-pose-weight needs a policy with a goal-pose head (PolicyConfig.goal_pose_head)")
        aux = torch.nn.functional.smooth_l1_loss(pose[valid], batch.goal_pose[valid])
        total, pose_loss = loss + goal_pose_weight * aux, aux.item()
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    if is_distributed():
        all_reduce_gradients([p for p in policy.parameters() if p.requires_grad])
    torch.nn.utils.clip_grad_norm_(policy.parameters(), max_grad_norm)
    optimizer.step()
    accuracy = (dist.probs.argmax(-1) == targets)[valid].float().mean().item()
    frames = int(all_ranks_sum([float(valid.sum())], run.device)[0])
    return ImitationStats(loss.item(), accuracy, frames, pose_loss)


def imitation_optimizer(run: Run, lr: float) -> torch.optim.Adam:
    """Adam over the trainable parameters, its state restored when resuming; weights synced over ranks."""
    optimizer = torch.optim.Adam([p for p in run.policy.parameters() if p.requires_grad], lr=lr)
    if run.resumed is not None and run.resumed.optimizer:
        optimizer.load_state_dict(run.resumed.optimizer)
    if is_distributed():
        broadcast_module(run.policy)
    return optimizer


def train_bc(run: Run, cfg: BCConfig) -> torch.optim.Optimizer:
    """Epochs over the selection's expert trajectories until ``total_steps`` frames."""
    config = run.config
    optimizer = imitation_optimizer(run, cfg.lr)
    simulator = NavEnv(run.env_config)
    keys = sorted(simulator.dataset.keys())  # the environment's dataset is the run's selection
    per_rank = len(keys) // run.ranks.world
    if per_rank < cfg.batch_episodes:
        raise InputError(f"{len(keys)} episodes over {run.ranks.world} rank(s) make no batch of {cfg.batch_episodes}")
    coef = selection_inflection_coefficient(simulator.dataset) if cfg.inflection_weighting else None

    def share(epoch: int) -> list:
        """This rank's episodes of ``epoch``, in its shuffled order."""
        order = np.random.default_rng([config.seed, epoch]).permutation(len(keys))
        return [keys[i] for i in order[run.ranks.rank * per_rank:(run.ranks.rank + 1) * per_rank]]

    cache: dict = {}
    cached_frames = 0
    epoch = run.update  # a resumed run re-seeds its shuffle from the update count
    # render the first epoch's episodes scene by scene into the cache: in shuffled order
    # nearly every episode would load its scene anew (an environment keeps two)
    needed = -(-(config.total_steps - run.step) // run.ranks.world)  # frames this rank still trains on
    for key in sorted(share(epoch)):
        if cached_frames >= needed:  # a short run renders no more than it trains on; later batches render as they go
            break
        item = simulator.expert_frames(key, cfg.demonstration)
        if cached_frames + len(item.actions) > cfg.cache_frames:
            break
        cache[key] = item
        cached_frames += len(item.actions)
    run.policy.train()
    while not run.done:
        mine = share(epoch)
        for start in range(0, per_rank - cfg.batch_episodes + 1, cfg.batch_episodes):
            batch = []
            for key in mine[start:start + cfg.batch_episodes]:
                if key in cache:
                    batch.append(cache[key])
                    continue
                item = simulator.expert_frames(key, cfg.demonstration)
                if cached_frames + len(item.actions) <= cfg.cache_frames:
                    cache[key] = item
                    cached_frames += len(item.actions)
                batch.append(item)
            aux = cfg.goal_pose_weight > 0
            tensors = bc_batch(batch, coef, run.device, goal_pose=aux, view_key=view_key(run.env_config))
            stats = imitation_step(run, optimizer, tensors, cfg.max_grad_norm, cfg.goal_pose_weight)
            run.advance(stats.frames)
            if run.log_due():
                run.log({"epoch": epoch, "loss": stats.loss, "accuracy": stats.accuracy,
                         GOAL_POSE_STAT: stats.goal_pose_loss}, loss=f"{stats.loss:.3f}", acc=f"{stats.accuracy:.2f}")
            run.checkpoint(optimizer)
            if run.done:
                break
        epoch += 1
    run.policy.eval()
    return optimizer
