"""Rollout storage for recurrent policies, GAE, and the PPO / DD-PPO update.

One update, top to bottom (habitat-baselines' PPO as ZSON configures it)::

    storage.reset(first_observations)
    for t in range(cfg.num_steps):                 # collect, policy in eval mode
        step = policy.act(*storage.current(), generator=g)
        obs, rewards, dones = env.step(step.actions)
        storage.insert(obs, step, rewards, dones)
    storage.compute_returns(bootstrap_value(policy, storage), cfg.gamma, cfg.tau)
    stats = ppo.update(storage)                    # policy in train mode
    storage.after_update()                         # last step becomes the first

DD-PPO: when ``torch.distributed`` is initialised (gloo on CPU, NCCL on GPUs), every
rank collects its own rollouts, parameters are broadcast from rank 0 when the
:class:`PPO` is built, and gradients are averaged over ranks before clipping,
which is what ``DistributedDataParallel`` does. Otherwise it is a plain process.
(habitat's straggler pre-emption, ``sync_frac``, is not implemented.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, NamedTuple

import torch
from torch import distributed as distrib
from torch import nn

from a2data.errors import InputError
from a2train.policy import ActResult, ZSONPolicy


@dataclass(frozen=True)
class PPOConfig:
    """PPO / DD-PPO hyper-parameters (ZSON ``imagenav_hm3d.yaml``, used by A²Nav)."""

    num_steps: int = 64
    """Rollout length per environment between updates."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.95
    """GAE λ."""
    ppo_epochs: int = 2
    """Passes over each rollout."""
    num_minibatches: int = 2
    """Minibatches per pass; the rollout is split by environment (whole sequences)."""
    lr: float = 2.25e-4
    """Adam learning rate."""
    eps: float = 1e-5
    """Adam epsilon."""
    weight_decay: float = 1e-6
    """Adam (L2) weight decay."""
    clip_param: float = 0.2
    """PPO ratio clip, also the value-clip range."""
    max_grad_norm: float = 0.2
    """Global gradient-norm clip (after the DD-PPO all-reduce)."""
    value_loss_coef: float = 0.5
    """Weight of the value loss."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus."""
    use_clipped_value_loss: bool = True
    """Clip the value update around the rollout's values (habitat default)."""
    normalize_advantage: bool = False
    """Standardise advantages per update (ZSON image-nav: off)."""
    advantage_eps: float = 1e-5
    """Added to the advantage std when normalising."""

    def __post_init__(self) -> None:
        problems = [f"PPO {name} must be >= 1, got {getattr(self, name)}"
                    for name in ("num_steps", "ppo_epochs", "num_minibatches") if getattr(self, name) < 1]
        problems += [f"PPO {name} must be in [0, 1], got {getattr(self, name)}"
                     for name in ("gamma", "tau") if not 0 <= getattr(self, name) <= 1]
        problems += [f"PPO {name} must be > 0, got {getattr(self, name)}"
                     for name in ("lr", "clip_param", "max_grad_norm") if not getattr(self, name) > 0]
        if problems:  # user values (--num-steps, --lr): exit 2 from the CLI
            raise InputError("; ".join(problems))



# --------------------------------------------------------------------------- GAE


def gae(rewards: torch.Tensor, values: torch.Tensor, masks: torch.Tensor, gamma: float, tau: float) -> torch.Tensor:
    """Generalised advantage estimates.

    rewards : (T, N) reward of action t; values : (T+1, N) with the bootstrap value
    at T; masks : (T+1, N), masks[t+1] = 0 when action t ended the episode.
    Returns advantages (T, N)::

        δ_t = r_t + γ·m_{t+1}·V_{t+1} − V_t
        A_t = δ_t + γ·τ·m_{t+1}·A_{t+1}
    """
    masks = masks.to(values.dtype)
    advantages = torch.zeros_like(rewards, dtype=values.dtype)
    running = torch.zeros_like(values[0])
    for t in reversed(range(rewards.size(0))):
        delta = rewards[t] + gamma * masks[t + 1] * values[t + 1] - values[t]
        running = delta + gamma * tau * masks[t + 1] * running
        advantages[t] = running
    return advantages


# --------------------------------------------------------------------------- storage


class Minibatch(NamedTuple):
    """Whole sequences of a subset of environments, flattened time-major (T·n rows)."""

    observations: dict[str, torch.Tensor]
    hidden: torch.Tensor
    """(n, L, H) recurrent state at t = 0."""
    prev_actions: torch.Tensor
    masks: torch.Tensor
    actions: torch.Tensor
    old_log_probs: torch.Tensor
    old_values: torch.Tensor
    returns: torch.Tensor
    advantages: torch.Tensor
    num_envs: int


