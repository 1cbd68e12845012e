"""One feature set's output table: rows done before, this run's part files, the merge.

The rows go from the workers to Parquet with pyarrow alone: part files are built from
Python values (:func:`toolwatch.features._table.meta_table`, the types
:func:`~toolwatch.features.write_features` gives the same values in a DataFrame) and
merged as Arrow tables, so a batch run does not import pandas. Tables whose columns are
not what this version writes (an older table, an extra column typed otherwise in an
earlier run) are combined by the DataFrame route instead, which gives them today's types.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._errors import DataError
from toolwatch.extract._worker import _Outcome
from toolwatch.features._arrow import float_array
from toolwatch.features._base import FeatureExtractor
from toolwatch.features._table import (
    META_COLUMNS,
    meta_table,
    read_arrow,
    read_features_config,
    write_arrow,
    write_table,
)

#: Arrow type names of the metadata columns a table of this version has, in this order.
_ARROW_META = {**{c: {"string": "large_string", "int64": "int64", "float64": "double"}[k]
                  for c, k in META_COLUMNS.items()}, "warnings": "large_string"}
#: Arrow types of further metadata columns that read and write back unchanged.
_ARROW_EXTRA = {"large_string", "double", "int64", "bool", "null"}


class _Rows:
    """Rows of a feature table as an Arrow table, with the columns the batch reads."""

    def __init__(self, table: Any) -> None:
        self.table = table
        self.file: list[Any] = table.column("file").to_pylist()
        self.segment: list[int | None] = table.column("segment").to_pylist()
        self.status: list[Any] = table.column("status").to_pylist()

    def column(self, name: str) -> list[Any]:
        return list(self.table.column(name).to_pylist())

    def take(self, index: np.ndarray) -> _Rows:
        """These rows in the order of ``index`` (all in order: itself, no pyarrow.compute)."""
        import pyarrow as pa

        index = np.ascontiguousarray(index, dtype=np.int64)
        if np.array_equal(index, np.arange(len(self.file))):
            return self
        return _Rows(self.table.take(
            pa.Array.from_buffers(pa.int64(), index.size, [None, pa.py_buffer(index)])))


class _Table:
    """One feature set's output: the rows done before, this run's part files, the merge."""

    def __init__(self, output: Path, extractor: FeatureExtractor, extraction: dict[str, Any],
                 files: list[str], overwrite: bool, flush_every: int, run_id: str) -> None:
        self.output = output
        self.parts = output.with_name(output.name + ".parts")
        self.names = list(extractor.names)
        #: per-segment values the extractor reports (extract_info), as extra columns
        self.info_columns = [str(c) for c in getattr(extractor, "info_columns", [])]
        self.config = extractor.to_config()
        self.extraction = extraction
        self.files = files
        self.flush_every = flush_every
        self.run_id = run_id
        self.buffer: list[tuple[str, int | None, float, _Outcome]] = []
        #: tool/layer/round/wear per file, filled in by the planning step
        self.meta_of: dict[str, dict[str, Any]] = {}
        #: further metadata columns the files' metadata names (a manifest's extra columns)
        self.extra_columns: list[str] = []
        self.n_parts = 0
        self.n_skipped = 0
        self.n_extracted = 0
        self.n_failed = 0
        if overwrite:
            self.output.unlink(missing_ok=True)
            shutil.rmtree(self.parts, ignore_errors=True)
        rows = self._load_previous()
        self.done = {(str(f), int(k)) for f, k, s in
                     zip(rows.file, rows.segment, rows.status, strict=True)
                     if s == "ok" and k is not None}

    def _check_same_config(self, path: Path) -> None:
        doc = read_features_config(path)
        same = (doc.get("names") == self.names and doc.get("config") == self.config
                and doc.get("extraction") == self.extraction)
        if not same:
            raise DataError(
                f"{path} was extracted with a different configuration (features, channels, "
                "fs or segmentation); write to a new output file or pass --overwrite"
            )

    def _load_previous(self) -> _Rows:
        """Rows of the output and of part files (earlier runs' and this one's).

        An ok row wins over an error row of the same (file, segment); error rows of an
        earlier run are dropped for the files given now, which this run tried again.
        """
        import pyarrow as pa

        sources = [self.output] if self.output.exists() else []
        if self.parts.is_dir():
            sources += sorted(self.parts.glob("part-*.parquet"))
        tables = []
        for path in sources:
            self._check_same_config(path)
            tables.append(read_arrow(path)[0])
        now = np.concatenate([np.zeros(0, dtype=bool)] + [
            np.full(t.num_rows, p.name.startswith(f"part-{self.run_id}-"))
            for p, t in zip(sources, tables, strict=True)])
        if not tables:
            empty: dict[str, list[Any]] = {c: [] for c in _ARROW_META}
            return _Rows(_with_features(meta_table(empty, strings=("warnings",)),
                                        np.empty((0, len(self.names))), self.names))
        if all(_current_layout(t, self.names) for t in tables) and all(
                t.schema.remove_metadata().equals(tables[0].schema.remove_metadata())
                for t in tables):
            rows = _Rows(pa.concat_tables(tables).combine_chunks())
            return rows.take(self._keep(rows.file, rows.segment, rows.status, now))
        return self._load_by_pandas(sources, now)

    def _keep(self, files: Sequence[Any], segments: Sequence[int | None],
              status: Sequence[Any], now: np.ndarray) -> np.ndarray:
        """Rows kept, in table order: per (file, segment) the last ok row, else the last.

        Error rows of an earlier run (not ``now``) of a file given again are dropped.
        """
        given = set(self.files)
        best: dict[tuple[str, int], tuple[bool, int]] = {}
        for i, (f, k, s) in enumerate(zip(files, segments, status, strict=True)):
            ok = s == "ok"
            if not ok and not now[i] and f in given:
                continue
            key = (str(f), -1 if k is None else int(k))
            best[key] = max(best.get(key, (False, -1)), (ok, i))
        return np.sort(np.array([i for _, i in best.values()], dtype=np.int64))

    def _load_by_pandas(self, sources: list[Path], now: np.ndarray) -> _Rows:
        """:meth:`_load_previous` of tables in other layouts, through DataFrames."""
        import pandas as pd
        import pyarrow as pa

        from toolwatch.features._table import _meta_frame, read_features

        metas, blocks = [], []
        for path in sources:
            meta, X, _ = read_features(path)
            metas.append(_with_warnings(meta))
            blocks.append(X)
        meta = pd.concat(metas, ignore_index=True)
        segments = [None if pd.isna(k) else int(k) for k in meta["segment"]]
        files = [None if pd.isna(f) else str(f) for f in meta["file"]]
        keep = self._keep(files, segments, list(meta["status"].astype(object)), now)
        meta = meta.iloc[keep].reset_index(drop=True)
        frame = _meta_frame(meta, len(meta), self.names)
        table = pa.Table.from_pandas(frame, preserve_index=False)
        return _Rows(_with_features(table, np.vstack(blocks)[keep], self.names))

    def add(self, file: str, segment: int | None, time_s: float, outcome: _Outcome) -> None:
        if outcome.error is None:
            self.n_extracted += 1
        else:
            self.n_failed += 1
        self.buffer.append((file, segment, time_s, outcome))
        if len(self.buffer) >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one part file (atomic), then forget them."""
        if not self.buffer:
            return
        self.parts.mkdir(parents=True, exist_ok=True)
        meta, X = self._rows(self.buffer, self.meta_of)
        part = self.parts / f"part-{self.run_id}-{self.n_parts:06d}.parquet"
        write_table(part, meta, X, self.names, self.config, extraction=self.extraction)
        self.n_parts += 1
        self.buffer = []

    def _rows(self, rows: list[tuple[str, int | None, float, _Outcome]],
              meta_of: Mapping[str, Mapping[str, Any]]) -> tuple[Any, np.ndarray]:
        """The metadata (an Arrow table) and the feature vectors of buffered rows."""
        n_feat = len(self.names)
        X = np.full((len(rows), n_feat), np.nan)
        columns: dict[str, list[Any]] = {
            c: [] for c in [*_ARROW_META, *self.info_columns, *self.extra_columns]}
        for i, (file, segment, time_s, outcome) in enumerate(rows):
            error = outcome.error
            if outcome.features is not None:
                if outcome.features.size != n_feat:
                    error = (f"extractor gave {outcome.features.size} features, expected "
                             f"{n_feat}")
                else:
                    X[i] = outcome.features
            meta = meta_of.get(file, {})
            wear = meta.get("wear", math.nan)
            if callable(wear):  # a wear log joined by time: VB at this snapshot
                wear = wear(time_s) if segment is not None else math.nan
            record = {"tool": meta.get("tool"), "layer": meta.get("layer"),
                      "round": meta.get("round"), "segment": segment, "time": time_s,
                      "wear": wear, "file": file,
                      "status": "ok" if error is None else "error", "error": error,
                      "warnings": outcome.warnings,
                      **{c: float((outcome.info or {}).get(c, math.nan))
                         for c in self.info_columns},
                      **{c: meta.get(c) for c in self.extra_columns}}
            for c, values in columns.items():
                values.append(record[c])
        return meta_table(columns, strings=("warnings",)), X

    def merge(self) -> _Rows:
        """Previous rows and this run's parts -> the output table, in input order."""
        rows = self._load_previous()
        rank = {f: i for i, f in enumerate(self.files)}
        # given files in the order given; files only in an earlier run after them, as before
        order = np.lexsort((
            np.arange(len(rows.file)),
            np.array([-1 if k is None else k for k in rows.segment], dtype=np.int64),
            np.array([rank.get(str(f), len(rank)) for f in rows.file], dtype=np.int64)))
        rows = rows.take(order)
        write_arrow(self.output, rows.table, self.names, self.config, extraction=self.extraction)
        shutil.rmtree(self.parts, ignore_errors=True)
        return rows


