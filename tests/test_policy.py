"""ZSON policy: habitat/ZSON state-dict names, checkpoint round trips, recurrent
forward semantics, augmentation and the input normaliser."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from a2train.augment import AugmentConfig, ImageAugment, random_shift
from a2train.checkpoint import CheckpointError, load_policy, read_checkpoint, save_checkpoint
from a2train.policy import PolicyConfig, RunningMeanAndVar, ZSONPolicy

torch.set_num_threads(1)


def _obs(n: int, cfg: PolicyConfig, g: torch.Generator, size: int | None = None) -> dict[str, torch.Tensor]:
    s = size or cfg.image_size
    return {"rgb": torch.randint(0, 256, (n, s, s, 3), dtype=torch.uint8, generator=g),
            "goal": torch.randn(n, cfg.goal_dim, generator=g)}


@pytest.fixture(scope="module")
def zson_policy() -> ZSONPolicy:
    torch.manual_seed(0)
    return ZSONPolicy(PolicyConfig.zson()).eval()


@pytest.fixture
def small_cfg() -> PolicyConfig:
    return PolicyConfig.small(goal_dim=16, image_size=32)


def test_zson_names_and_shapes(zson_policy):
    sd = zson_policy.state_dict()
    expected = {
        "net.state_encoder.rnn.weight_ih_l0": (2048, 1568),
        "net.state_encoder.rnn.weight_hh_l0": (2048, 512),
        "net.state_encoder.rnn.weight_ih_l1": (2048, 512),
        "action_distribution.linear.weight": (4, 512),
        "action_distribution.linear.bias": (4,),
        "critic.fc.weight": (1, 512),
        "critic.fc.bias": (1,),
        "net.prev_action_embedding.weight": (5, 32),
        "net.policy_mlp.0.weight": (256, 2048),
        "net.policy_mlp.2.weight": (512, 256),
        "net.visual_encoder.compression.0.weight": (128, 1024, 3, 3),
        "net.visual_encoder.compression.1.weight": (128,),
        "net.visual_encoder.backbone.conv1.weight": (32, 3, 7, 7),
        "net.visual_encoder.backbone.bn1.weight": (32,),
        "net.visual_encoder.backbone.layer1.0.conv3.weight": (128, 32, 1, 1),
        "net.visual_encoder.backbone.layer1.0.downsample.0.weight": (128, 32, 1, 1),
        "net.visual_encoder.backbone.layer4.2.bn3.weight": (1024,),
        "net.visual_encoder.normalize._mean": (1, 3, 1, 1),
        "net.visual_encoder.normalize._var": (1, 3, 1, 1),
        "net.visual_encoder.normalize._count": (),
    }
    for key, shape in expected.items():
        assert tuple(sd[key].shape) == shape, key
    # ResNet-50: 3, 4, 6, 3 bottlenecks; GroupNorm with 16 groups everywhere in the backbone
    for stage, blocks in enumerate((3, 4, 6, 3), start=1):
        assert {int(m.group(1)) for k in sd if (m := re.match(rf"net\.visual_encoder\.backbone\.layer{stage}\.(\d+)\.", k))} == set(range(blocks))
    gns = [m for n, m in zson_policy.net.visual_encoder.backbone.named_modules() if isinstance(m, torch.nn.GroupNorm)]
    assert gns and all(m.num_groups == 16 for m in gns)
    assert zson_policy.net.visual_encoder.output_shape == (128, 4, 4)
    assert zson_policy.cfg.rnn_input_size == 1568


def test_habitat_style_zson_checkpoint_loads_strictly(zson_policy, tmp_path):
    sd = zson_policy.state_dict()
    path = tmp_path / "zson_habitat.pth"
    torch.save({"state_dict": {"actor_critic." + k: v.clone() for k, v in sd.items()},
                "config": {"RL": {"POLICY": {"name": "ZSONPolicy", "backbone": "resnet50"}}},
                "extra_state": {"step": 123}}, path)
    policy, ckpt = load_policy(path)  # no model_args: zson preset, strict key match
    assert ckpt.model_args is None and ckpt.config["RL"]["POLICY"]["name"] == "ZSONPolicy"
    loaded = policy.state_dict()
    assert loaded.keys() == sd.keys()
    assert all(torch.equal(loaded[k], sd[k]) for k in sd)

    g = torch.Generator().manual_seed(1)
    obs = _obs(2, policy.cfg, g)
    args = (obs, policy.initial_hidden(2), torch.zeros(2, dtype=torch.long), torch.zeros(2, dtype=torch.bool))
    policy.eval()
    with torch.no_grad():
        d0, v0, h0 = zson_policy(*args)
        d1, v1, h1 = policy(*args)
    assert torch.allclose(d0.logits, d1.logits) and torch.allclose(v0, v1) and torch.allclose(h0, h1)


def _to_habitat_resnet_layout(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Rename ZSON resnet_gn keys to habitat-baselines' resnet.py layout."""
    branch = {"conv1": "0", "bn1": "1", "conv2": "3", "bn2": "4", "conv3": "6", "bn3": "7"}
    out = {}
    for k, v in sd.items():
        k = k.replace("backbone.conv1.", "backbone.conv1.0.").replace("backbone.bn1.", "backbone.conv1.1.")
        k = re.sub(r"(layer\d+\.\d+\.)(conv\d|bn\d)\.", lambda m: f"{m.group(1)}convs.{branch[m.group(2)]}.", k)
        k = k.replace("visual_encoder.normalize.", "visual_encoder.running_mean_and_var.")
        out["actor_critic." + k] = v
    return out


