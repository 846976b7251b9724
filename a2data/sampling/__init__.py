"""Action-specific episode sampling: one shared core, one proposer per action."""

from .actions import PROPOSERS, check_action, eligibility_problem, sample_episodes
from .core import ACTIONS, REGION_ACTIONS, REJECTION_REASONS, Rejected, SamplingConfig, SceneContext, prepare_scene

__all__ = [
    "ACTIONS",
    "PROPOSERS",
    "REGION_ACTIONS",
    "REJECTION_REASONS",
    "Rejected",
    "SamplingConfig",
    "SceneContext",
    "check_action",
    "eligibility_problem",
    "prepare_scene",
    "sample_episodes",
]
