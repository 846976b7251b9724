"""The sub-task of a parsed instruction: ``(action, landmark)`` with its landmark kind and source span.

A²Nav (paper §3.2) turns an instruction into an ordered list of sub-tasks of five
types: (goTo, object), (goPast, object), (goInto, region), (goThrough, region) and
(exit, region). The parsers (:mod:`a2train.vln.rules`, :mod:`a2train.vln.llm`) produce
them, the VLN executor consumes them.

>>> SubTask("goPast", "white couch", "object", (5, 24)).to_dict()
{'action': 'goPast', 'landmark': 'white couch', 'kind': 'object', 'span': [5, 24]}
>>> head_noun("the top of the stairs"), head_noun("two tables and post"), head_noun("")
('top', 'tables and post', '')
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

from a2data.errors import InputError

ACTIONS = ("goTo", "goPast", "goInto", "goThrough", "exit")
"""The five sub-task actions, in the paper's order."""

KINDS = ("object", "region")
"""What a landmark is: a thing (couch, fridge) or a place / passage (kitchen, hallway, doorway, stairs)."""

_ARTICLES = frozenset({"the", "a", "an"})
_HEAD_STOP = re.compile(r"\s+(?:of|with|to|from|going|leading)\s+")
_AND = re.compile(r"\s+and\s+")
_WORD = re.compile(r"[a-z0-9]+(?:[-'][a-z0-9]+)*")


@dataclass(frozen=True)
class SubTask:
    """One step of an instruction.

    ``span`` is the ``[start, end)`` character range of the instruction the sub-task
    came from (``None`` when a parser cannot place it, e.g. an LLM landmark that is
    not in the text).
    """

    action: str
    landmark: str
    kind: str
    span: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        problems = []
        if self.action not in ACTIONS:
            problems.append(f"action {self.action!r} is not one of {', '.join(ACTIONS)}")
        if not isinstance(self.landmark, str) or not self.landmark.strip():
            problems.append(f"landmark {self.landmark!r}: expected a non-empty string")
        if self.kind not in KINDS:
            problems.append(f"kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if self.span is not None:
            ok = (isinstance(self.span, tuple) and len(self.span) == 2
                  and all(isinstance(v, int) and not isinstance(v, bool) for v in self.span)
                  and 0 <= self.span[0] <= self.span[1])
            if not ok:
                problems.append(f"span {self.span!r}: expected (start, end) integers with 0 <= start <= end")
        if problems:
            raise ValueError("SubTask: " + "; ".join(problems))

    def to_dict(self) -> dict:
        """JSON form: ``{"action", "landmark", "kind", "span": [start, end] | None}``."""
        return {"action": self.action, "landmark": self.landmark, "kind": self.kind,
                "span": list(self.span) if self.span is not None else None}

    @classmethod
    def from_dict(cls, value: object, where: str = "subtask") -> "SubTask":
        """Inverse of :meth:`to_dict`; every bad field is named in one :class:`InputError`."""
        if not isinstance(value, dict):
            raise InputError(f"{where}: expected an object with action, landmark, kind, span")
        span = value.get("span")
        if isinstance(span, list):
            span = tuple(span)
        try:
            return cls(value.get("action"), value.get("landmark"), value.get("kind", "object"), span)
        except ValueError as e:
            raise InputError(f"{where}: {str(e).removeprefix('SubTask: ')}") from None


@lru_cache(maxsize=4096)
def head_noun(landmark: str) -> str:
    """The landmark's head noun, lower case: the last word before an ``of/with/to`` phrase.

    Conjoined landmarks (``"sofa and lamp"``) give their heads joined by ``" and "``.
    This is the unit on which :mod:`a2train.vln.scoring` matches landmarks.
    """
    parts = [p for p in _AND.split(landmark.lower().strip()) if p]
    heads = []
    for part in parts:
        first = _HEAD_STOP.split(" " + part + " ", maxsplit=1)[0]
        words = [w for w in _WORD.findall(first) if w not in _ARTICLES]
        if words:
            heads.append(words[-1])
    return " and ".join(heads)
