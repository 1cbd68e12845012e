"""Arrow arrays from NumPy and Python values without pandas.

``pyarrow.array`` (and ``Array.to_numpy``, ``Table.take`` with a NumPy index,
``parquet.read_table``) import pandas when it is installed, to check whether their
argument is a pandas object: about 0.3 s at every start of ``toolwatch extract``, which
writes its tables with pyarrow alone. These build the same arrays from their buffers
(``pyarrow.Array.from_buffers``): values, validity bitmap, string offsets.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["bool_array", "float_array", "int_array", "read_parquet", "string_array",
           "to_float64"]


def _validity(valid: np.ndarray) -> tuple[Any, int]:
    """The validity bitmap of ``valid`` (None when nothing is null) and the null count."""
    import pyarrow as pa

    nulls = int(valid.size - np.count_nonzero(valid))
    if nulls == 0:
        return None, 0
    return pa.py_buffer(np.packbits(valid, bitorder="little")), nulls


def float_array(x: np.ndarray, *, nan_is_null: bool) -> Any:
    """float64 array of ``x``; NaN as null with ``nan_is_null`` (as ``from_pandas=True``)."""
    import pyarrow as pa

    x = np.ascontiguousarray(x, dtype=np.float64)
    bitmap, nulls = _validity(~np.isnan(x)) if nan_is_null else (None, 0)
    return pa.Array.from_buffers(pa.float64(), x.size, [bitmap, pa.py_buffer(x)], nulls)


def int_array(values: Sequence[int | None]) -> Any:
    """int64 array of Python integers, None as null."""
    import pyarrow as pa

    valid = np.array([v is not None for v in values], dtype=bool)
    data = np.array([0 if v is None else v for v in values], dtype=np.int64)
    bitmap, nulls = _validity(valid)
    return pa.Array.from_buffers(pa.int64(), data.size, [bitmap, pa.py_buffer(data)], nulls)


def bool_array(values: Sequence[bool | None]) -> Any:
    """bool array, None as null."""
    import pyarrow as pa

    valid = np.array([v is not None for v in values], dtype=bool)
    data = np.packbits(np.array([bool(v) for v in values], dtype=bool), bitorder="little")
    bitmap, nulls = _validity(valid)
    return pa.Array.from_buffers(pa.bool_(), valid.size, [bitmap, pa.py_buffer(data)], nulls)


def string_array(values: Sequence[str | None]) -> Any:
    """large_string array of Python strings (UTF-8), None as null."""
    import pyarrow as pa

    encoded = [b"" if v is None else v.encode("utf-8") for v in values]
    valid = np.array([v is not None for v in values], dtype=bool)
    offsets = np.zeros(len(encoded) + 1, dtype=np.int64)
    np.cumsum([len(b) for b in encoded], out=offsets[1:])
    bitmap, nulls = _validity(valid)
    return pa.Array.from_buffers(pa.large_string(), len(encoded),
                                 [bitmap, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))],
                                 nulls)


def to_float64(column: Any) -> np.ndarray:
    """A float64 column (chunked or not) as a NumPy array, nulls as NaN."""
    chunks = getattr(column, "chunks", [column])
    parts = []
    for chunk in chunks:
        data = np.frombuffer(chunk.buffers()[1], dtype=np.float64)
        values = data[chunk.offset:chunk.offset + len(chunk)].copy()
        if chunk.null_count:
            bits = np.frombuffer(chunk.buffers()[0], dtype=np.uint8)
            valid = np.unpackbits(bits, bitorder="little")[chunk.offset:chunk.offset + len(chunk)]
            values[valid == 0] = np.nan
        parts.append(values)
    return np.concatenate(parts) if parts else np.empty(0)


def read_parquet(path: Path) -> Any:
    """The whole Parquet file as an Arrow table (``ParquetFile.read``: no dataset layer)."""
    import pyarrow.parquet as pq

    with pq.ParquetFile(path) as f:
        return f.read()
