"""Training and monitoring on feature tables (the ``train`` and ``monitor`` commands)."""

from __future__ import annotations

import logging
import os
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import DataError
from toolwatch.monitor._monitor import Monitor
from toolwatch.monitor._results import (
    CalibrationWarning,
    ChartResult,
    Contributions,
    TrainingDriftWarning,
)

logger = logging.getLogger(__name__)


@dataclass
class TableSelection:
    """Rows of a feature table chosen for training or monitoring, in table order."""

    meta: pd.DataFrame
    X: np.ndarray
    names: list[str]
    tool: str | None
    n_dropped: int

    @property
    def times(self) -> np.ndarray | None:
        if "time" not in self.meta.columns:
            return None
        t = pd.to_numeric(self.meta["time"], errors="coerce").to_numpy(dtype=float)
        return None if np.isnan(t).any() else t


def _query(meta: pd.DataFrame, where: str) -> np.ndarray:
    try:
        mask = meta.eval(where, engine="python")
    except Exception as exc:  # noqa: BLE001 - pandas raises many types for a bad expression
        cols = ", ".join(map(str, meta.columns))
        raise DataError(
            f"cannot evaluate where-expression {where!r} ({type(exc).__name__}: {exc}); "
            f"use the columns {cols}, e.g. \"layer <= 2\""
        ) from None
    arr = np.asarray(mask)
    if arr.dtype != bool or arr.shape != (len(meta),):
        raise DataError(f"where-expression {where!r} is not a condition on each row")
    return arr


def select_rows(
    path: str | os.PathLike[str], where: str | None = None, tool: str | None = None,
    negate: bool = False,
) -> TableSelection:
    """Read a feature table and keep the rows of one tool matching ``where``.

    ``where`` is a :meth:`pandas.DataFrame.query` expression on the metadata columns
    (tool, layer, round, segment, time, wear); ``negate`` keeps the rows *not* matching.
    A table holding several tools needs ``tool``. Rows whose extraction failed (``status``
    not ``"ok"``, their features NaN) are left out and counted; a NaN or infinite feature
    in a row that claims success is refused with the row named.
    """
    from toolwatch.features import read_features

    meta, X, names = read_features(path)
    meta = meta.reset_index(drop=True)
    keep = np.ones(len(meta), dtype=bool)
    tools = sorted(str(t) for t in meta["tool"].dropna().unique()) if "tool" in meta else []
    if tool is not None:
        if tool not in tools:
            raise DataError(f"tool {tool!r} is not in the table (it holds {', '.join(tools)})")
        keep &= (meta["tool"] == tool).fillna(False).to_numpy(dtype=bool)
    elif len(tools) > 1:
        raise DataError(
            f"the table holds {len(tools)} tools ({', '.join(tools)}); a monitor follows one "
            "tool's stream: pick one with --tool"
        )
    if where:
        match = _query(meta, where)
        keep &= ~match if negate else match
    ok = np.ones(len(meta), dtype=bool)
    if "status" in meta.columns:
        ok &= (meta["status"].fillna("ok") == "ok").to_numpy(dtype=bool)
    bad = keep & ok & ~np.isfinite(X).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        j = int(np.flatnonzero(~np.isfinite(X[i]))[0])
        at = ", ".join(f"{k} {v}" for k, v in _row_meta_of(meta, i).items()) or f"row {i}"
        raise DataError(
            f"{int(bad.sum())} selected row(s) marked ok hold NaN/Inf features, the first at "
            f"{at} (feature {names[j]}); re-extract them or leave them out with the "
            "where-expression"
        )
    n_dropped = int((keep & ~ok).sum())
    if n_dropped:
        logger.warning("left out %d rows whose feature extraction failed", n_dropped)
    keep &= ok
    if not keep.any():
        what = f" matching {where!r}" if where and not negate else ""
        raise DataError(
            f"no usable rows{what} in {os.fspath(path)}"
            f"{f' for tool {tool}' if tool else ''}; check the expression and the table"
        )
    chosen = tool if tool is not None else (tools[0] if tools else None)
    return TableSelection(meta[keep].reset_index(drop=True), X[keep], names, chosen, n_dropped)


def round_labels(meta: pd.DataFrame, group_by: str | None = "auto") -> np.ndarray | None:
    """The training round of every row, for ``Monitor.fit(groups=...)``.

    ``group_by``: ``"auto"`` (default) takes the layer and round columns together
    (``"L1-R3"``) where the table has both, the round column alone where it has only that,
    and nothing otherwise; ``"none"`` (or None) gives no groups (the monitor then uses
    consecutive blocks); any other value names one column, or several joined by commas.
    """
    if group_by is None or group_by == "none":
        return None
    if group_by == "auto":
        have = [c for c in ("layer", "round") if c in meta.columns and meta[c].notna().all()]
        if "round" not in have:
            return None
        cols = have
    else:
        cols = [c.strip() for c in group_by.split(",") if c.strip()]
        missing = [c for c in cols if c not in meta.columns]
        if missing or not cols:
            raise DataError(
                f"--group-by column(s) {', '.join(missing) or repr(group_by)} not in the table "
                f"(it has {', '.join(map(str, meta.columns))}); e.g. --group-by layer,round"
            )
        empty = [c for c in cols if meta[c].isna().any()]
        if empty:
            raise DataError(f"--group-by column {empty[0]} has missing values in the "
                            "training rows; label every row or pick another column")
    parts = [meta[c].astype(str).to_numpy(dtype=object) for c in cols]
    if len(parts) == 1:
        return parts[0]
    return np.array(["-".join(v) for v in zip(*parts, strict=True)], dtype=object)


