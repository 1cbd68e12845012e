"""Flank-wear estimate from feature vectors, with a conformal prediction interval.

A principal-component ridge regression from a segment's features to the flank wear VB,
trained on tool lives whose wear was measured, and a CV+ prediction interval whose folds
are the lives (Barber et al. 2021), so the interval speaks about a *new* tool. The alarm
on the estimate, "VB >= 300 µm with 90 % confidence", fires when the interval's lower
bound stays at or above the limit for a run of points.

Every fit works from per-life sums (count, ΣU, ΣUᵀU, Σy, ΣUᵀy of globally standardised
features ``U``), so the fold models of the interval and the nested leave-one-life-out of
:func:`toolwatch.monitor._wear_cv.leave_one_life_out` cost one p x p eigendecomposition
each, not a pass over the data.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator

from toolwatch._errors import DataError, FileFormatError, NotFittedError
from toolwatch.monitor._rules import run_counts

FORMAT = "toolwatch.wear/1"
WEIGHTINGS = ("life", "point")


class UnboundedIntervalWarning(UserWarning):
    """Too few training lives for a finite interval at the coverage asked."""


# ---------------------------------------------------------------------- input checks
def check_features(X: object, name: str = "X") -> np.ndarray:
    """A finite 2-D float matrix, or a one-line :class:`DataError`."""
    try:
        a = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name} must be a numeric matrix (samples x features): {exc}") from None
    if a.ndim != 2:
        raise DataError(f"{name} must be 2-D (samples x features), got shape {a.shape}; "
                        "reshape one sample with x.reshape(1, -1)")
    bad = ~np.isfinite(a)
    if bad.any():
        rows = np.flatnonzero(bad.any(axis=1))
        raise DataError(f"{name} has NaN or infinite values in {rows.size} rows (first: row "
                        f"{int(rows[0])}); drop or re-extract those segments")
    return a


def check_wear(vb: object, n: int, name: str = "vb") -> np.ndarray:
    """Measured flank wear, one finite non-negative value (µm) per row."""
    try:
        a = np.asarray(vb, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name} must be numbers (µm): {exc}") from None
    if a.size != n:
        raise DataError(f"{name} has {a.size} values but X has {n} rows; give one VB per row")
    missing = ~np.isfinite(a)
    if missing.any():
        raise DataError(f"{name} is missing (NaN) or infinite in {int(missing.sum())} of {n} "
                        f"rows (first: row {int(np.flatnonzero(missing)[0])}); train only on "
                        "segments with measured wear")
    if (a < 0).any():
        raise DataError(f"{name} has negative wear (min {a.min():g} µm); VB is >= 0")
    return a


def check_lives(groups: object, n: int, need: int = 2) -> tuple[np.ndarray, list[Any]]:
    """Integer codes of each row's life, and the life labels in order of first appearance."""
    if groups is None:
        raise DataError("groups (the tool life of each row) are needed: the interval's folds "
                        "are lives, e.g. fit(X, vb, groups=table['tool'])")
    g = np.asarray(groups, dtype=object).reshape(-1)
    if g.size != n:
        raise DataError(f"groups has {g.size} labels but X has {n} rows; give one life per row")
    labels: list[Any] = []
    index: dict[Any, int] = {}
    codes = np.empty(n, dtype=np.int64)
    for i, v in enumerate(g):
        key = _plain(v)
        if key is None:
            raise DataError(f"groups has a missing life label at row {i}; label every row")
        if key not in index:
            index[key] = len(labels)
            labels.append(key)
        codes[i] = index[key]
    if len(labels) < need:
        raise DataError(f"the wear data hold {len(labels)} tool life(s) ({labels}); the "
                        f"interval's folds are lives, so at least {need} are needed")
    return codes, labels


def _plain(v: Any) -> Any:
    """A JSON-native life label (int, float or str), None for a missing one."""
    if v is None:
        return None
    if isinstance(v, float | np.floating):
        return None if np.isnan(v) else (int(v) if float(v).is_integer() else float(v))
    if isinstance(v, bool | np.bool_):
        return int(v)
    if isinstance(v, int | np.integer):
        return int(v)
    s = str(v)
    return None if s in ("<NA>", "nan") else s


