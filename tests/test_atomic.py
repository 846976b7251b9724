"""Atomic writes: the final name holds the old file or the whole new one, never a part."""

from __future__ import annotations

import hashlib

import pytest

from a2data.atomic import atomic_write, sha256_file


def test_atomic_write_returns_the_digest_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "sub" / "file.bin"
    digest = atomic_write(path, lambda tmp: tmp.write_bytes(b"hello"))
    assert path.read_bytes() == b"hello"
    assert digest == hashlib.sha256(b"hello").hexdigest() == sha256_file(path)
    assert [p.name for p in path.parent.iterdir()] == ["file.bin"]


def test_a_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "file.bin"
    atomic_write(path, lambda tmp: tmp.write_bytes(b"old"))
    seen = []

    def half_write(tmp):
        seen.append(tmp.name)
        tmp.write_bytes(b"ne")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, half_write)
    assert seen[0].startswith(".file.bin.tmp-")  # hidden, beside the final file
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["file.bin"]