def test_habitat_baselines_resnet_layout_is_translated(small_cfg, tmp_path):
    policy = ZSONPolicy(small_cfg)
    sd = policy.state_dict()
    habitat = _to_habitat_resnet_layout(sd)
    assert "actor_critic.net.visual_encoder.backbone.layer1.0.convs.3.weight" in habitat
    path = tmp_path / "habitat_layout.pth"
    torch.save({"state_dict": habitat, "config": None}, path)
    loaded, _ = load_policy(path, cfg=small_cfg)
    assert all(torch.equal(loaded.state_dict()[k], sd[k]) for k in sd)


def test_own_checkpoint_round_trip_is_atomic(small_cfg, tmp_path):
    policy = ZSONPolicy(small_cfg)
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3)
    policy(*(_obs(2, small_cfg, torch.Generator().manual_seed(0)), policy.initial_hidden(2),
             torch.zeros(2, dtype=torch.long), torch.ones(2, dtype=torch.bool)))[1].sum().backward()
    opt.step()
    path = save_checkpoint(tmp_path / "ckpt" / "latest.pt", policy, config={"run": "smoke"}, optimizer=opt, step=4096, update=2)
    assert sorted(p.name for p in path.parent.iterdir()) == ["latest.pt"]  # no temporary left behind
    raw = torch.load(path, weights_only=False)
    assert {"state_dict", "config", "model_args", "optimizer", "step", "update"} <= raw.keys()
    assert all(k.startswith("actor_critic.") for k in raw["state_dict"])
    loaded, ckpt = load_policy(path)
    assert ckpt.model_args == small_cfg and ckpt.step == 4096 and ckpt.update == 2 and ckpt.config == {"run": "smoke"}
    assert all(torch.equal(loaded.state_dict()[k], v) for k, v in policy.state_dict().items())
    opt2 = torch.optim.Adam(loaded.parameters(), lr=1e-3)
    opt2.load_state_dict(ckpt.optimizer)
    assert opt2.state_dict()["state"].keys() == opt.state_dict()["state"].keys()


def test_mismatched_checkpoint_names_every_problem(small_cfg, tmp_path):
    path = save_checkpoint(tmp_path / "small.pt", ZSONPolicy(small_cfg))
    with pytest.raises(CheckpointError, match="shape mismatch"):
        load_policy(path, cfg=PolicyConfig.small(goal_dim=32, image_size=32))
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="bad.pt"):
        read_checkpoint(bad)
    with pytest.raises(CheckpointError, match="no such"):
        read_checkpoint(tmp_path / "missing.pt")


