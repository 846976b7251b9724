"""Files written whole or not at all, and the sha256 of what was written.

:func:`atomic_write` runs a writer on a hidden temporary name beside the final
file (:data:`TEMP_NAME`), fsyncs it, renames it over the final name and fsyncs the
folder, so a reader (or a resumed build) never sees a half-written file under a
final name, and a crash leaves the previous file as it was. Shards, meta tables,
``info.json``, embeddings, exports and training checkpoints are all written
through it.
"""

from __future__ import annotations

import hashlib
import itertools
import os
from pathlib import Path
from typing import Callable

TEMP_NAME = ".{name}.tmp-{pid}-{serial}"
"""Temporary name beside the final file: hidden, unique per process and write."""

_serial = itertools.count()


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, write: Callable[[Path], None]) -> str:
    """Run ``write(tmp)`` on a hidden name beside ``path``, fsync, rename; return the sha256.

    On any failure the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(TEMP_NAME.format(name=path.name, pid=os.getpid(), serial=next(_serial)))
    try:
        write(tmp)
        _fsync_path(tmp)
        digest = sha256_file(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_path(path.parent)
    return digest


def sha256_file(path: Path | str, chunk_bytes: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(chunk_bytes), b""):
            h.update(chunk)
    return h.hexdigest()
