"""What the environments give a navigator as its goal observation: one of three kinds,
an embedding width with the first.

>>> GoalSpec.embedding(1024), GoalSpec(GoalKind.IMAGE).dim
(GoalSpec(kind=<GoalKind.EMBEDDING: 'embedding'>, dim=1024), None)

:func:`a2train.env.goal_spec` says it of a set of environments;
:func:`a2train.policy.goal_overrides` makes a policy for it, and
:func:`a2train.checkpoint.load_policy` checks a loaded one against it.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class GoalKind(enum.Enum):
    """The kind of goal observation."""

    EMBEDDING = "embedding"
    """(D,) float vectors: CLIP embeddings of the goal image, or its pixels stand-in."""
    IMAGE = "image"
    """(H, W, 3) uint8 goal images, which the policy encodes itself (goal source ``learned``)."""
    POSE = "pose"
    """The goal's pose relative to the agent, for probe navigators (goal source ``pose``)."""


@dataclass(frozen=True)
class GoalSpec:
    """A goal kind, and the width of embedding goals."""

    kind: GoalKind
    dim: int | None = None
    """Width D of :attr:`GoalKind.EMBEDDING` goals; None for the other kinds."""

    def __post_init__(self) -> None:
        if not isinstance(self.kind, GoalKind):
            raise TypeError(f"kind must be a GoalKind, got {self.kind!r}")
        if (self.kind is GoalKind.EMBEDDING) != (self.dim is not None):
            raise ValueError(f"{self.kind.value} goals {'need' if self.dim is None else 'have no'} a width, got dim={self.dim!r}")
        if self.dim is not None and (isinstance(self.dim, bool) or not isinstance(self.dim, int) or self.dim < 1):
            raise ValueError(f"an embedding width is an int >= 1, got {self.dim!r}")

    @classmethod
    def embedding(cls, dim: int) -> GoalSpec:
        return cls(GoalKind.EMBEDDING, dim)
