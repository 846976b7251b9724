"""The one LRU cache: order of use, eviction, failures kept out."""

from __future__ import annotations

import doctest

import pytest

import a2data.cache as cache_module
from a2data.cache import LRUCache


def test_module_doctests():
    assert doctest.testmod(cache_module).failed == 0


def test_makes_each_value_once_while_kept_and_peeking_keeps_the_order():
    made = []
    cache = LRUCache(2)

    def make(key):
        made.append(key)
        return key.upper()

    for key in "abab":
        assert cache.get_or_make(key, lambda: make(key)) == key.upper()
    assert made == ["a", "b"]
    assert cache["a"] == "A"  # a peek: "a" stays the least recently used
    cache.get_or_make("c", lambda: make("c"))
    assert cache.keys() == ["b", "c"] and "a" not in cache


def test_a_failed_make_stores_nothing():
    cache = LRUCache(1)
    with pytest.raises(RuntimeError):
        cache.get_or_make("x", lambda: (_ for _ in ()).throw(RuntimeError("no scene")))
    assert len(cache) == 0 and "x" not in cache
    with pytest.raises(ValueError, match="size"):
        LRUCache(0)