class RolloutStorage:
    """Fixed-size buffers for ``num_steps`` steps of ``num_envs`` environments.

    ``obs_spec`` maps an observation key to ``(shape, dtype)`` of one environment's
    observation, e.g. ``{"rgb": ((128, 128, 3), torch.uint8), "goal": ((1024,), torch.float32)}``.
    Index t holds what the policy sees before action t: observations, recurrent
    state, previous action and mask (False at an episode's first step).
    """

    def __init__(self, num_steps: int, num_envs: int, obs_spec: dict[str, tuple[tuple[int, ...], torch.dtype]],
                 num_recurrent_layers: int, hidden_size: int, device: torch.device | str = "cpu"):
        self.num_steps, self.num_envs, self.device = num_steps, num_envs, torch.device(device)
        t1 = num_steps + 1
        self.observations = {k: torch.zeros((t1, num_envs, *shape), dtype=dtype, device=self.device)
                             for k, (shape, dtype) in obs_spec.items()}
        self.hidden = torch.zeros(t1, num_envs, num_recurrent_layers, hidden_size, device=self.device)
        self.prev_actions = torch.zeros(t1, num_envs, dtype=torch.long, device=self.device)
        self.masks = torch.zeros(t1, num_envs, dtype=torch.bool, device=self.device)
        self.values = torch.zeros(t1, num_envs, device=self.device)
        self.actions = torch.zeros(num_steps, num_envs, dtype=torch.long, device=self.device)
        self.log_probs = torch.zeros(num_steps, num_envs, device=self.device)
        self.rewards = torch.zeros(num_steps, num_envs, device=self.device)
        self.advantages = torch.zeros(num_steps, num_envs, device=self.device)
        self.returns = torch.zeros(num_steps, num_envs, device=self.device)
        self.step = 0

    @classmethod
    def for_policy(cls, policy: ZSONPolicy, num_steps: int, num_envs: int, image_shape: tuple[int, int, int],
                   device: torch.device | str = "cpu") -> "RolloutStorage":
        """Storage shaped for a :class:`ZSONPolicy` reading ``rgb`` (h, w, 3) uint8 and ``goal``."""
        cfg = policy.cfg
        goal = (tuple(image_shape), torch.uint8) if cfg.goal_image else ((cfg.goal_dim,), torch.float32)
        spec = {"rgb": (tuple(image_shape), torch.uint8), "goal": goal}
        return cls(num_steps, num_envs, spec, cfg.num_recurrent_layers, cfg.hidden_size, device)

    def _write_observations(self, index: int, observations: dict[str, torch.Tensor]) -> None:
        for k, buf in self.observations.items():
            buf[index].copy_(torch.as_tensor(observations[k]))

    def reset(self, observations: dict[str, torch.Tensor]) -> None:
        """Start from fresh episodes: observations at t = 0, zero state, start masks."""
        self._write_observations(0, observations)
        self.hidden[0].zero_()
        self.prev_actions[0].zero_()
        self.masks[0].zero_()
        self.step = 0

    def current(self) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor]:
        """(observations, hidden, prev_actions, masks) to act on at the current step."""
        t = self.step
        return ({k: v[t] for k, v in self.observations.items()}, self.hidden[t], self.prev_actions[t], self.masks[t])

    def insert(self, next_observations: dict[str, torch.Tensor], step: ActResult, rewards: torch.Tensor,
               dones: torch.Tensor) -> None:
        """Record action ``step`` taken at the current index and what followed it:
        rewards (N,) and dones (N,) bool (the episode ended; the env has already
        reset and ``next_observations`` are the new episode's first)."""
        if self.step >= self.num_steps:
            raise RuntimeError("RolloutStorage is full: call compute_returns/after_update")
        t = self.step
        self.actions[t].copy_(step.actions)
        self.log_probs[t].copy_(step.log_probs)
        self.values[t].copy_(step.values)
        self.rewards[t].copy_(torch.as_tensor(rewards, dtype=torch.float32))
        self._write_observations(t + 1, next_observations)
        self.hidden[t + 1].copy_(step.hidden)
        self.prev_actions[t + 1].copy_(step.actions)
        self.masks[t + 1].copy_(~torch.as_tensor(dones, dtype=torch.bool, device=self.device))
        self.step = t + 1

    def compute_returns(self, next_value: torch.Tensor, gamma: float, tau: float) -> None:
        """GAE over the filled rollout; ``next_value`` (N,) is V at index T."""
        if self.step != self.num_steps:
            raise RuntimeError(f"rollout holds {self.step} of {self.num_steps} steps")
        self.values[-1].copy_(next_value)
        self.advantages.copy_(gae(self.rewards, self.values, self.masks, gamma, tau))
        self.returns.copy_(self.advantages + self.values[:-1])

    def after_update(self) -> None:
        """Carry the last step over as the first of the next rollout."""
        for buf in self.observations.values():
            buf[0].copy_(buf[-1])
        for buf in (self.hidden, self.prev_actions, self.masks):
            buf[0].copy_(buf[-1])
        self.step = 0

    def minibatches(self, num_minibatches: int, advantages: torch.Tensor,
                    generator: torch.Generator | None = None) -> Iterator[Minibatch]:
        """Split environments at random into ``num_minibatches`` groups of whole sequences."""
        if num_minibatches > self.num_envs:
            raise ValueError(f"{num_minibatches} minibatches need at least as many environments, have {self.num_envs}")
        perm = torch.randperm(self.num_envs, generator=generator).to(self.device)
        t = self.num_steps
        for idx in perm.chunk(num_minibatches):
            def seq(x: torch.Tensor) -> torch.Tensor:
                return x[:t, idx].flatten(0, 1)
            yield Minibatch(
                observations={k: seq(v) for k, v in self.observations.items()},
                hidden=self.hidden[0, idx],
                prev_actions=seq(self.prev_actions),
                masks=seq(self.masks),
                actions=seq(self.actions),
                old_log_probs=seq(self.log_probs),
                old_values=seq(self.values),
                returns=seq(self.returns),
                advantages=seq(advantages),
                num_envs=len(idx),
            )


