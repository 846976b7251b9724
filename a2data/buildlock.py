"""One ``a2data build`` per dataset folder: an exclusive ``flock`` on ``meta/build.lock``.

The kernel frees the lock when the build's process dies, so a killed build leaves no stale
lock; the file says which process holds it. Forked pool workers close their copies of the
lock file at once (:func:`os.register_at_fork`), so that a worker outliving a killed build
does not keep the folder locked.
"""

from __future__ import annotations

import fcntl
import os
from contextlib import contextmanager

from .errors import InputError, OutputError
from .shards import DatasetLayout

LOCK_NAME = "build.lock"
"""Lock file in ``meta/``: one build per dataset folder (``fcntl.flock``; the kernel frees it when the process dies)."""


@contextmanager
def build_lock(layout: DatasetLayout):
    """Hold an exclusive ``flock`` on ``meta/build.lock`` (released by the kernel if the process dies)."""
    try:
        layout.meta_dir.mkdir(parents=True, exist_ok=True)
        handle = open(layout.meta_dir / LOCK_NAME, "a+", encoding="utf-8")
    except OSError as error:
        raise OutputError(f"--out {layout.root}: cannot write there ({error.strerror})") from None
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            raise InputError(f"--out {layout.root}: another a2data build is writing to this dataset ({holder} holds "
                             f"{layout.meta_dir / LOCK_NAME}); wait for it to finish or choose another --out") from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"a2data build, pid {os.getpid()}\n")
        handle.flush()
        _HELD_LOCKS.add(handle)
        yield
    finally:
        _HELD_LOCKS.discard(handle)
        handle.close()


_HELD_LOCKS: set = set()
"""Open lock files of builds running in this process. A forked pool worker closes its copies
(:func:`_release_locks_in_child`): a worker that outlives a killed build by the moment it takes
to notice would otherwise keep the dataset locked."""


def _release_locks_in_child() -> None:
    for handle in list(_HELD_LOCKS):
        handle.close()  # this process's descriptor only: the build's lock stays (no LOCK_UN)
    _HELD_LOCKS.clear()


os.register_at_fork(after_in_child=_release_locks_in_child)
