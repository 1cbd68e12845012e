"""Feature sensitivity report: which features carry the wear and which only noise.

Per feature of a feature table and per NOFRF order: the Spearman rank correlation with
the wear within each life (tool), the spread within a round cut, and the shift between
layers in units of that spread.
"""

from __future__ import annotations

import html
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from toolwatch._errors import DataError

__all__ = ["FeatureReport", "feature_order", "feature_sensitivity", "write_feature_report"]

_ORDER = re.compile(r"^(?:log10)?G(\d+)@")


def feature_order(name: str) -> int | None:
    """The NOFRF order of a feature name (``"G2@340Hz"``, ``"log10G2@340Hz"``), else None."""
    found = _ORDER.match(name)
    return int(found.group(1)) if found else None


@dataclass
class FeatureReport:
    """Outcome of :func:`feature_sensitivity`.

    Attributes
    ----------
    features : DataFrame
        One row per feature: ``feature``, ``order`` (NOFRF order, NaN for others),
        ``spearman_<tool>`` per life, ``spearman_median`` (over lives),
        ``within_round_sd``, ``shift_first_last`` and ``shift_max_step`` (median over
        lives, in units of ``within_round_sd``).
    orders : DataFrame
        Per order (``"all"`` for features without one): feature count and the medians of
        ``|spearman_median|``, ``within_round_sd`` and ``|shift_first_last|``.
    wear_column : str
    lives : list of str
        The tools with a wear that changes (Spearman defined); others get NaN.
    """

    features: pd.DataFrame
    orders: pd.DataFrame
    wear_column: str
    lives: list[str]

    def to_dict(self) -> dict[str, Any]:
        def clean(frame: pd.DataFrame) -> list[dict[str, Any]]:
            rows = frame.astype(object).where(frame.notna(), None).to_dict("records")
            return [{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                     for k, v in r.items()} for r in rows]
        return {"wear_column": self.wear_column, "lives": self.lives,
                "orders": clean(self.orders), "features": clean(self.features)}