def _transform(X: np.ndarray, log: bool, names: list[str] | None = None) -> np.ndarray:
    if not log:
        return X
    bad = X <= 0
    if bad.any():
        col = int(np.flatnonzero(bad.any(axis=0))[0])
        what = names[col] if names is not None and col < len(names) else f"column {col}"
        raise DataError(f"log features need positive values; X has {int(bad.sum())} values "
                        f"<= 0 (first in {what}); use log=False or drop those segments")
    return np.log10(X)


# ---------------------------------------------------------------------- the regression
@dataclass(frozen=True)
class LinearFit:
    """One principal-component ridge fit, in the coordinates of the (log-)features ``T``.

    ``predict(T) = T @ coef + intercept``; ``mean``, ``scale``, ``components`` and
    ``explained_variance`` are the standardisation and PCA it was fitted with.
    """

    coef: np.ndarray
    intercept: float
    mean: np.ndarray
    scale: np.ndarray
    components: np.ndarray
    explained_variance: np.ndarray

    def predict(self, T: np.ndarray) -> np.ndarray:
        return T @ self.coef + self.intercept


class LifeSums:
    """Per-life sums of the globally standardised features and the wear.

    ``U = (T - g) / h`` with ``g``, ``h`` the mean and standard deviation of all rows
    (a shift and scale only, so that the sums below do not cancel); per life ``k``:
    ``n_k``, ``ΣU``, ``ΣUᵀU``, ``Σy``, ``ΣUᵀy``.
    """

    def __init__(self, T: np.ndarray, y: np.ndarray, codes: np.ndarray, n_lives: int) -> None:
        self.g = T.mean(axis=0)
        h = T.std(axis=0)
        self.h = np.where(h > 0, h, 1.0)
        p = T.shape[1]
        self.n = np.zeros(n_lives)
        self.su = np.zeros((n_lives, p))
        self.suu = np.zeros((n_lives, p, p))
        self.sy = np.zeros(n_lives)
        self.suy = np.zeros((n_lives, p))
        self.rows = [np.flatnonzero(codes == k) for k in range(n_lives)]
        for k, idx in enumerate(self.rows):
            U = (T[idx] - self.g) / self.h
            self.n[k] = idx.size
            self.su[k] = U.sum(axis=0)
            self.suu[k] = U.T @ U
            self.sy[k] = y[idx].sum()
            self.suy[k] = U.T @ y[idx]
        self.total = (self.n.sum(), self.su.sum(axis=0), self.suu.sum(axis=0),
                      self.sy.sum(), self.suy.sum(axis=0))

    def without(self, *lives: int) -> tuple[Any, ...]:
        """The sums over every life but ``lives``."""
        n, su, suu, sy, suy = self.total
        for k in lives:
            n, su, suu = n - self.n[k], su - self.su[k], suu - self.suu[k]
            sy, suy = sy - self.sy[k], suy - self.suy[k]
        return n, su, suu, sy, suy

    def fit(self, sums: tuple[Any, ...], n_components: float | int, alpha: float) -> LinearFit:
        """Principal-component ridge regression from the sums (see :class:`WearEstimator`)."""
        n, su, suu, sy, suy = sums
        if n < 3:
            raise DataError(f"a wear fit needs at least 3 rows with measured wear, got {int(n)}")
        mu = su / n
        cov = (suu - n * np.outer(mu, mu)) / (n - 1)
        s = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        s = np.where(s > 1e-12 * max(1.0, float(s.max(initial=0.0))), s, 1.0)
        corr = cov / np.outer(s, s)
        eigval, eigvec = np.linalg.eigh(corr)
        order = np.argsort(eigval)[::-1]
        eigval = np.clip(eigval[order], 0.0, None)
        eigvec = eigvec[:, order]
        q = n_kept(eigval, n_components)
        V = eigvec[:, :q]
        ybar = sy / n
        zy = V.T @ ((suy - n * mu * ybar) / s)          # Zᵀ(y - ȳ)
        denom = (n - 1) * eigval[:q] + alpha            # ZᵀZ + αI = (n-1)Λ + αI
        c = np.divide(zy, denom, out=np.zeros(q), where=denom > 0)
        beta_u = (V @ c) / s
        coef = beta_u / self.h
        intercept = float(ybar - (self.g / self.h + mu) @ beta_u)
        return LinearFit(coef, intercept, self.g + self.h * mu, self.h * s, V, eigval[:q])


