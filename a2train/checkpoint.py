"""Policy checkpoints: ``.pt`` files habitat-baselines and ZSON can read, and that
read theirs.

Our file is a dict ``{"state_dict", "config", "model_args", "optimizer", "step",
"update"}`` whose ``state_dict`` keys carry habitat's ``actor_critic.`` prefix
(habitat saves the PPO agent, which owns the policy as ``actor_critic``). A
habitat/ZSON file has ``{"state_dict": {"actor_critic.net....": tensor}, "config": ...}``
and sometimes ``"extra_state"`` (``{"step": environment steps}``, read as
:attr:`Checkpoint.step`); it has no ``model_args``: the architecture is read from its
config's ``RL.POLICY`` (ZSON's ``backbone``, ``baseplanes``, ``hidden_size``,
``rnn_type``, ``rnn_num_layers``, ``CLIP_MODEL``; :func:`habitat_policy_config`), else the
caller names it (``PolicyConfig.zson()`` by default).

Key translation on load (:func:`policy_state_dict`): strip ``actor_critic.`` and a
DDP ``module.`` prefix; map habitat-baselines' own ResNet layout
(``backbone.conv1.0``, ``layerN.i.convs.k``) and the ``running_mean_and_var`` name
onto ZSON's ``resnet_gn`` layout used by :mod:`a2train.policy`; drop frozen CLIP
towers (``net.clip.*``) that ZSON's eval-time policy carries.

Loading never runs code from the file. Our files load with torch's ``weights_only``
unpickler; a habitat file pickles its yacs/OmegaConf config object, which that refuses,
and is read by a restricted unpickler with the same allow-list in which every other
class becomes an inert :class:`ForeignObject`, never imported (so no habitat install is
needed either). A file that needs more (weights that are not tensors, references to the
standard library's callables) is refused with a :class:`CheckpointError`.

Run folders (``a2train finetune --out``) keep ``checkpoints/ckpt-NNNNNN.pt``;
:func:`latest_checkpoint` finds the newest, and every reader takes a folder for it.
"""

from __future__ import annotations

import _compat_pickle
import os
import pickle
import re
import sys
import types
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from a2data.atomic import atomic_write
from a2data.jsontypes import to_json
from a2data.errors import InputError
from a2train.goals import GoalKind, GoalSpec
from a2train.policy import PolicyConfig, ZSONPolicy, goal_mismatch
from a2train.probe import ProbeConfig, ProbePolicy, is_probe_args

#: Prefix habitat puts on every policy key (the PPO agent's attribute name).
POLICY_PREFIX = "actor_critic."
#: Prefix of a DistributedDataParallel-wrapped module.
DDP_PREFIX = "module."
#: Keys of frozen modules a ZSON eval policy carries and we do not model.
IGNORED_PREFIXES = ("net.clip.",)
#: Version of our file layout, written as ``format_version``.
FORMAT_VERSION = 1
#: Where a run folder keeps its checkpoints, and their names.
CHECKPOINT_DIR = "checkpoints"
CHECKPOINT_NAME = "ckpt-{update:06d}.pt"
CHECKPOINT_PATTERN = re.compile(r"ckpt-(\d+)\.pt")

# habitat-baselines resnet.py Sequential indices → ZSON resnet_gn names.
_HABITAT_STEM = {"conv1.0.": "conv1.", "conv1.1.": "bn1."}
# Bottleneck and BasicBlock branches share indices (ReLUs at 2 and 5 hold no weights).
_HABITAT_BRANCH = {"0": "conv1", "1": "bn1", "3": "conv2", "4": "bn2", "6": "conv3", "7": "bn3"}
_BRANCH_RE = re.compile(r"^(net\.visual_encoder\.backbone\.layer\d+\.\d+\.)convs\.(\d+)\.(.*)$")


def latest_checkpoint(out: str | os.PathLike) -> Path | None:
    """Newest ``ckpt-N.pt`` of a run directory (highest N), None if there is none."""
    found = [(int(m.group(1)), p) for p in (Path(out) / CHECKPOINT_DIR).glob("ckpt-*.pt")
             if (m := CHECKPOINT_PATTERN.fullmatch(p.name))]
    return max(found)[1] if found else None


