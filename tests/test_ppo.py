"""GAE, rollout storage and the PPO / DD-PPO update on a goal-conditioned bandit."""

from __future__ import annotations

import os
import socket
from dataclasses import replace

import pytest
import torch
import torch.multiprocessing as mp

from a2train.augment import AugmentConfig, ImageAugment
from a2train.policy import PolicyConfig, ZSONPolicy
from a2train.ppo import PPO, PPOConfig, RolloutStorage, bootstrap_value, gae

torch.set_num_threads(1)

CFG = PolicyConfig.small(goal_dim=8, image_size=32, hidden_size=32, mlp_hidden=32, compressed_size=64, rnn_layers=1)
N_ENVS, IMAGE = 8, (32, 32, 3)
#: goal k rewards action REWARDED[k]
REWARDED = torch.tensor([2, 3])


def test_gae_matches_hand_computation():
    rewards = torch.tensor([[1.0, 0.0], [0.0, 2.0], [3.0, 1.0]])
    values = torch.tensor([[0.5, 1.0], [0.2, 0.4], [0.1, 0.3], [0.7, 0.6]])
    masks = torch.tensor([[0, 0], [1, 1], [0, 1], [1, 1]], dtype=torch.bool)  # env 0's episode ends after t = 1
    adv = gae(rewards, values, masks, gamma=0.9, tau=0.5)
    # env 0: δ2 = 3 + .9·.7 − .1 = 3.53; δ1 = 0 − .2 (terminal) ; δ0 = 1 + .9·.2 − .5 = .68, A0 = .68 + .45·(−.2)
    # env 1: δ2 = 1 + .9·.6 − .3 = 1.24; δ1 = 2 + .9·.3 − .4 = 1.87, A1 = 1.87 + .45·1.24; δ0 = .9·.4 − 1, A0 = −.64 + .45·A1
    expected = torch.tensor([[0.59, -0.64 + 0.45 * 2.428], [-0.2, 2.428], [3.53, 1.24]])
    torch.testing.assert_close(adv, expected)
    # γ = λ = 1: advantage + value is the undiscounted return to the episode end (or bootstrap)
    ret = gae(rewards, values, masks, 1.0, 1.0) + values[:-1]
    torch.testing.assert_close(ret[:, 0], torch.tensor([1.0, 0.0, 3.7]))
    torch.testing.assert_close(ret[:, 1], torch.tensor([3.6, 3.6, 1.6]))


def _bandit_obs(goal_ids: torch.Tensor, g: torch.Generator) -> dict[str, torch.Tensor]:
    n = goal_ids.numel()
    goal = torch.nn.functional.one_hot(goal_ids, CFG.goal_dim).float()
    return {"rgb": torch.randint(0, 256, (n, *IMAGE), dtype=torch.uint8, generator=g), "goal": goal}