def _ranks_corr(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Spearman correlation of each column of ``x`` with ``w``: Pearson of the mid-ranks."""
    rx = stats.rankdata(x, axis=0)
    rw = stats.rankdata(w)
    rx = rx - rx.mean(axis=0)
    rw = rw - rw.mean()
    den = np.sqrt((rx * rx).sum(axis=0) * (rw @ rw))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (rx.T @ rw) / den, np.nan)


def feature_sensitivity(
    meta: pd.DataFrame,
    X: np.ndarray,
    names: list[str],
    *,
    wear_column: str = "wear",
) -> FeatureReport:
    """Per feature: Spearman correlation with wear per life, within-round spread, layer shift.

    Parameters
    ----------
    meta : DataFrame
        ``tool``, ``layer``, ``round`` and the wear column, one row per segment (rows with
        ``status`` other than ``"ok"`` are left out).
    X : ndarray, shape (n_segments, n_features)
    names : list of str
    wear_column : str
        The wear column of ``meta`` (VB in µm).

    Returns
    -------
    FeatureReport

    Notes
    -----
    - Spearman ``ρ`` within each tool: Pearson correlation of the mid-ranks of the feature
      and of the wear over the tool's segments (NaN where either is constant).
    - Within-round spread ``s``: the pooled standard deviation within round cuts,
      ``s² = Σ_g Σ_i (x_gi - x̄_g)² / Σ_g (n_g - 1)`` over every (tool, layer, round) with
      at least two segments.
    - Between-layer shift, per tool, in units of ``s``: ``(x̄_last - x̄_first) / s`` over
      its first and last layer, and ``max |x̄_{L+1} - x̄_L| / s`` over consecutive layers
      (layer means ``x̄_L``); the report gives the median over tools.
    """
    for col in ("tool", "layer", "round", wear_column):
        if col not in meta.columns:
            raise DataError(f"the feature table has no {col!r} column; "
                            + ("choose the wear column with --wear-column (columns: "
                               f"{', '.join(map(str, meta.columns))})" if col == wear_column
                               else "extract with tool/layer/round metadata"))
    X = np.asarray(X, dtype=float)
    ok = np.ones(len(meta), dtype=bool)
    if "status" in meta.columns:
        ok &= (meta["status"].astype(str) == "ok").to_numpy()
    ok &= np.all(np.isfinite(X), axis=1)
    wear = pd.to_numeric(meta[wear_column], errors="coerce").to_numpy(float)
    ok &= np.isfinite(wear)
    if not ok.any():
        raise DataError(f"no segment has both finite features and a {wear_column!r} value; "
                        "attach the wear to the table (extract --manifest) or choose "
                        "another --wear-column")
    m = meta[ok].reset_index(drop=True)
    x, w = X[ok], wear[ok]
    tools = [str(t) for t in dict.fromkeys(m["tool"].astype(str))]
    tool_of = m["tool"].astype(str).to_numpy()
    out = pd.DataFrame({"feature": names,
                        "order": [feature_order(n) for n in names]})
    rhos = {}
    lives = []
    for tool in tools:
        mine = tool_of == tool
        if mine.sum() >= 3 and np.ptp(w[mine]) > 0:
            rhos[tool] = _ranks_corr(x[mine], w[mine])
            lives.append(tool)
        else:
            rhos[tool] = np.full(len(names), np.nan)
        out[f"spearman_{tool}"] = rhos[tool]
    stacked = np.vstack([rhos[t] for t in tools])
    with np.errstate(all="ignore"):
        out["spearman_median"] = (np.nanmedian(stacked[[tools.index(t) for t in lives]],
                                               axis=0) if lives else np.nan)
    keys = m[["tool", "layer", "round"]].astype(str).agg("|".join, axis=1).to_numpy()
    frame = pd.DataFrame(x)
    grouped = frame.groupby(keys)
    dev = frame - grouped.transform("mean")
    counts = grouped.size()
    dof = float((counts - 1).clip(lower=0).sum())
    if dof <= 0:
        raise DataError("no round cut has two or more segments, so the within-round spread "
                        "is undefined; extract several snapshots per round cut")
    sd = np.sqrt((dev.to_numpy() ** 2)[counts.reindex(keys).to_numpy() > 1].sum(axis=0) / dof)
    out["within_round_sd"] = sd
    first_last, max_step = [], []
    for tool in tools:
        mine = tool_of == tool
        layers = m.loc[mine, "layer"].astype(float).to_numpy()
        order = sorted(set(layers))
        means = np.vstack([x[mine][layers == lay].mean(axis=0) for lay in order])
        with np.errstate(invalid="ignore", divide="ignore"):
            first_last.append((means[-1] - means[0]) / sd)
            max_step.append(np.abs(np.diff(means, axis=0)).max(axis=0) / sd
                            if len(order) > 1 else np.full(len(names), np.nan))
    with np.errstate(all="ignore"):
        out["shift_first_last"] = np.nanmedian(np.vstack(first_last), axis=0)
        out["shift_max_step"] = np.nanmedian(np.vstack(max_step), axis=0)
    groups = out["order"].map(lambda v: "all" if v is None or pd.isna(v) else f"G{int(v)}")
    summary = pd.DataFrame({
        "order": list(dict.fromkeys(groups)),
    })
    summary["n_features"] = [int((groups == g).sum()) for g in summary["order"]]
    for col, src in (("median_abs_spearman", "spearman_median"),
                     ("median_within_round_sd", "within_round_sd"),
                     ("median_abs_shift_first_last", "shift_first_last")):
        summary[col] = [float(np.nanmedian(np.abs(out.loc[groups == g, src])))
                        if out.loc[groups == g, src].notna().any() else math.nan
                        for g in summary["order"]]
    return FeatureReport(features=out, orders=summary, wear_column=wear_column, lives=lives)


def write_feature_report(report: FeatureReport, path: str | os.PathLike[str],
                         *, source: str = "") -> Path:
    """Write the report: ``.csv`` (one row per feature) or ``.html`` (both tables)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        report.features.to_csv(path, index=False)
    elif suffix in (".html", ".htm"):
        title = "Feature sensitivity" + (f": {html.escape(source)}" if source else "")
        body = (f"<h1>{title}</h1><p>Spearman correlation with <code>"
                f"{html.escape(report.wear_column)}</code> within each life (lives with a "
                f"changing wear: {html.escape(', '.join(report.lives) or 'none')}), the "
                "pooled standard deviation within round cuts, and the shift between the "
                "first and last layer and the largest step between layers, in units of "
                "that spread (median over lives).</p><h2>Per order</h2>"
                + report.orders.to_html(index=False, float_format="%.3g")
                + "<h2>Per feature</h2>"
                + report.features.to_html(index=False, float_format="%.3g"))
        path.write_text("<!doctype html><html><head><meta charset='utf-8'><title>"
                        f"{title}</title><style>table{{border-collapse:collapse}}"
                        "td,th{border:1px solid #bbb;padding:2px 6px}</style></head><body>"
                        f"{body}</body></html>\n")
    else:
        raise DataError(f"cannot write the feature report to {path.name!r}: use a .html or "
                        ".csv file")
    return path
