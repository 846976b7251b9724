"""Pinned bytes of a small build, one digest per action.

Refactors and speed work must keep every episode exactly as it was. A change that
alters episodes on purpose (a fix) updates the digests below, and its commit message
says why. The digests are for this project's reference environment (the pinned
torch/numpy/embree and zlib of the README's install); another zlib may compress the
PNGs differently, other library builds round floats differently.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from dataset_fixtures import build_dataset

ACTIONS = ("goTo", "goPast", "goInto", "goThrough", "exit")
SCENES = ("procedural:0", "procedural:5?rooms=8")

PINNED = {
    "goTo": "d7f0b7e58de6609cefe9f3cb665916b2719ecf3dc7686f4b3f12087f401c478c",
    "goPast": "ca551bd85755be0871021050a01c2b0a0d4cf0252408ce43bfe4754b768a6023",
    "goInto": "b8392689493d6d0015c611dfd1b3159405a2bd2abadb0503325817c52af9efcb",
    "goThrough": "e71c769a34c2052e6d1d1105f86af38fbc43acb2fb9519cc641d7fd43cb07edd",
    "exit": "12ef44dae07f6ca1d446ddefc77d34d50bcd7ce576b58df6de4a496b2b96d77b",
}


def shards_digest(dataset: Path, action: str) -> str:
    """SHA-256 over (relative path, file sha256) of every shard of ``action``, in path order."""
    digest = hashlib.sha256()
    files = sorted((dataset / "data" / action).rglob("*.parquet"))
    assert files, f"no shards for {action}"
    for file in files:
        digest.update(file.relative_to(dataset).as_posix().encode())
        digest.update(hashlib.sha256(file.read_bytes()).digest())
    return digest.hexdigest()


@pytest.fixture(scope="module")
def small_build(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("pinned"), SCENES, ACTIONS, episodes=6, shard_size=4)


@pytest.mark.parametrize("action", ACTIONS)
def test_shards_match_pinned_digest(small_build: Path, action: str) -> None:
    assert shards_digest(small_build, action) == PINNED[action], (
        f"{action} shards changed: episodes differ from the pinned build "
        "(update PINNED only for a deliberate change, and say why in the commit)"
    )
