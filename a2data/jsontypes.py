"""One JSON round trip for config dataclasses and metadata (``info.json``, checkpoints' configs).

:func:`to_json` turns dataclasses, tuples, paths and numpy values into plain JSON types;
:func:`config_from_json` builds a config dataclass back from them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np


MAX_JSON_DEPTH = 100
"""Deepest nesting of arrays and objects read from a file: every format we read is a few
levels deep, and Python's own recursion ends (a ``RecursionError``) a few thousand down."""


def json_depth(value: Any) -> int:
    """Nesting depth of a parsed JSON value (a scalar is 0), without recursion.

    >>> json_depth([[1], {"a": [2]}]), json_depth(3)
    (3, 0)
    """
    deepest, todo = 0, [(value, 1)]
    while todo:
        item, depth = todo.pop()
        if isinstance(item, dict):
            item = list(item.values())
        if isinstance(item, list):
            deepest = max(deepest, depth)
            todo.extend((v, depth + 1) for v in item if isinstance(v, (list, dict)))
    return deepest


def parse_json(text: str | bytes, where: str, error=None) -> Any:
    """``json.loads`` for text read from a file or a peer: invalid JSON and nesting deeper than
    :data:`MAX_JSON_DEPTH` are an ``error`` (default :class:`~a2data.errors.InputError`) that
    names ``where`` (the file) and the line, never a ``RecursionError``."""
    import json

    from .errors import InputError

    error = error or InputError
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise error(f"{where}, line {e.lineno}: not valid JSON: {e.msg} at line {e.lineno} column {e.colno}") from None
    except RecursionError:
        raise error(f"{where}: JSON nested deeper than {MAX_JSON_DEPTH} levels; not a file this tool writes or reads") from None
    except (ValueError, TypeError) as e:
        raise error(f"{where}: not valid JSON ({e})") from None
    if json_depth(value) > MAX_JSON_DEPTH:
        raise error(f"{where}: JSON nested deeper than {MAX_JSON_DEPTH} levels; not a file this tool writes or reads")
    return value


def finite_number(value: Any) -> bool:
    """A JSON number (not a bool) that is finite as a float: ``-10**19`` is, ``10**400`` and NaN are not.

    >>> [finite_number(v) for v in (1, -10**19, 2.5, 10**400, float("nan"), True, "1")]
    [True, True, True, False, False, False, False]
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def to_json(value: Any) -> Any:
    """``value`` as plain JSON types: dataclasses → dicts, tuples → lists, paths → POSIX
    strings, numpy scalars/arrays → Python numbers/lists.

    >>> to_json({"a": (1, 2), "b": np.float64(0.5), "p": Path("x/y")})
    {'a': [1, 2], 'b': 0.5, 'p': 'x/y'}
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_json(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, Mapping):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return value.as_posix()
    return value


def _type_problem(value: Any, default: Any) -> str | None:
    """What is wrong with a recorded ``value`` for a field whose default is ``default`` (None: nothing)."""
    if default is None:
        return None
    if isinstance(default, bool):
        ok, what = isinstance(value, bool), "true or false"
    elif isinstance(default, int):
        ok, what = isinstance(value, int) and not isinstance(value, bool), "an int"
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        what = "a finite number"
    elif isinstance(default, (str, Path)):
        ok, what = isinstance(value, str), "a string"
    elif isinstance(default, tuple):
        ok, what = isinstance(value, list) and len(value) <= MAX_CONFIG_LIST, f"a list (at most {MAX_CONFIG_LIST} items)"
        if ok and default and not isinstance(default[0], tuple):
            bad = [_type_problem(v, default[0]) for v in value]
            if any(bad):
                return f"items: {next(b for b in bad if b)}"
    else:
        return None
    return None if ok else f"expected {what}, got {type(value).__name__} {str(value)[:40]!r}"


MAX_CONFIG_LIST = 10_000
"""Longest list a recorded config field may hold."""


def config_from_json(cls, values: Mapping[str, Any], where: str = ""):
    """A config dataclass from its recorded JSON (:func:`to_json`): unknown keys ignored,
    lists back to tuples where the field's default is a tuple. Every value is checked
    against its field's default type (an int field holding ``"128"`` is refused), then
    by the class's own bounds; :class:`~a2data.errors.InputError` naming ``where`` and
    each bad field otherwise.

    >>> from a2data.agent import AgentConfig
    >>> config_from_json(AgentConfig, {"image_width": 64, "unknown": 1}).image_width
    64
    """
    from .errors import InputError

    prefix = f"{where}: " if where else ""
    if not isinstance(values, Mapping):
        raise InputError(f"{prefix}expected an object of {cls.__name__} fields, got {type(values).__name__}")
    known = {f.name for f in fields(cls)}
    kwargs, problems = {}, []
    for name, value in dict(values or {}).items():
        if name not in known:
            continue
        default = getattr(cls, name, None)
        problem = _type_problem(value, default)
        if problem is not None:
            problems.append(f"{name}: {problem}")
            continue
        kwargs[name] = tuple(value) if isinstance(value, list) and isinstance(default, tuple) else value
    if problems:
        raise InputError(f"{prefix}" + "; ".join(problems))
    try:
        return cls(**kwargs)
    except (InputError, ValueError, TypeError) as error:
        raise InputError(f"{prefix}{error}") from None
