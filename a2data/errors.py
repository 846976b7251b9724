"""The one exception hierarchy of a2data.

Every error a user can cause (a bad URI, a malformed file, a wrong flag, a config
value out of range) is an :class:`InputError`; the CLI prints its message without a
traceback and exits 2. Anything else is a bug and keeps its traceback: checks on
arrays that the toolkit's own functions pass each other (a pose, a ray batch, a
record's field) raise ``ValueError``, as numpy does, so a wrong shape found deep in
a build points at the code that made it.

The rule, where a check lives:

- a config dataclass's ``__post_init__`` → :class:`InputError` (its values come from
  the CLI, a URI's options or a user's script);
- reading a file (scene, manifest, shard, ``info.json``) → :class:`SceneError` /
  :class:`DatasetError`, naming the file (and line, row or field);
- an internal array or invariant → ``ValueError`` (or ``assert``).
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
