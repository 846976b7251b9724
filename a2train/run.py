"""What every training loop of ``a2train finetune`` shares: ranks, the run folder, the
policy it starts from, seeds, metrics.csv + TensorBoard, the progress bar and checkpoints.

A loop (``train_ppo``, ``train_bc``, ``train_dagger``) gets an open :class:`Run` and its own
hyper-parameters, trains ``run.policy``, calls :meth:`Run.advance` after each update and :meth:`Run.log` /
:meth:`Run.checkpoint` when they are due, and returns its optimiser; building the
:class:`Run` (which checks the run folder: :func:`check_run_folder`), :meth:`Run.finish`
and :meth:`Run.close` do the rest. Only rank 0 writes.

This module is the base the loops stand on and names none of them: a run's settings come in
as any :class:`RunConfig` (``a2train.finetune.FinetuneConfig`` is the one the command
builds), and what an algorithm adds to the policy (BC's goal-pose head) is an argument.

Run layout::

    <out>/config.json                 the FinetuneConfig of the run
    <out>/checkpoints/ckpt-000010.pt  every checkpoint_interval updates and at the end
    <out>/metrics.csv                 one row per logged update
    <out>/tb/                         TensorBoard events
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from torch import distributed as distrib

from a2data.errors import InputError
from a2data.humanize import format_duration
from a2train.augment import AugmentConfig, ImageAugment
from a2train.checkpoint import (CHECKPOINT_DIR, CHECKPOINT_NAME, Checkpoint, latest_checkpoint, load_policy, make_policy,
                                save_checkpoint)
from a2train.env import EnvConfig, dataset_selection, goal_spec
from a2train.goals import GoalSpec
from a2train.policy import PRESETS, ZSONPolicy, goal_overrides
from a2train.probe import ProbeConfig
from a2train.ppo import is_distributed

SCRATCH = "scratch"
#: ``--preset`` of a probe navigator (:mod:`a2train.probe`; goal source ``pose``).
PROBE_PRESET = "probe"
#: Episode metrics averaged into the logs (keys of RewardTracker metrics).
EPISODE_METRICS = ("success", "angle_success", "spl", "soft_spl", "distance_to_goal", "num_steps", "return")


class RunConfig(Protocol):
    """The settings of a run that :class:`Run` reads (``FinetuneConfig`` has these and the
    algorithms' own); each is documented on ``FinetuneConfig``."""

    out: Path
    action: str
    algo: str
    init: str
    preset: str
    goal_encoder: str
    seed: int
    total_steps: int
    num_envs: int
    env_processes: bool
    augment: AugmentConfig | None
    checkpoint_interval: int
    log_interval: int
    resume: bool
    progress: bool
    debug_rank_hashes: bool

    def to_dict(self) -> dict:
        """The settings as plain JSON types (written to ``config.json`` and checkpoints)."""

    def env_config(self, **overrides) -> EnvConfig:
        """The environments of the run (``overrides``: other :class:`EnvConfig` fields)."""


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


#: FinetuneConfig fields a resumed run may change (how long, how often, on what machine).
RESUMABLE_CHANGES = ("total_steps", "resume", "progress", "checkpoint_interval", "log_interval", "device", "num_envs",
                     "env_processes", "debug_rank_hashes", "out")
METRICS_FILE = "metrics.csv"
CONFIG_FILE = "config.json"
#: Seconds of training after which the time the whole run needs is estimated (once). The clock
#: starts at the first update, so set-up (BC renders its first epoch's frames before it) is not
#: taken for training speed.
ESTIMATE_AFTER_S = 10.0
#: Updates after the first one the estimate waits for at least.
ESTIMATE_AFTER_UPDATES = 2


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def config_changes(old: dict, new: dict) -> list[str]:
    """``field: old → new`` for every field of two ``FinetuneConfig.to_dict()`` that a
    resumed run may not change (the dataset compared as a resolved path)."""
    a, b = _flat(old), _flat(new)
    for d in (a, b):
        if isinstance(d.get("data"), str):
            d["data"] = os.path.realpath(d["data"])
    keys = sorted(set(a) | set(b), key=lambda k: (k not in b, k))
    return [f"{k}: {a.get(k, '(absent)')!r} → {b.get(k, '(absent)')!r}" for k in keys
            if k.split(".")[0] not in RESUMABLE_CHANGES and a.get(k, "(absent)") != b.get(k, "(absent)")]


def check_run_folder(config: RunConfig, columns: list[str]) -> None:
    """Refuse a second run into the folder of another, and a resume that changes the run.

    Without ``resume`` the folder must hold no run (config, checkpoints, metrics), as
    ``a2data build`` refuses to build over a dataset. With ``resume`` its ``config.json``
    must equal this config but for :data:`RESUMABLE_CHANGES`, and ``metrics.csv`` must
    have these columns: a changed preset, algorithm, learning rate or dataset is another run.
    """
    out = config.out
    held = [name for name in (CONFIG_FILE, METRICS_FILE) if (out / name).exists()]
    newest = latest_checkpoint(out)
    if newest is not None:
        held.append(f"{CHECKPOINT_DIR}/{newest.name}")
    if not config.resume:
        if held:
            raise InputError(f"--out {out} already holds a run ({', '.join(held)}): add --resume to continue it, "
                             f"or give another --out")
        return
    if newest is None and (out / METRICS_FILE).exists():
        raise InputError(f"--resume: {out} has {METRICS_FILE} but no checkpoint to continue from; give another --out")
    if (out / CONFIG_FILE).exists():
        try:
            old = json.loads((out / CONFIG_FILE).read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"--resume: {out / CONFIG_FILE} is unreadable ({exc})") from exc
        changes = config_changes(old, config.to_dict())
        if changes:
            raise InputError(f"--resume would change the run in {out}: " + "; ".join(changes)
                             + " (resume with the same settings, or give another --out)")
    if (out / METRICS_FILE).exists():
        with open(out / METRICS_FILE, newline="") as f:
            header = next(csv.reader(f), [])
        if header != columns:
            raise InputError(f"--resume: {out / METRICS_FILE} has the columns {header}, this run writes {columns}; "
                             f"give another --out")


def build_policy(config: RunConfig, goals: GoalSpec, device: torch.device, pose_head: bool = False
                 ) -> tuple[ZSONPolicy, Checkpoint | None, int, int]:
    """Policy from scratch, from ``init``, or from the newest checkpoint when resuming.

    ``goals``: what the environments give (:func:`a2train.env.goal_spec`);
    ``pose_head``: the algorithm trains a goal-pose head (a new policy gets one, and so does
    an ``init`` checkpoint without one). Returns (policy, the resumed checkpoint or None, step, update)."""
    resume_from = latest_checkpoint(config.out) if config.resume else None
    source = resume_from or (None if config.init == SCRATCH else Path(config.init))
    torch.manual_seed(config.seed)
    if config.preset == PROBE_PRESET:
        default_cfg = ProbeConfig()
    else:
        default_cfg = PRESETS[config.preset](**goal_overrides(goals, config.goal_encoder), goal_pose_head=pose_head)
    if source is None:
        return make_policy(default_cfg).to(device), None, 0, 0
    # strict: actor, critic and normaliser all come from the checkpoint
    policy, ckpt = load_policy(source, default_cfg=default_cfg, goals=goals)
    goal_fields = ("goal_dim", "goal_encoder", "goal_pose_head")  # set by the data and the algorithm, not the preset
    if type(policy.cfg) is not type(default_cfg):
        differ = ["the kind of navigator"]
    else:
        differ = [f.name for f in dataclasses.fields(default_cfg)
                  if f.name not in goal_fields and getattr(policy.cfg, f.name) != getattr(default_cfg, f.name)]
    if resume_from is None and differ:
        print(f"a2train finetune: warning: --init {source} is another architecture than --preset {config.preset} "
              f"({', '.join(differ[:6])} differ); training it as the checkpoint describes it", file=sys.stderr)
    if pose_head and not policy.cfg.goal_pose_head:  # --init from a navigator trained without one: a fresh head
        with_head = ZSONPolicy(replace(policy.cfg, goal_pose_head=True))
        missing, unexpected = with_head.load_state_dict(policy.state_dict(), strict=False)
        assert not unexpected and all(k.startswith("goal_pose.") for k in missing), (missing, unexpected)
        policy = with_head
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

        path = out / METRICS_FILE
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


class EpisodeStats:
    """Sums of :data:`EPISODE_METRICS` over the episodes finished since the last log row."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.sums, self.count = dict.fromkeys(EPISODE_METRICS, 0.0), 0

    def add(self, infos: list[dict]) -> None:
        for info in infos:
            if "metrics" in info:
                self.count += 1
                for k in EPISODE_METRICS:
                    self.sums[k] += info["metrics"][k]

    def means(self, device: torch.device) -> dict:
        """Means over every rank's episodes (NaN when none finished) and ``episodes``; resets."""
        sums = all_ranks_sum([self.count, *self.sums.values()], device)
        row = {k: sums[i + 1] / sums[0] if sums[0] else float("nan") for i, k in enumerate(EPISODE_METRICS)}
        row["episodes"] = int(sums[0])
        self.reset()
        return row


class Run:
    """One training run as the loops see it: the policy, counters, seeded generators,
    logs, progress bar and checkpoints.

    ``stats``: the columns the loop logs beside the episode metrics; ``pose_head``: the loop
    trains a goal-pose head (:func:`build_policy`)."""

    def __init__(self, config: RunConfig, ranks: Ranks, device: torch.device, stats: tuple[str, ...],
                 pose_head: bool = False):
        self.config, self.ranks, self.device = config, ranks, device
        columns = ["update", "step", "time_s", "steps_per_s", "episodes", *EPISODE_METRICS, *stats, "epoch"]
        check_run_folder(config, columns)
        probe = config.env_config()
        dataset_selection(probe)  # an action or split the dataset lacks fails here: no run folder, no progress bar
        self.policy, self.resumed, self.step, self.update = build_policy(config, goal_spec(probe), device, pose_head)
        # a resumed run draws new episode streams and samples: seeds derive from (seed, rank, update)
        seeds = np.random.SeedSequence([config.seed, ranks.rank, self.update]).generate_state(3)
        probe_view = {"probe_view": self.policy.cfg.view} if hasattr(self.policy.cfg, "view") else {}
        self.env_config: EnvConfig = config.env_config(
            image_size=self.policy.cfg.image_size, **probe_view,
            seed=int(np.random.SeedSequence([config.seed, self.update]).generate_state(1)[0]))
        self.generator = torch.Generator(device=device).manual_seed(int(seeds[0]))  # action sampling
        self.shuffle = torch.Generator().manual_seed(int(seeds[2]))  # minibatch split (randperm runs on the CPU)
        self.augment = ImageAugment(config.augment, torch.Generator(device=device).manual_seed(int(seeds[1]))) \
            if config.augment is not None else None
        if ranks.main:
            config.out.mkdir(parents=True, exist_ok=True)
            (config.out / CONFIG_FILE).write_text(json.dumps(config.to_dict(), indent=1) + "\n")
        self._log = RunLog(config.out, columns, ranks.main)
        self._estimated = False
        from tqdm import tqdm

        self.bar = tqdm(total=config.total_steps, initial=min(self.step, config.total_steps), unit="step",
                        dynamic_ncols=True, disable=not (ranks.main and config.progress),
                        desc=f"{config.algo} {config.action}")
        self.last_path: Path | None = None
        self.started, self.start_step, self.start_update = time.perf_counter(), self.step, self.update
        self._first_update: tuple[float, int, int] | None = None  # (time, step, update) at the first update
        self.last_row: dict = {}

    @property
    def done(self) -> bool:
        return self.step >= self.config.total_steps

    def advance(self, steps: int) -> None:
        """One update that trained on ``steps`` environment steps / frames (all ranks)."""
        self.step += steps
        self.update += 1
        self.bar.update(steps)
        now = time.perf_counter()
        if self._first_update is None:
            self._first_update = (now, self.step, self.update)
            return
        since, first_step, first_update = self._first_update
        if (not self._estimated and now - since >= ESTIMATE_AFTER_S and self.update - first_update >= ESTIMATE_AFTER_UPDATES
                and self.ranks.main and not self.done):
            self._estimated = True
            rate = (self.step - first_step) / (now - since)
            left = (self.config.total_steps - self.step) / max(rate, 1e-9)
            self.bar.write(f"a2train finetune: {rate:,.0f} steps/s since the first update "
                           f"(set-up took {format_duration(since - self.started)}); the {self.config.total_steps:,} "
                           f"of --total-steps need ≈ {format_duration(left)} more at this speed", file=sys.stderr)

    def log_due(self) -> bool:
        return self.update % self.config.log_interval == 0

    def log(self, row: dict, **postfix: str) -> None:
        """Write a metrics row (update, step, time and speed added) and show ``postfix`` on the bar."""
        elapsed = time.perf_counter() - self.started
        self.last_row = {**row, "update": self.update, "step": self.step}
        self._log.write({**row, "update": self.update, "step": self.step, "time_s": round(elapsed, 2),
                         "steps_per_s": (self.step - self.start_step) / elapsed})
        if postfix:
            self.bar.set_postfix(**postfix)

    def checkpoint(self, optimizer: torch.optim.Optimizer | None, force: bool = False) -> Path | None:
        """Save (rank 0) when due after this update, or always with ``force``."""
        if not self.ranks.main or not (force or self.update % self.config.checkpoint_interval == 0):
            return None
        path = self.config.out / CHECKPOINT_DIR / CHECKPOINT_NAME.format(update=self.update)
        self.last_path = save_checkpoint(path, self.policy, config=self.config, optimizer=optimizer,
                                         step=self.step, update=self.update)
        return self.last_path

    def finish(self, optimizer: torch.optim.Optimizer | None) -> Path | None:
        """Final checkpoint (unless this update's is written) and the rank hashes."""
        if self.ranks.main and (self.last_path is None
                                or self.last_path.name != CHECKPOINT_NAME.format(update=self.update)):
            self.checkpoint(optimizer, force=True)
        if self.config.debug_rank_hashes:
            self.config.out.mkdir(parents=True, exist_ok=True)
            (self.config.out / f"rank-{self.ranks.rank}.sha256").write_text(weights_sha256(self.policy) + "\n")
        return self.last_path

    def summary(self) -> dict:
        """What the run did: ``seconds`` (set-up included), ``steps`` and ``updates`` trained now,
        ``steps_per_s`` (since the first update) and the last logged row's numbers (``loss``,
        ``accuracy`` for imitation; ``success``, ``spl`` for PPO)."""
        now = time.perf_counter()
        since, first_step, _ = self._first_update or (now, self.step, self.update)
        rate = (self.step - first_step) / (now - since) if now > since else float("nan")
        kept = {k: v for k, v in self.last_row.items() if isinstance(v, (int, float))}
        return {**kept, "seconds": now - self.started, "steps": self.step - self.start_step,
                "updates": self.update - self.start_update, "update": self.update, "steps_per_s": rate}

    def close(self) -> None:
        self.bar.close()
        self._log.close()