def _table_extractor(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    from toolwatch.features import read_features_config

    config = read_features_config(path).get("config")
    return config if isinstance(config, dict) else None


def train_on_table(
    path: str | os.PathLike[str], train_where: str, tool: str | None = None,
    group_by: str | None = "auto", **params: Any
) -> tuple[Monitor, TableSelection]:
    """Fit a :class:`Monitor` on the rows of a feature table selected by ``train_where``.

    The training rounds come from :func:`round_labels` (``group_by``); the table's
    extractor configuration (its Parquet metadata) goes into ``mon.extractor_``, so the
    monitor file carries it. A :class:`CalibrationWarning` or
    :class:`TrainingDriftWarning` is not raised here; their texts are in
    ``mon.arl_report_["warning"]`` and ``mon.training_check_["warning"]`` for the caller
    to show.
    """
    sel = select_rows(path, train_where, tool)
    groups = round_labels(sel.meta, group_by)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        warnings.simplefilter("ignore", TrainingDriftWarning)
        mon = Monitor(**params).fit(sel.X, sel.times, feature_names=sel.names, groups=groups)
    mon.extra_ = {"train_where": train_where, "tool": sel.tool, "table": os.fspath(path),
                  "n_train": len(sel.X), "n_dropped": sel.n_dropped,
                  "group_by": None if groups is None else group_by}
    mon.extractor_ = _table_extractor(path)
    return mon, sel


def monitor_table(
    mon: Monitor, path: str | os.PathLike[str], where: str | None = None,
    tool: str | None = None,
) -> tuple[ChartResult, TableSelection]:
    """Score the rows of a feature table with a trained monitor.

    Without ``where`` the rows *not* matching the monitor's training expression are
    scored (the rest of the tool's life); ``tool`` defaults to the training tool.
    """
    extra = getattr(mon, "extra_", {}) or {}
    tool = tool if tool is not None else extra.get("tool")
    if where is None and extra.get("train_where"):
        sel = select_rows(path, extra["train_where"], tool, negate=True)
    else:
        sel = select_rows(path, where, tool)
    if sel.names != list(mon.feature_names_in_) and len(sel.names) == mon.n_features_in_:
        logger.warning("feature names differ from the training table's")
    return mon.score(sel.X, sel.times), sel


def _row_meta_of(meta: pd.DataFrame, i: int) -> dict[str, Any]:
    row = meta.iloc[i]
    out: dict[str, Any] = {}
    for col in ("tool", "layer", "round", "segment", "time", "wear"):
        if col in meta.columns and not pd.isna(row[col]):
            v = row[col]
            out[col] = v.item() if hasattr(v, "item") else v
    return out


def _row_meta(sel: TableSelection, i: int | None) -> dict[str, Any]:
    return {} if i is None else _row_meta_of(sel.meta, i)


def contribution_summary(
    mon: Monitor, sel: TableSelection, res: ChartResult, top: int = 10
) -> tuple[dict[str, Any], Contributions]:
    """The features that drive the statistic at the alarm (else at its largest value).

    Returns the summary ``{"index", "statistic", "sum", "top": [{"feature", "value"}]}``
    and the :class:`Contributions` of every scored point, for the figures.
    """
    contrib = mon.contributions(sel.X, index=res.alarm_index)
    i = res.alarm_index if res.alarm_index is not None else int(np.argmax(res.statistic))
    values = contrib.at(i)
    return {"index": i, "at": _row_meta(sel, i), "statistic": float(res.statistic[i]),
            "sum": float(values.sum()),
            "top": [{"feature": n, "value": v} for n, v in contrib.top(top, i)]}, contrib


def _json_safe(obj: Any) -> Any:
    """``obj`` with infinite or NaN floats as None (strict JSON); an infinite ARL means the
    chart never alarmed on any stream of the training rounds."""
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def train_summary(mon: Monitor, sel: TableSelection) -> dict[str, Any]:
    """What ``toolwatch train`` reports: sizes, the limit, the ARL0 figures and report,
    and the training check (infinite ARLs as None)."""
    return _json_safe({
        "tool": sel.tool, "n_train": len(sel.X), "n_dropped": sel.n_dropped,
        "n_features": mon.n_features_in_, "n_components": mon.n_components_,
        "n_rounds": mon.n_rounds_, "group_by": mon.extra_.get("group_by"),
        "chart": mon.chart, "scale": mon.scale, "ucl": float(mon.ucl_),
        "config": mon.get_params(),
        "arl0": {"plugin": mon.arl0_plugin_, "q10": mon.arl0_q10_,
                 "median": mon.arl0_median_},
        "arl_report": mon.arl_report_, "training_check": mon.training_check_,
        "extractor": mon.extractor_ is not None,
    })


def monitor_summary(res: ChartResult, sel: TableSelection) -> dict[str, Any]:
    """What ``toolwatch monitor`` reports: the alarm, and every point with its metadata."""
    points = []
    for i in range(len(res.statistic)):
        points.append({**_row_meta(sel, i), "index": int(res.index[i]),
                       "statistic": float(res.statistic[i]), "above": bool(res.above[i]),
                       "run": int(res.run_length_at[i])})
    return {"tool": sel.tool, "chart": res.chart, "limit": res.limit,
            "run_length": res.run_length, "n_monitored": len(res.statistic),
            "alarm_index": res.alarm_index, "alarm_time": res.alarm_time,
            "alarm_at": _row_meta(sel, res.alarm_index), "points": points}
