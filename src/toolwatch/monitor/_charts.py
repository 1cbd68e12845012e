"""Control-chart statistics: the paper's moving-window Hotelling T² (Eq. 13-15), MEWMA, SPE.

Each statistic is "higher = more anomalous". The functions here take the chart's input
(PCA scores ``t_p`` or standardised features) as NumPy arrays; the :class:`Monitor`
chains them with standardisation, PCA, a limit and a run rule.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from toolwatch._errors import DataError
from toolwatch.monitor._ordered import ordered_matmul, ordered_sum_squares, ordered_window_sum

logger = logging.getLogger(__name__)

T2_SCALES = ("paper", "subgroup", "rounds")


def _as_matrix(t: object, name: str = "t") -> np.ndarray:
    arr = np.asarray(t, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise DataError(f"{name} must be a 2-D array (samples x variables), got shape {arr.shape}")
    return arr


def _check_window(window: int) -> int:
    if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 1:
        raise DataError(f"window must be a positive integer, got {window!r}")
    return int(window)


def subgroup_sizes(k: np.ndarray, window: int) -> np.ndarray:
    """``n_k = min(k, w)``: the number of samples in the k-th subgroup (k counted from 1)."""
    return np.minimum(np.asarray(k), window)


def subgroup_statistics(t: np.ndarray, window: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance of every moving-window subgroup of a stream (Eq. 13).

    Parameters
    ----------
    t : array_like, shape (P, R')
        The stream of transformed feature vectors ``t_1, ..., t_P``.
    window : int, default 20
        The window length ``w``.

    Returns
    -------
    z : ndarray, shape (P, R')
        Subgroup means ``z_k``.
    C : ndarray, shape (P, R', R')
        Subgroup covariances ``C_k`` (divided by the subgroup size, as in Eq. 13).

    Notes
    -----
    For :math:`1 \\le k \\le w` the subgroup grows, :math:`\\{t_1..t_k\\}`; for
    :math:`k > w` it slides, :math:`\\{t_{k-w+1}..t_k\\}`. With :math:`n_k = \\min(k, w)`,

    .. math::
        z_k = \\frac{1}{n_k} \\sum_p t_p, \\qquad
        C_k = \\frac{1}{n_k} \\sum_p (t_p - z_k)^T (t_p - z_k)

    over the samples of the subgroup [1]_.

    References
    ----------
    .. [1] Gui et al., Sec. II.D, Eq. (13).
    """
    t = _as_matrix(t)
    window = _check_window(window)
    n, d = t.shape
    csum = np.vstack([np.zeros((1, d)), np.cumsum(t, axis=0)])
    outer = t[:, :, None] * t[:, None, :]
    osum = np.concatenate([np.zeros((1, d, d)), np.cumsum(outer, axis=0)])
    k = np.arange(1, n + 1)
    nk = subgroup_sizes(k, window)
    lo = k - nk
    z = (csum[k] - csum[lo]) / nk[:, None]  # Eq. 13, z_k
    second = (osum[k] - osum[lo]) / nk[:, None, None]
    C = second - z[:, :, None] * z[:, None, :]  # Eq. 13, C_k = mean of outer products - z z^T
    return z, C


