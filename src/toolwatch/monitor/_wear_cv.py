"""Leave-one-life-out evaluation of the wear estimate: error and interval coverage per tool."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import DataError
from toolwatch.monitor._rules import run_counts
from toolwatch.monitor._wear import WearEstimator
from toolwatch.monitor._wear_core import (
    LifeSums,
    UnboundedIntervalWarning,
    _transform,
    check_features,
    check_lives,
    check_wear,
    cv_plus,
    fold_weights,
)


@dataclass
class LifeOutResult:
    """What :func:`leave_one_life_out` measured.

    Attributes
    ----------
    predictions : DataFrame
        One row per input row: ``row`` (its index in ``X``), ``life``, ``vb``,
        ``estimate``, ``lower``, ``upper`` (µm; ±inf where no finite interval),
        ``covered`` (``lower <= vb <= upper``), ``above`` (``lower >= limit``) and
        ``run`` (successive ``above`` within the life, rows in the given order).
    lives : DataFrame
        One row per left-out life: ``life``, ``n``, ``median_abs_error``, ``coverage``,
        ``median_width`` (µm), ``alarm_index`` (row within the life at which the estimate's
        alarm fires, or None), ``alarm_vb`` (measured VB there), ``limit_index`` (first
        row with measured VB >= limit, or None).
    median_abs_error : float
        Median of ``|estimate - vb|`` over every left-out row (µm).
    coverage : float
        Share of left-out rows whose interval holds the measured VB (an unbounded
        interval holds it trivially: read ``unbounded``).
    nominal_coverage, limit : float
        The interval's nominal coverage and the alarm's wear limit.
    unbounded : float
        Share of left-out rows with an infinite bound (life weighting with fewer than
        ``coverage / (1 - coverage)`` training lives; then ``coverage`` says nothing).
    """

    predictions: pd.DataFrame
    lives: pd.DataFrame
    median_abs_error: float
    coverage: float
    nominal_coverage: float
    limit: float
    unbounded: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON types; infinite bounds as None."""
        pred = self.predictions.replace([np.inf, -np.inf], np.nan).astype(object)
        lives = self.lives.astype(object)
        return {"median_abs_error": self.median_abs_error, "coverage": self.coverage,
                "nominal_coverage": self.nominal_coverage, "limit": self.limit,
                "unbounded": self.unbounded,
                "lives": lives.where(lives.notna(), None).to_dict(orient="records"),
                "predictions": pred.where(pred.notna(), None).to_dict(orient="list")}


def leave_one_life_out(
    X: object,
    vb: object,
    lives: object,
    *,
    n_components: float | int = 0.99,
    alpha: float = 1.0,
    log: bool = False,
    coverage: float = 0.9,
    weighting: str = "life",
    limit: float = 300.0,
    run_length: int = 7,
) -> LifeOutResult:
    """Train the wear estimate on all lives but one, estimate the one left out; each in turn.

    For left-out life ``j`` the result equals
    ``WearEstimator(...).fit(X[other], vb[other], lives[other])`` applied to ``X[j]``
    (point estimate from the fit on every other life, CV+ interval from the fold models
    without ``j`` and one more life ``k``), computed from per-life sums: one
    p x p eigendecomposition per pair of lives, so 30 lives of 1080 rows x 250 features
    take seconds.

    Parameters
    ----------
    X : array_like, shape (n, R)
        Feature vectors, rows of each life in time order.
    vb : array_like, shape (n,)
        Measured flank wear (µm).
    lives : array_like, shape (n,)
        Tool life of each row; at least three (two to train on, one left out).
    n_components, alpha, log, coverage, weighting, limit, run_length
        As :class:`~toolwatch.monitor._wear.WearEstimator`.

    Returns
    -------
    LifeOutResult
        Per-row predictions and intervals, per-life error, coverage and alarm, pooled
        median absolute error and coverage.
    """
    params = WearEstimator(n_components=n_components, alpha=alpha, log=log, coverage=coverage,
                           weighting=weighting, limit=limit, run_length=run_length)
    params._validate_params()
    Xa = check_features(X)
    n = Xa.shape[0]
    y = check_wear(vb, n)
    codes, labels = check_lives(lives, n, need=3)
    T = _transform(Xa, bool(log))
    sums = LifeSums(T, y, codes, len(labels))
    K = len(labels)
    rows = sums.rows
    # pair[j][k]: predictions on life j of the model trained without lives j and k
    pair: list[dict[int, np.ndarray]] = [{} for _ in range(K)]
    for j in range(K):
        for k in range(j + 1, K):
            fit = sums.fit(sums.without(j, k), n_components, float(alpha))
            pair[j][k] = fit.predict(T[rows[j]])
            pair[k][j] = fit.predict(T[rows[k]])
    est = np.empty(n)
    lo = np.empty(n)
    hi = np.empty(n)
    for j in range(K):
        idx = rows[j]
        est[idx] = sums.fit(sums.without(j), n_components, float(alpha)).predict(T[idx])
        others = [k for k in range(K) if k != j]
        mu = np.column_stack([pair[j][k] for k in others])
        residuals = [np.sort(np.abs(y[rows[k]] - pair[k][j])) for k in others]
        weights = fold_weights(sums.n[others], weighting)
        lo[idx], hi[idx] = cv_plus(mu, residuals, weights, float(coverage))
    above = lo >= float(limit)
    run = np.zeros(n, dtype=np.int64)
    per_life = []
    for j in range(K):
        idx = rows[j]
        run[idx] = run_counts(above[idx])
        err = np.abs(est[idx] - y[idx])
        inside = (lo[idx] <= y[idx]) & (y[idx] <= hi[idx])
        hits = np.flatnonzero(run[idx] >= run_length)
        at = int(hits[0]) if hits.size else None
        worn = np.flatnonzero(y[idx] >= float(limit))
        per_life.append({
            "life": labels[j], "n": int(idx.size),
            "median_abs_error": float(np.median(err)), "coverage": float(inside.mean()),
            "median_width": float(np.median(hi[idx] - lo[idx])),
            "alarm_index": at, "alarm_vb": None if at is None else float(y[idx][at]),
            "limit_index": int(worn[0]) if worn.size else None,
        })
    covered = (lo <= y) & (y <= hi)
    unbounded = ~(np.isfinite(lo) & np.isfinite(hi))
    if unbounded.any():
        warnings.warn(f"{K - 1} training lives per left-out life give no finite "
                      f"{weighting}-weighted {coverage:.0%} interval for "
                      f"{unbounded.mean():.0%} of the rows: their coverage is trivial; use "
                      "more lives or weighting='point'", UnboundedIntervalWarning,
                      stacklevel=2)
    predictions = pd.DataFrame({
        "row": np.arange(n), "life": [labels[c] for c in codes], "vb": y, "estimate": est,
        "lower": lo, "upper": hi, "covered": covered, "above": above, "run": run})
    if not np.isfinite(est).all():
        raise DataError("the wear regression gave non-finite estimates; check the features")
    return LifeOutResult(predictions, pd.DataFrame(per_life),
                         float(np.median(np.abs(est - y))), float(covered.mean()),
                         float(coverage), float(limit), float(unbounded.mean()))