def _collect(policy: ZSONPolicy, storage: RolloutStorage, goal_ids: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    """One-step episodes: reward 1 for the goal's action. Returns the next goal ids."""
    policy.eval()
    for _ in range(storage.num_steps):
        step = policy.act(*storage.current(), generator=g)
        rewards = (step.actions == REWARDED[goal_ids]).float()
        goal_ids = torch.randint(0, 2, (storage.num_envs,), generator=g)
        storage.insert(_bandit_obs(goal_ids, g), step, rewards, torch.ones(storage.num_envs, dtype=torch.bool))
    return goal_ids


def _p_correct(policy: ZSONPolicy, g: torch.Generator) -> float:
    goal_ids = torch.arange(16) % 2
    with torch.no_grad():
        dist, _, _ = policy.eval()(_bandit_obs(goal_ids, g), policy.initial_hidden(16),
                                   torch.zeros(16, dtype=torch.long), torch.zeros(16, dtype=torch.bool))
    return float(dist.probs[torch.arange(16), REWARDED[goal_ids]].mean())


def _train(policy: ZSONPolicy, cfg: PPOConfig, updates: int, seed: int, augment=None) -> list[dict]:
    g = torch.Generator().manual_seed(seed)
    ppo = PPO(policy, cfg, augment=augment)
    storage = RolloutStorage.for_policy(policy, cfg.num_steps, N_ENVS, IMAGE)
    goal_ids = torch.randint(0, 2, (N_ENVS,), generator=g)
    storage.reset(_bandit_obs(goal_ids, g))
    stats = []
    for _ in range(updates):
        goal_ids = _collect(policy, storage, goal_ids, g)
        storage.compute_returns(bootstrap_value(policy, storage), cfg.gamma, cfg.tau)
        stats.append(ppo.update(storage, generator=g) | {"reward": float(storage.rewards.mean())})
        storage.after_update()
    return stats


def test_storage_layout_and_minibatches():
    torch.manual_seed(0)
    policy = ZSONPolicy(CFG)
    g = torch.Generator().manual_seed(0)
    storage = RolloutStorage.for_policy(policy, num_steps=4, num_envs=N_ENVS, image_shape=IMAGE)
    goal_ids = torch.zeros(N_ENVS, dtype=torch.long)
    storage.reset(_bandit_obs(goal_ids, g))
    assert not storage.masks[0].any() and storage.step == 0
    _collect(policy, storage, goal_ids, g)
    assert storage.step == 4
    assert torch.equal(storage.prev_actions[1:], storage.actions)  # previous action of step t+1 is action t
    assert not storage.masks[1:].any()  # every episode lasts one step
    with pytest.raises(RuntimeError, match="full"):
        storage.insert(_bandit_obs(goal_ids, g), policy.act(*storage.current()), torch.zeros(N_ENVS), torch.zeros(N_ENVS))
    storage.compute_returns(torch.zeros(N_ENVS), 0.99, 0.95)
    torch.testing.assert_close(storage.returns, storage.rewards)  # one-step episodes: return = reward
    seen = []
    for mb in storage.minibatches(2, storage.advantages, torch.Generator().manual_seed(1)):
        assert mb.num_envs == 4 and mb.hidden.shape == (4, CFG.num_recurrent_layers, CFG.hidden_size)
        assert mb.observations["rgb"].shape == (16, *IMAGE) and mb.actions.shape == mb.masks.shape == (16,)
        seen.append(mb.actions.view(4, 4))
    assert sorted(torch.cat(seen, 1).T.tolist()) == sorted(storage.actions.T.tolist())  # envs split, none lost
    last = storage.observations["goal"][-1].clone()
    storage.after_update()
    assert storage.step == 0 and torch.equal(storage.observations["goal"][0], last)


def test_ppo_moves_policy_to_rewarded_action():
    torch.manual_seed(0)
    policy = ZSONPolicy(CFG)
    before = _p_correct(policy, torch.Generator().manual_seed(7))
    cfg = PPOConfig(num_steps=8, lr=5e-3)  # the toy problem tolerates a larger step
    stats = _train(policy, cfg, updates=25, seed=0)
    after = _p_correct(policy, torch.Generator().manual_seed(7))
    assert before < 0.35  # near-uniform start over 4 actions
    assert after > 0.7, (before, after)
    assert sum(s["reward"] for s in stats[-5:]) / 5 > sum(s["reward"] for s in stats[:5]) / 5
    assert all(set(s) >= {"value_loss", "action_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm"} for s in stats)


def test_update_with_augmentation_and_defaults_runs():
    torch.manual_seed(1)
    policy = ZSONPolicy(CFG)
    augment = ImageAugment(AugmentConfig(), torch.Generator().manual_seed(0))
    params = [p.detach().clone() for p in policy.parameters()]
    stats = _train(policy, replace(PPOConfig(), num_steps=4), updates=1, seed=1, augment=augment)
    moved = max(float((p.detach() - q).abs().max()) for p, q in zip(policy.parameters(), params))
    assert moved > 0 and all(torch.isfinite(torch.tensor(list(stats[0].values()))))
    assert stats[0]["grad_norm"] > 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddppo_worker(rank: int, world: int, port: int, out_dir: str) -> None:
    import torch.distributed as dist

    torch.set_num_threads(1)
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        torch.manual_seed(100 + rank)  # different initial weights per rank: PPO must broadcast rank 0's
        policy = ZSONPolicy(CFG)
        init = torch.cat([p.detach().flatten() for p in policy.parameters()])
        _train(policy, PPOConfig(num_steps=4), updates=2, seed=rank)  # different rollouts per rank
        final = torch.cat([p.detach().flatten() for p in policy.parameters()] + [b.flatten() for b in policy.buffers()])
        torch.save({"init": init, "final": final}, os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


def test_ddppo_ranks_stay_in_sync(tmp_path):
    # fork: the children reuse the imported torch instead of re-importing it (seconds per rank)
    mp.start_processes(_ddppo_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True, start_method="fork")
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    assert not torch.equal(r0["init"], r1["init"])  # they did start apart
    torch.testing.assert_close(r0["final"], r1["final"], rtol=0, atol=1e-6)
    assert not torch.allclose(r0["final"][: r0["init"].numel()], r0["init"])
