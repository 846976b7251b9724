"""Arrow arrays built from buffers (a2data/arrow.py): equal to pyarrow.array's for every
type the shards, meta and VLN tables use, nulls included; and values a type cannot hold
raise."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from a2data.arrow import arrow_array
from a2data.shards import IMAGE, POSITION

CASES = [
    ([1, None, -4, 2**31 - 1], pa.int32()),
    ([np.int64(3), 7, -(2**63)], pa.int64()),
    ([1.5, None, 2, np.float32(0.25), float("inf")], pa.float64()),
    ([True, None, False, np.bool_(True)] * 5, pa.bool_()),
    (["a", None, "héllo wörld", ""], pa.string()),
    ([b"\x89PNG", None, b""], pa.binary()),
    ([[1.0, 2.0, 3.0], np.array([4.0, 5.0, 6.0])], POSITION),
    ([[1, 2], [], [3]], pa.list_(pa.int32())),
    ([[[1.0, 2.0, 3.0]], [], [[0.0, 0.0, 1.0], [2.0, 2.0, 2.0]]], pa.list_(POSITION)),
    ([["goTo", "exit"], []], pa.list_(pa.string())),
    ([{"bytes": b"a", "path": None}, None, {"bytes": b"bb", "path": "x.png"}], IMAGE),
    ([[b"a", b"b"], [b""]], pa.list_(pa.binary())),
    (np.arange(-3, 3, dtype=np.int8), pa.int8()),
    (np.arange(4, dtype=np.int32), pa.int64()),
    (np.linspace(0, 1, 7), pa.float64()),
    ([], pa.string()),
    ([], pa.list_(pa.int32())),
]


@pytest.mark.parametrize("values, arrow_type", CASES, ids=[str(t) for _, t in CASES])
def test_arrays_equal_pyarrow_array(values, arrow_type):
    array = arrow_array(values, arrow_type)
    array.validate(full=True)
    assert array.type == arrow_type
    assert array.equals(pa.array(values, arrow_type))


@pytest.mark.parametrize("values, arrow_type", [
    ([1.5], pa.int64()), (["7"], pa.int32()), ([True], pa.int64()), ([2**31], pa.int32()),
    ([3], pa.string()), (["x"], pa.binary()), ([1], pa.bool_()), (np.array([0.5]), pa.int32()),
    (np.array([300], np.int64), pa.int8()), ([[1.0, 2.0]], POSITION), ([1], pa.large_string()),
])
def test_values_the_type_cannot_hold_raise(values, arrow_type):
    with pytest.raises((TypeError, ValueError)):
        arrow_array(values, arrow_type)
