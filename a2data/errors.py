"""The one exception hierarchy of a2data.

Every error a user can cause (a bad URI, a malformed file, a wrong flag) is an
:class:`InputError`; the CLI prints its message without a traceback and exits 2.
Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class A2DataError(Exception):
    """Base class of every error raised on purpose by a2data."""


class InputError(A2DataError):
    """Bad user input: names the input (file, line, field) and what was expected."""


class SceneError(InputError):
    """A scene cannot be loaded or has no usable geometry (no floor, no regions...)."""


class DatasetError(InputError):
    """A dataset directory or shard is missing, of another schema, or corrupt."""


class SamplingError(A2DataError):
    """Episodes could not be sampled (too many rejections, no eligible region)."""


class OutputError(InputError):
    """The output folder cannot be written: full, over quota, read-only or not permitted."""
