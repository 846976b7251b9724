"""``a2data`` command line: one sub-command per module in this package.

User errors (:class:`~a2data.errors.InputError`) print one line and exit 2; the
traceback is kept for bugs.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = {
    "scene": "Load a scene, print its levels, regions and entrances, draw its top-down map.",
    "build": "Sample action-specific episodes from the scenes of a manifest into Parquet shards.",
    "view": "Browse a dataset or one shard in Rerun: scenes, maps, entrances, replayed expert episodes.",
    "stats": "PNG figures and a Markdown summary of a dataset.",
    "verify": "Check every shard against meta/ and every row's invariants; exit 1 on any problem.",
    "embed": "CLIP image embeddings of every goal image, written beside the shards.",
    "export": "Write a dataset as habitat-lab PointNav-v1 episodes (and ZSON goal caches).",
}


def report_problems(command: str, problems: list[str]) -> int:
    """Print what a reading command had to leave out (to stderr); exit code 1 if anything, else 0."""
    for problem in problems:
        print(f"a2data {command}: left out: {problem}", file=sys.stderr)
    if problems:
        print(f"a2data {command}: {len(problems)} problem(s), the rest is shown; run `a2data verify` for the full list",
              file=sys.stderr)
    return 1 if problems else 0


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; with ``only``, just that command's module is imported and gets its
    options (``""``: none, enough for the command list, ``--help`` and ``--version``). A
    command module imports what it runs on (the build's scene and path code, Rerun, CLIP …),
    a second or more each, and one command line should not pay for all of them."""
    from .. import __version__
    from .parser import CommandParser

    parser = CommandParser(prog="a2data", description="A²Nav action-aware navigation data toolkit.")
    parser.add_argument("--version", action="version", version=f"a2data {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, help_text in COMMANDS.items():
        command = sub.add_parser(name, help=help_text, description=help_text)
        if only is None or only == name:
            importlib.import_module(f".{name}", __name__).add_arguments(command)
    return parser


def main(argv: list[str] | None = None) -> int:
    from ..errors import InputError

    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else "")
    args = parser.parse_args(argv)
    module = importlib.import_module(f".{args.command}", __name__)
    try:
        return int(module.run(args) or 0)
    except InputError as error:
        print(f"a2data {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"a2data {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and friends: stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
