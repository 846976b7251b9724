"""A least-recently-used cache of values that are expensive to make.

One small class for the toolkit's bounded caches: open Parquet files and decoded
row groups in the reader, prepared scenes in a build worker, loaded scenes in a
training environment. ``functools.lru_cache`` does not fit them: their keys are
not a function's arguments, and a cache belongs to one object, not to a module.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Callable, Generic, Hashable, TypeVar

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class LRUCache(Generic[K, V]):
    """At most ``size`` values; making one more drops the least recently used.

    >>> cache = LRUCache(2)
    >>> [cache.get_or_make(k, lambda: k * 10) for k in (1, 2, 1, 3)]
    [10, 20, 10, 30]
    >>> sorted(cache.keys())  # 2 was the least recently used when 3 came
    [1, 3]
    >>> cache[3], 2 in cache, len(cache)
    (30, False, 2)
    """

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"LRUCache size must be >= 1, got {size}")
        self.size = size
        self._values: OrderedDict[K, V] = OrderedDict()

    def get_or_make(self, key: K, make: Callable[[], V]) -> V:
        """The value of ``key``, made by ``make()`` (and kept) if absent; marks it most recently used."""
        if key in self._values:
            self._values.move_to_end(key)
            return self._values[key]
        value = make()
        self._values[key] = value
        while len(self._values) > self.size:
            self._values.popitem(last=False)
        return value

    def __getitem__(self, key: K) -> V:
        """The value of ``key`` (KeyError if absent), without changing the order of use."""
        return self._values[key]

    def __contains__(self, key: object) -> bool:
        return key in self._values

    def __len__(self) -> int:
        return len(self._values)

    def keys(self) -> list[K]:
        """Keys, least recently used first."""
        return list(self._values)
