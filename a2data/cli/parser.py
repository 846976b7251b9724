"""The argparse parser class of both command lines (``a2data`` and ``a2train``).

Two changes from :class:`argparse.ArgumentParser`:

- abbreviations are off: ``--episodes-per-scen 3`` is an error, not a silent
  ``--episodes-per-scene 3`` that changes meaning when another flag is added;
- an unknown argument of a sub-command is reported by that sub-command, with its
  usage and the closest flag it knows, instead of by the top-level parser::

      usage: a2data build [-h] --action ACTION --scenes MANIFEST ...
      a2data build: error: unrecognized arguments: --episode-per-scene 3 (did you mean --episodes-per-scene?)

- a value outside an argument's choices (a mistyped command, too) gets the closest choice::

      a2data: error: argument COMMAND: invalid choice: 'biuld' (choose from ...) (did you mean build?)

Sub-parsers made with ``add_subparsers().add_parser`` are of the same class.
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys

SUGGESTION_CUTOFF = 0.6
"""Least :func:`difflib.get_close_matches` similarity of a suggested flag or choice (0–1)."""

_INVALID_CHOICE = re.compile(r"^argument (?P<name>.+?): invalid choice: '(?P<value>[^']*)'")


def suggest_flag(unknown: str, known: list[str]) -> str | None:
    """The known option string closest to ``unknown`` (``--flag=value`` counts as ``--flag``), or None.

    >>> suggest_flag("--episode-per-scene", ["--episodes-per-scene", "--seed"])
    '--episodes-per-scene'
    >>> suggest_flag("--zzz", ["--seed"]) is None
    True
    """
    name = unknown.split("=", 1)[0]
    close = difflib.get_close_matches(name, known, n=1, cutoff=SUGGESTION_CUTOFF)
    return close[0] if close else None


class CommandParser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` without abbreviations whose every parser
    (top level or sub-command) rejects the arguments it does not know itself, and
    names the closest known flag of each unknown one in any error."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self._given: list[str] = []

    def parse_known_args(self, args=None, namespace=None):
        self._given = list(sys.argv[1:] if args is None else args)
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace, extras

    def error(self, message: str):
        unknown = self._unknown_flags()
        if unknown and not message.startswith("unrecognized"):
            message += f"; unrecognized arguments: {' '.join(unknown)}"
        hint = did_you_mean(unknown, [s for s in self._option_string_actions if s.startswith("--")])
        super().error(message + (hint or self._closest_choice(message)))

    def _closest_choice(self, message: str) -> str:
        """`` (did you mean X?)`` for an ``invalid choice`` error whose value is close to a choice."""
        match = _INVALID_CHOICE.match(message)
        if match is None:
            return ""
        for action in self._actions:
            if action.choices is not None and argparse._get_action_name(action) == match["name"]:
                close = difflib.get_close_matches(match["value"], [str(c) for c in action.choices], n=1,
                                                  cutoff=SUGGESTION_CUTOFF)
                return f" (did you mean {close[0]}?)" if close else ""
        return ""

    def _unknown_flags(self) -> list[str]:
        """The ``--flags`` this parser was given and does not know (a parser with
        sub-commands looks only before the first sub-command)."""
        given = self._given
        if self._subparsers is not None:
            first = next((i for i, a in enumerate(given) if not a.startswith("-")), len(given))
            given = given[:first]
        return [a for a in given if a.startswith("--") and a.split("=", 1)[0] not in self._option_string_actions]


def did_you_mean(unknown: list[str], known: list[str]) -> str:
    """`` (did you mean --x?)`` for the unknown flags close to known ones, else ``""``."""
    hints = [(arg.split("=", 1)[0], match) for arg in unknown if (match := suggest_flag(arg, known)) is not None]
    if len(hints) == 1:
        return f" (did you mean {hints[0][1]}?)"
    if hints:
        return f" (did you mean {', '.join(f'{match} for {arg}' for arg, match in hints)}?)"
    return ""
