"""Vision-and-language navigation on top of the action navigators (A²Nav §3.2).

:mod:`a2train.vln.subtask` (the ``SubTask`` type, ``ACTIONS``), :mod:`a2train.vln.rules`
(the offline rule parser and its word lists in :mod:`a2train.vln.lexicon`),
:mod:`a2train.vln.llm` (a chat-completions parser), :mod:`a2train.vln.actionmap`
(free-form actions → the five), :mod:`a2train.vln.parsing` (``parse`` and the
``a2train parse`` config), :mod:`a2train.vln.r2r` (R2R files → JSON lines) and
:mod:`a2train.vln.scoring` (parser scores against labels). Nothing here imports torch
(except the optional CLIP text encoder, when asked for).
"""

from .parsing import PARSERS, ParseConfig, parse
from .subtask import ACTIONS, KINDS, SubTask, head_noun

__all__ = ["ACTIONS", "KINDS", "PARSERS", "ParseConfig", "SubTask", "head_noun", "parse"]
