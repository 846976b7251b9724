"""Arrow arrays of Python and numpy values, built from their buffers.

``pyarrow.array`` imports pandas on its first call (to ask whether the values are pandas
objects): 0.3–0.6 s of every build process, before its first shard, that no worker pool
shares out. The writers of shards and meta tables build their columns here instead, from
numpy buffers (:meth:`pyarrow.Array.from_buffers`), and never import pandas. The arrays
equal ``pyarrow.array``'s of the same values and type, so the Parquet files are the same
bytes; values that type cannot hold raise, as ``pyarrow.array`` does, rather than being
converted silently.

Types: signed integers, float32/64, bool, string, binary, lists, fixed-size lists and
structs of these; ``None`` is a null in a column of scalars, strings or structs.
"""

from __future__ import annotations

import numbers
from typing import Any, Sequence

import numpy as np
import pyarrow as pa

_INTEGERS = {pa.int8(): np.int8, pa.int16(): np.int16, pa.int32(): np.int32, pa.int64(): np.int64}
_FLOATS = {pa.float32(): np.float32, pa.float64(): np.float64}
_OFFSET_LIMIT = 2**31 - 1
"""Largest offset of a (32-bit) string, binary or list array."""


def arrow_array(values: Sequence[Any] | np.ndarray, arrow_type: pa.DataType) -> pa.Array:
    """The ``arrow_type`` array of ``values`` (a sequence, or a 1-D numpy array for scalar
    types), equal to ``pyarrow.array(values, arrow_type)``. Raises ``TypeError`` /
    ``ValueError`` for a value the type cannot hold."""
    n = len(values)
    if arrow_type in _INTEGERS or arrow_type in _FLOATS:
        dtype = np.dtype(_INTEGERS.get(arrow_type) or _FLOATS[arrow_type])
        if isinstance(values, np.ndarray):
            if values.ndim != 1 or not np.can_cast(values.dtype, dtype, "same_kind") or (
                    dtype.kind == "i" and values.dtype.kind == "f"):
                raise TypeError(f"expected a 1-D array of {arrow_type}, got {values.dtype} {values.shape}")
            data = np.ascontiguousarray(values, dtype)
            if dtype.kind == "i" and values.dtype != dtype and len(values) and not np.array_equal(data, values):
                raise ValueError(f"values out of range for {arrow_type}")
            return pa.Array.from_buffers(arrow_type, n, [None, pa.py_buffer(data)])
        validity, nulls = _validity(values)
        integer = dtype.kind == "i"
        for v in values:
            if v is None:
                continue
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral if integer else numbers.Real):
                raise TypeError(f"expected {'an integer' if integer else 'a number'} for {arrow_type}, got {v!r}")
            if integer and not np.iinfo(dtype).min <= v <= np.iinfo(dtype).max:
                raise ValueError(f"{v} is out of range for {arrow_type}")
        data = np.array([0 if v is None else v for v in values], dtype)
        return pa.Array.from_buffers(arrow_type, n, [validity, pa.py_buffer(data)], null_count=nulls)
    if arrow_type == pa.bool_():
        validity, nulls = _validity(values)
        for v in values:
            if v is not None and not isinstance(v, (bool, np.bool_)):
                raise TypeError(f"expected a bool, got {v!r}")
        bits = np.packbits(np.array([bool(v) for v in values], bool), bitorder="little")
        return pa.Array.from_buffers(arrow_type, n, [validity, pa.py_buffer(bits)], null_count=nulls)
    if pa.types.is_string(arrow_type) or pa.types.is_binary(arrow_type):
        text = pa.types.is_string(arrow_type)
        validity, nulls = _validity(values)
        parts = []
        for v in values:
            if v is None:
                parts.append(b"")
            elif text and isinstance(v, str):
                parts.append(v.encode())
            elif not text and isinstance(v, (bytes, bytearray, memoryview)):
                parts.append(bytes(v))
            else:
                raise TypeError(f"expected {'a str' if text else 'bytes'} for {arrow_type}, got {type(v).__name__}")
        offsets = _offsets([len(p) for p in parts])
        return pa.Array.from_buffers(arrow_type, n, [validity, pa.py_buffer(offsets), pa.py_buffer(b"".join(parts))],
                                     null_count=nulls)
    if pa.types.is_fixed_size_list(arrow_type):
        k = arrow_type.list_size
        for v in values:
            if len(v) != k:
                raise ValueError(f"expected {k} values for {arrow_type}, got {len(v)}")
        return pa.FixedSizeListArray.from_arrays(arrow_array([x for v in values for x in v], arrow_type.value_type), k)
    if pa.types.is_list(arrow_type):
        offsets = _offsets([len(v) for v in values])
        child = arrow_array([x for v in values for x in v], arrow_type.value_type)
        return pa.ListArray.from_arrays(pa.Array.from_buffers(pa.int32(), n + 1, [None, pa.py_buffer(offsets)]), child)
    if pa.types.is_struct(arrow_type):
        children = [arrow_array([None if v is None else v.get(f.name) for v in values], f.type) for f in arrow_type]
        missing = _missing(values)
        mask = pa.Array.from_buffers(pa.bool_(), n, [None, pa.py_buffer(np.packbits(missing, bitorder="little"))])
        return pa.StructArray.from_arrays(children, fields=list(arrow_type), mask=mask if missing.any() else None)
    raise TypeError(f"arrow_array: no conversion to {arrow_type}")


def _missing(values: Sequence[Any]) -> np.ndarray:
    """(n,) bool: which of ``values`` are None (nulls)."""
    return np.fromiter((v is None for v in values), bool, count=len(values))


def _validity(values: Sequence[Any]) -> tuple[pa.Buffer | None, int]:
    """Arrow validity bitmap of ``values`` (None where none is null) and the null count."""
    missing = _missing(values)
    nulls = int(missing.sum())
    if not nulls:
        return None, 0
    return pa.py_buffer(np.packbits(~missing, bitorder="little")), nulls


def _offsets(lengths: Sequence[int]) -> np.ndarray:
    """(n + 1,) int32 start offsets of items of ``lengths``."""
    offsets = np.zeros(len(lengths) + 1, np.int64)
    np.cumsum(lengths, out=offsets[1:])
    if offsets[-1] > _OFFSET_LIMIT:
        raise ValueError(f"{offsets[-1]} bytes or items overflow a 32-bit Arrow offset")
    return offsets.astype(np.int32)