def n_kept(eigval: np.ndarray, n_components: float | int) -> int:
    """Components kept: a count, or the smallest number reaching a variance fraction."""
    r = eigval.size
    if isinstance(n_components, int | np.integer) and not isinstance(n_components, bool):
        return int(min(n_components, r))
    total = float(eigval.sum())
    if total <= 0:
        raise DataError("every feature is constant in the wear training rows; nothing to "
                        "regress VB on")
    cum = np.cumsum(eigval) / total
    return min(int(np.searchsorted(cum, float(n_components) - 1e-12)) + 1, r)


# ---------------------------------------------------------------------- the interval
def conformal_upper(mu: np.ndarray, residuals: list[np.ndarray], weights: np.ndarray,
                    level: float) -> np.ndarray:
    """Smallest ``t`` with ``Σ_k w_k #{j: μ_k + R_kj <= t} >= level``, per row of ``mu``.

    ``mu`` (m, K) are the fold models' predictions, ``residuals[k]`` the sorted
    out-of-fold absolute residuals of fold ``k`` and ``weights[k]`` the weight of each of
    them; the mass left over (``1 - Σ w_k n_k``) sits at ``+∞``. Found by bisection on
    ``t`` and then snapped to the candidate ``μ_k + R_kj`` it converged to, so the answer
    is one of the candidates (exact to the bisection's 1e-12 relative tolerance).
    """
    m, K = mu.shape
    counts = np.array([r.size for r in residuals], dtype=float)
    if float(weights @ counts) < level - 1e-12:
        return np.full(m, np.inf)
    rmin = np.array([r[0] for r in residuals])
    rmax = np.array([r[-1] for r in residuals])
    lo = (mu + rmin).min(axis=1)
    lo = lo - 1e-9 * (1.0 + np.abs(lo))
    hi = (mu + rmax).max(axis=1)
    tol = 1e-12 * (1.0 + np.abs(hi) + np.abs(lo))

    def mass(t: np.ndarray) -> np.ndarray:
        out = np.zeros(m)
        for k in range(K):
            out += weights[k] * np.searchsorted(residuals[k], t - mu[:, k], side="right")
        return out

    for _ in range(200):
        if not (hi - lo > tol).any():
            break
        mid = 0.5 * (lo + hi)
        ok = mass(mid) >= level - 1e-12
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
    best = np.full(m, -np.inf)
    for k in range(K):  # the largest candidate <= hi: the step the bisection found
        j = np.searchsorted(residuals[k], hi - mu[:, k], side="right") - 1
        cand = mu[:, k] + residuals[k][np.clip(j, 0, None)]
        best = np.where(j >= 0, np.maximum(best, cand), best)
    return np.where(np.isfinite(best), best, hi)


def cv_plus(mu: np.ndarray, residuals: list[np.ndarray], weights: np.ndarray,
            coverage: float) -> tuple[np.ndarray, np.ndarray]:
    """The CV+ interval ``[q⁻_α{μ_k(x) - R_i}, q⁺_α{μ_k(x) + R_i}]`` (Barber et al., Eq. 9)."""
    level = coverage
    hi = conformal_upper(mu, residuals, weights, level)
    lo = -conformal_upper(-mu, residuals, weights, level)
    return lo, hi


def fold_weights(counts: np.ndarray, weighting: str) -> np.ndarray:
    """Weight of each out-of-fold residual of each life: ``1/((K+1) n_k)`` or ``1/(n+1)``."""
    if weighting == "life":
        return 1.0 / ((counts.size + 1) * counts)
    return np.full(counts.size, 1.0 / (counts.sum() + 1))


