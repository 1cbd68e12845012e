"""The wear estimate on feature tables (the ``wear-train`` and ``wear-estimate`` commands)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import DataError
from toolwatch.monitor._wear import WearEstimator, WearResult


@dataclass
class WearRows:
    """Rows of a feature table chosen for the wear estimate, in table order."""

    meta: pd.DataFrame
    X: np.ndarray
    names: list[str]


def read_rows(path: str | os.PathLike[str], where: str | None = None) -> WearRows:
    """The usable rows of a feature table (extraction ``status`` ok), optionally filtered.

    ``where`` is a :meth:`pandas.DataFrame.eval` condition on the metadata columns.
    """
    from toolwatch.features import read_features

    meta, X, names = read_features(path)
    meta = meta.reset_index(drop=True)
    keep = np.ones(len(meta), dtype=bool)
    if "status" in meta.columns:
        keep &= (meta["status"].fillna("ok") == "ok").to_numpy(dtype=bool)
    if where:
        try:
            mask = np.asarray(meta.eval(where))
        except Exception as exc:  # noqa: BLE001 - pandas raises many types for a bad expression
            raise DataError(f"cannot evaluate where-expression {where!r} ({type(exc).__name__}: "
                            f"{exc}); use the columns {', '.join(map(str, meta.columns))}") \
                from None
        if mask.dtype != bool or mask.shape != (len(meta),):
            raise DataError(f"where-expression {where!r} is not a condition on each row")
        keep &= mask
    if not keep.any():
        raise DataError(f"no usable rows in {os.fspath(path)}"
                        f"{f' matching {where!r}' if where else ''}; check the table")
    return WearRows(meta[keep].reset_index(drop=True), X[keep], names)


def _column(meta: pd.DataFrame, name: str, option: str) -> pd.Series:
    if name not in meta.columns:
        raise DataError(f"{option} {name!r} is not a column of the table (it has "
                        f"{', '.join(map(str, meta.columns))})")
    return meta[name]


def training_data(rows: WearRows, wear_column: str,
                  lives_column: str) -> tuple[np.ndarray, np.ndarray]:
    """Measured VB and the life of each row, with one-line reasons for bad columns."""
    vb = pd.to_numeric(_column(rows.meta, wear_column, "--wear-column"), errors="coerce")
    lives = _column(rows.meta, lives_column, "--lives")
    missing = vb.isna().to_numpy()
    if missing.any():
        raise DataError(f"wear column {wear_column!r} is missing (NaN) in {int(missing.sum())} "
                        f"of {len(vb)} rows; keep the measured ones with --where "
                        f"\"{wear_column} == {wear_column}\"")
    n_lives = lives.dropna().nunique()
    if n_lives < 2:
        raise DataError(f"wear column {wear_column!r} covers {n_lives} tool life (column "
                        f"{lives_column!r}); the interval's folds are lives: give at least two")
    return vb.to_numpy(dtype=float), lives.to_numpy(dtype=object)


def aligned_features(est: WearEstimator, rows: WearRows) -> np.ndarray:
    """The table's feature columns in the estimate's order, or why they do not match."""
    want = list(est.feature_names_in_)
    if rows.names == want:
        return rows.X
    have = set(rows.names)
    missing = [n for n in want if n not in have]
    extra = [n for n in rows.names if n not in set(want)]
    if missing or extra:
        raise DataError(f"the table's feature columns do not match the wear estimate's "
                        f"({len(rows.names)} against {len(want)}; missing {missing[:3]}, "
                        f"extra {extra[:3]}); extract with the training configuration")
    index = {n: j for j, n in enumerate(rows.names)}
    return rows.X[:, [index[n] for n in want]]


def estimate_streams(
    est: WearEstimator, rows: WearRows, stream_column: str | None = "tool",
    wear_column: str | None = None,
) -> tuple[dict[str, Any], list[tuple[np.ndarray, WearResult, np.ndarray | None]]]:
    """Score each tool's rows as one stream: estimate, interval, run, alarm; error and
    coverage where ``wear_column`` holds the measured VB.

    Returns the summary (JSON types) and, per stream, its row indices, its
    :class:`WearResult` and the measured VB of its rows (or None).
    """
    X = aligned_features(est, rows)
    meta = rows.meta
    if stream_column is not None and stream_column in meta.columns:
        keys = meta[stream_column].astype(object).where(meta[stream_column].notna(), None)
    else:
        keys = pd.Series([None] * len(meta))
    streams, points = [], []
    scored: list[tuple[np.ndarray, WearResult, np.ndarray | None]] = []
    for key in dict.fromkeys(keys.tolist()):
        idx = np.flatnonzero((keys == key).to_numpy() if key is not None
                             else keys.isna().to_numpy())
        t = pd.to_numeric(meta["time"], errors="coerce").to_numpy(float)[idx] \
            if "time" in meta.columns else None
        res: WearResult = est.score(X[idx], None if t is None or np.isnan(t).any() else t)
        summary: dict[str, Any] = {"stream": None if key is None else str(key),
                                   "n": int(idx.size), "alarm_index": res.alarm_index,
                                   "alarm_at": None if res.alarm_index is None
                                   else _row_meta(meta, int(idx[res.alarm_index]))}
        measured = None
        if wear_column is not None and wear_column in meta.columns:
            measured = pd.to_numeric(meta[wear_column], errors="coerce").to_numpy(float)[idx]
            ok = np.isfinite(measured)
            if ok.any():
                summary["median_abs_error"] = float(np.median(np.abs(res.estimate[ok]
                                                                     - measured[ok])))
                inside = (res.lower[ok] <= measured[ok]) & (measured[ok] <= res.upper[ok])
                summary["coverage"] = float(inside.mean())
        streams.append(summary)
        scored.append((idx, res, measured))
        for i, j in enumerate(idx):
            points.append({**_row_meta(meta, int(j)), "estimate": float(res.estimate[i]),
                           "lower": _finite(res.lower[i]), "upper": _finite(res.upper[i]),
                           "run": int(res.run_length_at[i]),
                           "measured": None if measured is None else _finite(measured[i])})
    return {"coverage": float(est.coverage), "limit": float(est.limit),
            "run_length": int(est.run_length), "streams": streams, "points": points}, scored


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _row_meta(meta: pd.DataFrame, i: int) -> dict[str, Any]:
    out: dict[str, Any] = {"row": i}
    for col in ("tool", "layer", "round", "segment", "time"):
        if col in meta.columns and pd.notna(meta[col].iloc[i]):
            v = meta[col].iloc[i]
            out[col] = v.item() if isinstance(v, np.generic) else v
    return out
