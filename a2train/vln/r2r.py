"""R2R-format instruction files in, parsed JSON lines out.

R2R, FG-R2R and RxR share the shape the parser needs: a JSON list of items, each with
a ``path_id`` and its ``instructions`` (a list of strings; RxR's single
``instruction`` string is accepted too). One output line per instruction:
``{"path_id", "instruction_index", "instruction", "subtasks": [{"action", "landmark",
"kind", "span"}]}``; an instruction that cannot be parsed gets ``"subtasks": []`` and
an ``"error"`` instead of stopping the file.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from a2data.errors import InputError

from .llm import LLMUnreachable
from .parsing import Parser, check_instruction

MAX_REPORTED_PROBLEMS = 10
"""Bad items named in one error before the rest are counted."""


@dataclass(frozen=True)
class R2RInstruction:
    path_id: int | str
    instruction_index: int
    instruction: str


@dataclass(frozen=True)
class ParseFileResult:
    """What ``parse_file`` wrote: counts for the summary line."""

    out: Path
    instructions: int
    subtasks: int
    failed: int
    action_mappings: int
    kept: Path | None = None
    """An earlier ``--out`` left as it was (every line of it parsed), when this run had failures:
    ``out`` is then ``<out>.failed`` beside it."""


def read_r2r(path: Path | str) -> list[R2RInstruction]:
    """Every instruction of an R2R-format file; one :class:`InputError` naming every bad item."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read as UTF-8 text: {e}") from None
    from a2data.jsontypes import parse_json

    items = parse_json(text, str(path), InputError)
    if not isinstance(items, list):
        raise InputError(f"{path}: expected a JSON list of R2R items (objects with path_id and instructions), "
                         f"got a JSON {type(items).__name__}")
    out: list[R2RInstruction] = []
    problems: list[str] = []
    for k, item in enumerate(items):
        where = f"item {k}"
        if not isinstance(item, dict):
            problems.append(f"{where}: expected an object, got {type(item).__name__}")
            continue
        path_id = item.get("path_id", item.get("instruction_id"))
        if not isinstance(path_id, (int, str)) or isinstance(path_id, bool):
            problems.append(f"{where}: missing path_id (an integer or string)")
            continue
        instructions = item.get("instructions", None)
        if instructions is None and isinstance(item.get("instruction"), str):
            instructions = [item["instruction"]]
        if not isinstance(instructions, list) or not all(isinstance(s, str) for s in instructions):
            problems.append(f"{where} (path_id {path_id}): 'instructions' must be a list of strings")
            continue
        out.extend(R2RInstruction(path_id, j, s) for j, s in enumerate(instructions))
    if problems:
        more = len(problems) - MAX_REPORTED_PROBLEMS
        shown = "; ".join(problems[:MAX_REPORTED_PROBLEMS]) + (f"; and {more} more" if more > 0 else "")
        raise InputError(f"{path}: not in R2R format: {shown}")
    return out


def _lines(instructions: list[R2RInstruction], parser: Parser, max_words: int,
           progress: Callable[[int], None] | None) -> Iterator[tuple[dict, int, bool]]:
    detailed = getattr(parser, "parse_detailed", None)
    for item in instructions:
        record: dict = {"path_id": item.path_id, "instruction_index": item.instruction_index,
                        "instruction": item.instruction}
        mappings = 0
        try:
            check_instruction(item.instruction, max_words)
            if detailed is not None:
                result = detailed(item.instruction)
                subtasks = result.subtasks
                if result.mappings:
                    record["action_mappings"] = [m.to_dict() for m in result.mappings]
                    mappings = len(result.mappings)
            else:
                subtasks = parser.parse(item.instruction)
            record["subtasks"] = [s.to_dict() for s in subtasks]
            ok = True
        except LLMUnreachable:
            raise  # the whole file would fail: stop, and leave --out as it was
        except InputError as e:
            record["subtasks"] = []
            record["error"] = str(e)
            ok = False
        if progress is not None:
            progress(1)
        yield record, mappings, ok


FAILED_SUFFIX = ".failed"
"""Appended to ``--out`` for a run with failures that would have replaced a file whose every line parsed."""


def _every_line_parsed(path: Path) -> bool:
    """``path`` is an earlier output in which no line has an ``error``."""
    try:
        with path.open(encoding="utf-8") as f:
            return all("error" not in json.loads(line) for line in f if line.strip())
    except (OSError, ValueError, TypeError):
        return False


def parse_file(path: Path | str, out: Path | str, parser: Parser, max_words: int,
               progress: Callable[[int], None] | None = None) -> ParseFileResult:
    """Parse every instruction of ``path`` into JSON lines at ``out`` (written whole, then renamed).

    A run in which some instructions failed never replaces an earlier ``out`` whose every line
    parsed: its lines go to ``<out>.failed`` instead (:attr:`ParseFileResult.kept`)."""
    instructions = read_r2r(path)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + f".tmp{os.getpid()}")
    n_sub = failed = mapped = 0
    try:
        with tmp.open("w", encoding="utf-8") as f:
            for record, mappings, ok in _lines(instructions, parser, max_words, progress):
                f.write(json.dumps(record, ensure_ascii=False) + "\n")
                n_sub += len(record["subtasks"])
                failed += not ok
                mapped += mappings
        kept = out if failed and out.is_file() and _every_line_parsed(out) else None
        written = out.with_name(out.name + FAILED_SUFFIX) if kept is not None else out
        os.replace(tmp, written)
    finally:
        tmp.unlink(missing_ok=True)
    return ParseFileResult(written, len(instructions), n_sub, failed, mapped, kept)