# ---------------------------------------------------------------------- results
@dataclass
class WearResult:
    """Wear estimates of a stream of segments and the alarm on them.

    Attributes
    ----------
    estimate, lower, upper : ndarray, shape (n,)
        VB estimate (µm) and its prediction interval at ``coverage``.
    coverage : float
        Nominal coverage of the interval.
    limit : float
        The wear limit (µm) of the alarm.
    above : ndarray of bool, shape (n,)
        ``lower >= limit``: VB at or past the limit with ``coverage`` confidence (one-sided
        ``(1 + coverage) / 2``).
    run_length_at : ndarray of int, shape (n,)
        Successive points ``above`` so far.
    alarm_index : int or None
        0-based index of the first point with ``run_length`` successive points above.
    alarm_time : float or None
        ``times[alarm_index]`` when times were given.
    """

    estimate: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    coverage: float
    limit: float
    above: np.ndarray
    run_length_at: np.ndarray
    alarm_index: int | None
    alarm_time: float | None
    run_length: int
    times: np.ndarray | None = None

    @property
    def alarm(self) -> bool:
        return self.alarm_index is not None

    def to_dict(self) -> dict[str, Any]:
        return {"coverage": self.coverage, "limit": self.limit, "run_length": self.run_length,
                "alarm_index": self.alarm_index, "alarm_time": self.alarm_time,
                "estimate": self.estimate.tolist(), "lower": _json_list(self.lower),
                "upper": _json_list(self.upper), "above": self.above.tolist(),
                "run_length_at": self.run_length_at.tolist(),
                "times": None if self.times is None else self.times.tolist()}


@dataclass(frozen=True)
class WearPoint:
    """One streamed segment's estimate, interval and the alarm rule's state after it."""

    estimate: float
    lower: float
    upper: float
    above: bool
    run: int
    alarm: bool


def _json_list(a: np.ndarray) -> list[float | None]:
    """Floats for JSON, with an infinite bound written as None (no finite interval)."""
    return [float(v) if np.isfinite(v) else None for v in a]


