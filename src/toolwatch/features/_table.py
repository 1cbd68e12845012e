"""Feature tables: one Parquet row per segment, metadata columns then feature columns.

The schema metadata (key ``toolwatch``) holds a JSON document
``{"format": "toolwatch.features/1", "toolwatch_version", "names", "config", "extraction"}``:
the feature column names in order, the configuration of the extractor that produced them
(its ``to_config()``), how the segments were cut (``extraction``) and the toolwatch
version, so a table says how it was made.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np

from toolwatch._errors import DataError, FileFormatError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["META_COLUMNS", "TABLE_FORMAT", "meta_table", "read_arrow", "read_features",
           "read_features_config", "write_arrow", "write_features", "write_table"]

TABLE_FORMAT = "toolwatch.features/1"
_META_KEY = b"toolwatch"

#: The metadata columns every table has, in this order, with their Arrow types.
META_COLUMNS: dict[str, str] = {
    "tool": "string",
    "layer": "int64",
    "round": "int64",
    "segment": "int64",
    "time": "float64",
    "wear": "float64",
    "file": "string",
    "status": "string",
    "error": "string",
}


def _meta_frame(meta: pd.DataFrame, n_rows: int, names: list[str]) -> pd.DataFrame:
    import pandas as pd
    if not isinstance(meta, pd.DataFrame):
        raise DataError(f"meta must be a pandas DataFrame, got {type(meta).__name__}")
    if len(meta) != n_rows:
        raise DataError(f"meta has {len(meta)} rows but X has {n_rows}; give one meta row "
                        "per feature vector")
    clash = sorted(set(meta.columns) & set(names))
    if clash:
        raise DataError(f"feature names {clash} are also meta columns; rename the features")
    out = pd.DataFrame(index=range(n_rows))
    for col, kind in META_COLUMNS.items():
        if col in meta.columns:
            values = meta[col].reset_index(drop=True)
        elif col == "status":
            values = pd.Series(["ok"] * n_rows)
        elif col == "segment":
            values = pd.Series(np.arange(n_rows))
        else:
            values = pd.Series([None] * n_rows, dtype=object)
        if kind == "string":
            out[col] = values.astype("string")
        elif kind == "int64":
            try:
                out[col] = pd.array(values, dtype="Int64")
            except (TypeError, ValueError) as exc:
                raise DataError(f"meta column {col!r} must hold integers ({exc})") from exc
        else:
            out[col] = pd.to_numeric(values, errors="raise").astype("float64")
    for col in meta.columns:  # extra metadata a caller adds is kept, after the fixed ones
        if col not in META_COLUMNS:
            out[col] = meta[col].reset_index(drop=True)
    return out


def meta_table(columns: Mapping[str, Sequence[Any]], strings: Sequence[str] = ()) -> Any:
    """Metadata columns from Python values as a ``pyarrow.Table``, typed as written.

    The types are those :func:`write_features` gives a DataFrame built from the same
    lists (``pandas.DataFrame(columns)``): :data:`META_COLUMNS` by their kind, the columns
    in ``strings`` as strings, any other column as pandas infers it (text: string;
    integers: int64; numbers with a float or a gap: float64; booleans; all empty: null),
    NaN and None as nulls. Plain values (None, str, int, float, bool) are converted here,
    without pandas; a column holding anything else takes the DataFrame route itself, so
    the result and its errors are those of :func:`write_features`.
    """
    import pyarrow as pa

    lengths = {len(v) for v in columns.values()}
    if len(lengths) > 1:
        raise DataError(f"metadata columns of different lengths {sorted(lengths)}")
    n_rows = lengths.pop() if lengths else 0
    arrays = []
    for col, values in columns.items():
        kind = "string" if col in strings else META_COLUMNS.get(col)
        try:
            array = _plain_array(list(values), kind, n_rows)
        except (pa.ArrowException, OverflowError, TypeError, ValueError):
            array = None
        if array is None:
            return _meta_table_by_pandas(columns, strings, n_rows)
        arrays.append(array)
    return pa.Table.from_arrays(arrays, names=[str(c) for c in columns])


def _plain_array(values: list[Any], kind: str | None, n_rows: int) -> Any:
    """One column as an Arrow array, or None where its values need pandas' conversion."""
    import pyarrow as pa

    from toolwatch.features._arrow import bool_array, float_array, int_array, string_array

    present = [v for v in values if v is not None]
    plain_str = all(isinstance(v, str) for v in present)
    number = all(isinstance(v, int | float) and not isinstance(v, bool) for v in present)

    def floats() -> Any:
        return float_array(np.array([np.nan if v is None else float(v) for v in values]),
                           nan_is_null=True)

    if kind == "string":
        return string_array(values) if plain_str else None
    if kind == "int64":
        whole = number and all(isinstance(v, int) or float(v).is_integer() for v in present)
        return int_array([None if v is None else int(v) for v in values]) if whole else None
    if kind == "float64":
        return floats() if number else None
    if not present:
        return pa.nulls(n_rows)
    if plain_str:
        return string_array(values)
    if all(isinstance(v, bool) for v in present):
        return bool_array(values)
    if number and len(present) == n_rows and all(isinstance(v, int) for v in present):
        return int_array(values)
    return floats() if number else None


