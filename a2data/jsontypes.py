"""One JSON round trip for config dataclasses and metadata (``info.json``, checkpoints' configs).

:func:`to_json` turns dataclasses, tuples, paths and numpy values into plain JSON types;
:func:`config_from_json` builds a config dataclass back from them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np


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


def config_from_json(cls, values: Mapping[str, Any]):
    """A config dataclass from its recorded JSON (:func:`to_json`): unknown keys ignored,
    lists back to tuples where the field's default is a tuple."""
    known = {f.name for f in fields(cls)}
    kwargs = {}
    for name, value in dict(values or {}).items():
        if name not in known:
            continue
        default = getattr(cls, name, None)
        kwargs[name] = tuple(value) if isinstance(value, list) and isinstance(default, tuple) else value
    return cls(**kwargs)