# ---------------------------------------------------------------------- the estimator
class WearEstimator(BaseEstimator):
    """Flank wear VB from feature vectors, with a CV+ prediction interval over tool lives.

    Parameters
    ----------
    n_components : float or int, default 0.99
        Principal components of the standardised (log-)features regressed on: a variance
        fraction in (0, 1] (the smallest number reaching it) or a count.
    alpha : float, default 1.0
        Ridge penalty on the component scores (Notes).
    log : bool, default False
        Regress on ``log10`` of the features (NOFRF magnitudes; every value must be > 0).
    coverage : float, default 0.9
        Nominal coverage of :meth:`predict_interval`.
    weighting : {"life", "point"}, default "life"
        How the out-of-fold residuals are pooled (Notes). ``"life"`` weights every life
        alike and speaks about a new tool; it needs at least ``coverage / (1 - coverage)``
        training lives (9 for 90 %) for a finite interval. ``"point"`` is Barber et al.'s
        CV+ with the lives as folds: finite with two lives, but its guarantee assumes
        exchangeable rows, which the rows of one life are not.
    limit : float, default 300.0
        Wear limit VB (µm) of the alarm (the paper's tool-life criterion).
    run_length : int, default 7
        Successive segments whose interval lies at or above ``limit`` for an alarm.

    Attributes
    ----------
    n_features_in_ : int
    feature_names_in_ : list of str
    lives_ : list
        Training life labels, in order of first appearance.
    n_rows_ : ndarray of int, shape (K,)
        Training rows of each life.
    coef_ : ndarray, shape (R,)
        ``VB = T @ coef_ + intercept_`` with ``T`` the (log-)features.
    intercept_ : float
    mean_, scale_ : ndarray, shape (R,)
        Standardisation of the (log-)features (training mean, ``ddof=1`` std).
    components_ : ndarray, shape (R, R')
        Principal axes regressed on; ``explained_variance_`` their eigenvalues.
    fold_coef_ : ndarray, shape (K, R)
        Coefficients of each fold model (trained without life ``k``);
        ``fold_intercept_`` shape (K,).
    residuals_ : list of ndarray
        Sorted out-of-fold absolute residuals ``|vb - μ_{-k}(x)|`` of each life (µm).

    Notes
    -----
    The regression is principal-component ridge: with ``Z = ((T - mean_) / scale_) P'``
    the scores on the first ``R'`` eigenvectors of the correlation matrix,

    .. math:: \\hat c = (Z^T Z + \\alpha I)^{-1} Z^T (y - \\bar y),
              \\quad Z^T Z = (n - 1)\\Lambda_{R'},

    and ``VB(x) = ȳ + z(x)ᵀĉ``. The interval is CV+ [1]_ with one fold per life: each
    fold model ``μ_{-k}`` is the whole pipeline (standardisation, PCA, ridge) fitted
    without life ``k``, ``R_i = |y_i - μ_{-k(i)}(x_i)|`` for the rows of life ``k``, and

    .. math:: C(x) = [\\hat q^-_{\\alpha}\\{\\mu_{-k(i)}(x) - R_i\\},
                      \\hat q^+_{\\alpha}\\{\\mu_{-k(i)}(x) + R_i\\}]

    with ``α = 1 - coverage``, where ``q⁺`` is the smallest ``t`` whose weighted share
    of values ``<= t`` reaches ``1 - α`` and ``q⁻`` mirrors it. ``weighting="point"``
    gives each row ``1/(n+1)`` (Barber et al.'s ``⌈(1-α)(n+1)⌉``-th value);
    ``"life"`` gives each life ``1/(K+1)``, shared by its rows, as the pooled-CDF method
    for hierarchical data of Dunn et al. [2]_, with the remaining ``1/(K+1)`` at ``±∞``.
    Barber et al. prove coverage ``>= 1 - 2α`` for CV+ (about ``1 - α`` in practice);
    ``tests/monitor/test_wear.py`` measures it on synthetic lives.

    References
    ----------
    .. [1] R. F. Barber, E. J. Candès, A. Ramdas, R. J. Tibshirani, "Predictive inference
       with the jackknife+", *Ann. Statist.* 49(1), 486-507, 2021, Sec. 3-4.
    .. [2] R. Dunn, L. Wasserman, A. Ramdas, "Distribution-free prediction sets for
       two-layer hierarchical models", *J. Amer. Statist. Assoc.* 118, 2491-2502, 2023.
    """

    def __init__(self, n_components: float | int = 0.99, alpha: float = 1.0, log: bool = False,
                 coverage: float = 0.9, weighting: str = "life", limit: float = 300.0,
                 run_length: int = 7) -> None:
        self.n_components = n_components
        self.alpha = alpha
        self.log = log
        self.coverage = coverage
        self.weighting = weighting
        self.limit = limit
        self.run_length = run_length

    # ------------------------------------------------------------------ fitting
    def _validate_params(self) -> None:
        nc = self.n_components
        if isinstance(nc, bool) or not isinstance(nc, int | float | np.number):
            raise DataError(f"n_components must be a fraction in (0, 1] or a count, got {nc!r}")
        if isinstance(nc, int | np.integer) and nc < 1:
            raise DataError(f"n_components={nc} as a count must be at least 1")
        if isinstance(nc, float | np.floating) and not 0.0 < float(nc) <= 1.0:
            raise DataError(f"n_components={nc:g} as a variance fraction must be in (0, 1]")
        if not (_number(self.alpha) and float(self.alpha) >= 0):
            raise DataError(f"alpha must be a number >= 0, got {self.alpha!r}")
        check_coverage(self.coverage)
        if self.weighting not in WEIGHTINGS:
            raise DataError(f"weighting must be one of {WEIGHTINGS}, got {self.weighting!r}")
        if not (_number(self.limit) and np.isfinite(float(self.limit))):
            raise DataError(f"limit must be a wear in µm, got {self.limit!r}")
        rl = self.run_length
        if isinstance(rl, bool) or not isinstance(rl, int | np.integer) or rl < 1:
            raise DataError(f"run_length must be a positive integer, got {rl!r}")

    def fit(self, X: object, vb: object, groups: object = None,
            feature_names: list[str] | None = None) -> WearEstimator:
        """Fit the regression and the interval's fold models on lives with measured wear.

        Parameters
        ----------
        X : array_like, shape (n, R)
            Feature vectors of the training segments.
        vb : array_like, shape (n,)
            Measured flank wear VB of each segment (µm), finite and >= 0.
        groups : array_like, shape (n,)
            The tool life of each segment; at least two lives.
        feature_names : list of str, optional
            Names of the ``R`` features (checked when the estimate is applied to a table).
        """
        self._validate_params()
        Xa = check_features(X)
        n, r = Xa.shape
        y = check_wear(vb, n)
        codes, labels = check_lives(groups, n)
        if feature_names is not None and len(feature_names) != r:
            raise DataError(f"feature_names has {len(feature_names)} names but X has {r} "
                            "features")
        names = list(feature_names) if feature_names is not None else [f"x{j}" for j in range(r)]
        T = _transform(Xa, bool(self.log), names)
        sums = LifeSums(T, y, codes, len(labels))
        nc, alpha = self.n_components, float(self.alpha)
        full = sums.fit(sums.total, nc, alpha)
        folds = [sums.fit(sums.without(k), nc, alpha) for k in range(len(labels))]
        self.n_features_in_ = r
        self.feature_names_in_ = names
        self.lives_ = labels
        self.n_rows_ = sums.n.astype(np.int64)
        self.coef_, self.intercept_ = full.coef, full.intercept
        self.mean_, self.scale_ = full.mean, full.scale
        self.components_, self.explained_variance_ = full.components, full.explained_variance
        self.fold_coef_ = np.array([f.coef for f in folds])
        self.fold_intercept_ = np.array([f.intercept for f in folds])
        self.residuals_ = [np.sort(np.abs(y[idx] - folds[k].predict(T[idx])))
                           for k, idx in enumerate(sums.rows)]
        K, cov = len(labels), float(self.coverage)
        if self.weighting == "life" and K < cov * (K + 1) - 1e-9:
            warnings.warn(f"{K} training lives give no finite life-weighted {cov:.0%} interval "
                          f"(it needs {int(np.ceil(cov / (1 - cov) - 1e-9))}): the bounds are "
                          "infinite and the wear alarm cannot fire; train on more lives or use "
                          "weighting='point'", UnboundedIntervalWarning, stacklevel=2)
        return self

    # ------------------------------------------------------------------ prediction
    def _check_fitted(self) -> None:
        if not hasattr(self, "coef_"):
            raise NotFittedError("this WearEstimator is not fitted yet; call fit(X, vb, "
                                 "groups) or load a wear file first")

    def _features(self, X: object) -> np.ndarray:
        self._check_fitted()
        Xa = check_features(X)
        if Xa.shape[1] != self.n_features_in_:
            raise DataError(f"X has {Xa.shape[1]} features but the wear estimate was trained "
                            f"on {self.n_features_in_}; extract them with the training "
                            "configuration")
        return _transform(Xa, bool(self.log), self.feature_names_in_)

    def predict(self, X: object) -> np.ndarray:
        """VB estimate (µm) of each row of ``X``: ``T @ coef_ + intercept_``."""
        return self._features(X) @ self.coef_ + self.intercept_

    def predict_interval(self, X: object,
                         coverage: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """CV+ prediction interval ``(lower, upper)`` of VB (µm) at ``coverage``.

        A bound is ``-inf`` / ``+inf`` when too few lives were trained on for the coverage
        asked (``weighting="life"``: fewer than ``coverage / (1 - coverage)``).
        """
        cov = self.coverage if coverage is None else check_coverage(coverage)
        T = self._features(X)
        mu = T @ self.fold_coef_.T + self.fold_intercept_
        weights = fold_weights(self.n_rows_.astype(float), self.weighting)
        return cv_plus(mu, self.residuals_, weights, float(cov))

    def score(self, X: object, times: object = None) -> WearResult:
        """Estimate, interval and the wear alarm over a stream of segments (in time order)."""
        est = self.predict(X)
        lo, hi = self.predict_interval(X)
        above = lo >= float(self.limit)
        runs = run_counts(above)
        hits = np.flatnonzero(runs >= self.run_length)
        idx = int(hits[0]) if hits.size else None
        t = None if times is None else np.asarray(times, dtype=float).reshape(-1)
        if t is not None and t.size != est.size:
            raise DataError(f"times has {t.size} values but X has {est.size} rows")
        return WearResult(est, lo, hi, float(self.coverage), float(self.limit), above,
                          runs.astype(np.int64), idx,
                          None if idx is None or t is None else float(t[idx]),
                          int(self.run_length), t)

    def update(self, x: object, previous_run: int = 0) -> WearPoint:
        """One segment of a stream: its estimate and interval, and the run after it.

        ``previous_run`` is the run count the previous segment left (0 at the start); the
        arithmetic is that of :meth:`score`, one point at a time.
        """
        xa = np.asarray(x, dtype=float).reshape(1, -1)
        est = float(self.predict(xa)[0])
        lo, hi = (float(v[0]) for v in self.predict_interval(xa))
        above = bool(lo >= float(self.limit))
        run = int(previous_run) + 1 if above else 0
        return WearPoint(est, lo, hi, above, run, run >= int(self.run_length))

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        """The fitted estimate as JSON types (``"format": "toolwatch.wear/1"``)."""
        self._check_fitted()
        return {
            "format": FORMAT,
            "config": {k: (v.item() if isinstance(v, np.generic) else v)
                       for k, v in self.get_params().items()},
            "n_features_in": int(self.n_features_in_),
            "feature_names": list(self.feature_names_in_),
            "lives": list(self.lives_),
            "n_rows": self.n_rows_.tolist(),
            "coef": self.coef_.tolist(),
            "intercept": float(self.intercept_),
            "mean": self.mean_.tolist(),
            "scale": self.scale_.tolist(),
            "components": self.components_.tolist(),
            "explained_variance": self.explained_variance_.tolist(),
            "fold_coef": self.fold_coef_.tolist(),
            "fold_intercept": self.fold_intercept_.tolist(),
            "residuals": [r.tolist() for r in self.residuals_],
        }

    @classmethod
    def from_dict(cls, d: Any) -> WearEstimator:
        """Rebuild a fitted estimate from :meth:`to_dict` output."""
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise FileFormatError(f"not a toolwatch wear estimate (format {got!r}, expected "
                                  f"{FORMAT!r}); write one with 'toolwatch wear-train'")
        try:
            est = cls(**d["config"])
            est.n_features_in_ = int(d["n_features_in"])
            est.feature_names_in_ = [str(s) for s in d["feature_names"]]
            est.lives_ = list(d["lives"])
            est.n_rows_ = np.asarray(d["n_rows"], dtype=np.int64)
            est.coef_ = np.asarray(d["coef"], dtype=float)
            est.intercept_ = float(d["intercept"])
            est.mean_ = np.asarray(d["mean"], dtype=float)
            est.scale_ = np.asarray(d["scale"], dtype=float)
            est.components_ = np.asarray(d["components"], dtype=float).reshape(
                est.n_features_in_, -1)
            est.explained_variance_ = np.asarray(d["explained_variance"], dtype=float)
            est.fold_coef_ = np.asarray(d["fold_coef"], dtype=float).reshape(
                len(est.lives_), est.n_features_in_)
            est.fold_intercept_ = np.asarray(d["fold_intercept"], dtype=float)
            est.residuals_ = [np.asarray(r, dtype=float) for r in d["residuals"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"wear estimate is incomplete or corrupt ({exc!r}); train "
                                  "it again") from None
        if est.coef_.shape != (est.n_features_in_,) or len(est.residuals_) != len(est.lives_) \
                or any(r.size == 0 for r in est.residuals_):
            raise FileFormatError("wear estimate's arrays do not match its feature count and "
                                  "lives; train it again")
        return est

    def save(self, path: str | Path) -> Path:
        """Write the estimate to its own JSON file."""
        p = Path(path)
        p.write_text(json.dumps(self.to_dict()))
        return p

    @classmethod
    def load(cls, path: str | Path) -> WearEstimator:
        """Read a wear file, or the ``wear_estimate`` slot of a monitor file."""
        p = Path(path)
        if not p.is_file():
            raise FileFormatError(f"no wear file at {p}; train one with 'toolwatch wear-train'")
        try:
            d = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise FileFormatError(f"{p} is not a JSON wear file ({exc})") from None
        if isinstance(d, dict) and d.get("format") == "toolwatch.monitor/1":
            if d.get("wear_estimate") is None:
                raise FileFormatError(f"monitor file {p} holds no wear estimate; embed one "
                                      "with 'toolwatch wear-train ... --monitor'")
            d = d["wear_estimate"]
        return cls.from_dict(d)


def check_coverage(coverage: object) -> float:
    """A coverage in (0, 1)."""
    if not (_number(coverage) and 0.0 < float(coverage) < 1.0):  # type: ignore[arg-type]
        raise DataError(f"coverage must be in (0, 1), e.g. 0.9, got {coverage!r}")
    return float(coverage)  # type: ignore[arg-type]


def _number(x: object) -> bool:
    return isinstance(x, int | float | np.number) and not isinstance(x, bool)