class CheckpointError(InputError):
    """A checkpoint file is unreadable or does not fit the policy."""


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint, keys translated to :class:`ZSONPolicy` names."""

    state_dict: dict[str, torch.Tensor]
    """Policy parameters and buffers, no ``actor_critic.`` prefix."""
    config: Any
    """The run config stored with it (our dict, or habitat's config object)."""
    model_args: PolicyConfig | ProbeConfig | None
    """Architecture it was saved with (a probe navigator's :class:`~a2train.probe.ProbeConfig`);
    None for a habitat/ZSON file."""
    optimizer: dict | None
    """Optimizer state, when saved."""
    step: int
    """Environment steps trained."""
    update: int
    """PPO updates done."""
    path: Path
    """The file it came from."""

    @property
    def goal(self) -> dict:
        """The goal settings of the run that saved it (``{"source": "learned", ...}``, as
        :class:`a2train.env.GoalConfig`); ``{}`` when its config does not say (habitat / ZSON files)."""
        if not isinstance(self.config, dict):
            return {}
        goal = self.config.get("goal")
        if isinstance(goal, dict) and isinstance(goal.get("source"), str):
            return goal
        source = self.config.get("goal_source")  # runs written before the goal settings were nested
        return {"source": source} if isinstance(source, str) else {}

    def goal_source(self, given: str | None = None) -> str:
        """The goal source to run this navigator with: ``given`` (a flag), else the one its
        run trained with, else ``clip`` (ZSON's, for files that do not say)."""
        return given or self.goal.get("source") or "clip"



def save_checkpoint(path: str | os.PathLike, policy: ZSONPolicy, config: Any = None,
                    optimizer: torch.optim.Optimizer | None = None, step: int = 0, update: int = 0) -> Path:
    """Write ``path`` atomically (:func:`a2data.atomic.atomic_write`: hidden temporary file
    in the same folder, fsync, rename)."""
    path = Path(path)
    payload = {
        "format_version": FORMAT_VERSION,
        "state_dict": {POLICY_PREFIX + k: v.detach().cpu() for k, v in policy.state_dict().items()},
        "config": to_json(config) if config is not None else {},
        "model_args": policy.cfg.to_dict(),
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "step": int(step),
        "update": int(update),
    }
    atomic_write(path, lambda tmp: torch.save(payload, tmp))
    return path


#: ZSON / habitat-baselines backbone names → (block, blocks per stage).
BACKBONES = {"resnet18": ("basic", (2, 2, 2, 2)), "resnet34": ("basic", (3, 4, 6, 3)),
             "resnet50": ("bottleneck", (3, 4, 6, 3)), "resnet101": ("bottleneck", (3, 4, 23, 3))}
#: CLIP model → goal embedding width, as ZSON's ``ZSONPolicyNet`` sets it (RN50: 1024, else 768).
CLIP_GOAL_DIMS = {"RN50": 1024}
CLIP_OTHER_GOAL_DIM = 768


def _lookup(config: Any, *keys: str) -> Any:
    """``config[k1][k2]...`` through dicts, inert stand-ins of yacs configs (dict items) and
    attribute bags; None where a key is missing."""
    for key in keys:
        if isinstance(config, dict) and key in config:
            config = config[key]
        elif key in getattr(config, "__dict__", {}):
            config = config.__dict__[key]
        else:
            return None
    return config


def habitat_policy_config(config: Any) -> PolicyConfig | None:
    """The architecture a habitat / ZSON run config names (``RL.POLICY``, as ZSON's
    ``ZSONPolicy.from_config`` reads it), or None when it names none or one we do not model.

    ZSON's defaults fill what the config leaves out: 32 base planes (GroupNorm groups =
    half of them), hidden 512 (MLP hidden = half), 2-layer LSTM, CLIP RN50 goals."""
    policy = _lookup(config, "RL", "POLICY")
    if policy is None or _lookup(policy, "backbone") not in BACKBONES:
        return None
    block, layers = BACKBONES[_lookup(policy, "backbone")]
    base = PolicyConfig.zson()
    planes = int(_lookup(policy, "baseplanes") or base.base_planes)
    hidden = int(_lookup(policy, "hidden_size") or _lookup(config, "RL", "PPO", "hidden_size") or base.hidden_size)
    rnn_type = str(_lookup(policy, "rnn_type") or base.rnn_type)
    rnn_layers = int(_lookup(policy, "rnn_num_layers") or base.rnn_layers)
    clip_model = str(_lookup(policy, "CLIP_MODEL") or "RN50")
    try:
        return PolicyConfig.zson(block=block, layers=layers, base_planes=planes, ngroups=max(1, planes // 2),
                                 hidden_size=hidden, mlp_hidden=max(1, hidden // 2), rnn_type=rnn_type,
                                 rnn_layers=rnn_layers, goal_dim=CLIP_GOAL_DIMS.get(clip_model, CLIP_OTHER_GOAL_DIM))
    except ValueError:
        return None


def _translate_key(key: str) -> str:
    if key.startswith(DDP_PREFIX):
        key = key[len(DDP_PREFIX):]
    key = key.replace("net.visual_encoder.running_mean_and_var.", "net.visual_encoder.normalize.")
    for old, new in _HABITAT_STEM.items():
        key = key.replace("net.visual_encoder.backbone." + old, "net.visual_encoder.backbone." + new)
    m = _BRANCH_RE.match(key)
    if m:
        if m.group(2) in _HABITAT_BRANCH:
            key = f"{m.group(1)}{_HABITAT_BRANCH[m.group(2)]}.{m.group(3)}"
    return key


def policy_state_dict(raw: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Habitat/ZSON/our checkpoint ``state_dict`` → :class:`ZSONPolicy` keys.

    Keys outside ``actor_critic.`` (when the file uses that prefix) are not policy
    weights and are dropped, as are :data:`IGNORED_PREFIXES`.
    """
    prefixed = any(k.startswith(POLICY_PREFIX) for k in raw)
    out = {}
    for key, value in raw.items():
        if prefixed:
            if not key.startswith(POLICY_PREFIX):
                continue
            key = key[len(POLICY_PREFIX):]
        key = _translate_key(key)
        if key.startswith(IGNORED_PREFIXES):
            continue
        out[key] = value
    return out


class ForeignObject(dict):
    """Inert stand-in for a pickled object of any class outside the allow-list (habitat's
    yacs ``Config``, OmegaConf ``DictConfig``...): keeps its items, attributes and
    constructor arguments; its class is never imported and none of its code runs."""

    foreign_name = ""

    def __new__(cls, *args, **kwargs):
        return super().__new__(cls)

    def __init__(self, *args, **kwargs):
        super().__init__()
        self.args, self.kwargs = args, kwargs

    def __setstate__(self, state):
        if isinstance(state, dict):
            self.__dict__.update(state)
        else:
            self.__dict__["state"] = state

    def __repr__(self) -> str:
        return f"<foreign {self.foreign_name} {dict.__repr__(self)}>"


def _allowed_globals() -> dict[str, Any]:
    """``module.name`` → object: what torch's ``weights_only`` loader may rebuild (tensors,
    storages, dtypes, ``OrderedDict``...), the only globals a checkpoint gets."""
    from torch._weights_only_unpickler import _get_allowed_globals

    allowed = dict(_get_allowed_globals())
    for item in torch.serialization.get_safe_globals():
        obj = item[0] if isinstance(item, tuple) else item
        allowed[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return allowed


def _restricted_pickle(stand_ins: list[str]) -> types.SimpleNamespace:
    """A ``pickle_module`` for ``torch.load`` whose unpickler resolves allow-listed globals
    and turns every other ``module.name`` into a :class:`ForeignObject` subclass, without
    importing it; each such name is appended to ``stand_ins``."""
    allowed = _allowed_globals()

    class RestrictedUnpickler(pickle.Unpickler):
        def find_class(self, module: str, name: str):
            # protocol 0-2 pickles name Python 2 modules (``__builtin__.exec``): read them as Python 3's
            module, name = _compat_pickle.NAME_MAPPING.get((module, name), (module, name))
            module = _compat_pickle.IMPORT_MAPPING.get(module, module)
            qualified = f"{module}.{name}"
            if qualified in allowed:
                return allowed[qualified]
            stand_ins.append(qualified)
            return type(name, (ForeignObject,), {"foreign_name": qualified})

    return types.SimpleNamespace(Unpickler=RestrictedUnpickler, __name__="a2train_restricted_pickle",
                                 load=lambda f, **kw: RestrictedUnpickler(f, **kw).load())


def _refuse_code(path: Path, stand_ins: list[str]) -> None:
    """A reference to the standard library (``os.system``, ``builtins.exec``...) is never a
    config class: a file holding one is refused, though its stand-in could not run."""
    code = sorted({n for n in stand_ins if n.split(".")[0] in sys.stdlib_module_names})
    if code:
        raise CheckpointError(f"{path}: refers to {', '.join(code)}, which no checkpoint needs (a file crafted to run "
                              f"code?); refused, nothing of it was run")


def checkpoint_file(path: str | os.PathLike) -> Path:
    """``path`` itself, or for a run folder its newest ``checkpoints/ckpt-N.pt``."""
    path = Path(path)
    if path.is_dir():
        newest = latest_checkpoint(path)
        if newest is None:
            raise CheckpointError(f"{path}: a folder without {CHECKPOINT_DIR}/ckpt-*.pt (not a finetune run folder)")
        return newest
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file or run folder")
    return path


def read_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu", mmap: bool = False) -> Checkpoint:
    """Read ours or a habitat/ZSON checkpoint (a file, or a run folder's newest); no code in it runs.

    ``mmap``: map the tensors from the file instead of reading them (torch's zip format,
    which ours and recent habitat files have; others are read whole), for a look at the
    config, counters or architecture that costs no read of the weights.

    torch's ``weights_only`` loader reads ours. A habitat file pickles its config object,
    which that loader refuses: it is read again by a restricted unpickler that resolves only
    the same allow-list and turns every other class into an inert :class:`ForeignObject`,
    never importing it. A file whose weights are not all tensors, or that refers to the
    standard library's callables, is refused.
    """
    path = checkpoint_file(path)
    stand_ins: list[str] = []
    mmap = mmap and zipfile.is_zipfile(path)
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True, mmap=mmap)
    except pickle.UnpicklingError:
        try:
            payload = torch.load(path, map_location=map_location, weights_only=False, mmap=mmap,
                                 pickle_module=_restricted_pickle(stand_ins))
        except Exception as exc:  # torch raises many types for a corrupt file
            _refuse_code(path, stand_ins)
            raise CheckpointError(f"{path}: not a readable torch checkpoint ({exc})") from exc
    except Exception as exc:
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({exc})") from exc
    _refuse_code(path, stand_ins)
    if not isinstance(payload, dict) or not isinstance(payload.get("state_dict"), dict):
        raise CheckpointError(f"{path}: expected a dict with a 'state_dict' entry (habitat layout)")
    odd = sorted({type(v).__name__ if not isinstance(v, ForeignObject) else v.foreign_name
                  for v in payload["state_dict"].values() if not isinstance(v, torch.Tensor)})
    if odd:
        raise CheckpointError(f"{path}: 'state_dict' holds {', '.join(odd)} besides tensors; refused")
    model_args = payload.get("model_args")
    try:
        if is_probe_args(model_args):
            cfg = ProbeConfig.from_dict(model_args)
        else:
            cfg = PolicyConfig.from_dict(model_args) if isinstance(model_args, dict) else None
    except InputError as error:
        raise CheckpointError(f"{path}: model_args: {error}") from None
    extra = payload.get("extra_state") if isinstance(payload.get("extra_state"), dict) else {}
    counters = {}
    for name in ("step", "update"):
        value = payload.get(name, extra.get(name, 0))  # habitat-baselines keeps the step in extra_state
        value = 0 if value is None else value
        if isinstance(value, torch.Tensor) and value.numel() == 1 and not value.is_floating_point():
            value = int(value.item())
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise CheckpointError(f"{path}: '{name}' is {repr(value)[:40]}, expected an int >= 0")
        counters[name] = value
    return Checkpoint(
        state_dict=policy_state_dict(payload["state_dict"]),
        config=payload.get("config"),
        model_args=cfg,
        optimizer=payload.get("optimizer"),
        step=counters["step"],
        update=counters["update"],
        path=path,
    )


def load_into(policy: ZSONPolicy, state_dict: dict[str, torch.Tensor], source: str = "checkpoint",
              strict: bool = True) -> None:
    """Load with one error listing every missing, unexpected and mis-shaped key."""
    own = policy.state_dict()
    missing = sorted(set(own) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(own))
    shapes = sorted(f"{k}: file {tuple(state_dict[k].shape)} vs policy {tuple(own[k].shape)}"
                    for k in set(own) & set(state_dict) if state_dict[k].shape != own[k].shape)
    if shapes or (strict and (missing or unexpected)):
        parts = []
        for label, keys in (("missing", missing), ("unexpected", unexpected), ("shape mismatch", shapes)):
            if keys:
                parts.append(f"{label} ({len(keys)}): " + ", ".join(keys[:8]) + (" ..." if len(keys) > 8 else ""))
        raise CheckpointError(f"{source}: does not fit the policy: " + "; ".join(parts))
    policy.load_state_dict(state_dict, strict=strict)


def make_policy(cfg: PolicyConfig | ProbeConfig) -> ZSONPolicy | ProbePolicy:
    """The policy an architecture config describes: a ZSON navigator or a probe navigator."""
    return ProbePolicy(cfg) if isinstance(cfg, ProbeConfig) else ZSONPolicy(cfg)


def policy_goal_mismatch(cfg: PolicyConfig | ProbeConfig, goals: GoalSpec) -> str | None:
    """Why a policy cannot take the environments' goals, or None."""
    if isinstance(cfg, ProbeConfig):
        return None if goals.kind is GoalKind.POSE else \
            "a probe navigator reads the goal's pose, not images: use --goal-source pose"
    return goal_mismatch(cfg, goals)


def load_policy(path: str | os.PathLike | Checkpoint, cfg: PolicyConfig | ProbeConfig | None = None, strict: bool = True,
                map_location: str | torch.device = "cpu", default_cfg: PolicyConfig | ProbeConfig | None = None,
                goals: GoalSpec | None = None) -> tuple[ZSONPolicy | ProbePolicy, Checkpoint]:
    """Build the policy a checkpoint describes and load its weights.

    ``path``: a checkpoint file or run folder, or a :class:`Checkpoint` already read (then
    ``map_location`` is the one it was read with).

    ``cfg`` overrides the stored ``model_args``; a file without model args (habitat /
    ZSON) uses the architecture its config names (:func:`habitat_policy_config`), else
    ``default_cfg``, else :meth:`PolicyConfig.zson`. ``goals``: what the environments give
    (:func:`a2train.env.goal_spec`); a policy that cannot take them is an
    :class:`~a2data.errors.InputError`. None: not checked.
    """
    if goals is not None and not isinstance(goals, GoalSpec):
        raise TypeError(f"goals must be a GoalSpec or None, got {goals!r}")
    ckpt = path if isinstance(path, Checkpoint) else read_checkpoint(path, map_location)
    path = ckpt.path if isinstance(path, Checkpoint) else path
    named = None if cfg or ckpt.model_args else habitat_policy_config(ckpt.config)
    cfg = cfg or ckpt.model_args or named or default_cfg or PolicyConfig.zson()
    if goals is not None:
        problem = policy_goal_mismatch(cfg, goals)
        if problem:
            raise InputError(f"{path}: {problem}")
    policy = make_policy(cfg)
    try:
        load_into(policy, ckpt.state_dict, source=str(path), strict=strict)
    except CheckpointError as error:
        if ckpt.model_args is not None or named is not None:
            raise
        raise CheckpointError(f"{error}. The file names no architecture (no model_args, no RL.POLICY backbone in "
                              f"its config): a published ZSON checkpoint fits --preset zson") from None
    return policy, ckpt
