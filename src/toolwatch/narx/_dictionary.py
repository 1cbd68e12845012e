"""The candidate dictionary ``D`` of a polynomial NARX model (paper Eq. 1-3)."""

from __future__ import annotations

import math
from functools import lru_cache
from itertools import combinations_with_replacement

import numpy as np

from toolwatch._aot import kernel
from toolwatch._checks import as_signal, check_same_length
from toolwatch._errors import DataError, ModelError
from toolwatch.narx._model import Term

__all__ = ["DEFAULT_MAX_BYTES", "PRODUCT_SUMS_MAX", "build_dictionary", "candidate_terms",
           "dictionary_columns", "dictionary_gram", "lagged_gram", "n_candidates",
           "product_sums_count", "product_sums_plannable"]

#: The compiled loops of the product-sum plan and sums (``narx/_kernels.py``), AOT or JIT.
_walk, _pair_ranks, _product_sums = (kernel(k) for k in ("walk", "pair_ranks", "product_sums"))

DEFAULT_MAX_BYTES = 2 * 1024**3
"""Largest dictionary matrix (bytes) :func:`build_dictionary` allocates unless told more."""


def _check_orders(ny: int, nu: int, degree: int) -> None:
    for name, value in (("ny", ny), ("nu", nu), ("degree", degree)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ModelError(f"{name} must be a whole number, got {value!r}")
        if value < 1:
            raise ModelError(f"{name} must be >= 1, got {value}; a NARX model needs lagged "
                             "outputs, lagged inputs and degree >= 1")


def n_candidates(ny: int, nu: int, degree: int, constant: bool = False) -> int:
    """Number of monomials of degree 1..``degree`` in ``ny + nu`` lagged signals.

    Parameters
    ----------
    ny, nu : int
        Maximum output and input lags.
    degree : int
        Maximum polynomial degree ``ℓ``.
    constant : bool, optional
        Count the constant term too.

    Returns
    -------
    int
        ``C(ny + nu + ℓ, ℓ) - 1`` (plus one with the constant).
    """
    _check_orders(ny, nu, degree)
    return math.comb(int(ny) + int(nu) + int(degree), int(degree)) - (0 if constant else 1)


def candidate_terms(ny: int, nu: int, degree: int, constant: bool = False) -> list[Term]:
    """All monomials up to degree ``ℓ`` of ``y(t-1..ny)`` and ``u(t-1..nu)``.

    Parameters
    ----------
    ny, nu : int
        Maximum output and input lags (``δ_y``, ``δ_u`` of Eq. 1), both >= 1.
    degree : int
        Maximum polynomial degree ``ℓ`` (>= 1).
    constant : bool, optional
        Include the constant term (off by default: the GALEs assume a zero equilibrium).

    Returns
    -------
    list of Term
        Ordered by degree, then lexicographically over the base signals
        ``y(t-1), ..., y(t-ny), u(t-1), ..., u(t-nu)``; the column order of
        :func:`build_dictionary`.

    References
    ----------
    .. [1] S. A. Billings, "Nonlinear System Identification: NARMAX Methods in the Time,
       Frequency, and Spatio-Temporal Domains", Wiley, 2013, Ch. 2.
    .. [2] Y. Gui, Z.-Q. Lang, Z. Liu, H. Laalej, "Tool condition monitoring based on
       nonlinear output frequency response functions and multivariate control chart",
       Eq. 1-2.

    Examples
    --------
    >>> [t.name for t in candidate_terms(1, 1, 2)]
    ['y(t-1)', 'u(t-1)', 'y(t-1)^2', 'y(t-1) u(t-1)', 'u(t-1)^2']
    """
    _check_orders(ny, nu, degree)
    return list(_terms(int(ny), int(nu), int(degree), bool(constant)))


@lru_cache(maxsize=64)
def _terms(ny: int, nu: int, degree: int, constant: bool) -> tuple[Term, ...]:
    return tuple(_combo_term(c, ny) for c in _combos(ny + nu, degree, constant))


@lru_cache(maxsize=64)
def _combos(n_base: int, degree: int, constant: bool) -> tuple[tuple[int, ...], ...]:
    out: list[tuple[int, ...]] = [()] if constant else []
    for d in range(1, degree + 1):
        out.extend(combinations_with_replacement(range(n_base), d))
    return tuple(out)


def _combo_term(combo: tuple[int, ...], ny: int) -> Term:
    return Term(tuple(i + 1 for i in combo if i < ny), tuple(i - ny + 1 for i in combo if i >= ny))


def _check_dictionary_size(rows: int, m: int, max_bytes: int) -> None:
    size = rows * m * 8
    if size > max_bytes:
        raise ModelError(
            f"the dictionary would have {m:,} candidate terms x {rows:,} samples = "
            f"{_fmt_bytes(size)}, more than the {_fmt_bytes(max_bytes)} allowed; lower degree, "
            "ny or nu, or shorten the record"
        )


def build_dictionary(
    u: np.ndarray,
    y: np.ndarray,
    ny: int,
    nu: int,
    degree: int,
    *,
    constant: bool = False,
    max_bytes: int = DEFAULT_MAX_BYTES,
) -> tuple[np.ndarray, np.ndarray, list[Term]]:
    """The dictionary matrix ``D`` and target ``y`` of Eq. 3.

    Parameters
    ----------
    u, y : array_like, shape (n,)
        Input and output signals.
    ny, nu, degree : int
        Maximum output lag, input lag and polynomial degree.
    constant : bool, optional
        Include the constant term as the first column.
    max_bytes : int, optional
        Refuse to allocate a dictionary larger than this (default 2 GiB).

    Returns
    -------
    D : ndarray, shape (n - L, M), Fortran order
        Column ``m`` is ``d_m(t)`` for ``t = L, ..., n - 1`` with ``L = max(ny, nu)``
        (the first ``L`` samples serve as initial conditions, as in Billings 2013).
    target : ndarray, shape (n - L,)
        ``y(t)`` for the same rows (a view of ``y``).
    terms : list of Term
        The ``M`` candidates, in column order (see :func:`candidate_terms`).

    Notes
    -----
    Each column of degree ``j`` is the elementwise product of a column of degree
    ``j - 1`` already in ``D`` and one lagged signal, written straight into its slot:
    one multiply per column and no intermediate arrays.

    References
    ----------
    .. [1] S. A. Billings, "Nonlinear System Identification: NARMAX Methods in the Time,
       Frequency, and Spatio-Temporal Domains", Wiley, 2013, Ch. 2-3.
    """
    _check_orders(ny, nu, degree)
    ua, ya = as_signal(u, "u"), as_signal(y, "y")
    check_same_length(ua, ya)
    n = len(ya)
    lag = max(int(ny), int(nu))
    if n <= lag:
        raise DataError(f"the signals have {n} samples but the lags need more than {lag}; "
                        "give a longer record or smaller ny/nu")
    rows = n - lag
    m = n_candidates(ny, nu, degree, constant)
    _check_dictionary_size(rows, m, max_bytes)
    base = [ya[lag - l: n - l] for l in range(1, ny + 1)]
    base += [ua[lag - l: n - l] for l in range(1, nu + 1)]
    combos = _combos(ny + nu, degree, constant)
    D = np.empty((rows, m), order="F")
    column: dict[tuple[int, ...], int] = {}
    for k, combo in enumerate(combos):
        column[combo] = k
        if not combo:
            D[:, k] = 1.0
        elif len(combo) == 1:
            D[:, k] = base[combo[0]]
        else:
            np.multiply(D[:, column[combo[:-1]]], base[combo[-1]], out=D[:, k])
    return D, ya[lag:], list(_terms(int(ny), int(nu), int(degree), bool(constant)))


def _fmt_bytes(size: float) -> str:
    units = ("B", "KiB", "MiB", "GiB", "TiB")
    for unit in units:
        if size < 1024:
            return f"{size:.1f} {unit}"
        size /= 1024
    return f"{size:,.1f} PiB"


def dictionary_gram(
    D: np.ndarray, u: np.ndarray, y: np.ndarray, ny: int, nu: int, degree: int, *,
    constant: bool = False,
) -> np.ndarray:
    """``DᵀD`` of a dictionary from :func:`build_dictionary`, using its shift structure.

    Parameters
    ----------
    D : ndarray, shape (n - L, M)
        The dictionary of ``u``, ``y`` with these orders (:func:`build_dictionary`).
    u, y : ndarray, shape (n,)
        The signals it was built from.
    ny, nu, degree : int
        Its orders.
    constant : bool, optional
        Whether it has the constant column.

    Returns
    -------
    ndarray, shape (M, M)
        The Gram matrix ``DᵀD`` (symmetric, both triangles filled).

    Notes
    -----
    A candidate ``a`` whose lags are all above ``s`` is candidate ``σ_s a`` (every lag
    lowered by ``s``) delayed by ``s``: ``d_a(t) = d_{σ_s a}(t - s)``. So for two such
    candidates, with ``L = max(ny, nu)``,

    .. math:: \\sum_{t=L}^{n-1} d_a d_b = \\sum_{t=L}^{n-1} d_{σ_s a} d_{σ_s b}
              + \\sum_{t=L-s}^{L-1} d_{σ_s a} d_{σ_s b}
              - \\sum_{t=n-s}^{n-1} d_{σ_s a} d_{σ_s b},

    a Gram entry already known plus ``s < L`` products at each end of the record. Only
    the rows of the candidates with a factor at lag 1 (and the constant) are computed
    from ``D`` (one BLAS product); every other entry follows with ``s`` one less than the
    smallest lag of the pair. For ny = nu = 8, degree 3 that is 289 of 968 rows.

    References
    ----------
    .. [1] M. J. Korenberg, "A robust orthogonal algorithm for system identification and
       time-series analysis", Biol. Cybern. 60, 267-276, 1989 (correlations of lagged
       terms from their shift relations).
    """
    terms = _terms(int(ny), int(nu), int(degree), bool(constant))
    lag = max(int(ny), int(nu))
    m = len(terms)
    min_lag = np.array([min(t.y_lags + t.u_lags, default=0) for t in terms])
    direct = np.flatnonzero(min_lag <= 1)  # a lag-1 factor, or the constant
    shifted = np.flatnonzero(min_lag > 1)
    rows = np.zeros((len(direct), m))
    for r0 in range(0, D.shape[0], 8192):  # blocks of rows: D is read once, copied in parts
        block = D[r0:r0 + 8192]
        rows += block[:, direct].T @ block
    gram = np.empty((m, m))
    gram[direct] = rows
    gram[:, direct] = rows.T
    if len(shifted) == 0:
        return gram
    index = {(t.y_lags, t.u_lags): k for k, t in enumerate(terms)}
    # candidate values at t = 0 .. L-1 (the rows before D's first), signals zero before 0
    pad = np.zeros(lag)
    head, _, _ = build_dictionary(np.concatenate((pad, u[:lag])), np.concatenate((pad, y[:lag])),
                                  ny, nu, degree, constant=constant)
    tail = D[D.shape[0] - (lag - 1):] if lag > 1 else D[:0]
    a, b = np.meshgrid(shifted, shifted, indexing="ij")
    s_pair = np.minimum(min_lag[a], min_lag[b]) - 1
    for s in range(1, lag):
        sel = s_pair == s
        if not sel.any():
            continue
        down = np.full(m, -1)
        for k in shifted[min_lag[shifted] > s]:
            t = terms[k]
            down[k] = index[(tuple(v - s for v in t.y_lags), tuple(v - s for v in t.u_lags))]
        ia, ib = down[a[sel]], down[b[sel]]
        ends = (np.einsum("ti,ti->i", head[lag - s:, ia], head[lag - s:, ib])
                - np.einsum("ti,ti->i", tail[tail.shape[0] - s:, ia],
                            tail[tail.shape[0] - s:, ib]))
        gram[a[sel], b[sel]] = gram[ia, ib] + ends
    return gram


def _lagged_base(u: np.ndarray, y: np.ndarray, ny: int, nu: int) -> tuple[np.ndarray, int]:
    """The ``ny + nu`` lagged signals of :func:`build_dictionary`'s rows, one per row here."""
    n = len(y)
    lag = max(ny, nu)
    if n <= lag:
        raise DataError(f"the signals have {n} samples but the lags need more than {lag}; "
                        "give a longer record or smaller ny/nu")
    base = np.empty((ny + nu, n - lag))
    for l in range(1, ny + 1):
        base[l - 1] = y[lag - l: n - l]
    for l in range(1, nu + 1):
        base[ny + l - 1] = u[lag - l: n - l]
    return base, lag


def dictionary_columns(
    u: np.ndarray, y: np.ndarray, ny: int, nu: int, degree: int, columns: np.ndarray, *,
    constant: bool = False,
) -> np.ndarray:
    """Only the given columns of :func:`build_dictionary`'s ``D``, the rest never formed.

    Parameters
    ----------
    u, y : array_like, shape (n,)
        Input and output signals.
    ny, nu, degree : int
        The dictionary's orders.
    columns : array_like of int
        Column indices of ``D`` (its candidate order, see :func:`candidate_terms`).
    constant : bool, optional
        Whether the dictionary has the constant column.

    Returns
    -------
    ndarray, shape (n - max(ny, nu), len(columns)), Fortran order
        Equal, bit for bit, to ``D[:, columns]``: each column is the product of its lagged
        signals taken left to right, the order :func:`build_dictionary` multiplies in.
    """
    _check_orders(ny, nu, degree)
    ua, ya = as_signal(u, "u"), as_signal(y, "y")
    check_same_length(ua, ya)
    combos = _combos(int(ny) + int(nu), int(degree), bool(constant))
    idx = np.asarray(columns).reshape(-1)
    if idx.size and not np.issubdtype(idx.dtype, np.integer):
        raise ModelError(f"column indices must be integers, got an array of {idx.dtype}")
    idx = idx.astype(np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= len(combos)):
        raise ModelError(f"column indices must be in 0..{len(combos) - 1}, got "
                         f"{idx.min()}..{idx.max()}")
    base, lag = _lagged_base(ua, ya, int(ny), int(nu))
    W = np.empty((base.shape[1], idx.size), order="F")
    for j, k in enumerate(idx):
        combo = combos[k]
        if not combo:
            W[:, j] = 1.0
            continue
        W[:, j] = base[combo[0]]
        for v in combo[1:]:
            W[:, j] *= base[v]
    return W


#: Largest number of product sums (monomials of degree <= 2ℓ) :func:`lagged_gram` plans for.
PRODUCT_SUMS_MAX = 2_000_000


@lru_cache(maxsize=4)
def _product_plan(n_base: int, degree: int, constant: bool) -> tuple[np.ndarray, ...]:
    """Monomials of degree 0..2ℓ in depth-first order, and where each ``DᵀD`` entry is.

    Returns ``depth`` and ``var`` (each monomial's degree and last factor, in the order
    :func:`_product_sums` visits them: a monomial's parent, itself without its last factor,
    always comes before it and is the last one visited at one degree less), ``is_column``
    (the monomial is a dictionary column), ``pair`` (``pair[i, j]``: the monomial of
    column ``i`` times column ``j``, int32) and ``column`` (each column's monomial).
    Positions in that order are computed from the factors (:func:`_pair_ranks`), not
    looked up.
    """
    top = 2 * degree
    depth, var = _walk(n_base, top, product_sums_count(n_base, degree))
    # before[k, w]: monomials visited ahead of the first one whose k-th factor is w, among
    # those sharing the first k - 1 factors: the subtrees of k-th factors below w, each
    # the C(n_base - w' + top - k, top - k) sequences of up to top - k factors >= w'
    before = np.zeros((top + 1, n_base + 1), dtype=np.int64)
    for k in range(1, top + 1):
        sizes = [math.comb(n_base - w + top - k, top - k) for w in range(n_base)]
        before[k, 1:] = np.cumsum(sizes)
    combos = _combos(n_base, degree, constant)
    factors = np.full((len(combos), degree), -1, dtype=np.int64)
    for i, c in enumerate(combos):
        factors[i, : len(c)] = c
    pair = np.empty((len(combos), len(combos)), dtype=np.int32)
    column = np.empty(len(combos), dtype=np.int64)
    _pair_ranks(factors, np.array([len(c) for c in combos], dtype=np.int64), before,
                pair, column)
    is_column = np.zeros(len(depth), dtype=np.bool_)
    is_column[column] = True
    return depth, var, is_column, pair, column


def product_sums_count(n_base: int, degree: int) -> int:
    """Number of monomials of degree 0..2ℓ in ``n_base`` signals: ``C(n_base + 2ℓ, 2ℓ)``."""
    return math.comb(n_base + 2 * degree, 2 * degree)


def product_sums_plannable(n_base: int, degree: int) -> bool:
    """Whether :func:`lagged_gram` plans the product sums of ``n_base`` signals: at most
    ``PRODUCT_SUMS_MAX`` of them."""
    return product_sums_count(n_base, degree) <= PRODUCT_SUMS_MAX


def lagged_gram(
    u: np.ndarray, y: np.ndarray, ny: int, nu: int, degree: int, *, constant: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """``DᵀD`` and ``Dᵀy`` of :func:`build_dictionary`'s ``D`` and target, ``D`` never formed.

    Parameters
    ----------
    u, y : array_like, shape (n,)
        Input and output signals.
    ny, nu, degree : int
        The dictionary's orders.
    constant : bool, optional
        Whether the dictionary has the constant column.

    Returns
    -------
    gram : ndarray, shape (M, M)
        ``DᵀD``, both triangles filled.
    dty : ndarray, shape (M,)
        ``Dᵀy`` with ``y(t)`` for the rows of ``D`` (the ``target`` of
        :func:`build_dictionary`).

    Notes
    -----
    Every column of ``D`` is a monomial of degree <= ℓ in the ``ny + nu`` lagged signals,
    so every entry ``Σ_t d_i(t) d_j(t)`` is the sum over the rows of one monomial of degree
    <= 2ℓ, and many entries are the same sum (``y(t-1)·y(t-2)u(t-1)`` and
    ``y(t-1)y(t-2)·u(t-1)``): for ny = nu = 4, degree 3 the 13 695 distinct entries of the
    165 x 165 Gram matrix are 3003 sums. These are computed once each, in blocks of rows
    that stay in the L1 cache, visiting the monomials depth-first so each is one multiply
    of its parent's values (kept on a stack of 2ℓ vectors, one per degree below 2ℓ) by
    one lagged signal; the
    degree-2ℓ ones are dot products only. This is Korenberg's observation [1]_ that the
    correlations of a polynomial model's terms are averages of products of lagged signals,
    used for every entry rather than through the delay relations of
    :func:`dictionary_gram`. The sums differ from ``D.T @ D`` only in rounding (the
    products are taken in another order); the tests check them against it. Each lagged
    signal and ``y`` are scaled by a power of two (exact) so their largest value is below
    one, and each sum scaled back: an intermediate product cannot overflow where the
    entry itself does not.

    References
    ----------
    .. [1] M. J. Korenberg, "A robust orthogonal algorithm for system identification and
       time-series analysis", Biol. Cybern. 60, 267-276, 1989.
    """
    _check_orders(ny, nu, degree)
    ua, ya = as_signal(u, "u"), as_signal(y, "y")
    check_same_length(ua, ya)
    n_base = int(ny) + int(nu)
    if not product_sums_plannable(n_base, int(degree)):
        raise ModelError(
            f"lagged_gram cannot plan the {product_sums_count(n_base, int(degree)):,} product "
            f"sums of {n_base} lagged signals at degree {degree} (it plans at most "
            f"{PRODUCT_SUMS_MAX:,}); use build_dictionary and frols(D, y)")
    m = n_candidates(ny, nu, degree, constant)
    if 12 * m * m > DEFAULT_MAX_BYTES:  # the Gram matrix and its int32 plan
        raise ModelError(f"the Gram matrix of {m:,} candidates and its plan need "
                         f"{_fmt_bytes(12 * m * m)}, more than {_fmt_bytes(DEFAULT_MAX_BYTES)}; "
                         "lower degree, ny or nu")
    depth, var, is_column, pair, column = _product_plan(n_base, int(degree), bool(constant))
    base, lag = _lagged_base(ua, ya, int(ny), int(nu))  # a fresh array: scaled in place
    shift = _exponents(base)
    _scale_by_powers_of_two(base, -shift)
    target = ya[lag:].copy()
    shift_y = int(_exponents(target))
    _scale_by_powers_of_two(target, np.array(-shift_y))
    sums, sums_y = _product_sums(base, target, depth, var, is_column,
                                 2 * int(degree), 512, shift, shift_y)
    return sums[pair], sums_y[column]


def _scale_by_powers_of_two(rows: np.ndarray, exponents: np.ndarray) -> None:
    """``rows *= 2**exponents`` in place (one exponent per row, or one for a 1-D array):
    the same values as ``np.ldexp`` (a product by a power of two is exact or, in the
    subnormal range, correctly rounded, as ``ldexp`` is), at a multiply's cost instead of
    ``ldexp``'s per-element call (2 ms against 0.1 ms for 400 000 values). Exponents whose
    power of two is not a normal or subnormal double fall back to ``ldexp``."""
    with np.errstate(over="ignore", under="ignore"):
        factors = np.ldexp(1.0, exponents)
    if not (np.all(np.isfinite(factors)) and np.all(factors > 0.0)):
        np.ldexp(rows, exponents if rows.ndim == 1 else exponents[:, None], out=rows)
        return
    rows *= factors if rows.ndim == 1 else factors[:, None]


def _exponents(rows: np.ndarray) -> np.ndarray:
    """Per row (along the last axis), the power of two that brings its largest magnitude
    into [0.5, 1)."""
    return np.frexp(np.abs(rows).max(axis=-1))[1].astype(np.int64)