def _meta_table_by_pandas(columns: Mapping[str, Sequence[Any]], strings: Sequence[str],
                          n_rows: int) -> Any:
    """:func:`meta_table` through a DataFrame, the route of :func:`write_features`."""
    import pandas as pd
    import pyarrow as pa

    frame = pd.DataFrame({c: list(v) for c, v in columns.items()}, index=range(n_rows))
    for col in strings:
        frame[col] = frame[col].astype("string")
    out = _meta_frame(frame, n_rows, [])
    return pa.Table.from_pandas(out[[str(c) for c in columns]], preserve_index=False)


def write_features(
    path: str | os.PathLike[str],
    meta: pd.DataFrame,
    X: np.ndarray,
    names: list[str],
    config: dict[str, Any] | None = None,
    *,
    extraction: dict[str, Any] | None = None,
) -> Path:
    """Write a feature table to Parquet, one row per segment.

    Parameters
    ----------
    path : str or Path
        Output file (``.parquet``); written to a temporary file and renamed, so a reader
        never sees half a table.
    meta : DataFrame
        One row per segment. Columns of :data:`META_COLUMNS` that are missing are filled:
        ``status`` with ``"ok"``, ``segment`` with ``0, 1, ...``, the rest with nulls
        (``wear`` NaN when unknown; flank wear VB in µm). Other columns are kept.
    X : ndarray, shape (n_segments, n_features)
        Feature vectors; NaN rows for segments whose extraction failed.
    names : list of str
        Feature column names, ``len(names) == X.shape[1]``, unique.
    config : dict, optional
        The extractor's ``to_config()``; stored in the schema metadata.
    extraction : dict, optional
        How the segments were cut and read (channels, fs, length, every); stored in the
        schema metadata beside ``config``.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    DataError
        Shapes or names that do not fit together, or a meta column of the wrong type.
    """
    import pyarrow as pa

    X, names = _check_features(X, names)
    frame = _meta_frame(meta, X.shape[0], names)
    return write_table(path, pa.Table.from_pandas(frame, preserve_index=False), X, names,
                       config, extraction=extraction)


def _check_features(X: np.ndarray, names: list[str]) -> tuple[np.ndarray, list[str]]:
    X = np.asarray(X, dtype=float)
    names = [str(n) for n in names]
    if X.ndim != 2:
        raise DataError(f"X must be 2-D (segments x features), got shape {X.shape}")
    if X.shape[1] != len(names):
        raise DataError(f"X has {X.shape[1]} feature columns but {len(names)} names were given")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise DataError(f"feature names must be unique, {dup} repeat")
    return X, names


def write_table(
    path: str | os.PathLike[str],
    meta: Any,
    X: np.ndarray,
    names: list[str],
    config: dict[str, Any] | None = None,
    *,
    extraction: dict[str, Any] | None = None,
) -> Path:
    """:func:`write_features` with the metadata as a ``pyarrow.Table`` (no pandas).

    ``meta`` holds the metadata columns as written (:func:`meta_table` makes them from
    Python values); the feature columns follow them, and the schema metadata is set as
    :func:`write_features` sets it.
    """
    import pyarrow as pa

    from toolwatch.features._arrow import float_array

    X, names = _check_features(X, names)
    clash = sorted(set(meta.column_names) & set(names))
    if clash:
        raise DataError(f"feature names {clash} are also meta columns; rename the features")
    if meta.num_rows != X.shape[0]:
        raise DataError(f"meta has {meta.num_rows} rows but X has {X.shape[0]}; give one "
                        "meta row per feature vector")
    columns = np.ascontiguousarray(X.T)
    table = pa.Table.from_arrays(
        [*meta.columns, *(float_array(columns[j], nan_is_null=False) for j in range(len(names)))],
        names=[*meta.column_names, *names])
    return write_arrow(path, table, names, config, extraction=extraction)


