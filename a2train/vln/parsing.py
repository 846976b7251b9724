"""``parse(instruction, parser=...)`` and the ``a2train parse`` command's configuration.

>>> [s.to_dict()["action"] for s in parse("Walk through the kitchen and into the hallway.")]
['goThrough', 'goInto']
>>> parse("   ")
[]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from a2data.errors import InputError

from .llm import LLMConfig, LLMParser
from .rules import parse_rules
from .subtask import SubTask

PARSERS = ("rules", "llm")
"""The parsers: ``rules`` (offline, the default) and ``llm`` (a chat-completions endpoint)."""


@dataclass(frozen=True)
class ParseConfig:
    """``a2train parse``: one instruction, or every instruction of an R2R-format file."""

    instruction: str | None = None
    """The instruction to parse (when no ``r2r`` file is given)."""
    r2r: Path | None = None
    """R2R / FG-R2R / RxR-format JSON file: a list of items with ``path_id`` and ``instructions``."""
    out: Path | None = None
    """JSON-lines output for ``r2r`` (one line per instruction)."""
    parser: str = "rules"
    """Which parser: ``rules`` or ``llm``."""
    llm: LLMConfig = field(default_factory=LLMConfig)
    """Endpoint, model, retries and cache of the ``llm`` parser."""
    max_words: int = 1000
    """Longest instruction accepted, in words (R2R's are under 100; longer ones are refused, not truncated)."""
    progress: bool = True
    """Show a progress bar while parsing a file."""

    def __post_init__(self) -> None:
        if self.parser not in PARSERS:
            raise InputError(f"--parser {self.parser!r}: expected one of {', '.join(PARSERS)}")
        if self.max_words < 1:
            raise InputError(f"max_words {self.max_words}: expected a positive number")


class Parser(Protocol):
    name: str

    def parse(self, instruction: str) -> list[SubTask]:
        """Sub-tasks of one instruction in path order."""


class RuleParser:
    """The rule parser of :mod:`a2train.vln.rules` behind the :class:`Parser` interface."""

    name = "rules"

    def parse(self, instruction: str) -> list[SubTask]:
        return parse_rules(instruction)


def make_parser(config: ParseConfig) -> Parser:
    """The parser a config names (the LLM one is built with its endpoint settings)."""
    return RuleParser() if config.parser == "rules" else LLMParser(config.llm)


def check_instruction(instruction: object, max_words: int = ParseConfig.max_words) -> str:
    """The instruction if it can be parsed; an :class:`InputError` saying why not otherwise."""
    if not isinstance(instruction, str):
        raise InputError(f"instruction: expected a string, got {type(instruction).__name__}")
    words = len(instruction.split())
    if words > max_words:
        raise InputError(f"instruction has {words} words; at most {max_words} are parsed "
                         "(R2R instructions have under 100)")
    return instruction


def parse(instruction: str, parser: str | Parser = "rules", llm: LLMConfig | None = None,
          max_words: int = ParseConfig.max_words) -> list[SubTask]:
    """Sub-tasks of one instruction, in path order; ``[]`` for an empty or non-English one.

    ``parser`` is ``"rules"`` (default), ``"llm"`` (with ``llm`` settings) or a :class:`Parser`.
    Raises :class:`InputError` for a non-string or an instruction over ``max_words`` words.
    """
    check_instruction(instruction, max_words)
    if isinstance(parser, str):
        parser = make_parser(ParseConfig(parser=parser, llm=llm or LLMConfig()))
    return parser.parse(instruction)
