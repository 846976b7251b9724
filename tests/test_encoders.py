"""Pretrained visual encoders (`--visual-encoder`): EfficientNet-Lite0 written in our code
loads the published 296-tensor files strictly, classifies a photograph with the weights the
package ships, trains frozen or fine-tuned from the CLI, and comes back from its checkpoint
in `eval`; bad weight files are one clear error; frozen features are cached per frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from a2data.errors import InputError
from a2train.bc import bc_batch
from a2train.checkpoint import load_policy, read_checkpoint
from a2train.cli import main
from a2train.encoders import (IMAGENET_MEAN, IMAGENET_STD, EfficientNetLite0, FeatureCache, load_pretrained,
                              packaged_weights)
from a2train.env import EnvConfig, GoalConfig, NavEnv
from a2train.finetune import latest_checkpoint
from a2train.policy import PolicyConfig, ZSONPolicy
from dataset_fixtures import build_dataset

#: The tensor list of the published efficientnet-lite0 .pth (efficientnet_pytorch naming): a few of its 296.
PUBLISHED_SHAPES = {
    "_conv_stem.weight": (32, 3, 3, 3), "_bn0.num_batches_tracked": (),
    "_blocks.0._depthwise_conv.weight": (32, 1, 3, 3), "_blocks.0._project_conv.weight": (16, 32, 1, 1),
    "_blocks.1._expand_conv.weight": (96, 16, 1, 1), "_blocks.3._depthwise_conv.weight": (144, 1, 5, 5),
    "_blocks.11._project_conv.weight": (192, 672, 1, 1), "_blocks.15._project_conv.weight": (320, 1152, 1, 1),
    "_conv_head.weight": (1280, 320, 1, 1), "_bn1.running_var": (1280,), "_fc.weight": (1000, 1280),
}
#: ImageNet class 652, "military uniform": what EfficientNets see in matplotlib's portrait of Grace Hopper.
MILITARY_UNIFORM = 652


def random_lite0_file(path: Path, seed: int = 0) -> dict[str, torch.Tensor]:
    """A random-init EfficientNet-Lite0 state dict in the published naming, written to ``path``."""
    torch.manual_seed(seed)
    state = {k: v.clone() for k, v in EfficientNetLite0().state_dict().items()}
    for k, v in state.items():
        if "running_mean" in k:
            v.normal_(0, 0.1)
    torch.save(state, path)
    return state


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("encoders"), ["procedural:7"], ["goTo"], episodes=3)


@pytest.fixture(scope="module")
def weights(tmp_path_factory) -> tuple[Path, dict[str, torch.Tensor]]:
    path = tmp_path_factory.mktemp("weights") / "lite0.pth"
    return path, random_lite0_file(path)


def test_lite0_has_the_published_tensors_and_every_one_is_loaded(weights):
    path, state = weights
    assert len(state) == 296
    for key, shape in PUBLISHED_SHAPES.items():
        assert tuple(state[key].shape) == shape, key
    policy = ZSONPolicy(PolicyConfig.small(visual_encoder="efficientnet-lite0", goal_encoder="siamese"))
    assert load_pretrained(policy, path) == path
    backbone = policy.net.visual_encoder.backbone.state_dict()
    assert set(backbone) == set(state)
    assert all(torch.equal(backbone[k], state[k]) for k in state)


def test_a_file_that_does_not_fit_names_itself_and_the_tensors(weights, tmp_path):
    _, state = weights
    bad = dict(state)
    bad.pop("_blocks.3._bn1.weight")
    bad["_blocks.3._se_reduce.weight"] = torch.zeros(6, 144, 1, 1)  # EfficientNet-B0's squeeze-excitation, not Lite's
    bad["_conv_head.weight"] = torch.zeros(1280, 321, 1, 1)
    torch.save(bad, tmp_path / "b0.pth")
    policy = ZSONPolicy(PolicyConfig.small(visual_encoder="efficientnet-lite0", goal_encoder="siamese"))
    with pytest.raises(InputError) as error:
        load_pretrained(policy, tmp_path / "b0.pth")
    text = str(error.value)
    assert str(tmp_path / "b0.pth") in text
    assert "missing (1): _blocks.3._bn1.weight" in text and "unexpected (1): _blocks.3._se_reduce.weight" in text
    assert "_conv_head.weight: file (1280, 321, 1, 1) vs (1280, 320, 1, 1)" in text
    (tmp_path / "junk.pth").write_bytes(b"not a torch file")
    with pytest.raises(InputError, match="junk.pth: not a readable torch state dict"):
        load_pretrained(policy, tmp_path / "junk.pth")
    with pytest.raises(InputError, match="absent.pth: no such file"):
        load_pretrained(policy, tmp_path / "absent.pth")


def test_the_packaged_imagenet_weights_recognise_a_photograph():
    from PIL import Image
    import matplotlib

    path = packaged_weights("efficientnet-lite0")
    policy = ZSONPolicy(PolicyConfig.small(visual_encoder="efficientnet-lite0", goal_encoder="siamese"))
    load_pretrained(policy, None)
    backbone = policy.net.visual_encoder.backbone
    assert torch.equal(backbone._fc.weight, torch.load(path, weights_only=True)["_fc.weight"])
    image = Image.open(Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg").convert("RGB")
    side = min(image.size)
    image = image.crop(((image.width - side) // 2, (image.height - side) // 2,
                        (image.width + side) // 2, (image.height + side) // 2)).resize((224, 224))
    x = torch.from_numpy(np.array(image)).permute(2, 0, 1)[None].float() / 255
    x = (x - torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)) / torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    with torch.no_grad():
        assert int(backbone.logits(x).argmax()) == MILITARY_UNIFORM


def test_torchvision_resnet_weights_load_strictly(tmp_path):
    import torchvision

    torch.save(torchvision.models.resnet18(weights=None).state_dict(), tmp_path / "resnet18.pth")
    policy = ZSONPolicy(PolicyConfig.small(visual_encoder="resnet18", goal_encoder="siamese", freeze_encoder=True))
    load_pretrained(policy, tmp_path / "resnet18.pth")
    state = torch.load(tmp_path / "resnet18.pth", weights_only=True)
    assert set(policy.net.visual_encoder.backbone.state_dict()) == set(state)
    with pytest.raises(InputError, match="no weights come with a package"):
        load_pretrained(ZSONPolicy(PolicyConfig.small(visual_encoder="resnet50", goal_encoder="siamese")))
    with pytest.raises(InputError, match="not the resnet50 backbone"):
        load_pretrained(ZSONPolicy(PolicyConfig.small(visual_encoder="resnet50", goal_encoder="siamese")),
                        tmp_path / "resnet18.pth")
    with pytest.raises(ValueError, match="early_fusion"):
        PolicyConfig.small(visual_encoder="resnet18", goal_encoder="early_fusion")
    with pytest.raises(ValueError, match="freeze_encoder keeps pretrained weights"):
        PolicyConfig.small(freeze_encoder=True)


@pytest.mark.parametrize("frozen", [True, False])
def test_lite0_trains_from_the_cli_and_eval_rebuilds_it(dataset, weights, tmp_path, frozen):
    path, state = weights
    run = tmp_path / "run"
    argv = ["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--goal-source", "learned",
            "--visual-encoder", "efficientnet-lite0", "--visual-weights", str(path), "--total-steps", "40",
            "--bc-batch-episodes", "2", "--no-augment", "--no-progress", "--lr", "1e-3", "--out", str(run)]
    assert main([*argv, *(["--freeze-encoder"] if frozen else [])]) == 0
    ckpt = read_checkpoint(latest_checkpoint(run))
    assert ckpt.model_args.visual_encoder == "efficientnet-lite0" and ckpt.model_args.freeze_encoder == frozen
    assert ckpt.config["visual_weights"] == str(path)
    prefix = "net.visual_encoder.backbone."
    trained = {k[len(prefix):]: v for k, v in ckpt.state_dict.items() if k.startswith(prefix)}
    assert set(trained) == set(state)
    moved = [k for k in state if "running" not in k and not torch.equal(trained[k], state[k])]
    assert (not moved) if frozen else moved
    assert all(torch.equal(trained[k], state[k]) for k in state if "running" in k)  # ImageNet statistics kept
    # eval rebuilds the encoder from the checkpoint alone (no --visual-weights)
    report = tmp_path / "eval.json"
    assert main(["eval", "--data", str(dataset), "--checkpoint", str(run), "--episodes", "2", "--json", str(report)]) == 0
    assert json.loads(report.read_text())["actions"]["goTo"]["episodes"] == 2
    policy, _ = load_policy(run)
    assert policy.net.visual_encoder.frozen == frozen


def test_bad_encoder_flags_exit_2(dataset, weights, tmp_path, capsys):
    base = ["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--goal-source", "learned",
            "--no-progress", "--total-steps", "10"]
    assert main([*base, "--freeze-encoder", "--out", str(tmp_path / "a")]) == 2
    assert "--freeze-encoder keeps pretrained weights" in capsys.readouterr().err
    assert main([*base, "--visual-encoder", "efficientnet-lite0", "--visual-weights", str(tmp_path / "none.pth"),
                 "--out", str(tmp_path / "b")]) == 2
    assert "none.pth: no such file" in capsys.readouterr().err


def test_cached_and_uncached_frozen_features_give_the_same_loss(dataset, weights):
    path, _ = weights
    torch.manual_seed(0)
    policy = ZSONPolicy(PolicyConfig.small(visual_encoder="efficientnet-lite0", goal_encoder="siamese",
                                           freeze_encoder=True))
    load_pretrained(policy, path)
    policy.train()
    env = NavEnv(EnvConfig(dataset, "goTo", goal=GoalConfig(source="learned"), image_size=64))
    episodes = [env.expert_frames(k) for k in sorted(env.dataset.keys())[:2]]
    batch = bc_batch(episodes, 2.0, torch.device("cpu"))

    def loss() -> torch.Tensor:
        dist, _ = policy.imitate(batch.observations, policy.initial_hidden(2), batch.prev_actions, batch.masks)
        return -(dist.log_prob(batch.targets) * batch.weights).sum() / batch.weights.sum()

    plain = loss()
    cache = FeatureCache(policy.net.visual_encoder, 2**30)
    policy.net.feature_caches = {"visual_encoder": cache}
    first, again = loss(), loss()
    frames = len(torch.unique(batch.observations["rgb"].flatten(1), dim=0)) + 2  # the two goal images
    assert cache.misses == frames and cache.hits >= frames
    assert torch.allclose(first, plain, rtol=1e-5) and torch.equal(first, again)
    again.backward()  # the trainable layers behind the cache still learn
    assert policy.net.visual_encoder.compression[0].weight.grad is not None
    # bounded: a cache with room for three frames keeps three
    small = FeatureCache(policy.net.visual_encoder, 3 * cache.bytes // len(cache))
    policy.net.feature_caches = {"visual_encoder": small}
    assert torch.allclose(loss(), plain, rtol=1e-5) and len(small) == 3


def test_bc_with_the_feature_cache_trains_as_without_it(dataset, weights, tmp_path):
    path, _ = weights
    states = []
    for cache_mb in ("64", "0"):
        run = tmp_path / f"cache-{cache_mb}"
        assert main(["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--goal-source", "learned",
                     "--visual-encoder", "efficientnet-lite0", "--visual-weights", str(path), "--freeze-encoder",
                     "--feature-cache-mb", cache_mb, "--total-steps", "60", "--bc-batch-episodes", "2", "--no-augment",
                     "--no-progress", "--lr", "1e-3", "--out", str(run)]) == 0
        states.append(read_checkpoint(latest_checkpoint(run)).state_dict)
    assert all(torch.allclose(states[0][k].float(), states[1][k].float(), atol=1e-5) for k in states[0])


def test_freeze_encoder_applies_to_an_init_and_needs_a_pretrained_one(dataset, weights, tmp_path, capsys):
    path, _ = weights
    base = ["finetune", "--data", str(dataset), "--action", "goTo", "--algo", "bc", "--goal-source", "learned",
            "--total-steps", "20", "--bc-batch-episodes", "2", "--no-augment", "--no-progress"]
    assert main([*base, "--visual-encoder", "efficientnet-lite0", "--visual-weights", str(path),
                 "--out", str(tmp_path / "tuned")]) == 0
    assert main([*base, "--init", str(tmp_path / "tuned"), "--freeze-encoder", "--out", str(tmp_path / "frozen")]) == 0
    before, after = (read_checkpoint(latest_checkpoint(tmp_path / n)) for n in ("tuned", "frozen"))
    assert not before.model_args.freeze_encoder and after.model_args.freeze_encoder
    backbone = [k for k in before.state_dict if k.startswith("net.visual_encoder.backbone.")]
    assert all(torch.equal(before.state_dict[k], after.state_dict[k]) for k in backbone)
    assert main([*base, "--out", str(tmp_path / "learned")]) == 0
    capsys.readouterr()
    assert main([*base, "--init", str(tmp_path / "learned"), "--freeze-encoder", "--out", str(tmp_path / "x")]) == 2
    assert "nothing pretrained to freeze" in capsys.readouterr().err
    assert main([*base, "--init", str(tmp_path / "tuned"), "--visual-encoder", "efficientnet-lite0", "--visual-weights",
                 str(path), "--out", str(tmp_path / "y")]) == 2
    assert "is read for a new policy" in capsys.readouterr().err