def write_arrow(path: str | os.PathLike[str], table: Any, names: list[str],
                config: dict[str, Any] | None = None, *,
                extraction: dict[str, Any] | None = None) -> Path:
    """A whole table (metadata then feature columns ``names``) to Parquet, atomically."""
    import pyarrow.parquet as pq

    doc = {"format": TABLE_FORMAT, "toolwatch_version": _version(), "names": list(names),
           "config": config, "extraction": extraction}
    table = table.replace_schema_metadata({_META_KEY: json.dumps(doc).encode()})
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _version() -> str:
    from toolwatch import __version__

    return __version__


def _open_parquet(path: Path, read: Callable[[Path], Any]) -> Any:
    """``read(path)`` (a pyarrow reader), with a missing or unreadable file as one line."""
    import pyarrow as pa

    if not path.is_file():
        raise FileFormatError(f"feature table {path} not found; create it with "
                              f"`toolwatch extract FILES... -o {path.name}`")
    try:
        return read(path)
    except (pa.ArrowInvalid, OSError) as exc:
        reason = " ".join(str(exc).split())
        raise FileFormatError(f"{path} is not a readable Parquet file ({reason}); "
                              "extract the features again") from exc


def _read_doc(path: Path) -> tuple[Any, dict[str, Any]]:
    import pyarrow.parquet as pq

    table = _open_parquet(path, pq.read_table)
    return table, _schema_doc(path, table.schema)


def read_arrow(path: str | os.PathLike[str]) -> tuple[Any, dict[str, Any]]:
    """A feature table as a ``pyarrow.Table`` and its stored document (no pandas)."""
    from toolwatch.features._arrow import read_parquet

    path = Path(path)
    table = _open_parquet(path, read_parquet)
    return table, _schema_doc(path, table.schema)


def _schema_doc(path: Path, schema: Any) -> dict[str, Any]:
    raw = (schema.metadata or {}).get(_META_KEY)
    if raw is None:
        raise FileFormatError(f"{path} is a Parquet file but not a toolwatch feature table "
                              "(no 'toolwatch' schema metadata); write it with write_features")
    doc: dict[str, Any] = json.loads(raw)
    if doc.get("format") != TABLE_FORMAT:
        raise FileFormatError(f"{path} has table format {doc.get('format')!r}, this toolwatch "
                              f"reads {TABLE_FORMAT!r}; extract the features again")
    return doc


@overload
def read_features(
    path: str | os.PathLike[str], *, with_config: Literal[False] = ...
) -> tuple[pd.DataFrame, np.ndarray, list[str]]: ...


@overload
def read_features(
    path: str | os.PathLike[str], *, with_config: Literal[True]
) -> tuple[pd.DataFrame, np.ndarray, list[str], dict[str, Any] | None]: ...


def read_features(
    path: str | os.PathLike[str], *, with_config: bool = False
) -> Any:
    """Read a feature table written by :func:`write_features`.

    Parameters
    ----------
    path : str or Path
        The Parquet file.
    with_config : bool
        Also return the extractor configuration stored with the table.

    Returns
    -------
    meta : DataFrame
        The metadata columns (:data:`META_COLUMNS` and any extra ones).
    X : ndarray, shape (n_segments, n_features)
        The feature columns, float64, in the order of ``names``.
    names : list of str
        Feature column names.
    config : dict or None
        Only with ``with_config=True``: the extractor's ``to_config()`` or None.

    Raises
    ------
    FileFormatError
        Missing file, not Parquet, or not a toolwatch feature table.
    """
    table, doc = _read_doc(Path(path))
    names = list(doc["names"])
    meta_cols = [c for c in table.column_names if c not in set(names)]
    meta = table.select(meta_cols).to_pandas()
    for col, kind in META_COLUMNS.items():
        if col in meta.columns and kind == "int64":
            meta[col] = meta[col].astype("Int64")
        elif col in meta.columns and kind == "string":
            meta[col] = meta[col].astype("string")
    if names:
        X = np.column_stack([table.column(n).to_numpy(zero_copy_only=False).astype(float)
                             for n in names])
    else:
        X = np.empty((table.num_rows, 0))
    if with_config:
        return meta, X, names, doc.get("config")
    return meta, X, names


def read_features_config(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The table's stored ``format``, ``toolwatch_version``, ``names``, ``config``, ``extraction``.

    Reads only the Parquet footer, not the data.
    """
    import pyarrow.parquet as pq

    path = Path(path)
    return _schema_doc(path, _open_parquet(path, pq.read_schema))
