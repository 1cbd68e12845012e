"""One feature set's output table: rows done before, this run's part files, the merge."""

from __future__ import annotations

import math
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from toolwatch._errors import DataError
from toolwatch.extract._worker import _Outcome
from toolwatch.features import read_features, read_features_config, write_features
from toolwatch.features._base import FeatureExtractor
from toolwatch.features._table import META_COLUMNS

if TYPE_CHECKING:
    import pandas as pd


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
        meta, _ = self._load_previous()
        ok = meta[meta["status"] == "ok"]
        self.done = set(zip(ok["file"].astype(str), ok["segment"].astype(int), strict=True))

    def _check_same_config(self, path: Path) -> None:
        doc = read_features_config(path)
        same = (doc.get("names") == self.names and doc.get("config") == self.config
                and doc.get("extraction") == self.extraction)
        if not same:
            raise DataError(
                f"{path} was extracted with a different configuration (features, channels, "
                "fs or segmentation); write to a new output file or pass --overwrite"
            )

    def _load_previous(self) -> tuple[pd.DataFrame, np.ndarray]:
        """Rows of the output and of part files (earlier runs' and this one's).

        An ok row wins over an error row of the same (file, segment); error rows of an
        earlier run are dropped for the files given now, which this run tried again.
        Metadata and features are kept apart (a frame with hundreds of feature columns
        that gains columns one by one is what pandas warns about as fragmented).
        """
        import pandas as pd

        sources = [self.output] if self.output.exists() else []
        if self.parts.is_dir():
            sources += sorted(self.parts.glob("part-*.parquet"))
        metas, blocks, now = [], [], []
        for path in sources:
            self._check_same_config(path)
            meta, X, _ = read_features(path)
            metas.append(_with_warnings(meta))
            blocks.append(X)
            now.append(np.full(len(meta), path.name.startswith(f"part-{self.run_id}-")))
        if not metas:
            empty = _with_warnings(pd.DataFrame({c: [] for c in META_COLUMNS}))
            return empty, np.empty((0, len(self.names)))
        meta = pd.concat(metas, ignore_index=True)
        X = np.vstack(blocks)
        ok = (meta["status"] == "ok").to_numpy()
        stale = ~ok & ~np.concatenate(now) & meta["file"].isin(self.files).to_numpy()
        key = pd.DataFrame({"file": meta["file"].astype(str),
                            "seg": meta["segment"].astype("Int64").fillna(-1).astype(int),
                            "ok": ok, "order": np.arange(len(meta))})[~stale]
        key = key.sort_values(["ok", "order"], kind="stable")
        key = key.drop_duplicates(["file", "seg"], keep="last").sort_values("order")
        keep = key["order"].to_numpy()
        return meta.iloc[keep].reset_index(drop=True), X[keep]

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
        write_features(part, meta, X, self.names, self.config, extraction=self.extraction)
        self.n_parts += 1
        self.buffer = []

    def _rows(self, rows: list[tuple[str, int | None, float, _Outcome]],
              meta_of: Mapping[str, Mapping[str, Any]]) -> tuple[pd.DataFrame, np.ndarray]:
        import pandas as pd
        n_feat = len(self.names)
        X = np.full((len(rows), n_feat), np.nan)
        records = []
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
            records.append({"tool": meta.get("tool"), "layer": meta.get("layer"),
                            "round": meta.get("round"), "segment": segment, "time": time_s,
                            "wear": wear, "file": file,
                            "status": "ok" if error is None else "error", "error": error,
                            "warnings": outcome.warnings,
                            **{c: float((outcome.info or {}).get(c, math.nan))
                               for c in self.info_columns},
                            **{c: meta.get(c) for c in self.extra_columns}})
        meta_frame = pd.DataFrame(records, columns=[*META_COLUMNS, "warnings",
                                                    *self.info_columns, *self.extra_columns])
        return _with_warnings(meta_frame), X

    def merge(self) -> tuple[pd.DataFrame, np.ndarray]:
        """Previous rows and this run's parts -> the output table, in input order."""
        import pandas as pd

        meta, X = self._load_previous()
        rank = {f: i for i, f in enumerate(self.files)}
        key = pd.DataFrame({
            "file": meta["file"].astype(str).map(rank).fillna(len(rank)).astype(int),
            "seg": meta["segment"].astype("Int64").fillna(-1).astype(int),
            "prev": np.arange(len(meta)),
        })
        # given files in the order given; files only in an earlier run after them, as before
        order = key.sort_values(["file", "seg", "prev"], kind="stable")["prev"].to_numpy()
        meta, X = meta.iloc[order].reset_index(drop=True), X[order]
        write_features(self.output, meta, X, self.names, self.config,
                       extraction=self.extraction)
        shutil.rmtree(self.parts, ignore_errors=True)
        return meta, X


def _with_warnings(meta: pd.DataFrame) -> pd.DataFrame:
    """``meta`` with a string ``warnings`` column (null where a row has none)."""
    import pandas as pd

    values = meta["warnings"] if "warnings" in meta.columns else pd.Series(
        [None] * len(meta), index=meta.index, dtype=object)
    return meta.assign(warnings=values.astype("string"))


