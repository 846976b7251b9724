"""The probe navigator: a small CNN over the egocentric map and goal planes, the goal
camera's relative pose and the previous action, into a GRU and linear actor/critic heads.

It sees no image at all (:mod:`a2train.egocentric`): whatever it cannot learn from an
action's dataset is a property of the data, not of perception. It has the interface of
:class:`a2train.policy.ZSONPolicy` (``initial_hidden``, ``act``, ``imitate``,
``evaluate_actions``, ``cfg``), so the BC and DAgger loops, ``a2train eval``, the
cross-action matrix and ``vln-eval`` run it unchanged; its observations are
``{"probe": (B, num_bytes) uint8, "goal": (B, 3) float32}`` (the goal's world pose is
carried along but not read: the relative pose inside ``probe`` is what it acts on).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import torch
from torch import nn

from a2data.errors import InputError
from a2data.jsontypes import config_from_json, to_json
from a2train.egocentric import POSE_BYTES, POSE_FEATURES, ProbeViewConfig
from a2train.policy import ActorCritic, CategoricalNet, CriticHead, RNNStateEncoder

#: Observation key of the packed probe observation.
PROBE_KEY = "probe"
#: ``model_args["architecture"]`` of a probe checkpoint (ZSON checkpoints have none).
ARCHITECTURE = "probe"


@dataclass(frozen=True)
class ProbeConfig:
    """Architecture of :class:`ProbePolicy`."""

    view: ProbeViewConfig = field(default_factory=ProbeViewConfig)
    """The observation it reads (crop size, cell size, goal encoding)."""
    channels: tuple[int, ...] = (16, 32, 32)
    """Conv widths; each conv halves the crop (5×5 first, then 3×3)."""
    map_features: int = 128
    """Width of the map feature after the convs."""
    pose_features: int = 32
    """Width of the embedded goal pose."""
    action_embedding_dim: int = 16
    """Width of the previous-action embedding (0 = episode start)."""
    hidden_size: int = 128
    """GRU state width."""
    rnn_layers: int = 1
    """Stacked GRU layers."""
    num_actions: int = 4
    """Discrete actions (STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT)."""
    actor_init_gain: float = 0.01
    """Orthogonal-init gain of the actor head: near-uniform start."""
    architecture: str = ARCHITECTURE
    """Marks the checkpoint's model args as a probe's."""

    def __post_init__(self) -> None:
        problems = []
        if self.architecture != ARCHITECTURE:
            problems.append(f"architecture must be {ARCHITECTURE!r}, got {self.architecture!r}")
        if not self.channels or min(self.channels) < 1:
            problems.append(f"channels must be positive conv widths, got {self.channels}")
        elif self.view.size % (2 ** len(self.channels)):
            problems.append(f"view size {self.view.size} is not divisible by 2^{len(self.channels)} (one halving per conv)")
        for name in ("map_features", "pose_features", "action_embedding_dim", "hidden_size", "rnn_layers", "num_actions"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1, got {getattr(self, name)}")
        if problems:
            raise InputError("invalid ProbeConfig: " + "; ".join(problems))

    # what the training loops, eval and vln-eval read of a policy's config
    rnn_type = "GRU"
    image_size = None
    """The probe renders nothing: environments keep the dataset's camera (unused)."""
    goal_pose_head = False

    @property
    def num_recurrent_layers(self) -> int:
        return self.rnn_layers

    def to_dict(self) -> dict:
        return to_json(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ProbeConfig":
        """Inverse of :meth:`to_dict`; unknown keys are ignored."""
        d = dict(d)
        view = config_from_json(ProbeViewConfig, d.pop("view", {}) or {})
        return replace(config_from_json(cls, d), view=view)


def is_probe_args(model_args: object) -> bool:
    """Whether a checkpoint's ``model_args`` describe a probe navigator."""
    return isinstance(model_args, dict) and model_args.get("architecture") == ARCHITECTURE


def unpack(observation: torch.Tensor, view: ProbeViewConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, num_bytes) uint8 → planes (B, 2, size, size) float in {0, 1} and pose (B, POSE_FEATURES) float."""
    if observation.dim() != 2 or observation.size(1) != view.num_bytes:
        raise InputError(f"a probe navigator takes (B, {view.num_bytes}) packed observations, got "
                         f"{tuple(observation.shape)} (is the environment's goal source 'pose'?)")
    n = 2 * view.plane_bytes
    shifts = torch.arange(7, -1, -1, device=observation.device, dtype=torch.uint8)
    bits = (observation[:, :n, None] >> shifts) & 1  # np.packbits order: most significant bit first
    planes = bits.reshape(-1, 2, view.size, view.size).float()
    pose = observation[:, n:n + POSE_BYTES].contiguous().view(torch.float32)
    return planes, pose


class ProbeNet(nn.Module):
    """Observation + previous action + recurrent state → features (T·N, hidden)."""

    def __init__(self, cfg: ProbeConfig):
        super().__init__()
        self.cfg = cfg
        layers, width = [], 2
        for i, channels in enumerate(cfg.channels):
            kernel = 5 if i == 0 else 3
            layers += [nn.Conv2d(width, channels, kernel, stride=2, padding=kernel // 2), nn.ReLU(True)]
            width = channels
        side = cfg.view.size // 2 ** len(cfg.channels)
        self.map_encoder = nn.Sequential(*layers, nn.Flatten(), nn.Linear(width * side * side, cfg.map_features),
                                         nn.ReLU(True))
        self.pose_encoder = nn.Sequential(nn.Linear(POSE_FEATURES, cfg.pose_features), nn.ReLU(True))
        self.prev_action_embedding = nn.Embedding(cfg.num_actions + 1, cfg.action_embedding_dim)
        self.state_encoder = RNNStateEncoder(cfg.map_features + cfg.pose_features + cfg.action_embedding_dim,
                                             cfg.hidden_size, cfg.rnn_layers, "GRU")

    def forward(self, observations: dict[str, torch.Tensor], hidden: torch.Tensor, prev_actions: torch.Tensor,
                masks: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if PROBE_KEY not in observations:
            raise InputError("a probe navigator needs 'probe' observations: evaluate and train it with --goal-source pose")
        planes, pose = unpack(observations[PROBE_KEY], self.cfg.view)
        tokens = torch.where(masks.view(-1).bool(), prev_actions.view(-1).long() + 1,
                             torch.zeros_like(prev_actions.view(-1).long()))
        x = torch.cat([self.map_encoder(planes), self.pose_encoder(pose), self.prev_action_embedding(tokens)], dim=1)
        return self.state_encoder(x, hidden, masks.view(-1))


class ProbePolicy(ActorCritic, nn.Module):
    """Actor-critic over :class:`ProbeNet`, with :class:`~a2train.policy.ZSONPolicy`'s interface
    (``augment`` is accepted and ignored: there is no image to augment)."""

    def __init__(self, cfg: ProbeConfig):
        super().__init__()
        self.cfg = cfg
        self.net = ProbeNet(cfg)
        self.action_distribution = CategoricalNet(cfg.hidden_size, cfg.num_actions, cfg.actor_init_gain)
        self.critic = CriticHead(cfg.hidden_size)

    def initial_hidden(self, num_envs: int, device: torch.device | str | None = None) -> torch.Tensor:
        """(N, layers, hidden) zeros."""
        return torch.zeros(num_envs, self.cfg.num_recurrent_layers, self.cfg.hidden_size, device=device)

    def forward(self, observations, hidden, prev_actions, masks, augment=None):
        features, hidden = self.net(observations, hidden, prev_actions, masks)
        return self.action_distribution(features), self.critic(features), hidden

    def imitate(self, observations, hidden, prev_actions, masks, augment=None):
        """→ (action distribution over B rows, None): the probe has no goal-pose head."""
        features, _ = self.net(observations, hidden, prev_actions, masks)
        return self.action_distribution(features), None

