"""Vision-and-language navigation on top of the action navigators (A²Nav §3.2).

:mod:`a2train.vln.subtask` (the ``SubTask`` type, ``ACTIONS``), :mod:`a2train.vln.rules`
(the offline rule parser and its word lists in :mod:`a2train.vln.lexicon`),
:mod:`a2train.vln.llm` (a chat-completions parser), :mod:`a2train.vln.actionmap`
(free-form actions → the five), :mod:`a2train.vln.parsing` (``parse`` and the
``a2train parse`` config), :mod:`a2train.vln.r2r` (R2R files → JSON lines) and
:mod:`a2train.vln.scoring` (parser scores against labels); the last stage:
:mod:`a2train.vln.executor` (``ActionAwareAgent``: one navigator per action, m_s / m_e),
:mod:`a2train.vln.metrics` (VLN-CE's SR, SPL, NE, OSR, nDTW, SDTW; CSR),
:mod:`a2train.vln.evaluation` (``a2train vln-eval``, ``vln-csr``), :mod:`a2train.vln.vlnce`
(VLN-CE episode files, FG-R2R) and :mod:`a2train.vln.view`
(``a2train vln-view``). Parsing never imports torch (only navigators and the optional
CLIP encoders do, when asked for).
"""

from .parsing import PARSERS, ParseConfig, parse
from .subtask import ACTIONS, KINDS, SubTask, head_noun

__all__ = ["ACTIONS", "KINDS", "PARSERS", "ParseConfig", "SubTask", "head_noun", "parse"]
