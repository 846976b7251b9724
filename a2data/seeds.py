"""Reproducible seeds: derived from named parts through SHA-256, never ``hash()``.

The same ``(global seed, scene id, action, shard index)`` gives the same seed in
every process, whatever the number of workers or the order tasks run in.
"""

from __future__ import annotations

import hashlib


def derive_seed(*parts: object) -> int:
    """A 63-bit seed from the parts' text, e.g. ``derive_seed(0, "procedural-3", "goTo", 2)``.

    >>> derive_seed(0, "a") == derive_seed(0, "a")
    True
    """
    text = "\x1f".join(repr(p) if not isinstance(p, str) else p for p in parts)
    digest = hashlib.sha256(text.encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "little") >> 1
