"""Training check: is the training stream in control, or does it drift (break-in)?

A chart learns "in control" from its training rows. If those rows drift (a new tool's
break-in, a warming spindle), the reference is a blur of states and the limit is wide, so
the check runs a Mann-Kendall trend test on the round medians of every chart input
(principal component or standardised feature) and of the chart statistic, and names what
drifts and which way.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

from toolwatch._errors import DataError

#: Fewest rounds for which a two-sided Mann-Kendall test can reach p < 0.05 (5! = 120
#: orderings, the two monotone ones give p = 1/60).
MIN_ROUNDS = 5


def round_ids(groups: object, n: int) -> np.ndarray:
    """Integer round index of every sample, numbered in order of first appearance.

    Parameters
    ----------
    groups : array_like, shape (n,)
        Any hashable labels (round names, ``"L1-R3"``, integers), one per sample.
    n : int
        Number of samples they must label.

    Returns
    -------
    ndarray of int, shape (n,)
        0 for the first round met in the stream, 1 for the next, ...
    """
    g = np.asarray(groups, dtype=object).reshape(-1)
    if g.size != n:
        raise DataError(f"groups has {g.size} labels but X has {n} samples; pass one per row")
    order: dict[Any, int] = {}
    out = np.empty(n, dtype=np.int64)
    for i, label in enumerate(g.tolist()):
        if label is None or (isinstance(label, float) and np.isnan(label)):
            raise DataError(f"groups has a missing label at row {i}; label every training row")
        out[i] = order.setdefault(label, len(order))
    return out


def block_ids(n: int, block: int) -> np.ndarray:
    """Pseudo-rounds: consecutive blocks of ``block`` samples (the last may be longer)."""
    m = max(1, n // max(1, block))
    return np.minimum(np.arange(n) // max(1, block), m - 1)


def round_medians(values: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Median of each column over each round, rounds in stream order: shape (m, d)."""
    v = np.asarray(values, dtype=float)
    if v.ndim == 1:
        v = v[:, None]
    m = int(ids.max()) + 1
    return np.vstack([np.median(v[ids == r], axis=0) for r in range(m)])


