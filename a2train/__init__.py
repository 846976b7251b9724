"""a2train: fine-tuning and evaluating ZSON-style image-goal navigators on a2data scenes.

Modules: :mod:`a2train.policy` (the ZSON actor-critic), :mod:`a2train.reward`
(ZSON ``SimpleReward``, success, SPL), :mod:`a2train.ppo` (rollout storage,
GAE, PPO/DD-PPO update), :mod:`a2train.augment` (colour jitter, random shift),
:mod:`a2train.checkpoint` (habitat-compatible ``.pt`` files), :mod:`a2train.env`
(the image-goal task on the a2data simulator, vectorised), :mod:`a2train.goals` (what kind of
goal observation the environments give), :mod:`a2train.run` (what the
training loops share: ranks, seeds, logs, checkpoints), :mod:`a2train.finetune` (the
command and the DD-PPO loop), :mod:`a2train.bc` (behaviour cloning),
:mod:`a2train.evaluate` (SR, SPL, angle SR, DTG),
:mod:`a2train.cli` (``a2train finetune`` / ``a2train eval`` / ``a2train parse``) and
:mod:`a2train.vln` (instructions → ``(action, landmark)`` sub-tasks; no torch).

Importing the package is cheap; torch is imported by the submodules that need it.
a2data never imports a2train.
"""

__all__ = ["policy", "reward", "ppo", "augment", "checkpoint", "env", "goals", "run", "finetune", "bc", "evaluate", "cli", "vln"]