def test_step_shapes_and_rollout_matches_stepwise(small_cfg):
    torch.manual_seed(0)
    policy = ZSONPolicy(small_cfg).eval()
    g = torch.Generator().manual_seed(3)
    t, n = 6, 3
    obs = [_obs(n, small_cfg, g, size=48) for _ in range(t)]  # 48 px: exercises the resize
    masks = torch.ones(t, n, dtype=torch.bool)
    masks[0] = False
    masks[3, 1] = False  # env 1 starts a new episode at t = 3
    actions = torch.randint(0, 4, (t, n), generator=g)
    prev = torch.cat([torch.zeros(1, n, dtype=torch.long), actions[:-1]])
    h0 = torch.randn(n, small_cfg.num_recurrent_layers, small_cfg.hidden_size, generator=g)

    hidden, step_logp, step_values = h0, [], []
    for i in range(t):
        dist, values, hidden = policy(obs[i], hidden, prev[i], masks[i])
        assert dist.logits.shape == (n, 4) and values.shape == (n,)
        assert hidden.shape == (n, small_cfg.num_recurrent_layers, small_cfg.hidden_size) == (3, 4, 128)
        step_logp.append(dist.log_prob(actions[i]))
        step_values.append(values)
    flat = {k: torch.cat([o[k] for o in obs]) for k in obs[0]}
    ev = policy.evaluate_actions(flat, h0, prev.flatten(), masks.flatten(), actions.flatten())
    assert ev.values.shape == ev.log_probs.shape == ev.entropy.shape == (t * n,)
    torch.testing.assert_close(ev.log_probs, torch.cat(step_logp), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(ev.values, torch.cat(step_values), rtol=1e-5, atol=1e-5)

    act = policy.act(obs[0], h0, prev[0], masks[0], generator=torch.Generator().manual_seed(0))
    assert act.actions.dtype == torch.long and act.actions.shape == (n,) and act.hidden.shape == h0.shape
    assert torch.equal(policy.act(obs[0], h0, prev[0], masks[0], deterministic=True).actions,
                       policy.act(obs[0], h0, prev[0], masks[0], deterministic=True).actions)


def test_mask_resets_state_and_goal_is_normalised(small_cfg):
    torch.manual_seed(0)
    policy = ZSONPolicy(small_cfg).eval()
    g = torch.Generator().manual_seed(5)
    obs = _obs(2, small_cfg, g)
    start = torch.zeros(2, dtype=torch.bool)
    prev = torch.tensor([1, 2])
    with torch.no_grad():
        a = policy(obs, torch.randn(2, 4, 128, generator=g), prev, start)
        b = policy(obs, torch.randn(2, 4, 128, generator=g), torch.tensor([3, 0]), start)
        scaled = policy({"rgb": obs["rgb"], "goal": 7.5 * obs["goal"]}, torch.zeros(2, 4, 128), prev, start)
    # at an episode start neither the old state nor the previous action matters
    torch.testing.assert_close(a[0].logits, b[0].logits)
    torch.testing.assert_close(a[2], b[2])
    torch.testing.assert_close(scaled[0].logits, a[0].logits, rtol=1e-5, atol=1e-6)


def test_running_mean_and_var_tracks_pooled_statistics():
    norm = RunningMeanAndVar(3, initial_count=1.0).train()
    g = torch.Generator().manual_seed(0)
    batches = [torch.rand(4, 3, 5, 5, generator=g) * 3 + 2 for _ in range(3)]
    for x in batches:
        out = norm(x)
    # the initial (mean 0, var 1, count 1) prior is one pseudo-sample per channel
    per_channel = torch.cat([x.transpose(0, 1).reshape(3, 4, -1).mean(-1) for x in batches], dim=1)  # (3, 12) image means
    assert float(norm._count) == 13
    mean = norm._mean.flatten()
    assert torch.all((mean > 1.5) & (mean < 3.5))
    torch.testing.assert_close(mean, per_channel.sum(1) / 13, rtol=1e-4, atol=1e-4)
    norm.eval()
    before = norm._mean.clone()
    norm(batches[0])
    assert torch.equal(before, norm._mean) and out.shape == batches[-1].shape


def test_augment_is_seeded_grouped_and_in_range():
    g = torch.Generator().manual_seed(0)
    images = torch.rand(6, 3, 20, 20, generator=g)
    cfg = AugmentConfig(shift_pad=0)
    a = ImageAugment(cfg, torch.Generator().manual_seed(42))(images, num_groups=3)
    b = ImageAugment(cfg, torch.Generator().manual_seed(42))(images, num_groups=3)
    c = ImageAugment(cfg, torch.Generator().manual_seed(43))(images, num_groups=3)
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert a.min() >= 0 and a.max() <= 1 and a.shape == images.shape
    # rows 0 and 3 share group 0: the same jitter applied to the same image gives the same result
    same = torch.cat([images[:3], images[:3]])
    d = ImageAugment(cfg, torch.Generator().manual_seed(1))(same, num_groups=3)
    torch.testing.assert_close(d[:3], d[3:])
    assert not torch.allclose(d[0], d[1])
    with pytest.raises(ValueError, match="groups"):
        ImageAugment(cfg, torch.Generator())(images, num_groups=4)


def test_random_shift_moves_content_by_offset():
    x = torch.arange(2 * 1 * 8 * 8, dtype=torch.float32).view(2, 1, 8, 8)
    offsets = torch.tensor([[2, 2], [0, 4]])  # pad 2: first unchanged, second moved down 2 and left 2
    y = random_shift(x, offsets, pad=2)
    assert torch.equal(y[0], x[0])
    assert torch.equal(y[1, :, 2:, :-2], x[1, :, :-2, 2:])
    assert torch.equal(y[1, :, 0], y[1, :, 2])  # replicated border
    np.testing.assert_array_equal(random_shift(x, offsets, pad=0).numpy(), x.numpy())


def test_habitat_config_object_without_habitat_installed(small_cfg, tmp_path, monkeypatch):
    """habitat pickles its yacs Config; the file must load where habitat is absent."""
    import sys
    import types

    fake = types.ModuleType("habitat_config_standin")

    class Config(dict):
        pass

    Config.__module__, Config.__qualname__ = fake.__name__, "Config"
    fake.Config = Config
    monkeypatch.setitem(sys.modules, fake.__name__, fake)
    policy = ZSONPolicy(small_cfg)
    path = tmp_path / "with_config_object.pth"
    torch.save({"state_dict": {"actor_critic." + k: v for k, v in policy.state_dict().items()},
                "config": Config(RL=Config(POLICY=Config(name="ZSONPolicy")))}, path)
    monkeypatch.delitem(sys.modules, fake.__name__)
    loaded, ckpt = load_policy(path, cfg=small_cfg)
    assert ckpt.config["RL"]["POLICY"]["name"] == "ZSONPolicy"
    assert all(torch.equal(loaded.state_dict()[k], v) for k, v in policy.state_dict().items())


@pytest.mark.parametrize("encoder", ["siamese", "separate", "early_fusion"])
def test_learned_goal_encoder_rollout_matches_stepwise_and_trains_end_to_end(encoder):
    """Goal images encoded once per run of equal rows give the step-by-step result, and
    the loss reaches the goal tower (shared with the observation's when siamese; the
    observation's first layer, which sees the goal channels, with early fusion)."""
    cfg = PolicyConfig.small(image_size=32, goal_encoder=encoder)
    goal_width = 0 if encoder == "early_fusion" else cfg.hidden_size
    assert cfg.goal_image and cfg.rnn_input_size == cfg.hidden_size + goal_width + cfg.action_embedding_dim
    torch.manual_seed(0)
    policy = ZSONPolicy(cfg).eval()
    names = set(policy.state_dict())
    assert any(k.startswith("net.goal_visual_encoder.") for k in names) == (encoder == "separate")
    g = torch.Generator().manual_seed(1)
    t, n = 5, 2
    rgb = torch.randint(0, 256, (t, n, 32, 32, 3), dtype=torch.uint8, generator=g)
    goals = torch.randint(0, 256, (3, 32, 32, 3), dtype=torch.uint8, generator=g)
    # env 0 keeps goal 0; env 1 switches from goal 1 to goal 2 at t = 2 (a new episode)
    goal = torch.stack([goals[[0, 1]], goals[[0, 1]], goals[[0, 2]], goals[[0, 2]], goals[[0, 2]]])
    masks = torch.ones(t, n, dtype=torch.bool)
    masks[0] = False
    masks[2, 1] = False
    prev = torch.randint(0, 4, (t, n), generator=g)
    hidden, step_logits = policy.initial_hidden(n), []
    with torch.no_grad():
        for i in range(t):
            dist, _, hidden = policy({"rgb": rgb[i], "goal": goal[i]}, hidden, prev[i], masks[i])
            step_logits.append(dist.logits)
        flat = {"rgb": rgb.flatten(0, 1), "goal": goal.flatten(0, 1)}
        dist, _, _ = policy(flat, policy.initial_hidden(n), prev.flatten(), masks.flatten())
    torch.testing.assert_close(dist.logits, torch.cat(step_logits), rtol=1e-5, atol=1e-5)
    # different goal images give different goal features (or, fused, different actions)
    if encoder == "early_fusion":
        assert policy.net.visual_encoder.backbone.conv1.weight.shape[1] == 6
        with torch.no_grad():
            swapped = policy({"rgb": rgb[0], "goal": goal[0].flip(0)}, policy.initial_hidden(n), prev[0], masks[0])[0]
        assert not torch.allclose(swapped.logits, step_logits[0])
    else:
        features = policy.net.encode_goal(goals, 3)
        assert features.shape == (3, cfg.hidden_size) and not torch.allclose(features[0], features[1])

    policy.train()
    dist, _, _ = policy(flat, policy.initial_hidden(n), prev.flatten(), masks.flatten())
    dist.log_prob(prev.flatten()).sum().backward()
    tower = policy.net.goal_visual_encoder if encoder == "separate" else policy.net.visual_encoder
    grad = tower.backbone.conv1.weight.grad
    assert (grad[:, 3:] if encoder == "early_fusion" else grad).abs().sum() > 0
    with pytest.raises(ValueError, match="goal"):
        policy.net.encode_goal(torch.randn(2, 16), 2)


def test_goal_mismatch_messages():
    from a2train.goals import GoalKind, GoalSpec
    from a2train.policy import goal_mismatch, goal_overrides

    images, poses = GoalSpec(GoalKind.IMAGE), GoalSpec(GoalKind.POSE)
    learned = PolicyConfig.small(**goal_overrides(images, "siamese"))
    clip = PolicyConfig.small(**goal_overrides(GoalSpec.embedding(512)))
    assert clip.goal_dim == 512 and not clip.goal_image and learned.goal_image
    assert goal_mismatch(learned, images) is None and goal_mismatch(clip, GoalSpec.embedding(512)) is None
    assert "--goal-source learned" in goal_mismatch(learned, GoalSpec.embedding(512))
    assert "goal images" in goal_mismatch(clip, images)
    assert "384-d" in goal_mismatch(clip, GoalSpec.embedding(384))
    assert "probe navigators" in goal_mismatch(clip, poses) and "probe navigators" in goal_mismatch(learned, poses)
    with pytest.raises(ValueError, match="probe navigators"):
        goal_overrides(poses)
    # one kind, and a width exactly with embeddings
    for bad in ((GoalKind.EMBEDDING, None), (GoalKind.IMAGE, 512), (GoalKind.POSE, 3), (GoalKind.EMBEDDING, 0)):
        with pytest.raises(ValueError):
            GoalSpec(*bad)
    with pytest.raises(TypeError):
        GoalSpec("image")
    with pytest.raises(ValueError, match="goal_encoder"):
        PolicyConfig.small(goal_encoder="clip")


@pytest.mark.parametrize("encoder", ["siamese", "separate"])
def test_stepping_reencodes_only_changed_goals(encoder):
    """In eval mode a step re-encodes only the goal images that changed since the last step;
    the actions' distributions are those of encoding every goal anew, and train() or new
    weights drop what was kept."""
    torch.manual_seed(0)
    cfg = PolicyConfig.small(image_size=32, goal_encoder=encoder)
    policy, other = ZSONPolicy(cfg).eval(), ZSONPolicy(cfg).eval()
    n, steps = 3, 5
    rgb = torch.randint(0, 256, (steps, n, 32, 32, 3), dtype=torch.uint8)
    goals = torch.randint(0, 256, (steps, n, 32, 32, 3), dtype=torch.uint8)
    goals[1:] = goals[0]
    goals[3:, 1] = torch.randint(0, 256, (32, 32, 3), dtype=torch.uint8)  # env 1's next episode
    encoded = []
    original = policy.net._goal_features

    def counting(goal, k):
        encoded.append(k)
        return original(goal, k)

    policy.net._goal_features = counting
    hidden, fresh = policy.initial_hidden(n), policy.initial_hidden(n)
    prev, masks = torch.zeros(n, dtype=torch.long), torch.ones(n, dtype=torch.bool)
    per_step = []
    for t in range(steps):
        obs = {"rgb": rgb[t], "goal": goals[t]}
        encoded.clear()
        step = policy.act(obs, hidden, prev, masks, deterministic=True)
        per_step.append(sum(encoded))
        kept = policy.net._goal_cache
        policy.net._goal_cache = None  # the same step with every goal encoded anew
        again = policy.act(obs, fresh, prev, masks, deterministic=True)
        policy.net._goal_cache = kept
        assert torch.allclose(step.log_probs, again.log_probs, atol=1e-6)
        assert torch.allclose(step.hidden, again.hidden, atol=1e-6)
        hidden, fresh = step.hidden, again.hidden
    assert per_step == [n, 0, 0, 1, 0]  # the first step encodes all; then only env 1's new goal
    assert policy.net._goal_cache is not None
    policy.train()
    assert policy.net._goal_cache is None
    policy.eval()
    obs = {"rgb": rgb[0], "goal": goals[0]}
    policy.act(obs, policy.initial_hidden(n), prev, masks)
    policy.load_state_dict(other.state_dict())  # in eval mode: what was kept belongs to other weights
    mine = policy.act(obs, policy.initial_hidden(n), prev, masks, deterministic=True)
    theirs = other.act(obs, other.initial_hidden(n), prev, masks, deterministic=True)
    assert torch.allclose(mine.log_probs, theirs.log_probs, atol=1e-6)


def test_preprocess_rgb_resizes_as_torchvision_resize_and_center_crop():
    """torchvision truncates the long side (480×640 → 128×170, not 171), and ZSON's
    ResizeTransform uses it; the crop then matches to float precision."""
    import torch
    from torchvision.transforms import functional as TF

    from a2train.policy import preprocess_rgb

    generator = torch.Generator().manual_seed(0)
    for h, w in ((480, 640), (640, 480), (100, 333)):
        rgb = torch.randint(0, 256, (1, h, w, 3), dtype=torch.uint8, generator=generator)
        x = rgb.permute(0, 3, 1, 2).float() / 255.0
        expected = TF.center_crop(TF.resize(x, 128, antialias=True), [128, 128])
        assert torch.allclose(preprocess_rgb(rgb, 128), expected, atol=1e-5), (h, w)
