"""Scores of a parser against hand-labelled sub-tasks (the ``benchmarks/parser.py`` figures).

A predicted sub-task matches a labelled one when the actions are equal and the
landmarks' head nouns (:func:`~a2train.vln.subtask.head_noun`) are equal, and matches
are taken **in order**: the most pairs of a common subsequence (LCS). Precision,
recall and F1 count those matches over all instructions. Action accuracy is measured
on the pairs an in-order alignment on the head noun alone matches; the confusion
matrix counts those pairs (rows: labelled action, columns: predicted). The exact
rate is the share of instructions whose (action, head) sequence is the labelled one.

>>> s = score([[("goTo", "the fridge")]], [[("goTo", "fridge"), ("exit", "kitchen")]])
>>> round(s.precision, 2), round(s.recall, 2), s.exact_rate
(1.0, 0.5, 0.0)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

from .subtask import ACTIONS, head_noun

Pair = tuple[str, str]


def _lcs_pairs(a: Sequence, b: Sequence, equal: Callable[[object, object], bool]) -> list[tuple[int, int]]:
    """Index pairs of a longest common subsequence of ``a`` and ``b`` under ``equal``."""
    n, m = len(a), len(b)
    table = [[0] * (m + 1) for _ in range(n + 1)]
    for i in range(n - 1, -1, -1):
        for j in range(m - 1, -1, -1):
            table[i][j] = table[i + 1][j + 1] + 1 if equal(a[i], b[j]) else max(table[i + 1][j], table[i][j + 1])
    pairs, i, j = [], 0, 0
    while i < n and j < m:
        if equal(a[i], b[j]) and table[i][j] == table[i + 1][j + 1] + 1:
            pairs.append((i, j))
            i, j = i + 1, j + 1
        elif table[i + 1][j] >= table[i][j + 1]:
            i += 1
        else:
            j += 1
    return pairs


@dataclass(frozen=True)
class ParserScores:
    """Sub-task P / R / F1, action accuracy on landmark-matched pairs, exact-sequence rate, confusion."""

    instructions: int
    predicted: int
    labelled: int
    matched: int
    landmark_matched: int
    action_correct: int
    exact: int
    confusion: dict[str, dict[str, int]] = field(default_factory=dict)

    @property
    def precision(self) -> float:
        return self.matched / self.predicted if self.predicted else 0.0

    @property
    def recall(self) -> float:
        return self.matched / self.labelled if self.labelled else 0.0

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    @property
    def action_accuracy(self) -> float:
        return self.action_correct / self.landmark_matched if self.landmark_matched else 0.0

    @property
    def exact_rate(self) -> float:
        return self.exact / self.instructions if self.instructions else 0.0

    def confusion_table(self) -> str:
        """The confusion matrix as aligned text (rows: labelled action, columns: predicted)."""
        width = max(len(a) for a in ACTIONS) + 1
        lines = ["label \\ pred".ljust(width + 2) + "".join(a.rjust(width) for a in ACTIONS)]
        for g in ACTIONS:
            lines.append(g.ljust(width + 2) + "".join(str(self.confusion[g][p]).rjust(width) for p in ACTIONS))
        return "\n".join(lines)


def score(predicted: Sequence[Sequence[Pair]], labelled: Sequence[Sequence[Pair]]) -> ParserScores:
    """Scores of ``predicted`` against ``labelled``: one sequence of (action, landmark) per instruction."""
    if len(predicted) != len(labelled):
        raise ValueError(f"{len(predicted)} predictions for {len(labelled)} labelled instructions")
    confusion = {g: {p: 0 for p in ACTIONS} for g in ACTIONS}
    n_pred = n_gold = matched = lm = correct = exact = 0
    for pred, gold in zip(predicted, labelled):
        p = [(a, head_noun(l)) for a, l in pred]
        g = [(a, head_noun(l)) for a, l in gold]
        n_pred += len(p)
        n_gold += len(g)
        matched += len(_lcs_pairs(p, g, lambda x, y: x == y))
        for i, j in _lcs_pairs(p, g, lambda x, y: x[1] == y[1]):
            lm += 1
            correct += p[i][0] == g[j][0]
            if g[j][0] in confusion and p[i][0] in confusion[g[j][0]]:
                confusion[g[j][0]][p[i][0]] += 1
        exact += p == g
    return ParserScores(len(labelled), n_pred, n_gold, matched, lm, correct, exact, confusion)


@dataclass(frozen=True)
class LabelledInstruction:
    """One line of a labels file: ``{"path_id", "instruction", "subtasks": [[action, landmark], ...]}``."""

    line: int
    path_id: object
    instruction: str
    subtasks: list[Pair]


def read_labels(path) -> list[LabelledInstruction]:
    """A labels JSON-lines file (``r2r_dev/labels.jsonl`` format); one error naming every bad line."""
    import json
    from pathlib import Path

    from a2data.errors import InputError

    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read: {e}") from None
    out, problems = [], []
    for k, text in enumerate(lines, 1):
        if not text.strip():
            continue
        try:
            row = json.loads(text)
        except json.JSONDecodeError as e:
            problems.append(f"line {k}: not JSON ({e.msg})")
            continue
        subtasks = row.get("subtasks") if isinstance(row, dict) else None
        if not isinstance(row, dict) or not isinstance(row.get("instruction"), str):
            problems.append(f"line {k}: expected an object with a string 'instruction'")
        elif not isinstance(subtasks, list) or not all(
                isinstance(s, list) and len(s) == 2 and s[0] in ACTIONS and isinstance(s[1], str) for s in subtasks):
            problems.append(f"line {k}: 'subtasks' must be a list of [action, landmark] with action in {ACTIONS}")
        else:
            out.append(LabelledInstruction(k, row.get("path_id"), row["instruction"], [tuple(s) for s in subtasks]))
    if problems:
        raise InputError(f"{path}: " + "; ".join(problems[:10]) + (f"; and {len(problems) - 10} more" if len(problems) > 10 else ""))
    return out