def mann_kendall(x: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """Mann-Kendall trend test of a series: Kendall's tau against time and its p-value.

    Parameters
    ----------
    x : array_like, shape (m,)
        The series in time order (here: round medians).

    Returns
    -------
    tau : float
        Kendall's :math:`\\tau_b` between the index and ``x``; positive = rising.
    p_value : float
        Two-sided p-value of :math:`H_0`: no monotone trend.

    Notes
    -----
    The Mann-Kendall statistic is :math:`S = \\sum_{i<j} \\operatorname{sign}(x_j - x_i)`,
    Kendall's tau between the time index and the series. Without ties the p-value is
    exact (the permutation distribution of :math:`S`, SciPy's ``method="exact"``); with
    ties it uses the normal approximation with the tie-corrected variance
    :math:`\\operatorname{Var} S = [m(m-1)(2m+5) - \\sum_t t(t-1)(2t+5)]/18` [1]_ [2]_.

    References
    ----------
    .. [1] H. B. Mann, "Nonparametric tests against trend", *Econometrica* 13(3),
       245-259, 1945.
    .. [2] M. G. Kendall, *Rank Correlation Methods*, 4th ed., Griffin, 1975.
    """
    y = np.asarray(x, dtype=float).reshape(-1)
    if y.size < 3:
        raise DataError(f"a trend test needs at least 3 values, got {y.size}")
    if np.ptp(y) == 0:
        return 0.0, 1.0
    res = stats.kendalltau(np.arange(y.size), y)
    return float(res.statistic), float(res.pvalue)


def training_check(
    chart_input: np.ndarray,
    statistic: np.ndarray,
    ids: np.ndarray,
    names: Sequence[str],
    alpha: float = 0.05,
    loadings: np.ndarray | None = None,
    feature_names: Sequence[str] | None = None,
    grouping: str = "groups",
    statistic_from: int = 0,
    features: np.ndarray | None = None,
) -> dict[str, Any]:
    """Trend test on the training rounds of the chart inputs, the statistic and features.

    Parameters
    ----------
    chart_input : ndarray, shape (P1, d)
        What the chart sees: PCA scores (or standardised features without PCA).
    statistic : ndarray, shape (P1,)
        The chart statistic over training.
    ids : ndarray of int, shape (P1,)
        Round of each training sample (:func:`round_ids` or :func:`block_ids`).
    names : sequence of str
        Names of the ``d`` chart inputs (``component 1`` ...).
    alpha : float, default 0.05
        Family-wise level: each of the ``d + 1`` series is tested at ``alpha / (d + 1)``
        (Bonferroni), so a stationary training set is flagged with probability at most
        ``alpha`` (``d + R + 1`` series with ``features``).
    loadings : ndarray, shape (R, d), optional
        PCA loadings; a drifting component is then explained by its three features of
        largest loading, each with the direction it moves in.
    feature_names : sequence of str, optional
        Names of the ``R`` original features.
    grouping : str
        How the rounds were formed (``"groups"`` or ``"blocks of 40 samples"``), for the
        report.
    statistic_from : int, default 0
        First training sample whose statistic is comparable with the rest: ``w - 1`` for
        a moving window, whose growing part (Eq. 13, ``k < w``) has a larger spread. The
        statistic's round medians use the samples from there on (rounds without any are
        left out of that series).
    features : ndarray, shape (P1, R), optional
        The standardised original features (with PCA): each is tested too, so a drift in
        directions the kept components leave out is still found, and named.

    Returns
    -------
    dict
        ``test``, ``alpha``, ``level`` (per series), ``grouping``, ``n_rounds``,
        ``series`` (per series: ``name``, ``tau``, ``p_value``, ``direction``,
        ``drifting``, and ``features`` for a drifting component), ``drifting`` (names),
        ``in_control`` (bool, None when there are too few rounds, with a ``note`` saying
        so) and ``warning`` (the text shown to people, None when nothing drifts).
    """
    u = np.asarray(chart_input, dtype=float)
    m = int(ids.max()) + 1 if ids.size else 0
    report: dict[str, Any] = {"test": "mann-kendall on round medians", "alpha": float(alpha),
                              "grouping": grouping, "n_rounds": m, "series": [],
                              "drifting": [], "in_control": None, "warning": None}
    if m < MIN_ROUNDS:
        report["note"] = (
            f"training check skipped: {m} training round(s), a trend test needs at least "
            f"{MIN_ROUNDS}; pass the round of each row (groups=, --group-by)"
        )
        return report
    med = round_medians(u, ids)
    late = np.arange(ids.size) >= statistic_from
    stat_rounds = np.unique(ids[late])
    stat_med = np.array([np.median(np.asarray(statistic)[late & (ids == r)])
                         for r in stat_rounds])
    labels = [*names, "chart statistic"]
    fnames_all = list(feature_names) if feature_names is not None else []
    if features is not None:
        fmed = round_medians(features, ids)
        if len(fnames_all) != fmed.shape[1]:
            fnames_all = [f"x{i}" for i in range(fmed.shape[1])]
        labels += fnames_all
    level = float(alpha) / len(labels)  # Bonferroni over the series tested
    report["level"] = level
    drifting: list[str] = []
    texts: list[tuple[float, str]] = []
    for j, label in enumerate(labels):
        d = med.shape[1]
        series = med[:, j] if j < d else stat_med if j == d else fmed[:, j - d - 1]
        if series.size < MIN_ROUNDS:
            continue
        tau, p = mann_kendall(series)
        up = tau > 0
        item: dict[str, Any] = {"name": label, "tau": tau, "p_value": p,
                                "direction": "rises" if up else "falls", "drifting": p < level}
        if p < level:
            drifting.append(label)
            what = f"{label} {item['direction']} (tau {tau:+.2f}, p = {p:.2g})"
            if loadings is not None and j < loadings.shape[1]:
                col = loadings[:, j]
                fnames = list(feature_names) if feature_names is not None else [
                    f"x{i}" for i in range(len(col))]
                top = np.argsort(np.abs(col))[::-1][:3]
                feats = [{"feature": fnames[i],
                          "direction": "rises" if (col[i] > 0) == up else "falls"}
                         for i in top]
                item["features"] = feats
                what += " - " + ", ".join(f"{f['feature']} {f['direction']}" for f in feats)
            texts.append((p, what))
        report["series"].append(item)
    report["drifting"] = drifting
    report["in_control"] = not drifting
    shown = [t for _, t in sorted(texts, key=lambda pt: pt[0])[:8]]  # the strongest
    if len(texts) > len(shown):
        shown.append(f"and {len(texts) - len(shown)} more")
    if drifting:
        report["warning"] = (
            f"the training data drift over their {m} rounds ({grouping}): "
            + "; ".join(shown)
            + ". The chart's reference mixes states (break-in?): train on rounds after "
            "the drift ends or read its alarms with care"
        )
    return report
