"""Forward regression with orthogonal least squares (FROLS), term selection by ERR."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from toolwatch._aot import kernel
from toolwatch._checks import check_signal_pair
from toolwatch._errors import DataError, ModelError
from toolwatch.narx._dictionary import (
    DEFAULT_MAX_BYTES,
    _check_dictionary_size,
    _check_orders,
    build_dictionary,
    dictionary_columns,
    dictionary_gram,
    lagged_gram,
    n_candidates,
    product_sums_plannable,
)

__all__ = ["CRITERIA", "FrolsResult", "frols", "frols_signals", "information_criterion"]

CRITERIA = ("aic", "bic", "fpe")

#: The FROLS selection loop (``narx/_kernels.py``), AOT-compiled or JIT.
_select = kernel("select")

#: On the dictionary route, above this many multiply-adds (rows x candidates²) DᵀD is
#: formed from the dictionary's shift structure (:func:`dictionary_gram`); below it its
#: gathers cost more than they save (2044 x 164: 2.4 ms against 1.1 ms for one syrk;
#: 52042 x 968: 0.52 s against 1.0 s).
SHIFT_GRAM_MIN_FLOPS = 2e9


@dataclass(frozen=True)
class FrolsResult:
    """Outcome of :func:`frols`.

    Attributes
    ----------
    indices : ndarray of int, shape (M0,)
        Selected dictionary columns, in order of selection.
    err : ndarray, shape (M0,)
        Error reduction ratio of each selected term at its selection step.
    coef : ndarray, shape (M0,)
        Least-squares parameters of the selected terms (Eq. 4), from a QR solve.
    criterion : str or None
        Information criterion used to choose ``M0``, if any.
    criterion_values : ndarray, shape (K,)
        The criterion after 1..K selection steps (empty without a criterion).
    n_samples : int
        Number of rows (samples) the selection used.
    r : ndarray, shape (M0, M0)
        Upper-triangular factor of the QR decomposition ``W = QR`` of the selected columns.
    qty : ndarray, shape (M0,)
        ``Qᵀy`` of the same decomposition (``ERR_k = qty[k]² / yᵀy``).
    """

    indices: np.ndarray
    err: np.ndarray
    coef: np.ndarray
    criterion: str | None
    criterion_values: np.ndarray
    n_samples: int
    r: np.ndarray
    qty: np.ndarray

    @property
    def esr(self) -> float:
        """Error-to-signal ratio ``1 - sum(ERR)`` left after the selected terms."""
        return float(1.0 - self.err.sum())


def information_criterion(name: str, esr: float, n: int, k: int, yy: float) -> float:
    """AIC, BIC or FPE of a ``k``-term model with error-to-signal ratio ``esr``.

    Parameters
    ----------
    name : {"aic", "bic", "fpe"}
        The criterion.
    esr : float
        ``1 - sum(ERR)``: residual energy over output energy.
    n : int
        Number of samples.
    k : int
        Number of terms.
    yy : float
        Output energy ``yᵀy``.

    Returns
    -------
    float
        ``n ln σ² + 2k`` (AIC), ``n ln σ² + k ln n`` (BIC) or
        ``n ln σ² + n ln((n + k)/(n - k))`` (FPE), with ``σ² = esr·yᵀy/n``.
    """
    var = max(esr, 1e-300) * yy / n
    base = n * math.log(var)
    if name == "aic":
        return base + 2.0 * k
    if name == "bic":
        return base + k * math.log(n)
    if name == "fpe":
        return base + n * math.log((n + k) / (n - k)) if k < n else math.inf
    raise ModelError(f"unknown criterion {name!r}; choose one of {', '.join(CRITERIA)}")


def frols(
    D: np.ndarray,
    y: np.ndarray,
    *,
    max_terms: int | None = 20,
    err_tol: float | None = None,
    criterion: str | None = None,
    collinear_tol: float = 1e-10,
    gram: np.ndarray | None = None,
) -> FrolsResult:
    """Select model terms from a dictionary by forward orthogonal regression (FROLS).

    Parameters
    ----------
    D : array_like, shape (n, M)
        Dictionary matrix, one candidate term per column (Eq. 3).
    y : array_like, shape (n,)
        Output vector.
    max_terms : int or None, optional
        Most terms to select (``None``: up to ``M``).
    err_tol : float or None, optional
        Stop once the error-to-signal ratio ``1 - sum(ERR)`` is at most ``err_tol``.
    criterion : {"aic", "bic", "fpe"} or None, optional
        Choose the model size that minimises this information criterion over the
        ``1..max_terms`` models of the same single selection pass.
    collinear_tol : float, optional
        A candidate whose part orthogonal to the selected terms has a squared norm below
        ``collinear_tol`` times its own is numerically in their span and is never chosen.
    gram : ndarray, shape (M, M), optional
        ``DᵀD`` if already known (e.g. from :func:`dictionary_gram`); at least its upper
        triangle is read. Formed here (BLAS ``syrk``) when not given.

    Returns
    -------
    FrolsResult
        Selected columns, their ERR, least-squares coefficients and criterion values.

    Notes
    -----
    At step ``k`` the classical FROLS [1]_ orthogonalises every remaining candidate
    ``p_m`` against the selected ``q_1..q_{k-1}`` (modified Gram-Schmidt) and selects the
    one with the largest error reduction ratio

    .. math:: \\mathrm{ERR}_m = \\frac{(w_m^T y)^2}{(w_m^T w_m)(y^T y)},
              \\qquad w_m = p_m - \\sum_{j<k} \\frac{q_j^T p_m}{q_j^T q_j} q_j .

    Here everything is computed from the correlation matrix ``C = S⁻¹DᵀDS⁻¹``
    (``S = diag‖d_m‖``) and ``c = S⁻¹Dᵀy/‖y‖``, formed once, as in Korenberg's fast
    orthogonal search [2]_: with ``r_k = (C[s_k] - Σ_{j<k} r_j[s_k] r_j)/√δ_{s_k}`` the
    squared residual norms ``δ_m ← δ_m - r_k[m]²`` and correlations
    ``g_m ← g_m - r_k[m] g_{s_k}/√δ_{s_k}`` give ``ERR_m = g_m²/δ_m`` in ``O(M)`` per
    candidate and step, ``O(n M² + M0² M)`` overall instead of ``O(n M M0)`` passes over
    ``D``. The ERRs returned and the coefficients are recomputed from a QR of the selected
    columns ``W`` (``ERR_k = (Q^T y)_k² / y^T y``; CholeskyQR2 with its first ``WᵀW`` read
    from ``DᵀD``, Householder when ``W`` is ill-conditioned), exact for the chosen order
    and numerically stable. ``ERR`` is invariant to scaling ``D``'s columns and
    ``y``. Ties go to the lowest column index: the result is deterministic.

    The information criteria use ``σ²_k = (1 - Σ_{j≤k} ERR_j) yᵀy / n``, available at
    every step of the same pass (see :func:`information_criterion`).

    References
    ----------
    .. [1] S. A. Billings, "Nonlinear System Identification: NARMAX Methods in the Time,
       Frequency, and Spatio-Temporal Domains", Wiley, 2013, Ch. 3.
    .. [2] M. J. Korenberg, "A robust orthogonal algorithm for system identification and
       time-series analysis", Biol. Cybern. 60, 267-276, 1989.
    """
    D = np.asarray(D, dtype=float)
    y = np.asarray(y, dtype=float).reshape(-1)
    if D.ndim != 2 or D.shape[0] != len(y):
        raise DataError(f"D must be (n, M) with n = len(y) = {len(y)}, got shape {D.shape}")
    n, m = D.shape
    criterion = _check_options(max_terms, err_tol, criterion)
    _check_gram_size(m)
    yy = _energy(y)
    # Gram matrix DᵀD, formed once (Korenberg's fast orthogonal search); BLAS syrk fills
    # its upper triangle, and only the rows of the selected candidates are ever read
    if gram is None:
        from scipy import linalg  # here: scipy.linalg is not on narx's import path

        gram = linalg.blas.dsyrk(1.0, np.asfortranarray(D), trans=1)
    elif np.shape(gram) != (m, m):
        raise DataError(f"gram must be DᵀD of shape {(m, m)}, got {np.shape(gram)}")
    else:
        gram = np.asarray(gram, dtype=float)
    return _frols_gram(gram, D.T @ y, y, yy, lambda idx: D[:, idx], max_terms=max_terms,
                       err_tol=err_tol, criterion=criterion, collinear_tol=collinear_tol)


def frols_signals(
    u: np.ndarray,
    y: np.ndarray,
    ny: int,
    nu: int,
    degree: int,
    *,
    constant: bool = False,
    max_terms: int | None = 20,
    err_tol: float | None = None,
    criterion: str | None = None,
    collinear_tol: float = 1e-10,
    max_bytes: int = DEFAULT_MAX_BYTES,
) -> FrolsResult:
    """FROLS on the dictionary of ``u``, ``y`` (:func:`build_dictionary`), without forming it.

    Parameters
    ----------
    u, y : array_like, shape (n,)
        Input and output signals (finite, equal length, not constant).
    ny, nu, degree : int
        Maximum output lag, input lag and polynomial degree of the candidates.
    constant : bool, optional
        Include the constant candidate.
    max_terms, err_tol, criterion, collinear_tol
        As for :func:`frols`.
    max_bytes : int, optional
        Largest dictionary allowed in memory, when it has to be formed (see Notes).

    Returns
    -------
    FrolsResult
        The same selection, ERRs and coefficients as
        ``frols(*build_dictionary(u, y, ny, nu, degree, constant=constant)[:2], ...)``
        up to rounding; ``indices`` refer to :func:`candidate_terms`.

    Notes
    -----
    ``DᵀD`` and ``Dᵀy`` come from sums of products of the lagged signals
    (:func:`lagged_gram`) and only the selected columns are formed for the refit
    (:func:`dictionary_columns`), so memory is ``O(M²)`` rather than ``O(n M)``. For
    degree 1 (no two Gram entries share a sum), or when the product sums are too many to
    plan (see :func:`lagged_gram`), the dictionary is built and the Gram matrix taken
    from it (:func:`dictionary_gram` or one syrk), as :func:`frols` does.
    """
    return _frols_signals(u, y, ny, nu, degree, constant=constant, max_terms=max_terms,
                          err_tol=err_tol, criterion=criterion, collinear_tol=collinear_tol,
                          max_bytes=max_bytes)[0]


def _frols_signals(
    u: np.ndarray, y: np.ndarray, ny: int, nu: int, degree: int, *, constant: bool,
    max_terms: int | None, err_tol: float | None, criterion: str | None,
    collinear_tol: float, max_bytes: int, route: str = "auto",
) -> tuple[FrolsResult, np.ndarray]:
    """:func:`frols_signals`, also returning the target ``y(t)``, ``t >= max(ny, nu)``.

    ``route``: ``"auto"``, ``"products"`` (:func:`lagged_gram`) or ``"dictionary"``.
    """
    if route not in ("auto", "products", "dictionary"):
        raise ModelError(f"route must be 'auto', 'products' or 'dictionary', got {route!r}")
    _check_orders(ny, nu, degree)
    criterion = _check_options(max_terms, err_tol, criterion)
    ua, ya = check_signal_pair(u, y, min_samples=2)
    lag = max(int(ny), int(nu))
    if len(ya) <= lag:
        raise DataError(f"the signals have {len(ya)} samples but the lags need more than "
                        f"{lag}; give a longer record or smaller ny/nu")
    # degree 1 shares no sums between Gram entries: one syrk on the small D is faster
    products = int(degree) >= 2 and product_sums_plannable(int(ny) + int(nu), int(degree))
    m = n_candidates(ny, nu, degree, constant)
    if route == "dictionary" or (route == "auto" and not products):
        _check_dictionary_size(len(ya) - lag, m, max_bytes)
        _check_gram_size(m)  # before D and DᵀD are formed
        D, target, _ = build_dictionary(ua, ya, ny, nu, degree, constant=constant,
                                        max_bytes=max_bytes)
        gram = (dictionary_gram(D, ua, ya, ny, nu, degree, constant=constant)
                if D.shape[0] * D.shape[1] ** 2 > SHIFT_GRAM_MIN_FLOPS else None)
        return frols(D, target, max_terms=max_terms, err_tol=err_tol, criterion=criterion,
                     collinear_tol=collinear_tol, gram=gram), target
    _check_gram_size(m)
    target = ya[lag:]
    yy = _energy(target)
    gram, dty = lagged_gram(ua, ya, ny, nu, degree, constant=constant)
    return _frols_gram(
        gram, dty, target, yy,
        lambda idx: dictionary_columns(ua, ya, ny, nu, degree, idx, constant=constant),
        max_terms=max_terms, err_tol=err_tol, criterion=criterion,
        collinear_tol=collinear_tol), target


def _check_options(max_terms: int | None, err_tol: float | None,
                   criterion: str | None) -> str | None:
    """Validate FROLS options; the criterion name in lower case."""
    if criterion is not None:
        criterion = criterion.lower()
        if criterion not in CRITERIA:
            raise ModelError(f"unknown criterion {criterion!r}; choose one of "
                             f"{', '.join(CRITERIA)}")
    if err_tol is not None and not 0.0 <= err_tol < 1.0:
        raise ModelError(f"err_tol must be in [0, 1), got {err_tol}")
    if max_terms is not None and max_terms < 1:
        raise ModelError(f"max_terms must be >= 1, got {max_terms}")
    return criterion


def _check_gram_size(m: int) -> None:
    """Refuse ``m`` candidates whose correlation matrix and its copies exceed 2 GiB."""
    gram_bytes = 3 * 8 * m * m
    if gram_bytes > DEFAULT_MAX_BYTES:
        raise ModelError(f"FROLS on {m:,} candidates needs {gram_bytes / 2**30:.1f} GiB for "
                         "its correlation matrix; lower degree, ny or nu")


def _energy(y: np.ndarray) -> float:
    yy = float(np.einsum("i,i->", y, y))  # no BLAS call: its threads cost more than the sum
    if yy == 0.0:
        raise DataError("the output y is zero over the fitted samples; nothing to model")
    return yy


def _frols_gram(
    gram: np.ndarray, dty: np.ndarray, y: np.ndarray, yy: float,
    columns: Callable[[np.ndarray], np.ndarray], *, max_terms: int | None,
    err_tol: float | None, criterion: str | None, collinear_tol: float,
) -> FrolsResult:
    """Selection on ``DᵀD`` (upper triangle read), ``Dᵀy``, then the refit on the chosen
    columns (``columns(idx)`` gives ``D[:, idx]`` as a fresh array, overwritten here)."""
    m = gram.shape[0]
    n = len(y)
    cap = min(m, n - 1) if max_terms is None else min(int(max_terms), m, n - 1)
    chosen_arr, err_steps = _select(np.ascontiguousarray(gram, dtype=float),
                                    np.ascontiguousarray(dty, dtype=float), yy, cap,
                                    collinear_tol,
                                    -1.0 if err_tol is None else float(err_tol))
    chosen = [int(i) for i in chosen_arr]
    crit_values: list[float] = []
    if criterion is not None:
        err_sum = np.cumsum(err_steps)
        crit_values = [information_criterion(criterion, 1.0 - float(err_sum[k]), n, k + 1, yy)
                       for k in range(len(chosen))]
    if criterion is not None and crit_values:
        chosen = chosen[: int(np.argmin(crit_values)) + 1]
    idx = np.array(chosen, dtype=np.int64)
    # WᵀW of the selected columns from the upper triangle of DᵀD (no pass over W)
    lo, hi = np.minimum.outer(idx, idx), np.maximum.outer(idx, idx)
    r, qty = _qr_project(columns(idx), y, gram[lo, hi], overwrite=True)
    err = qty * qty / max(yy, float(qty @ qty))
    coef = _solve_upper(r, qty) if len(idx) else np.zeros(0)
    return FrolsResult(indices=idx, err=err, coef=coef, criterion=criterion,
                       criterion_values=np.array(crit_values), n_samples=n, r=r, qty=qty)


def qr_project(W: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R`` and ``Qᵀy`` of a thin QR decomposition ``W = QR`` (``Q`` never formed).

    CholeskyQR2 [1]_ (two Cholesky passes, BLAS-3, orthogonal to working precision while
    ``cond(W) < 10⁷``); Householder QR (LAPACK ``geqrf``) for worse-conditioned ``W``.
    ``R`` is unique up to the signs of its rows, ``Qᵀy`` up to the same signs.

    References
    ----------
    .. [1] Y. Yamamoto, Y. Nakatsukasa, Y. Yanagisawa, T. Fukaya, "Roundoff error analysis
       of the CholeskyQR2 algorithm", Electron. Trans. Numer. Anal. 44, 306-326, 2015.
    """
    return _qr_project(np.asarray(W, dtype=float), np.asarray(y, dtype=float), None,
                       overwrite=False)


