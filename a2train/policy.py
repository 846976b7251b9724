"""The ZSON image-goal navigator: a GroupNorm ResNet on RGB, a CLIP goal embedding,
the previous action, a recurrent state encoder and linear actor/critic heads.

Module names follow ZSON's ``ZSONPolicy`` (itself a habitat-baselines ``Policy``) so
that ``policy.state_dict()`` keys are those of a published ZSON checkpoint with the
``actor_critic.`` prefix removed::

    net.visual_encoder.normalize._mean / _var / _count     RunningMeanAndVar buffers
    net.visual_encoder.backbone.conv1 / bn1                stem (7×7 conv, GroupNorm)
    net.visual_encoder.backbone.layer{1..4}.{i}.conv{1,2,3} / bn{1,2,3} / downsample.{0,1}
    net.visual_encoder.compression.{0,1}                   3×3 conv to 2048 values, GroupNorm(1)
    net.policy_mlp.{0,2}                                   Linear 2048→256, ReLU, Linear 256→512
    net.prev_action_embedding                              Embedding(5, 32), 0 = episode start
    net.state_encoder.rnn.{weight,bias}_{ih,hh}_l{0,1}     LSTM(1568 → 512, 2 layers)
    action_distribution.linear                             Linear(512, 4)
    critic.fc                                              Linear(512, 1)

(ZSON's backbone is ``zson/models/resnet_gn.py``, a torchvision-layout ResNet with
GroupNorm; :mod:`a2train.checkpoint` also translates habitat-baselines' own
``resnet.py`` layout, ``conv1.0``/``layerN.i.convs.k``, and the
``running_mean_and_var`` name into these keys.)

Tensors move as habitat lays them out: a rollout of ``T`` steps over ``N``
environments is flattened time-major to ``T·N`` rows; recurrent state is
``(N, L, hidden)`` with ``L = layers`` for a GRU and ``2·layers`` for an LSTM
(``h`` of every layer, then ``c``); ``masks`` is False at the first step of an
episode, which zeroes the recurrent state and feeds the start action token.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import distributed as distrib
from torch import nn

from a2data.jsontypes import config_from_json, to_json
from a2train.goals import GoalKind, GoalSpec

#: Observation keys the policy reads.
RGB_KEY, GOAL_KEY = "rgb", "goal"

BLOCKS = ("bottleneck", "basic")
RNN_TYPES = ("LSTM", "GRU")
#: How the goal observation becomes the goal feature: a given embedding (CLIP), a goal
#: image through the observation's own visual tower (siamese) or a tower of its own, or
#: the goal image stacked with the observation as extra input channels (early fusion).
GOAL_ENCODERS = ("embedding", "siamese", "separate", "early_fusion")
#: The encoders that learn from goal images.
LEARNED_GOAL_ENCODERS = GOAL_ENCODERS[1:]
#: Outputs of the goal-pose head: forward, right (scaled metres), sin and cos of the relative heading.
GOAL_POSE_SIZE = 4
#: Output stride of the backbone: stem conv 2, max-pool 2, stages 2-4 each 2.
BACKBONE_STRIDE = 32
#: Floor on the running variance before dividing by its square root (habitat's value).
MIN_RUNNING_VAR = 1e-2


MAX_WIDTH = 65_536
"""Largest width (channels, features, image side) a policy config may ask for."""
MAX_DEPTH = 64
"""Most blocks per backbone stage and recurrent layers."""
MAX_PARAMETERS = 2_000_000_000
"""Most parameters a policy may have (ZSON's has about 40 M)."""


@dataclass(frozen=True)
class PolicyConfig:
    """Architecture of :class:`ZSONPolicy`; :meth:`zson` gives the published numbers."""

    block: str = "bottleneck"
    """Residual block of the backbone: ``"bottleneck"`` (ResNet-50) or ``"basic"`` (ResNet-18)."""
    layers: tuple[int, ...] = (3, 4, 6, 3)
    """Blocks per stage (four stages, each halving resolution after the first)."""
    base_planes: int = 32
    """Width of the stem and first stage; stage k has ``base_planes·2^k`` planes."""
    ngroups: int = 16
    """GroupNorm groups in the backbone (ZSON: ``base_planes // 2``)."""
    image_size: int = 128
    """Side (px) the RGB observation is resized and centre-cropped to before the backbone."""
    compressed_size: int = 2048
    """Flat size of the compression conv output (channels·s², s = image_size/32)."""
    normalize_input: bool = True
    """Put a running mean/var normaliser in front of the backbone."""
    mlp_hidden: int = 256
    """Hidden width of the visual MLP (ZSON: hidden_size // 2)."""
    hidden_size: int = 512
    """Visual feature width and recurrent state width."""
    goal_dim: int = 1024
    """Goal embedding width (CLIP RN50 image embedding: 1024); read only with ``goal_encoder="embedding"``."""
    goal_encoder: str = "embedding"
    """``"embedding"``: the goal observation is a (goal_dim,) embedding (CLIP), L2-normalised;
    ``"siamese"``: it is a goal image (H, W, 3) uint8 encoded by the observation's visual
    encoder and MLP (shared weights, the ImageNav baseline); ``"separate"``: a goal image
    through a visual encoder and MLP of its own (both give ``hidden_size``-wide goal features);
    ``"early_fusion"``: the goal image is stacked with the observation as three more input
    channels of the visual encoder (FGPrompt's early fusion), so the two are compared from
    the first layer on and there is no separate goal feature."""
    action_embedding_dim: int = 32
    """Width of the previous-action embedding."""
    num_actions: int = 4
    """Discrete actions (STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT)."""
    rnn_type: str = "LSTM"
    """Recurrent cell: ``"LSTM"`` or ``"GRU"``."""
    rnn_layers: int = 2
    """Stacked recurrent layers."""
    actor_init_gain: float = 0.01
    """Orthogonal-init gain of the actor head (habitat ``CategoricalNet``): near-uniform start."""
    goal_pose_head: bool = False
    """Add ``goal_pose``, a linear head from the recurrent features to the goal's pose in the
    agent's frame (:func:`a2train.env.goal_pose_targets`), trained as an auxiliary loss by
    imitation (``--goal-pose-weight``); acting never reads it."""

    def __post_init__(self) -> None:
        problems = []
        if self.block not in BLOCKS:
            problems.append(f"block must be one of {BLOCKS}, got {self.block!r}")
        if self.goal_encoder not in GOAL_ENCODERS:
            problems.append(f"goal_encoder must be one of {GOAL_ENCODERS}, got {self.goal_encoder!r}")
        if self.rnn_type not in RNN_TYPES:
            problems.append(f"rnn_type must be one of {RNN_TYPES}, got {self.rnn_type!r}")
        if len(self.layers) != 4 or min(self.layers) < 1:
            problems.append(f"layers must be four positive block counts, got {self.layers}")
        spatial = self.image_size // BACKBONE_STRIDE
        if self.image_size % BACKBONE_STRIDE or spatial < 1:
            problems.append(f"image_size must be a positive multiple of {BACKBONE_STRIDE}, got {self.image_size}")
        elif self.compressed_size % (spatial * spatial):
            problems.append(f"compressed_size {self.compressed_size} is not a multiple of {spatial}² (image_size/32 squared)")
        if self.base_planes % self.ngroups:
            problems.append(f"base_planes {self.base_planes} is not divisible by ngroups {self.ngroups}")
        for name in ("mlp_hidden", "hidden_size", "goal_dim", "action_embedding_dim", "num_actions", "rnn_layers",
                     "base_planes", "ngroups", "compressed_size", "image_size"):
            if not 1 <= getattr(self, name) <= MAX_WIDTH:
                problems.append(f"{name} must be in 1..{MAX_WIDTH}, got {getattr(self, name)}")
        if self.rnn_layers > MAX_DEPTH or max(self.layers, default=0) > MAX_DEPTH:
            problems.append(f"rnn_layers and layers must be at most {MAX_DEPTH}, got {self.rnn_layers} and {self.layers}")
        if not problems and self.parameter_estimate() > MAX_PARAMETERS:
            problems.append(f"about {self.parameter_estimate():,} parameters, more than the {MAX_PARAMETERS:,} a "
                            f"policy may have (a config asking for a tensor of hundreds of GB)")
        if problems:
            raise ValueError("invalid PolicyConfig: " + "; ".join(problems))

    def parameter_estimate(self) -> int:
        """A rough upper bound of the parameter count (the largest layers), checked before any
        tensor is allocated."""
        stem = 64 * self.base_planes * self.base_planes * 9 * sum(self.layers)
        mlp = self.compressed_size * self.mlp_hidden + self.mlp_hidden * self.hidden_size
        rnn = 4 * self.rnn_layers * (self.rnn_input_size + self.hidden_size) * self.hidden_size
        return int(stem + mlp + rnn + self.goal_dim * self.hidden_size)

    @classmethod
    def zson(cls, **overrides) -> "PolicyConfig":
        """ZSON / A²Nav: ResNet-50-GN (32 planes, 16 groups), 128×4×4, MLP 2048→256→512,
        CLIP RN50 goal (1024), action embedding 32, 2-layer LSTM(512)."""
        return replace(cls(), **overrides)

    @classmethod
    def small(cls, **overrides) -> "PolicyConfig":
        """Same interface, tiny widths: ResNet-10-ish basic blocks, 8 planes, 64 px, hidden 128.

        For tests and CPU smoke runs; pass ``goal_dim`` for a small CLIP model.
        """
        base = cls(block="basic", layers=(1, 1, 1, 1), base_planes=8, ngroups=4, image_size=64,
                   compressed_size=256, mlp_hidden=64, hidden_size=128, rnn_layers=2)
        return replace(base, **overrides)

    @property
    def num_recurrent_layers(self) -> int:
        """Second axis of the recurrent state: layers, doubled for an LSTM (h and c)."""
        return self.rnn_layers * (2 if self.rnn_type == "LSTM" else 1)

    @property
    def goal_image(self) -> bool:
        """True when the goal observation is an image the policy encodes itself."""
        return self.goal_encoder != "embedding"

    @property
    def goal_feature_size(self) -> int:
        """Width of the goal feature fed to the recurrent encoder."""
        if self.goal_encoder == "early_fusion":
            return 0
        return self.hidden_size if self.goal_image else self.goal_dim

    @property
    def rnn_input_size(self) -> int:
        """Width of the [visual, goal, previous action] concat (ZSON: 512+1024+32 = 1568)."""
        return self.hidden_size + self.goal_feature_size + self.action_embedding_dim

    def to_dict(self) -> dict:
        return to_json(self)

    @classmethod
    def from_dict(cls, d: dict) -> "PolicyConfig":
        """Inverse of :meth:`to_dict`; unknown keys (from newer versions) are ignored."""
        return config_from_json(cls, d)


PRESETS: dict[str, Callable[..., PolicyConfig]] = {"zson": PolicyConfig.zson, "small": PolicyConfig.small}


def goal_overrides(goals: GoalSpec, goal_encoder: str = "siamese") -> dict:
    """:class:`PolicyConfig` fields for the environments' goals: embeddings of their width,
    or goal images encoded by ``goal_encoder``. Pose goals are a probe navigator's
    (:class:`a2train.probe.ProbeConfig`)."""
    if goals.kind is GoalKind.POSE:
        raise ValueError("pose goals are for probe navigators (ProbeConfig), not a PolicyConfig")
    if goals.kind is GoalKind.IMAGE:
        return {"goal_encoder": goal_encoder}
    return {"goal_dim": goals.dim, "goal_encoder": "embedding"}


def goal_mismatch(cfg: PolicyConfig, goals: GoalSpec) -> str | None:
    """Why a policy cannot take the environments' goals, or None when it can."""
    if goals.kind is GoalKind.POSE:
        return "the navigator takes goal images or embeddings; --goal-source pose is for probe navigators"
    if goals.kind is GoalKind.IMAGE and not cfg.goal_image:
        return f"the policy takes {cfg.goal_dim}-d goal embeddings, the environments give goal images (--goal-source learned)"
    if goals.kind is GoalKind.EMBEDDING and cfg.goal_image:
        return (f"the policy encodes goal images itself ({cfg.goal_encoder}), the environments give "
                f"{goals.dim}-d embeddings: evaluate it with --goal-source learned")
    if goals.kind is GoalKind.EMBEDDING and cfg.goal_dim != goals.dim:
        return (f"the policy takes {cfg.goal_dim}-d goals, the dataset's are {goals.dim}-d "
                f"(embed with the CLIP model the policy was trained with)")
    return None


# --------------------------------------------------------------------------- normaliser


class RunningMeanAndVar(nn.Module):
    """Per-channel running mean/variance normaliser (habitat-baselines), merged with
    Welford's parallel update; statistics are averaged over ranks when
    ``torch.distributed`` is initialised, so every rank keeps the same buffers.

    In training mode each forward folds the batch statistics in, then normalises.
    """

    def __init__(self, n_channels: int, initial_count: float = 1.0) -> None:
        super().__init__()
        self.register_buffer("_mean", torch.zeros(1, n_channels, 1, 1))
        self.register_buffer("_var", torch.ones(1, n_channels, 1, 1))
        self.register_buffer("_count", torch.full((), initial_count))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x : (n, c, h, w) float → (n, c, h, w) normalised."""
        if self.training:
            self._update(x)
        inv_std = torch.rsqrt(torch.clamp(self._var, min=MIN_RUNNING_VAR))
        return (x - self._mean.type_as(x)) * inv_std.type_as(x)

    @torch.no_grad()
    def _update(self, x: torch.Tensor) -> None:
        per_channel = x.transpose(0, 1).reshape(x.size(1), -1).float()
        new_count = torch.full_like(self._count, x.size(0))
        new_mean = per_channel.mean(-1)
        distributed = distrib.is_available() and distrib.is_initialized()
        if distributed:
            world = distrib.get_world_size()
            distrib.all_reduce(new_count)
            distrib.all_reduce(new_mean)
            new_mean /= world
        new_var = (per_channel - new_mean[:, None]).pow(2).mean(-1)
        if distributed:
            distrib.all_reduce(new_var)
            new_var /= world
        new_mean, new_var = new_mean.view_as(self._mean), new_var.view_as(self._var)
        total = self._count + new_count
        m2 = self._var * self._count + new_var * new_count + (new_mean - self._mean).pow(2) * self._count * new_count / total
        self._mean.copy_((self._count * self._mean + new_count * new_mean) / total)
        self._var.copy_(m2 / total)
        self._count.copy_(total)


# --------------------------------------------------------------------------- backbone


class BasicBlock(nn.Module):
    """Two 3×3 convs with GroupNorm and an identity (or 1×1 projected) shortcut."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, ngroups: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.GroupNorm(ngroups, planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, padding=1, bias=False)
        self.bn2 = nn.GroupNorm(ngroups, planes)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        shortcut = x if self.downsample is None else self.downsample(x)
        return F.relu(out + shortcut)


class Bottleneck(nn.Module):
    """1×1 reduce, 3×3 (strided), 1×1 expand ×4, GroupNorm after each."""

    expansion = 4

    def __init__(self, inplanes: int, planes: int, ngroups: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = nn.GroupNorm(ngroups, planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.GroupNorm(ngroups, planes)
        self.conv3 = nn.Conv2d(planes, planes * self.expansion, 1, bias=False)
        self.bn3 = nn.GroupNorm(ngroups, planes * self.expansion)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.bn1(self.conv1(x)))
        out = F.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        shortcut = x if self.downsample is None else self.downsample(x)
        return F.relu(out + shortcut)


class ResNetGN(nn.Module):
    """GroupNorm ResNet without pooling head: (n, c, s, s) → (n, final_channels, s/32, s/32)."""

    def __init__(self, in_channels: int, base_planes: int, ngroups: int, block: str, layers: tuple[int, ...]):
        super().__init__()
        block_cls = Bottleneck if block == "bottleneck" else BasicBlock
        self.conv1 = nn.Conv2d(in_channels, base_planes, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.GroupNorm(ngroups, base_planes)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.inplanes = base_planes
        self.layer1 = self._make_layer(block_cls, ngroups, base_planes, layers[0], stride=1)
        self.layer2 = self._make_layer(block_cls, ngroups, base_planes * 2, layers[1], stride=2)
        self.layer3 = self._make_layer(block_cls, ngroups, base_planes * 4, layers[2], stride=2)
        self.layer4 = self._make_layer(block_cls, ngroups, base_planes * 8, layers[3], stride=2)
        self.final_channels = self.inplanes

    def _make_layer(self, block_cls, ngroups: int, planes: int, blocks: int, stride: int) -> nn.Sequential:
        downsample = None
        if stride != 1 or self.inplanes != planes * block_cls.expansion:
            downsample = nn.Sequential(
                nn.Conv2d(self.inplanes, planes * block_cls.expansion, 1, stride=stride, bias=False),
                nn.GroupNorm(ngroups, planes * block_cls.expansion),
            )
        stage = [block_cls(self.inplanes, planes, ngroups, stride, downsample)]
        self.inplanes = planes * block_cls.expansion
        stage += [block_cls(self.inplanes, planes, ngroups) for _ in range(1, blocks)]
        return nn.Sequential(*stage)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(F.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


class VisualEncoder(nn.Module):
    """Normaliser → ResNet-GN → 3×3 compression conv to ``compressed_size`` values, flattened."""

    def __init__(self, cfg: PolicyConfig, in_channels: int = 3):
        super().__init__()
        self.normalize = RunningMeanAndVar(in_channels) if cfg.normalize_input else nn.Identity()
        self.backbone = ResNetGN(in_channels, cfg.base_planes, cfg.ngroups, cfg.block, cfg.layers)
        spatial = cfg.image_size // BACKBONE_STRIDE
        channels = cfg.compressed_size // (spatial * spatial)
        self.compression = nn.Sequential(
            nn.Conv2d(self.backbone.final_channels, channels, 3, padding=1, bias=False),
            nn.GroupNorm(1, channels),
            nn.ReLU(True),
        )
        self.output_shape = (channels, spatial, spatial)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.GroupNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x : (n, 3, s, s) float in [0, 1] → (n, compressed_size)."""
        return torch.flatten(self.compression(self.backbone(self.normalize(x))), 1)


# --------------------------------------------------------------------------- recurrence


class RNNStateEncoder(nn.Module):
    """GRU/LSTM over habitat's flat layout with episode resets by ``masks``.

    Single step: x (N, D), hidden (N, L, H). Sequence: x (T·N, D) time-major with
    hidden at t = 0; the sequence is run in segments between steps where any
    environment resets, the state of resetting environments zeroed at each cut.
    """

    def __init__(self, input_size: int, hidden_size: int, num_layers: int, rnn_type: str):
        super().__init__()
        self.rnn_type = rnn_type
        self.num_layers = num_layers
        self.rnn = getattr(nn, rnn_type)(input_size=input_size, hidden_size=hidden_size, num_layers=num_layers)
        for name, param in self.rnn.named_parameters():
            if "weight" in name:
                nn.init.orthogonal_(param)
            else:
                nn.init.zeros_(param)

    def _unpack(self, hidden: torch.Tensor):
        hidden = hidden.transpose(0, 1).contiguous()  # (L, N, H)
        if self.rnn_type == "LSTM":
            return hidden[: self.num_layers], hidden[self.num_layers :]
        return hidden

    def _pack(self, hidden) -> torch.Tensor:
        if self.rnn_type == "LSTM":
            hidden = torch.cat(hidden, dim=0)
        return hidden.transpose(0, 1)

    @staticmethod
    def _mask(hidden, keep: torch.Tensor):
        """keep : (N,) float; zero the state of environments starting a new episode."""
        keep = keep.view(1, -1, 1)
        if isinstance(hidden, tuple):
            return tuple(h * keep for h in hidden)
        return hidden * keep

    def forward(self, x: torch.Tensor, hidden: torch.Tensor, masks: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n = hidden.size(0)
        t = x.size(0) // n
        keep = masks.to(x.dtype).view(t, n)
        x = x.view(t, n, -1)
        # cut the sequence where any environment resets (t = 0 always starts a segment)
        cuts = [0] + [int(i) + 1 for i in torch.nonzero((keep[1:] == 0).any(dim=1)).flatten().tolist()] + [t]
        state = self._unpack(hidden)
        outputs = []
        for start, end in zip(cuts[:-1], cuts[1:]):
            out, state = self.rnn(x[start:end], self._mask(state, keep[start]))
            outputs.append(out)
        return torch.cat(outputs, dim=0).reshape(t * n, -1), self._pack(state)


# --------------------------------------------------------------------------- policy


def preprocess_rgb(rgb: torch.Tensor, size: int) -> torch.Tensor:
    """rgb : (n, h, w, 3) uint8 → (n, 3, size, size) float in [0, 1].

    Resize so the shorter side is ``size`` (bilinear, antialiased), then centre-crop
    (ZSON's ``ResizeTransform``); a no-op resize when the image is already that size. The
    long side is ``int(size · long / short)``, truncated as torchvision's ``Resize(size)``
    computes it (480×640 → 128×170, not 171).
    """
    x = rgb.permute(0, 3, 1, 2).float() / 255.0
    h, w = x.shape[-2:]
    if (h, w) != (size, size):
        short, long = min(h, w), max(h, w)
        long = int(size * long / short)
        new_h, new_w = (size, long) if h <= w else (long, size)
        x = F.interpolate(x, size=(new_h, new_w), mode="bilinear", align_corners=False, antialias=True)
        top, left = (new_h - size) // 2, (new_w - size) // 2
        x = x[..., top : top + size, left : left + size]
    return x


def visual_mlp(cfg: PolicyConfig) -> nn.Sequential:
    """Compressed visual features → hidden_size (ZSON's ``policy_mlp``)."""
    return nn.Sequential(nn.Linear(cfg.compressed_size, cfg.mlp_hidden), nn.ReLU(True),
                         nn.Linear(cfg.mlp_hidden, cfg.hidden_size))


def episode_first_rows(goal: torch.Tensor, n: int) -> torch.Tensor:
    """goal (T·N, ...) time-major → (T·N,) long: for each row, the row at or before it
    (same environment) where this goal first appeared in an unbroken run.

    Rows of one environment keep the same goal image through an episode, so a learned
    goal encoder needs to run only on the rows where it changes.
    """
    t = goal.size(0) // n
    flat = goal.reshape(t, n, -1)
    new = torch.ones(t, n, dtype=torch.bool, device=goal.device)
    if t > 1:
        new[1:] = (flat[1:] != flat[:-1]).any(dim=-1)
    rows = torch.arange(t * n, device=goal.device).view(t, n)
    return torch.where(new, rows, torch.zeros_like(rows)).cummax(dim=0).values.reshape(-1)


class ZSONNet(nn.Module):
    """Observation + previous action + recurrent state → features (N·T, hidden).

    With a learned goal encoder (``cfg.goal_encoder`` ``siamese`` / ``separate``) the
    goal image of each row goes through a visual tower (the observation's, or
    ``goal_visual_encoder`` + ``goal_mlp``), once per run of equal goal rows; with
    ``early_fusion`` it is concatenated to the observation's channels.
    """

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        self.cfg = cfg
        self.visual_encoder = VisualEncoder(cfg, in_channels=6 if cfg.goal_encoder == "early_fusion" else 3)
        self.policy_mlp = visual_mlp(cfg)
        if cfg.goal_encoder == "separate":
            self.goal_visual_encoder = VisualEncoder(cfg)
            self.goal_mlp = visual_mlp(cfg)
        self.prev_action_embedding = nn.Embedding(cfg.num_actions + 1, cfg.action_embedding_dim)
        self.state_encoder = RNNStateEncoder(cfg.rnn_input_size, cfg.hidden_size, cfg.rnn_layers, cfg.rnn_type)
        # goal images and their features of the last step in eval mode, one row per environment: a
        # goal stays the same for a whole episode, so stepping re-encodes only the goals that changed.
        # Valid while the weights are fixed: train() and load_state_dict drop it (an optimiser step
        # taken in eval mode would have to as well; every training loop here trains in train mode)
        self._goal_cache: tuple[torch.Tensor, torch.Tensor] | None = None

    def train(self, mode: bool = True):
        self._goal_cache = None  # the weights may change from here on
        return super().train(mode)

    def _load_from_state_dict(self, *args, **kwargs):
        self._goal_cache = None
        return super()._load_from_state_dict(*args, **kwargs)

    def forward(self, observations: dict[str, torch.Tensor], hidden: torch.Tensor, prev_actions: torch.Tensor,
                masks: torch.Tensor, augment: Callable[[torch.Tensor, int], torch.Tensor] | None = None):
        rgb = preprocess_rgb(observations[RGB_KEY], self.cfg.image_size)
        if augment is not None:
            rgb = augment(rgb, hidden.size(0))
        if self.cfg.goal_encoder == "early_fusion":
            goal_image = observations[GOAL_KEY]
            if goal_image.dim() != 4:
                raise ValueError(f"an early_fusion policy takes (B, H, W, 3) goal images, got {tuple(goal_image.shape)}")
            rgb = torch.cat([rgb, preprocess_rgb(goal_image, self.cfg.image_size)], dim=1)
            features = [self.policy_mlp(self.visual_encoder(rgb))]
        else:
            features = [self.policy_mlp(self.visual_encoder(rgb)), self.encode_goal(observations[GOAL_KEY], hidden.size(0))]
        # token 0 marks an episode start; action a is token a + 1
        tokens = torch.where(masks.view(-1).bool(), prev_actions.view(-1).long() + 1, torch.zeros_like(prev_actions.view(-1).long()))
        x = torch.cat([*features, self.prev_action_embedding(tokens)], dim=1)
        return self.state_encoder(x, hidden, masks.view(-1))

    def encode_goal(self, goal: torch.Tensor, n: int) -> torch.Tensor:
        """Goal observations (T·N, D) float or (T·N, H, W, 3) uint8 → (T·N, goal_feature_size)."""
        if not self.cfg.goal_image:
            goal = goal.float()
            return goal / goal.norm(dim=-1, keepdim=True)
        if self.cfg.goal_encoder == "early_fusion":
            raise ValueError("an early_fusion policy has no goal feature of its own: the goal joins the observation")
        if goal.dim() != 4:
            raise ValueError(f"a {self.cfg.goal_encoder} goal encoder takes (B, H, W, 3) goal images, got {tuple(goal.shape)}")
        stepping = not self.training and not torch.is_grad_enabled() and goal.size(0) == n
        cache = self._goal_cache if stepping else None
        if cache is not None and cache[0].shape == goal.shape and cache[0].device == goal.device:
            changed = (goal != cache[0]).flatten(1).any(dim=1)
            features = cache[1].clone()
            if changed.any():
                features[changed] = self._goal_features(goal[changed], int(changed.sum()))
        else:
            features = self._goal_features(goal, n)
        if stepping:
            self._goal_cache = (goal.clone(), features)
        return features

    def _goal_features(self, goal: torch.Tensor, n: int) -> torch.Tensor:
        """Goal images (T·N, H, W, 3) → features, each run of equal rows encoded once."""
        source = episode_first_rows(goal, n)
        unique, slot = torch.unique(source, return_inverse=True)
        image = preprocess_rgb(goal[unique], self.cfg.image_size)
        if self.cfg.goal_encoder == "siamese":
            features = self.policy_mlp(self.visual_encoder(image))
        else:
            features = self.goal_mlp(self.goal_visual_encoder(image))
        return features[slot]


class CategoricalNet(nn.Module):
    """Actor head: features → action logits."""

    def __init__(self, num_inputs: int, num_outputs: int, gain: float):
        super().__init__()
        self.linear = nn.Linear(num_inputs, num_outputs)
        nn.init.orthogonal_(self.linear.weight, gain=gain)
        nn.init.zeros_(self.linear.bias)

    def forward(self, x: torch.Tensor) -> torch.distributions.Categorical:
        return torch.distributions.Categorical(logits=self.linear(x))


class CriticHead(nn.Module):
    """Critic head: features → state value."""

    def __init__(self, num_inputs: int):
        super().__init__()
        self.fc = nn.Linear(num_inputs, 1)
        nn.init.orthogonal_(self.fc.weight)
        nn.init.zeros_(self.fc.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(x).squeeze(-1)


class ActResult(NamedTuple):
    """One acting step for N environments."""

    actions: torch.Tensor
    """(N,) long chosen actions."""
    log_probs: torch.Tensor
    """(N,) float log-probability of ``actions``."""
    values: torch.Tensor
    """(N,) float critic value."""
    hidden: torch.Tensor
    """(N, L, H) recurrent state after the step."""


class Evaluation(NamedTuple):
    """Policy re-evaluated on a stored rollout (T·N rows)."""

    values: torch.Tensor
    """(T·N,) critic values."""
    log_probs: torch.Tensor
    """(T·N,) log-probabilities of the stored actions."""
    entropy: torch.Tensor
    """(T·N,) entropy of the action distribution."""


class ActorCritic:
    """``act`` and ``evaluate_actions`` of a recurrent actor-critic whose ``forward``
    returns (action distribution, values, hidden): the ZSON policy and the probe share them."""

    @torch.no_grad()
    def act(self, observations, hidden, prev_actions, masks, deterministic: bool = False,
            generator: torch.Generator | None = None, augment=None) -> ActResult:
        """One step for N environments; samples with ``generator`` (or takes the arg-max)."""
        dist, values, hidden = self(observations, hidden, prev_actions, masks, augment)
        if deterministic:
            actions = dist.probs.argmax(dim=-1)
        else:
            actions = torch.multinomial(dist.probs, 1, generator=generator).squeeze(-1)
        return ActResult(actions, dist.log_prob(actions), values, hidden)

    def evaluate_actions(self, observations, hidden, prev_actions, masks, actions, augment=None) -> Evaluation:
        """Re-run a T·N rollout from its t = 0 state ``hidden`` (N, L, H)."""
        dist, values, _ = self(observations, hidden, prev_actions, masks, augment)
        return Evaluation(values, dist.log_prob(actions), dist.entropy())


class ZSONPolicy(ActorCritic, nn.Module):
    """Actor-critic over :class:`ZSONNet`; the submodule names are habitat's
    (``net``, ``action_distribution``, ``critic``).

    ``observations`` is ``{"rgb": (B, H, W, 3) uint8, "goal": (B, goal_dim) float}``
    with B = N for a step and T·N (time-major) for a rollout; ``prev_actions`` (B,)
    long, ``masks`` (B,) bool (False: first step of an episode).
    ``augment(images (B, 3, s, s), N) → images`` is applied in the visual pipeline
    when given (see :class:`a2train.augment.ImageAugment`).
    """

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        self.cfg = cfg
        self.net = ZSONNet(cfg)
        self.action_distribution = CategoricalNet(cfg.hidden_size, cfg.num_actions, cfg.actor_init_gain)
        self.critic = CriticHead(cfg.hidden_size)
        if cfg.goal_pose_head:
            self.goal_pose = nn.Linear(cfg.hidden_size, GOAL_POSE_SIZE)

    def initial_hidden(self, num_envs: int, device: torch.device | str | None = None) -> torch.Tensor:
        """(N, L, H) zeros."""
        return torch.zeros(num_envs, self.cfg.num_recurrent_layers, self.cfg.hidden_size, device=device)

    def forward(self, observations, hidden, prev_actions, masks, augment=None):
        """→ (action distribution over B rows, values (B,), hidden (N, L, H))."""
        features, hidden = self.net(observations, hidden, prev_actions, masks, augment)
        return self.action_distribution(features), self.critic(features), hidden

    def imitate(self, observations, hidden, prev_actions, masks, augment=None):
        """→ (action distribution over B rows, goal pose (B, 4) or None without the head): what
        the imitation losses read."""
        features, _ = self.net(observations, hidden, prev_actions, masks, augment)
        pose = self.goal_pose(features) if self.cfg.goal_pose_head else None
        return self.action_distribution(features), pose



def to_torch(observations: dict[str, np.ndarray], device: torch.device) -> dict[str, torch.Tensor]:
    """Environment observations (numpy arrays) as tensors on ``device``."""
    return {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in observations.items()}