def _current_layout(table: Any, names: list[str]) -> bool:
    """``table`` has the columns, order and types this version writes (no nulls in X)."""
    schema = table.schema
    fixed = list(_ARROW_META)
    columns = schema.names
    if (columns[:len(fixed)] != fixed or columns[len(columns) - len(names):] != names
            or len(columns) < len(fixed) + len(names)):
        return False
    for field in schema:
        kind = str(field.type)
        if field.name in _ARROW_META:
            wanted = kind == _ARROW_META[field.name]
        elif field.name in names:
            wanted = kind == "double" and table.column(field.name).null_count == 0
        else:  # an extra column: an integer one with gaps would come back as floats
            wanted = kind in _ARROW_EXTRA and not (
                kind == "int64" and table.column(field.name).null_count)
        if not wanted:
            return False
    return True


def _with_features(meta: Any, X: np.ndarray, names: list[str]) -> Any:
    """``meta`` (an Arrow table) followed by the feature columns, as tables are written."""
    import pyarrow as pa

    columns = np.ascontiguousarray(X.T)
    return pa.Table.from_arrays(
        [*meta.columns, *(float_array(columns[j], nan_is_null=False) for j in range(len(names)))],
        names=[*meta.column_names, *names])


def _with_warnings(meta: Any) -> Any:
    """``meta`` (a DataFrame) with a string ``warnings`` column (null where a row has none)."""
    import pandas as pd

    values = meta["warnings"] if "warnings" in meta.columns else pd.Series(
        [None] * len(meta), index=meta.index, dtype=object)
    return meta.assign(warnings=values.astype("string"))