def in_control_reference(t: np.ndarray, window: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """In-control mean ``z̄`` and covariance ``C̄``: Eq. 13 subgroups averaged (Eq. 14).

    Parameters
    ----------
    t : array_like, shape (P1, R')
        The training stream.
    window : int, default 20
        The window length ``w``.

    Returns
    -------
    z_bar : ndarray, shape (R',)
    C_bar : ndarray, shape (R', R')

    Notes
    -----
    .. math:: \\bar z = \\frac{1}{P_1} \\sum_{k=1}^{P_1} z_k, \\qquad
              \\bar C = \\frac{1}{P_1} \\sum_{k=1}^{P_1} C_k

    With ``window=1`` every subgroup is one sample and Eq. 13 gives :math:`C_k = 0`; the
    chart is then the individual-sample chart of the paper's Fig. 7 and :math:`\\bar C` is
    taken as the covariance of the training samples about :math:`\\bar z` (divided by
    :math:`P_1`).

    References
    ----------
    .. [1] Gui et al., Sec. II.D, Eq. (14).
    """
    t = _as_matrix(t)
    z, C = subgroup_statistics(t, window)
    z_bar = z.mean(axis=0)  # Eq. 14
    if window == 1:
        dev = t - z_bar
        return z_bar, dev.T @ dev / len(t)
    return z_bar, C.mean(axis=0)  # Eq. 14


def whitening(
    C: np.ndarray,
    singular: str = "raise",
    names: Sequence[str] | None = None,
    rtol: float = 1e-10,
) -> tuple[np.ndarray, tuple[int, ...]]:
    """A matrix ``W`` with ``W W^T = C^{-1}``, so that ``d C^{-1} d^T = ||d W||²``.

    Parameters
    ----------
    C : ndarray, shape (d, d)
        A symmetric positive semi-definite covariance.
    singular : {"raise", "drop"}
        What to do when ``C`` is singular (an eigenvalue below ``rtol`` times the largest):
        raise a :class:`~toolwatch._errors.DataError` naming the variables involved in the
        null directions, or leave those directions out (a pseudo-inverse), with a warning.
    names : sequence of str, optional
        Names of the ``d`` variables for the message (default ``component 1..d``).
    rtol : float, default 1e-10
        Eigenvalues at or below ``rtol`` times the largest count as zero.

    Returns
    -------
    W : ndarray, shape (d, r)
        ``r`` is the rank kept; ``d - r`` null directions are left out.
    involved : tuple of int
        Indices (0-based) of the variables with a share in the null directions: the
        ``i`` with :math:`(V_0 V_0^T)_{ii} > 10^{-6}` for the null eigenvectors
        :math:`V_0`, which does not depend on how a repeated zero eigenvalue's
        eigenvectors happen to be rotated.
    """
    C = np.asarray(C, dtype=float)
    d = C.shape[0]
    eigval, eigvec = np.linalg.eigh((C + C.T) / 2)
    top = float(eigval.max()) if d else 0.0
    null = eigval <= rtol * max(top, 0.0) if top > 0 else np.ones(d, dtype=bool)
    if not null.any():
        return eigvec / np.sqrt(eigval), ()
    labels = list(names) if names is not None else [f"component {i + 1}" for i in range(d)]
    V0 = eigvec[:, null]
    share = np.einsum("ij,ij->i", V0, V0)  # diagonal of the projector on the null space
    involved = tuple(int(i) for i in np.flatnonzero(share > 1e-6))
    rank = int((~null).sum())
    which = ", ".join(labels[i] for i in involved)
    if len(involved) == 1:
        what = f"{which} does not vary in training"
    elif V0.shape[1] == 1:
        v = V0[:, 0] / np.abs(V0[:, 0]).max()
        terms = " ".join(f"{'-' if v[i] < 0 else '+'} {abs(v[i]):.3g} {labels[i]}"
                         for i in involved)
        what = f"{which} are linearly dependent ({terms.removeprefix('+ ')} is constant)"
    else:
        what = f"{which} are linearly dependent ({d - rank} combinations are constant)"
    if singular == "drop" and rank > 0:
        logger.warning(
            "the in-control covariance is singular (rank %d of %d): %s; those %d "
            "direction(s) were left out of the statistic", rank, d, what, d - rank,
        )
        keep = ~null
        return eigvec[:, keep] / np.sqrt(eigval[keep]), involved
    raise DataError(
        f"the in-control covariance is singular (rank {rank} of {d}): {what}; nothing was "
        "fitted; use fewer components, pca=True, drop "
        "one of those features, or singular='drop' (--singular drop) to leave the "
        f"{d - rank} null direction(s) out"
    )


def t2_factor(scale: str, n_components: int, nk: np.ndarray) -> np.ndarray:
    """The factor in front of the quadratic form of Eq. 15.

    ``"paper"``: :math:`R'` as Eq. 15 writes it; ``"subgroup"``: the subgroup size
    :math:`n_k`, the usual Hotelling factor, which makes the in-control distribution the
    same for the growing and the sliding windows; ``"rounds"``: 1, because the matrix is
    then already the covariance of a window mean (:func:`rounds_reference`).
    """
    if scale == "rounds":
        return np.ones(nk.shape)
    if scale == "paper":
        return np.full(nk.shape, float(n_components))
    if scale == "subgroup":
        return nk.astype(float)
    raise DataError(f"scale must be one of {T2_SCALES}, got {scale!r}")


def window_means(
    t: np.ndarray, window: int, history: np.ndarray | None = None, n_seen: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Subgroup means ``z_k`` (Eq. 13) of new samples ``t`` continuing a stream, and ``n_k``.

    ``history`` holds the last ``min(n_seen, w - 1)`` samples before ``t``; ``n_seen`` is
    the number of samples already in the stream. Order-exact: the result does not depend
    on how the stream is cut into calls.
    """
    n, d = t.shape
    hist = np.zeros((0, d)) if history is None else np.asarray(history, dtype=float)
    hist = hist[len(hist) - min(len(hist), window - 1) :] if window > 1 else hist[:0]
    pad = np.zeros((window - 1 - len(hist), d))
    ext = np.vstack([pad, hist, t])
    nk = subgroup_sizes(np.arange(n_seen + 1, n_seen + n + 1), window)
    return ordered_window_sum(ext, window, n) / nk[:, None], nk  # Eq. 13, z_k


def t2_from_whitened(
    t: np.ndarray,
    z_bar: np.ndarray,
    W: np.ndarray,
    window: int,
    scale: str = "paper",
    history: np.ndarray | None = None,
    n_seen: int = 0,
) -> np.ndarray:
    """Eq. 15 for new samples ``t`` continuing a stream (order-exact arithmetic)."""
    z, nk = window_means(t, window, history, n_seen)
    u = ordered_matmul(z - z_bar, W)
    return t2_factor(scale, z_bar.shape[0], nk) * ordered_sum_squares(u)  # Eq. 15


def moving_window_t2(
    t: np.ndarray,
    z_bar: np.ndarray,
    C_bar: np.ndarray,
    window: int = 20,
    scale: str = "paper",
    history: np.ndarray | None = None,
    n_seen: int = 0,
) -> np.ndarray:
    """The paper's moving-window Hotelling T² of every sample of a stream (Eq. 13-15).

    Parameters
    ----------
    t : array_like, shape (P, R')
        Transformed feature vectors, in stream order.
    z_bar, C_bar : ndarray
        In-control mean and covariance, from :func:`in_control_reference` (Eq. 14).
    window : int, default 20
        Window length ``w``.
    scale : {"paper", "subgroup", "rounds"}, default "paper"
        Factor in front of the quadratic form: ``R'`` (Eq. 15), the subgroup size, or 1
        (``C_bar`` is then the window-mean covariance of :func:`rounds_reference`).
    history : ndarray, shape (h, R'), optional
        Samples that came before ``t`` (only the last ``w - 1`` are used), so a monitoring
        stream continues the training windows.
    n_seen : int, default 0
        How many samples the stream had before ``t`` (sets the growing-window sizes).

    Returns
    -------
    ndarray, shape (P,)
        :math:`T_k^2`; higher is more anomalous.

    Notes
    -----
    With :math:`z_k` the mean of the k-th subgroup (Eq. 13),

    .. math:: T_k^2 = R' (z_k - \\bar z) \\bar C^{-1} (z_k - \\bar z)^T \\qquad (15)

    A constant factor such as :math:`R'` rescales every :math:`T^2` and the KDE limit
    alike (the Gaussian-kernel bandwidth rules are scale-equivariant), so it changes no
    alarm under a KDE limit; ``scale="subgroup"`` uses :math:`n_k` instead, which does
    change the growing-window part of the stream.

    References
    ----------
    .. [1] Gui et al., Sec. II.D, Eq. (13)-(15).
    .. [2] D. C. Montgomery, *Introduction to Statistical Quality Control*, 7th ed.,
       Wiley, 2013, Sec. 11.3 (Hotelling T² for subgroups).
    """
    t = _as_matrix(t)
    window = _check_window(window)
    z_bar = np.asarray(z_bar, dtype=float).reshape(-1)
    if t.shape[1] != z_bar.shape[0]:
        raise DataError(f"t has {t.shape[1]} variables but z_bar has {z_bar.shape[0]}")
    W, _ = whitening(np.asarray(C_bar, dtype=float))
    return t2_from_whitened(t, z_bar, W, window, scale, history, n_seen)


def mewma_covariance_factor(lam: float, i: np.ndarray, covariance: str) -> np.ndarray:
    """``c_i`` with ``Σ_{Z_i} = c_i Σ``: ``λ/(2-λ)`` or ``λ/(2-λ) [1 - (1-λ)^{2i}]``."""
    base = lam / (2.0 - lam)
    if covariance == "asymptotic":
        return np.full(np.shape(i), base)
    if covariance == "exact":
        return base * (1.0 - (1.0 - lam) ** (2 * np.asarray(i, dtype=float)))
    raise DataError(f"covariance must be 'asymptotic' or 'exact', got {covariance!r}")


def mewma_recursion(dev: np.ndarray, lam: float, z0: np.ndarray | None = None) -> np.ndarray:
    """``Z_i = λ x_i + (1 - λ) Z_{i-1}`` for every row of ``dev`` (in order, exact)."""
    n, d = dev.shape
    Z = np.empty((n, d))
    prev = np.zeros(d) if z0 is None else np.asarray(z0, dtype=float)
    for i in range(n):
        prev = lam * dev[i] + (1.0 - lam) * prev
        Z[i] = prev
    return Z


def mewma_from_whitened(
    x: np.ndarray,
    mean: np.ndarray,
    W: np.ndarray,
    lam: float,
    covariance: str = "asymptotic",
    z0: np.ndarray | None = None,
    n_seen: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """MEWMA statistics of new samples continuing from ``z0`` (order-exact); returns ``(T², Z)``."""
    Z = mewma_recursion(x - mean, lam, z0)
    c = mewma_covariance_factor(lam, np.arange(n_seen + 1, n_seen + len(x) + 1), covariance)
    return ordered_sum_squares(ordered_matmul(Z, W)) / c, Z


def mewma(
    x: np.ndarray,
    cov: np.ndarray,
    lam: float = 0.1,
    mean: np.ndarray | None = None,
    covariance: str = "asymptotic",
    z0: np.ndarray | None = None,
) -> np.ndarray:
    """Multivariate EWMA statistic of a stream (Lowry et al. 1992).

    Parameters
    ----------
    x : array_like, shape (n, p)
        Observations in stream order.
    cov : ndarray, shape (p, p)
        In-control covariance ``Σ`` of one observation.
    lam : float, default 0.1
        Smoothing constant ``λ`` in (0, 1].
    mean : ndarray, shape (p,), optional
        In-control mean (default zero).
    covariance : {"asymptotic", "exact"}
        Use the steady-state covariance of ``Z_i`` (as in the published ARL tables) or
        the exact one of the i-th point.
    z0 : ndarray, shape (p,), optional
        Starting value of ``Z`` (default the in-control mean: a zero-state start).

    Returns
    -------
    ndarray, shape (n,)
        :math:`T_i^2 = Z_i^T \\Sigma_{Z_i}^{-1} Z_i`; higher is more anomalous.

    Notes
    -----
    .. math::
        Z_i = \\lambda (x_i - \\mu) + (1 - \\lambda) Z_{i-1}, \\qquad
        \\Sigma_{Z_i} = \\frac{\\lambda}{2 - \\lambda}
        \\left[1 - (1 - \\lambda)^{2i}\\right] \\Sigma

    and the asymptotic form drops the bracket. The chart signals when
    :math:`T_i^2 > h`; with ``λ = 1`` it is the individual-sample Hotelling chart.

    References
    ----------
    .. [1] C. A. Lowry, W. H. Woodall, C. W. Champ, S. E. Rigdon, "A multivariate
       exponentially weighted moving average control chart", *Technometrics* 34(1),
       46-53, 1992.
    """
    x = _as_matrix(x, "x")
    if not 0.0 < lam <= 1.0:
        raise DataError(f"lam must be in (0, 1], got {lam}")
    mu = np.zeros(x.shape[1]) if mean is None else np.asarray(mean, dtype=float)
    W, _ = whitening(np.atleast_2d(np.asarray(cov, dtype=float)))
    stat, _ = mewma_from_whitened(x, mu, W, lam, covariance, z0)
    return stat


def spe(x_std: np.ndarray, loadings: np.ndarray) -> np.ndarray:
    """Squared prediction error (Q statistic) of standardised samples off the PCA subspace.

    Parameters
    ----------
    x_std : array_like, shape (n, R)
        Standardised feature vectors ``x'``.
    loadings : ndarray, shape (R, R')
        The retained loadings ``P'``.

    Returns
    -------
    ndarray, shape (n,)
        :math:`Q = \\lVert x' - x' P' P'^T \\rVert^2`; higher is more anomalous.

    References
    ----------
    .. [1] J. E. Jackson, G. S. Mudholkar, "Control procedures for residuals associated
       with principal component analysis", *Technometrics* 21(3), 341-349, 1979.
    """
    xs = _as_matrix(x_std, "x_std")
    P = np.asarray(loadings, dtype=float)
    resid = xs - ordered_matmul(ordered_matmul(xs, P), np.ascontiguousarray(P.T))
    return ordered_sum_squares(resid)
