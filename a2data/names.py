"""Names read from data that become path components: one check, used everywhere.

A dataset's meta tables and ``info.json`` are data, not code: a scene id, an action
or a split name read from them may end up as a folder or file name (shards,
exports, figures, embeddings). :func:`check_path_name` refuses anything that could
reach outside the folder it is joined to, or that no file system shows faithfully.

>>> check_path_name("procedural-3", "scene id")
'procedural-3'
>>> check_path_name("../x", "scene id")
Traceback (most recent call last):
...
a2data.names.UnsafeNameError: scene id '../x': not a plain file or folder name (it holds a path separator)
"""

from __future__ import annotations

from .errors import DatasetError

MAX_NAME_BYTES = 255
"""Longest file name (UTF-8 bytes) the common file systems accept."""
SEPARATORS = ("/", "\\")
"""Path separators of POSIX and Windows: a name holds neither, whatever the host."""


class UnsafeNameError(DatasetError, ValueError):
    """A name that would not stay one path component (a :class:`DatasetError`, also a ``ValueError``)."""


def path_name_problem(value: object) -> str | None:
    """What keeps ``value`` from being a single, plain path component; None when it is fine."""
    if not isinstance(value, str):
        return f"expected a string, got {type(value).__name__}"
    if not value:
        return "empty"
    if value in (".", ".."):
        return "a relative folder reference"
    if any(s in value for s in SEPARATORS):
        return "it holds a path separator"
    if "\x00" in value:
        return "it holds a NUL byte"
    if any(ord(c) < 0x20 or 0x7F <= ord(c) < 0xA0 for c in value):
        return "it holds a control character"
    if value[1:2] == ":" and value[:1].isalpha():
        return "it starts with a drive letter"
    if len(value.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES:
        return f"longer than {MAX_NAME_BYTES} bytes"
    return None


def check_path_name(value: object, what: str) -> str:
    """``value`` when it is one plain path component, else :class:`UnsafeNameError` naming ``what``.

    Refused: non-strings, empty names, ``.`` and ``..``, path separators (``/``, ``\\``),
    NUL and other control characters, drive prefixes (``C:``) and names over
    :data:`MAX_NAME_BYTES` bytes.
    """
    problem = path_name_problem(value)
    if problem is not None:
        raise UnsafeNameError(f"{what} {value!r}: not a plain file or folder name ({problem})")
    return value  # type: ignore[return-value]
