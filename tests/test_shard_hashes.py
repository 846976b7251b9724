"""Pinned bytes of a small build, one digest per action.

Refactors and speed work must keep every episode exactly as it was. A change that
alters episodes on purpose (a fix) updates the digests below, and its commit message
says why.

The digests hold for the environment they were pinned in (:data:`PINNED_ENVIRONMENT`,
which ``requirements/lock.txt`` installs): another pyarrow writes other file bytes for
the same rows (its version is in every Parquet footer), another manifold3d triangulates
the generated walls otherwise. So each action pins two digests: the files', and the rows'
(every decoded value), and a failure says which of them moved and which installed
versions differ from the pinned ones. The CPU is recorded but does not matter: ray hits
are recomputed in double precision and a ray on an edge shared by two faces is decided
there too (:mod:`a2data.hitrefine`), angles come from the C library, sorts that meet ties
are stable. The digests were checked on an AVX-512 (X86_V4) machine and on the same
machine under ``qemu-x86_64 -cpu Haswell`` (X86_V3, no AVX-512, which Embree then runs
without): the same bytes.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from a2data.provenance import differences
from dataset_fixtures import build_dataset

ACTIONS = ("goTo", "goPast", "goInto", "goThrough", "exit")
SCENES = ("procedural:0", "procedural:5?rooms=8")

PINNED = {
    "goTo": "d4b045d26f79e935f1656be1f15efbf8c30865f82ebef8e953ee24211bfca204",
    "goPast": "afe7ba50dd506e5b7b0d1e78ea0175ce303d07c4c46aafa1aa448a277fdf1dbf",
    "goInto": "538079254c3f405845f655191f12d42f99f53f71df11830e168a2995d1b3866e",
    "goThrough": "b3693f01d30b8cca3c04e1e9879027a9e33dae83b52735337b3c1636dc2bd8a4",
    "exit": "c84b2be18265e59d13b63d96befe17b8f4dc2ce367268411b5322b3ef6680d0d",
}
"""action → sha256 over (relative path, file sha256) of its shards."""

PINNED_ROWS = {
    "goTo": "651b117c607b7905fab510c60ab892b735cb5954e6e19bb2f70b4a4980954df5",
    "goPast": "2c7df272f4bef625f16b11d00d71908a55c5ca3f57904b3e1c139ba2d75aef99",
    "goInto": "90ab21f97ae8640bea4d48f72187f99fc05709d63b401934cf64734e37b3ad37",
    "goThrough": "e63df985475ca1e379c1d87cede1d3224651ff15a4e6aa0299f2fa2a4a4fcbd4",
    "exit": "46e68fb607abf0e3650747a430377b4f3ade9915f200111ff5f1adee93a1bc50",
}
"""action → sha256 over (relative path, every decoded value) of its shards: what a change of
the Parquet writer leaves alone."""

PINNED_ENVIRONMENT = {
    "numpy": "2.4.6",
    "scipy": "1.17.1",
    "numba": "0.68.1",
    "llvmlite": "0.50.0",
    "embreex": "4.4.0.post1",
    "manifold3d": "4.0.0",
    "trimesh": "5.2.5",
    "opencv": "5.1.0.95",
    "pyarrow": "26.0.1",
    "pillow": "13.0.0",
    "python": "3.11.7",
    "zlib": "1.2.13",
    "cpu": "x86_64 X86_V3",
}
""":func:`a2data.provenance.environment` where the digests were pinned."""


def shards_digest(dataset: Path, action: str) -> str:
    """SHA-256 over (relative path, file sha256) of every shard of ``action``, in path order."""
    digest = hashlib.sha256()
    for file in _shards(dataset, action):
        digest.update(file.relative_to(dataset).as_posix().encode())
        digest.update(hashlib.sha256(file.read_bytes()).digest())
    return digest.hexdigest()


def rows_digest(dataset: Path, action: str) -> str:
    """SHA-256 over (relative path, ``repr`` of every row's decoded values) of every shard of ``action``."""
    digest = hashlib.sha256()
    for file in _shards(dataset, action):
        digest.update(file.relative_to(dataset).as_posix().encode())
        digest.update(repr(pq.read_table(file).to_pylist()).encode())
    return digest.hexdigest()


def _shards(dataset: Path, action: str) -> list[Path]:
    files = sorted((dataset / "data" / action).rglob("*.parquet"))
    assert files, f"no shards for {action}"
    return files


@pytest.fixture(scope="module")
def small_build(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("pinned"), SCENES, ACTIONS, episodes=6, shard_size=4)


@pytest.mark.parametrize("action", ACTIONS)
def test_shards_match_pinned_digest(small_build: Path, action: str) -> None:
    files, rows = shards_digest(small_build, action), rows_digest(small_build, action)
    if (files, rows) == (PINNED[action], PINNED_ROWS[action]):
        return
    found = differences(PINNED_ENVIRONMENT)
    versions = [line for line in found if not line.startswith("cpu ")]
    cpu = "".join(f" (the CPU differs too, {line[4:]}: it should not matter)" for line in found if line.startswith("cpu "))
    what = ("the rows are the pinned ones, the files' bytes are not" if rows == PINNED_ROWS[action]
            else "the episodes differ from the pinned build")
    why = (f"installed versions differ from the pinned environment: {'; '.join(versions)} "
           f"(install requirements/lock.txt to compare)" if versions else
           "in the pinned environment: update PINNED and PINNED_ROWS only for a deliberate change, and say why "
           "in the commit")
    why += cpu
    pytest.fail(f"{action} shards changed: {what}; {why}")
