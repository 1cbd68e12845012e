"""Flank-wear estimate from feature vectors, with a conformal prediction interval.

A principal-component ridge regression from a segment's features to the flank wear VB,
trained on tool lives whose wear was measured, and a CV+ prediction interval whose folds
are the lives (Barber et al. 2021), so the interval speaks about a *new* tool. The alarm
on the estimate, "VB >= 300 µm with 90 % confidence", fires when the interval's lower
bound stays at or above the limit for a run of points.

The fits work from per-life sums (:mod:`toolwatch.monitor._wear_core`), so the fold
models of the interval and the nested leave-one-life-out of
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
from toolwatch.monitor._wear_core import (
    LifeSums,
    UnboundedIntervalWarning,
    _number,
    _transform,
    check_coverage,
    check_features,
    check_lives,
    check_wear,
    cv_plus,
    fold_weights,
)

__all__ = ["FORMAT", "WEIGHTINGS", "UnboundedIntervalWarning", "WearEstimator", "WearPoint",
           "WearResult"]

FORMAT = "toolwatch.wear/1"
WEIGHTINGS = ("life", "point")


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
    For exchangeable rows Barber et al. prove CV+ covers at least ``1 - 2α`` less a term
    of the order of one over the fold size (about ``1 - α`` in practice);
    ``tests/monitor/test_wear_estimate.py`` measures it on synthetic lives.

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
