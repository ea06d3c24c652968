"""Arrow arrays from NumPy arrays and lists of bytes, built from their buffers.

``pa.array`` first asks pyarrow's pandas shim whether its input is a pandas object, and the
shim imports pandas to answer: every process that stores a seed or writes a log would load
pandas for nothing. These give the arrays ``pa.array`` gives (type, values, no nulls) for the
inputs the harness has: 1-D numeric and bool NumPy arrays, and lists of ``bytes``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa


def array(a: np.ndarray) -> pa.Array:
    """``pa.array(a)`` of a 1-D numeric or bool NumPy array (a strided one is copied)."""
    a = np.ascontiguousarray(a)
    if a.ndim != 1:
        raise ValueError(f"expected a 1-D array, got shape {a.shape}")
    if a.dtype == np.bool_:
        bits = pa.py_buffer(np.packbits(a, bitorder="little"))   # Arrow's bit order
        return pa.Array.from_buffers(pa.bool_(), len(a), [None, bits])
    return pa.Array.from_buffers(pa.from_numpy_dtype(a.dtype), len(a), [None, pa.py_buffer(a)])


def binary(items: Sequence[bytes], large: bool = False) -> pa.Array:
    """``pa.array(items, pa.binary())`` (``pa.large_binary()`` with ``large``)."""
    lengths = np.fromiter((len(b) for b in items), dtype=np.int64, count=len(items))
    offsets = np.zeros(len(items) + 1, dtype=np.int64 if large else np.int32)
    np.cumsum(lengths, out=offsets[1:])
    data = pa.py_buffer(b"".join(items))
    return pa.Array.from_buffers(pa.large_binary() if large else pa.binary(), len(items),
                                 [None, pa.py_buffer(offsets), data])


def text(value: str) -> pa.StringScalar:
    """``pa.scalar(value)`` of a ``str`` (a one-element string array's element)."""
    data = value.encode()
    offsets = np.array([0, len(data)], dtype=np.int32)
    return pa.Array.from_buffers(pa.string(), 1, [None, pa.py_buffer(offsets),
                                                  pa.py_buffer(data)])[0]


def values(a: pa.Array) -> np.ndarray:
    """``a.to_numpy()`` of a numeric Arrow array without nulls (a read-only view)."""
    if a.null_count:
        raise ValueError("an array with nulls has no plain NumPy view")
    dtype = a.type.to_pandas_dtype()
    return np.frombuffer(a.buffers()[1], dtype=dtype, count=len(a),
                         offset=a.offset * np.dtype(dtype).itemsize)