def _qr_project(
    W: np.ndarray, y: np.ndarray, gram_w: np.ndarray | None, *, overwrite: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`qr_project` given ``WᵀW`` (if known); ``overwrite``: ``W`` may be overwritten."""
    from scipy import linalg  # here: scipy.linalg is not on narx's import path

    k = W.shape[1]
    if k == 0:
        return np.zeros((0, 0)), np.zeros(0)
    try:
        r1 = linalg.cholesky(W.T @ W if gram_w is None else gram_w, check_finite=False)
    except linalg.LinAlgError:
        return _householder(W, y)
    if np.linalg.cond(r1) >= 1e7:
        return _householder(W, y)
    # first pass Q1 = W R1⁻¹, second pass R2 from Q1ᵀQ1 (upper triangle, syrk): R = R2 R1
    q1 = linalg.blas.dtrsm(1.0, r1, W, side=1, lower=0,
                           overwrite_b=overwrite and W.flags.f_contiguous)
    try:
        r2 = linalg.cholesky(linalg.blas.dsyrk(1.0, q1, trans=1), check_finite=False)
    except linalg.LinAlgError:  # W may be Q1 now: W = Q1 R1 and Q1 = Q R', so R = R' R1
        r2, qty = _householder(q1, y)
        return r2 @ r1, qty
    qty = linalg.solve_triangular(r2, q1.T @ y, trans="T", check_finite=False)
    return r2 @ r1, qty


def _householder(W: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R`` and ``Qᵀy`` by Householder QR (LAPACK ``geqrf``, ``ormqr``)."""
    from scipy import linalg

    k = W.shape[1]
    (qr, tau), r = linalg.qr(W, mode="raw", check_finite=False)
    qty = linalg.lapack.dormqr("L", "T", qr, tau, y[:, None], lwork=max(1, k * 64))[0]
    return np.triu(r[:k]), qty[:k, 0]


def _solve_upper(r: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``R⁻¹ b`` for upper triangular ``R`` (LAPACK ``trtrs`` through SciPy)."""
    from scipy import linalg

    return np.asarray(linalg.solve_triangular(r, b, check_finite=False))
