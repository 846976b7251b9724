"""R2R-style instructions from templates: one clause per sub-task, joined by connectives.

Each action has at least five phrasings; the last sub-task of an instruction may use
a phrasing that says where to stop. Clauses are joined by ``", then "``, ``" and "``
or a new sentence (``"Next, "``, ``"After that, "`` ...), sentences start with a
capital and end with a full stop. Every sub-task's ``[start, end)`` characters in the
text are returned with it, so generated instructions are labelled for the parser.

"""

from __future__ import annotations

from typing import Sequence

import numpy as np

PHRASES = {
    "goTo": ("walk to the {}", "go to the {}", "head over to the {}", "make your way to the {}", "approach the {}",
             "walk over to the {}"),
    "goPast": ("walk past the {}", "go past the {}", "pass the {}", "continue past the {}", "walk by the {}",
               "move past the {}"),
    "goInto": ("go into the {}", "enter the {}", "walk into the {}", "step into the {}", "head into the {}",
               "turn into the {}"),
    "goThrough": ("walk through the {}", "go through the {}", "cross the {}", "pass through the {}",
                  "continue through the {}", "make your way through the {}"),
    "exit": ("exit the {}", "leave the {}", "walk out of the {}", "go out of the {}", "step out of the {}",
             "get out of the {}"),
}
"""Clauses per action; ``{}`` is the landmark."""

FINAL_PHRASES = {
    "goTo": ("stop at the {}", "wait by the {}", "go to the {} and stop", "stop next to the {}",
             "walk to the {} and wait there"),
}
"""Extra phrasings of a goTo that ends the instruction (where to stop)."""

HALLWAY_PHRASES = ("walk down the {}", "go down the {}")
"""goThrough phrasings for long passages (``hallway`` landmarks)."""

CONNECTIVES = (", then ", " and ", ". Then ", ". Next, ", ". After that, ", ", and then ", ". ")
"""What joins two clauses."""


def _clause(action: str, landmark: str, last: bool, rng: np.random.Generator) -> str:
    options = list(PHRASES[action])
    if last:
        options += FINAL_PHRASES.get(action, ())
    if action == "goThrough" and "hall" in landmark:
        options += HALLWAY_PHRASES
    return options[int(rng.integers(len(options)))]


def write_instruction(subtasks: Sequence, rng: np.random.Generator) -> tuple[str, list[tuple[int, int]]]:
    """The instruction text of ``subtasks`` (objects with ``action`` and ``landmark``)
    and the ``[start, end)`` character span of each sub-task's clause."""
    text = ""
    spans = []
    sentence_start = True
    for k, subtask in enumerate(subtasks):
        if k:
            connective = CONNECTIVES[int(rng.integers(len(CONNECTIVES)))]
            text += connective
            sentence_start = connective.startswith(". ")
            if sentence_start and connective != ". ":
                sentence_start = False  # "Next, " is already capitalised
        clause = _clause(subtask.action, subtask.landmark, k == len(subtasks) - 1, rng).format(subtask.landmark)
        if sentence_start:
            clause = clause[0].upper() + clause[1:]
        spans.append((len(text), len(text) + len(clause)))
        text += clause
        sentence_start = False
    return text + ".", spans