@torch.no_grad()
def bootstrap_value(policy: ZSONPolicy, storage: RolloutStorage, augment=None) -> torch.Tensor:
    """(N,) critic value of the observation after the last stored step."""
    _, values, _ = policy(*storage.current(), augment=augment)
    return values


# --------------------------------------------------------------------------- distributed


def is_distributed() -> bool:
    return distrib.is_available() and distrib.is_initialized()


def broadcast_module(module: nn.Module, src: int = 0) -> None:
    """Copy parameters and buffers of rank ``src`` to every rank."""
    for tensor in list(module.parameters()) + list(module.buffers()):
        distrib.broadcast(tensor.data, src)


def all_reduce_gradients(params: list[nn.Parameter]) -> None:
    """Average gradients over ranks in one flat all-reduce (what DDP does)."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    distrib.all_reduce(flat)
    flat /= distrib.get_world_size()
    offset = 0
    for g in grads:
        g.copy_(flat[offset : offset + g.numel()].view_as(g))
        offset += g.numel()


# --------------------------------------------------------------------------- PPO


class PPO:
    """PPO with clipped ratio and value losses over a :class:`RolloutStorage`.

    ``augment`` (see :mod:`a2train.augment`) is passed to the policy in the update.
    """

    def __init__(self, policy: ZSONPolicy, cfg: PPOConfig, augment=None):
        self.policy, self.cfg, self.augment = policy, cfg, augment
        self.params = [p for p in policy.parameters() if p.requires_grad]
        self.critic_params = [p for p in policy.critic.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(self.params, lr=cfg.lr, eps=cfg.eps, weight_decay=cfg.weight_decay)
        if is_distributed():
            broadcast_module(policy)

    def update(self, storage: RolloutStorage, generator: torch.Generator | None = None,
               value_only: bool = False) -> dict[str, float]:
        """Run ``ppo_epochs × num_minibatches`` gradient steps; return mean losses and diagnostics.

        ``value_only``: the critic warm-up after imitation — only the critic head learns,
        from the value loss alone, so actor and shared trunk stay as they are."""
        cfg = self.cfg
        advantages = storage.advantages
        if cfg.normalize_advantage:
            advantages = (advantages - advantages.mean()) / (advantages.std() + cfg.advantage_eps)
        self.policy.train()
        totals = dict.fromkeys(("value_loss", "action_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm"), 0.0)
        count = 0
        for _ in range(cfg.ppo_epochs):
            for mb in storage.minibatches(cfg.num_minibatches, advantages, generator):
                ev = self.policy.evaluate_actions(mb.observations, mb.hidden, mb.prev_actions, mb.masks,
                                                  mb.actions, augment=self.augment)
                log_ratio = ev.log_probs - mb.old_log_probs
                ratio = torch.exp(log_ratio)
                surrogate = torch.min(ratio * mb.advantages,
                                      ratio.clamp(1 - cfg.clip_param, 1 + cfg.clip_param) * mb.advantages)
                action_loss = -surrogate.mean()
                if cfg.use_clipped_value_loss:
                    clipped = mb.old_values + (ev.values - mb.old_values).clamp(-cfg.clip_param, cfg.clip_param)
                    value_loss = 0.5 * torch.max((ev.values - mb.returns) ** 2, (clipped - mb.returns) ** 2).mean()
                else:
                    value_loss = 0.5 * ((ev.values - mb.returns) ** 2).mean()
                entropy = ev.entropy.mean()
                loss = cfg.value_loss_coef * value_loss
                if not value_only:
                    loss = loss + action_loss - cfg.entropy_coef * entropy
                params = self.critic_params if value_only else self.params

                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if value_only:  # Adam skips parameters without a gradient
                    critic = {id(p) for p in params}
                    for p in self.params:
                        if id(p) not in critic:
                            p.grad = None
                if is_distributed():
                    all_reduce_gradients(params)
                grad_norm = nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.optimizer.step()

                with torch.no_grad():
                    totals["value_loss"] += value_loss.item()
                    totals["action_loss"] += action_loss.item()
                    totals["entropy"] += entropy.item()
                    totals["approx_kl"] += ((ratio - 1) - log_ratio).mean().item()
                    totals["clip_fraction"] += ((ratio - 1).abs() > cfg.clip_param).float().mean().item()
                    totals["grad_norm"] += float(grad_norm)
                count += 1
        self.policy.eval()
        return {k: v / count for k, v in totals.items()}
