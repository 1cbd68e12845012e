"""Parameter estimation: ridge (Eq. 5) with λ tuned by differential evolution, and identify."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolwatch._aot import kernel
from toolwatch._checks import check_signal_pair
from toolwatch._errors import DataError, ModelError
from toolwatch.narx._dictionary import (
    DEFAULT_MAX_BYTES,
    _check_orders,
    candidate_terms,
    dictionary_columns,
)
from toolwatch.narx._evolution import evolve_1d
from toolwatch.narx._frols import _frols_signals, qr_project
from toolwatch.narx._model import NarxModel, Term, _lag_matrix

__all__ = ["LambdaSearch", "identify", "ridge", "search_lambda"]

logger = logging.getLogger(__name__)

#: The free runs of the λ search (``narx/_kernels.py``), AOT-compiled or JIT.
_free_run_errors = kernel("free_run_errors")

#: Default range of the relative ridge penalty ``λ / σ_max(W)²`` searched by DE.
LAM_BOUNDS = (1e-12, 1e-2)


def ridge(W: np.ndarray, y: np.ndarray, lam: float | np.ndarray) -> np.ndarray:
    """Ridge estimate ``α = (WᵀW + λI)⁻¹ Wᵀy`` of Eq. 5.

    Parameters
    ----------
    W : array_like, shape (n, M0)
        Regressors of the selected terms.
    y : array_like, shape (n,)
        Output vector.
    lam : float or array_like of float, shape (K,)
        Penalty ``λ >= 0`` (absolute, in the units of ``WᵀW``); several at once give
        one solution per value.

    Returns
    -------
    ndarray, shape (M0,) or (K, M0)
        The parameters ``α``.

    Notes
    -----
    Solved through the thin SVD ``W = U S Vᵀ`` (that of the small factor ``R`` of a
    Householder QR ``W = QR``), ``α = V diag(s_i / (s_i² + λ)) Uᵀ y``, which never forms
    ``WᵀW`` (stable for ``λ → 0``, where it is the minimum-norm least-squares solution) and
    costs ``O(M0²)`` per extra ``λ`` once the SVD is known.

    References
    ----------
    .. [1] Y. Gui, Z.-Q. Lang, Z. Liu, H. Laalej, "Tool condition monitoring based on
       nonlinear output frequency response functions and multivariate control chart",
       Eq. 5.
    .. [2] A. E. Hoerl, R. W. Kennard, "Ridge regression: biased estimation for
       nonorthogonal problems", Technometrics 12, 55-67, 1970.
    """
    W = np.asarray(W, dtype=float)
    y = np.asarray(y, dtype=float).reshape(-1)
    lams = np.atleast_1d(np.asarray(lam, dtype=float))
    if np.any(~np.isfinite(lams)) or np.any(lams < 0):
        raise ModelError(f"the ridge penalty λ must be finite and >= 0, got {lam}")
    svd = _Svd.of(W, y)
    out = np.stack([svd.solve(v) for v in lams])
    return out[0] if np.ndim(lam) == 0 else out


class _Svd:
    """SVD of W = QR from R and Qᵀy (W = Q U_r S Vᵀ): each λ then costs O(M0²)."""

    def __init__(self, r: np.ndarray, qty: np.ndarray) -> None:
        from scipy import linalg  # here: not on the import path

        u_r, s, vt = linalg.svd(r, full_matrices=False, check_finite=False,
                                lapack_driver="gesdd")
        self.s, self.vt = s, vt
        self.uty = u_r.T @ qty
        self.smax2 = float(s[0] ** 2) if len(s) and s[0] > 0 else 1.0

    @classmethod
    def of(cls, W: np.ndarray, y: np.ndarray) -> _Svd:
        return cls(*qr_project(W, y))

    def solve_many(self, lams: np.ndarray) -> np.ndarray:
        """Ridge parameters for several ``λ > 0`` at once, shape ``(K, M0)``."""
        s = self.s
        f = s / (s * s + lams[:, None])  # (K, M0): the filter factors s_i / (s_i² + λ)
        return np.asarray((f * self.uty) @ self.vt)

    def solve(self, lam: float) -> np.ndarray:
        s = self.s
        if lam > 0:
            f = s / (s * s + lam)
        else:  # least squares: pseudo-inverse, singular values below rounding dropped
            keep = s > s[0] * len(s) * np.finfo(float).eps if len(s) else s > 0
            f = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
        return np.asarray(self.vt.T @ (f * self.uty))


@dataclass(frozen=True)
class LambdaSearch:
    """Result of :func:`search_lambda`.

    Attributes
    ----------
    lam : float
        Chosen penalty λ (absolute).
    coef : ndarray, shape (M0,)
        Ridge parameters at ``lam``.
    objective : float
        Objective value ``J(λ)`` at ``lam`` (see :func:`search_lambda`).
    margin : float
        Stability margin ``1 - max|pole|`` of the model's linear AR part.
    bounded : bool
        Whether the free run on the held-out samples stayed bounded.
    nmse : float
        Normalised mean squared error of the held-out free run.
    evaluations : int
        Objective evaluations spent.
    feasible : bool
        Whether ``lam`` meets the stability and robustness constraints.
    """

    lam: float
    coef: np.ndarray
    objective: float
    margin: float
    bounded: bool
    nmse: float
    evaluations: int
    feasible: bool

    def as_dict(self) -> dict[str, Any]:
        return {"objective": self.objective, "margin": self.margin, "bounded": self.bounded,
                "nmse_free_run_validation": self.nmse, "evaluations": self.evaluations}


def _lag_products(lag_lists: Sequence[tuple[int, ...]], x: np.ndarray) -> np.ndarray:
    """Rows ``Π_l x(t - l)`` over each lag list (``x = 0`` before ``t = 0``), shape (K, n).

    No lists gives one row of zeros (an empty input part).
    """
    n = len(x)
    if not lag_lists:
        return np.zeros((1, n))
    top = max((max(lags, default=0) for lags in lag_lists), default=0)
    padded = np.concatenate((np.zeros(top), x))
    out = np.ones((len(lag_lists), n))
    for k, lags in enumerate(lag_lists):
        for lag in lags:
            out[k] *= padded[top - lag: top - lag + n]
    return out


def _ar_margins(coef: np.ndarray, ar_index: np.ndarray, ar_lag: np.ndarray) -> np.ndarray:
    """``1 -`` spectral radius of ``z^p - a_1 z^(p-1) - ... - a_p`` for each row of ``coef``.

    The poles are the eigenvalues of the companion matrices (one batched call for all
    rows); without AR terms (or with all of them zero) every pole is 0 and the margin 1.
    """
    if len(ar_index) == 0:
        return np.ones(len(coef))
    p = int(ar_lag.max())
    comp = np.zeros((len(coef), p, p))
    comp[:, 0, ar_lag - 1] = coef[:, ar_index]
    comp[:, np.arange(1, p), np.arange(p - 1)] = 1.0
    return np.asarray(1.0 - np.max(np.abs(np.linalg.eigvals(comp)), axis=1))


def search_lambda(
    W: np.ndarray,
    y: np.ndarray,
    terms: Sequence[Term],
    u_val: np.ndarray,
    y_val: np.ndarray,
    *,
    fs: float = 1.0,
    bounds: tuple[float, float] = LAM_BOUNDS,
    min_margin: float = 1e-3,
    bound_factor: float = 10.0,
    skip: int | None = None,
    seed: int = 0,
    popsize: int = 20,
    maxiter: int = 2,
    tol: float = 1e-2,
) -> LambdaSearch:
    """Tune the ridge penalty λ of Eq. 5 by differential evolution.

    Parameters
    ----------
    W : array_like, shape (n, M0)
        Regressors of the selected terms on the estimation samples.
    y : array_like, shape (n,)
        Output on the estimation samples.
    terms : sequence of Term
        The ``M0`` terms (to build the model for the stability and free-run checks).
    u_val, y_val : array_like, shape (n_val,)
        Held-out input and output.
    fs : float, optional
        Sampling rate (Hz), recorded in the trial models.
    bounds : (float, float), optional
        Range of the *relative* penalty ``λ / σ_max(W)²`` (searched in log10).
    min_margin : float, optional
        Required stability margin ``1 - max|pole|`` of the linear AR part.
    bound_factor : float, optional
        The held-out free run counts as bounded while ``max|ŷ| <= bound_factor·max|y_val|``.
    skip : int, optional
        Leading held-out samples not scored (default: the model's maximum lag); the free
        run starts from the measured outputs there.
    seed : int, optional
        Seed of the evolutionary search (deterministic).
    popsize, maxiter : int, optional
        Population size (at least 5) and generations of the differential evolution
        (default 20 and 2).
    tol : float, optional
        Its relative convergence tolerance on the population's objective values.

    Returns
    -------
    LambdaSearch
        The chosen λ, parameters, objective, margin and held-out fit.

    Raises
    ------
    ModelError
        If no λ tried gives a stable, bounded model (the message gives the best margin).

    Notes
    -----
    The objective minimised over ``x = log10(λ/σ_max²)`` is

    .. math:: J(λ) = \\mathrm{NMSE}_{sim}(λ) + P(λ), \\qquad
              \\mathrm{NMSE}_{sim} = \\frac{\\sum_t (y(t) - ŷ_λ(t))^2}
                                       {\\sum_t (y(t) - \\bar y)^2}

    over the scored held-out samples, ``ŷ_λ`` the free-run simulation of the ridge model
    (accuracy). The penalty ``P`` is 0 when the linear AR part's poles lie inside
    ``|z| <= 1 - min_margin`` (stability) and the free run stays finite and within
    ``bound_factor`` times the measured amplitude (robustness), and
    ``P = 10 + 100 max(0, min_margin - margin) + 10 [unbounded]`` otherwise, with
    ``NMSE_sim`` capped at 10: any feasible λ beats every infeasible one. The paper [1]_
    tunes λ "such that the built model meets the stability, robustness, and accuracy
    requirements" with an evolutionary algorithm; this is that objective written down.

    The search is one-dimensional, so it is kept small and each generation is one call:
    the initial population is ``popsize`` values of ``x`` evenly spaced over the bounds
    (both ends included), a whole generation goes to the objective in one call, which
    solves all its ridge problems from one SVD (``O(M0²)`` per λ), finds all AR
    poles in one batched eigenvalue call and runs all free runs in one compiled loop that
    scores each run as it goes and stops it once unbounded. No polishing; the result is
    the figures of the best ``x`` as the evolution evaluated it. The evolution is
    ``scipy.optimize.differential_evolution(..., seed=seed, polish=False,
    vectorized=True, updating="deferred")`` step for step, random draws included
    (:func:`toolwatch.narx._evolution.evolve_1d`, which skips SciPy's set-up and
    per-candidate calls; same ``x``). The seed fixes the mutations: the result is
    deterministic.

    References
    ----------
    .. [1] Y. Gui, Z.-Q. Lang, Z. Liu, H. Laalej, "Tool condition monitoring based on
       nonlinear output frequency response functions and multivariate control chart",
       Sec. II.A, Eq. 5.
    .. [2] R. Storn, K. Price, "Differential evolution - a simple and efficient heuristic
       for global optimization over continuous spaces", J. Global Optim. 11, 341-359, 1997.
    """
    return _search(_Svd.of(np.asarray(W, dtype=float), np.asarray(y, dtype=float).reshape(-1)),
                   terms, u_val, y_val, fs=fs, bounds=bounds, min_margin=min_margin,
                   bound_factor=bound_factor, skip=skip, seed=seed, popsize=popsize,
                   maxiter=maxiter, tol=tol)


def _search(
    svd: _Svd,
    terms: Sequence[Term],
    u_val: np.ndarray,
    y_val: np.ndarray,
    *,
    fs: float,
    bounds: tuple[float, float],
    min_margin: float,
    bound_factor: float = 10.0,
    skip: int | None = None,
    seed: int = 0,
    popsize: int = 20,
    maxiter: int = 2,
    tol: float = 1e-2,
) -> LambdaSearch:
    u_val = np.ascontiguousarray(u_val, dtype=float).reshape(-1)
    y_val = np.ascontiguousarray(y_val, dtype=float).reshape(-1)
    lo, hi = float(bounds[0]), float(bounds[1])
    if not (0 < lo < hi):
        raise ModelError(f"λ bounds must satisfy 0 < low < high, got {bounds}")
    terms = list(terms)
    lag = max((t.max_lag for t in terms), default=0) if skip is None else int(skip)
    if len(y_val) < lag + 10:
        raise DataError(f"the held-out part has {len(y_val)} samples; the λ search needs at "
                        f"least {lag + 10}: give a longer record or a larger validation share")
    out_idx = np.array([i for i, t in enumerate(terms) if t.y_lags], dtype=np.int64)
    in_idx = np.array([i for i, t in enumerate(terms) if not t.y_lags], dtype=np.int64)
    ylag = _lag_matrix([terms[i].y_lags for i in out_idx])
    u_part = np.ascontiguousarray(_lag_products([terms[i].u_lags for i in out_idx], u_val).T)
    inputs = _lag_products([terms[i].u_lags for i in in_idx], u_val)
    ar = [(i, t.y_lags[0]) for i, t in enumerate(terms) if t.degree == 1 and t.y_lags]
    ar_index = np.array([i for i, _ in ar], dtype=np.int64)
    ar_lag = np.array([l for _, l in ar], dtype=np.int64)
    scored = y_val[lag:]
    denom = float(np.sum((scored - scored.mean()) ** 2)) or 1.0
    limit = bound_factor * float(np.max(np.abs(y_val)))
    # every evaluation: x, objective, margin, boundedness, NMSE, parameters
    tried: list[tuple[np.ndarray, ...]] = []

    def evaluate(xs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          np.ndarray]:
        """Objective, margin, boundedness, NMSE and parameters for each x = log10(λ/σ²)."""
        coef = svd.solve_many(10.0 ** xs * svd.smax2)  # (K, M0), O(M0²) each
        margin = _ar_margins(coef, ar_index, ar_lag)
        drive = (coef[:, in_idx] @ inputs if len(in_idx)
                 else np.zeros((len(xs), len(u_val))))
        sse, bounded = _free_run_errors(drive, u_part, y_val,
                                        np.ascontiguousarray(coef[:, out_idx]), ylag, lag,
                                        limit)
        nmse = np.where(bounded, sse / denom, math.inf)
        infeasible = (margin < min_margin) | ~bounded
        penalty = np.where(infeasible, 10.0 + 100.0 * np.maximum(0.0, min_margin - margin)
                           + np.where(bounded, 0.0, 10.0), 0.0)
        obj = np.minimum(nmse, 10.0) + penalty
        tried.append((xs, obj, margin, bounded, nmse, coef))
        return obj, margin, bounded, nmse, coef

    res = evolve_1d(  # scipy.optimize.differential_evolution's steps, without its set-up
        lambda X: evaluate(np.asarray(X, dtype=float).reshape(-1))[0],
        (math.log10(lo), math.log10(hi)), seed=seed, maxiter=maxiter, tol=tol,
        init=np.linspace(math.log10(lo), math.log10(hi), max(popsize, 5)),
    )
    x_best = res.x
    n_tried = len(np.unique(np.concatenate([t[0] for t in tried])))
    # the best x is one the evolution evaluated: its figures are taken, not recomputed
    found = next(((t, int(np.flatnonzero(t[0] == x_best)[0])) for t in tried
                  if np.any(t[0] == x_best)), None)
    if found is None:  # pragma: no cover - the evolution returns an evaluated member
        found = (evaluate(np.array([x_best])), 0)
        found = ((np.array([x_best]), *found[0]), 0)
    (_, obj_a, margin_a, bounded_a, nmse_a, coef_a), at = found
    obj, margin, bounded, nmse = (float(obj_a[at]), float(margin_a[at]), bool(bounded_a[at]),
                                  float(nmse_a[at]))
    best_coef = np.array(coef_a[at])
    feasible = margin >= min_margin and bounded
    if not feasible:
        best_margin = float(max(t[2].max() for t in tried))
        raise ModelError(
            f"no λ in [{lo:g}, {hi:g}]·σ_max² gives a stable, bounded model: the best "
            f"stability margin reached was {best_margin:.3g} (need >= {min_margin:g}); "
            "lower ny or max_terms, or widen the λ range"
        )
    return LambdaSearch(lam=10.0 ** x_best * svd.smax2, coef=best_coef, objective=obj,
                        margin=margin, bounded=bounded, nmse=nmse, evaluations=n_tried,
                        feasible=feasible)


def _nmse(y: np.ndarray, yhat: np.ndarray) -> float:
    den = float(np.sum((y - y.mean()) ** 2))
    return float(np.sum((y - yhat) ** 2)) / den if den > 0 else math.inf


def identify(
    u: np.ndarray,
    y: np.ndarray,
    *,
    fs: float = 1.0,
    ny: int = 4,
    nu: int = 4,
    degree: int = 3,
    max_terms: int = 20,
    criterion: str | None = None,
    err_tol: float | None = None,
    lam: str | float = "auto",
    constant: bool = False,
    validation: float = 0.2,
    lam_bounds: tuple[float, float] = LAM_BOUNDS,
    min_margin: float = 1e-3,
    seed: int = 0,
    max_bytes: int = DEFAULT_MAX_BYTES,
) -> NarxModel:
    """Identify a polynomial NARX model from input ``u`` and output ``y`` (Eq. 1-5).

    Parameters
    ----------
    u, y : array_like, shape (n,)
        Input and output signals, sampled together at ``fs``.
    fs : float, optional
        Sampling rate in Hz (recorded in the model).
    ny, nu, degree : int, optional
        Maximum output lag, input lag and polynomial degree of the dictionary
        (default 4, 4, 3: 164 candidates).
    max_terms : int, optional
        Most terms FROLS selects (default 20).
    criterion : {"aic", "bic", "fpe"} or None, optional
        Choose the number of terms by this information criterion (up to ``max_terms``).
    err_tol : float or None, optional
        Stop selecting once ``1 - sum(ERR) <= err_tol``.
    lam : "auto" or float, optional
        Ridge penalty λ of Eq. 5: ``"auto"`` tunes it with :func:`search_lambda`; a number
        is used as is (0: plain least squares).
    constant : bool, optional
        Offer a constant term (off: the GALEs assume a zero equilibrium).
    validation : float, optional
        Share of the record (its end) held out for the λ search and the validation fit;
        FROLS and the parameters use the rest. 0 fits on everything (needs a numeric ``lam``).
    lam_bounds : (float, float), optional
        Search range of the relative penalty ``λ/σ_max(W)²``.
    min_margin : float, optional
        Required stability margin ``1 - max|pole|`` (default 0.001).
    seed : int, optional
        Seed of the λ search.
    max_bytes : int, optional
        Largest dictionary allowed in memory, for the orders where it is formed (see
        :func:`frols_signals`).

    Returns
    -------
    NarxModel
        With ``err`` (ERR per term), ``lam`` and in ``extra``: ``"fit"`` (NMSE of the
        one-step prediction on estimation and validation samples, of the free run on the
        validation samples, sample counts), ``"selection"`` (candidates, criterion values,
        ESR) and ``"lambda_search"`` (objective, margin, evaluations) when λ was tuned.

    See Also
    --------
    build_dictionary, frols, frols_signals, ridge, search_lambda

    Notes
    -----
    Steps: the dictionary ``D`` of all monomials (Eq. 2-3) on the estimation part,
    FROLS term selection by ERR (Eq. 4; :func:`frols_signals`, which forms ``DᵀD`` from
    sums of products of the lagged signals and only the selected columns of ``D``),
    ridge parameters (Eq. 5) with λ tuned for stability, robustness and held-out
    free-run accuracy. Signals are taken as zero before
    ``t = 0`` only by :class:`NarxModel`; the fit itself uses the rows ``t >= max(ny, nu)``.

    References
    ----------
    .. [1] Y. Gui, Z.-Q. Lang, Z. Liu, H. Laalej, "Tool condition monitoring based on
       nonlinear output frequency response functions and multivariate control chart",
       Sec. II.A, Eq. 1-5.
    .. [2] S. A. Billings, "Nonlinear System Identification: NARMAX Methods in the Time,
       Frequency, and Spatio-Temporal Domains", Wiley, 2013.
    """
    fs = float(fs)
    if not (math.isfinite(fs) and fs > 0):
        raise ModelError(f"fs must be a positive sampling rate in Hz, got {fs}")
    _check_fit_options(validation, lam)
    if isinstance(max_terms, bool) or not isinstance(max_terms, (int, np.integer)) \
            or max_terms < 1:
        raise ModelError(f"max_terms must be a whole number >= 1, got {max_terms!r}")
    _check_orders(ny, nu, degree)
    lag = max(int(ny), int(nu))
    ua, ya = check_signal_pair(u, y, min_samples=2)
    n = len(ya)
    n_val = int(round(validation * n))
    n_est = n - n_val
    need_est = lag + 2 * int(max_terms) + 1
    if n_est < need_est or (n_val and n_val < lag + 10):
        raise DataError(
            f"{n} samples are too few for lags {ny}/{nu} and {max_terms} terms with "
            f"{validation:.0%} held out: need at least {need_est} for estimation and "
            f"{lag + 10 if n_val else 0} held out; give a longer record"
        )
    t0 = time.perf_counter()
    sel, target = _frols_signals(ua[:n_est], ya[:n_est], ny, nu, degree, constant=constant,
                                 max_terms=max_terms, err_tol=err_tol, criterion=criterion,
                                 collinear_tol=1e-10, max_bytes=max_bytes)
    cands = candidate_terms(ny, nu, degree, constant)
    terms = [cands[i] for i in sel.indices]
    W = dictionary_columns(ua[:n_est], ya[:n_est], ny, nu, degree, sel.indices,
                           constant=constant)
    selection: dict[str, Any] = {"n_candidates": len(cands), "criterion": sel.criterion,
                                 "criterion_values": sel.criterion_values.tolist(),
                                 "err_tol": err_tol, "esr": sel.esr}
    extra: dict[str, Any] = {"selection": selection}
    u_val, y_val = ua[n_est - lag:], ya[n_est - lag:]
    lam_value, coef = _coefficients(_Svd(sel.r, sel.qty), terms, u_val, y_val, fs, lam,
                                    lam_bounds, min_margin, lag, seed, extra,
                                    least_squares=sel.coef)
    model = NarxModel(terms=terms, coef=coef, fs=fs, err=sel.err, lam=lam_value, ny=int(ny),
                      nu=int(nu), degree=int(degree), extra=extra)
    extra["fit"] = _fit_report(model, target, W, u_val, y_val, lag, n_est, n_val)
    logger.debug("identified a %d-term NARX model in %.1f ms", len(terms),
                 1e3 * (time.perf_counter() - t0))
    return model


def _check_fit_options(validation: float, lam: str | float) -> None:
    """Refuse a held-out share outside [0, 1) and a λ that is neither 'auto' nor >= 0."""
    if not 0.0 <= validation < 1.0:
        raise ModelError(f"validation must be a share in [0, 1), got {validation}")
    if isinstance(lam, str) and lam != "auto":
        raise ModelError(f"lam must be 'auto' or a number >= 0, got {lam!r}")
    if not isinstance(lam, str) and not (math.isfinite(float(lam)) and float(lam) >= 0):
        raise ModelError(f"lam must be 'auto' or a number >= 0, got {lam!r}")
    if lam == "auto" and validation == 0.0:
        raise ModelError("lam='auto' needs held-out samples; set validation > 0 or give lam")


def _coefficients(svd: _Svd, terms: Sequence[Term], u_val: np.ndarray, y_val: np.ndarray,
                  fs: float, lam: str | float, lam_bounds: tuple[float, float],
                  min_margin: float, lag: int, seed: int, extra: dict[str, Any],
                  least_squares: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """λ and the ridge coefficients: searched (``lam="auto"``, recorded in ``extra``) or
    given; ``least_squares`` is returned as is for ``lam == 0`` when already known."""
    if lam == "auto":
        found = _search(svd, terms, u_val, y_val, fs=fs, bounds=lam_bounds,
                        min_margin=min_margin, skip=lag, seed=seed)
        extra["lambda_search"] = found.as_dict() | {"relative_bounds": list(lam_bounds),
                                                    "min_margin": min_margin, "seed": seed}
        return found.lam, found.coef
    lam_value = float(lam)
    if lam_value == 0.0 and least_squares is not None:
        return lam_value, least_squares
    return lam_value, svd.solve(lam_value)


def _fit_report(model: NarxModel, target: np.ndarray, W: np.ndarray, u_val: np.ndarray,
                y_val: np.ndarray, lag: int, n_est: int, n_val: int) -> dict[str, Any]:
    """The ``extra["fit"]`` figures: one-step NMSE on the fitted samples, one-step and
    free-run NMSE on the held-out ones."""
    fit: dict[str, Any] = {"n_estimation": n_est, "n_validation": n_val,
                           "nmse_one_step_estimation": _nmse(target, W @ model.coef)}
    if n_val:
        pred = model.predict(u_val, y_val)[lag:]
        sim = model.simulate(u_val, y0=y_val[:lag])[lag:]
        fit["nmse_one_step_validation"] = _nmse(y_val[lag:], pred)
        fit["nmse_free_run_validation"] = _nmse(y_val[lag:], sim)
    return fit
