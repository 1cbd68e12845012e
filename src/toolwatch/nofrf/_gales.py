"""The Generalized Associated Linear Equations (paper Eq. 8-9): y_n of a polynomial NARX model."""

from __future__ import annotations

import itertools
import operator
from functools import lru_cache

import numpy as np

from toolwatch._aot import kernel
from toolwatch._checks import as_signal, check_finite
from toolwatch._errors import ModelError, ToolwatchError
from toolwatch.narx import NarxModel

__all__ = ["check_gale_model", "check_orders", "gale_orders", "gales"]

#: The GALE recursions (``nofrf/_gale_kernels.py``), AOT-compiled or JIT.
_gale_kernel = kernel("gale")


def check_orders(orders: object) -> int:
    """The highest order ``N`` as an int >= 1, or a ToolwatchError saying what was wrong."""
    if isinstance(orders, bool) or not isinstance(orders, int | np.integer):
        raise ToolwatchError(f"orders must be a whole number >= 1 (the highest order N), "
                             f"got {orders!r}")
    if orders < 1:
        raise ToolwatchError(f"orders must be >= 1 (the highest order N), got {orders}")
    return operator.index(orders)


def check_gale_model(model: object) -> NarxModel:
    """Raise a ModelError unless ``model`` is a NarxModel the GALEs can expand.

    The GALEs expand the response about the zero equilibrium (``y = 0`` for ``u = 0``) and
    need a stable linear AR part, so a constant term or an AR root on or outside the unit
    circle is an error.
    """
    if not isinstance(model, NarxModel):
        raise ModelError(f"expected a NarxModel, got {type(model).__name__}; load one with "
                         "NarxModel.from_json(path)")
    if model.has_constant:
        c = float(model.coef[[t.is_constant for t in model.terms].index(True)])
        raise ModelError(
            f"the model has a constant term ({c:g}): the GALEs expand about the zero "
            "equilibrium (y = 0 when u = 0), which a constant term moves; re-identify "
            "without a constant (the default) or delete the term with empty y_lags and "
            "u_lags from the model file"
        )
    if not model.is_stable:
        raise ModelError(
            f"the model's linear AR part is unstable (largest |pole| = "
            f"{model.spectral_radius:.6g} >= 1), so its Volterra series does not exist; "
            "re-identify with a larger ridge penalty or a stability constraint"
        )
    return model


def gales(model: NarxModel, u: object, orders: int = 3) -> list[np.ndarray]:
    """The n-th order outputs ``y_1 .. y_N`` of a polynomial NARX model by the GALEs.

    Parameters
    ----------
    model : NarxModel
        Polynomial NARX model without a constant term, with a stable linear AR part. Any
        degree, lags, input-output cross terms and pure output nonlinearities.
    u : array_like, shape (n,)
        The input, zero before t = 0 (the system starts from rest).
    orders : int
        The highest order ``N`` (>= 1).

    Returns
    -------
    list of ndarray, each shape (n,)
        ``[y_1, ..., y_N]``: the model's response to ``a u`` is
        ``sum_n a**n * y_n + O(a**(N+1))``.

    Raises
    ------
    ModelError
        A constant term (no zero equilibrium) or an unstable AR part.

    Notes
    -----
    Write the model (Eq. 7) as the AR part plus terms
    :math:`c \\prod_{k=1}^{p} y(t-l_k) \\prod_{i=1}^{q} u(t-m_i)`. Put :math:`y = \\sum_n y_n`
    for the input :math:`a u` and collect the powers :math:`a^n`: a term with ``p`` output and
    ``q`` input factors contributes to order ``n`` the sum over compositions
    :math:`i_1 + \\dots + i_p = n - q` (:math:`i_k \\ge 1`) of
    :math:`c \\prod_k y_{i_k}(t - l_k) \\prod_i u(t - m_i)`. So (Eq. 8)

    .. math:: y_n(t) - \\sum_l c_{1,0}(l) y_n(t-l) = f_n(t),

    a linear difference equation with the model's AR part, forced by :math:`f_n`, built
    only from ``u`` and the lower orders :math:`y_1 .. y_{n-1}` (every non-AR term has
    :math:`p + q \\ge 2`, hence :math:`i_k \\le n - 1`). The sum over compositions is
    Eq. 9's recursion

    .. math:: y^{L}_{m,1}(t) = y_m(t - l_1), \\qquad
              y^{L}_{m,j}(t) = \\sum_{i=1}^{m-j+1} y_i(t - l_j)\\, y^{L}_{m-i,j-1}(t),

    unrolled here: the compositions of every ``(p, m)`` are tabulated once, and one
    compiled pass per order (compiled ahead of time, or numba's JIT cached on disk) adds
    each term's products over the time axis and then runs the AR recursion of Eq. 8 in
    place, so there is no Python loop over terms, no temporary array per partial product
    and no symbolic GFRF. Terms
    with an input factor are summed only while the input (plus the largest lag) lasts.
    Linear input terms (``p = 0, q = 1``) force order 1 only; pure input terms of degree
    ``q`` force order ``q`` only.

    References
    ----------
    .. [1] Y.-P. Zhu, Z. Q. Lang, H.-L. Mao, H. Laalej, "Nonlinear output frequency response
           functions: a new evaluation approach and applications to railway and
           manufacturing systems' condition monitoring", Mech. Syst. Signal Process. 163,
           108179, 2022.

    Examples
    --------
    >>> import numpy as np
    >>> from toolwatch.narx import NarxModel, Term
    >>> from toolwatch.nofrf import gales
    >>> m = NarxModel([Term((1,)), Term((), (1,)), Term((1, 1))], [0.5, 1.0, 0.2], fs=1000.0)
    >>> y1, y2 = gales(m, np.r_[1.0, np.zeros(4)], orders=2)
    >>> y1
    array([0.   , 1.   , 0.5  , 0.25 , 0.125])
    >>> y2  # 0.2 * y1(t-1)**2 through the AR part
    array([0.    , 0.    , 0.2   , 0.15  , 0.0875])
    """
    model = check_gale_model(model)
    u = as_signal(u, "u")
    check_finite(u, "u")
    return gale_orders(model, u, check_orders(orders))


def gale_orders(model: NarxModel, u: np.ndarray, n_max: int) -> list[np.ndarray]:
    """:func:`gales` without the input checks, for callers that have made them.

    Returns views into one ``(n_max, lead + n)`` array (``lead`` zeros before each order).
    """
    n = len(u)
    lead = max(model.max_lag, 1)
    u_pad = np.concatenate((np.zeros(lead), np.asarray(u, dtype=float)))
    nonzero = np.flatnonzero(u)
    # terms with an input factor vanish after the input has ended plus the largest lag
    support = min(n, int(nonzero[-1]) + 1 + lead) if nonzero.size else 0
    # every term but the AR part (left-hand side of Eq. 8) forces some order
    forcing = [(t, float(c)) for t, c in zip(model.terms, model.coef, strict=True)
               if not (len(t.y_lags) == 1 and not t.u_lags)]
    width = max((max(len(t.y_lags), len(t.u_lags)) for t, _ in forcing), default=1)
    ylag = np.zeros((len(forcing), max(width, 1)), dtype=np.int64)
    ulag = np.zeros_like(ylag)
    n_y = np.zeros(len(forcing), dtype=np.int64)
    n_u = np.zeros(len(forcing), dtype=np.int64)
    for k, (term, _) in enumerate(forcing):
        n_y[k], n_u[k] = len(term.y_lags), len(term.u_lags)
        ylag[k, :n_y[k]] = term.y_lags
        ulag[k, :n_u[k]] = term.u_lags
    coef = np.array([c for _, c in forcing], dtype=float)
    comp, start, count = _compositions(int(n_y.max(initial=1)), n_max)
    ar = np.ascontiguousarray(model.ar_coefficients(), dtype=float)
    y_all = _gale_kernel(u_pad, lead, support, n_max, ar, coef, ylag, ulag, n_y, n_u,
                         comp, start, count)
    return [y_all[i, lead:] for i in range(n_max)]


@lru_cache(maxsize=32)
def _compositions(p_max: int, n_max: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every composition of ``m`` into ``p`` parts >= 1, for ``p <= p_max``, ``m <= n_max``.

    Returns the rows (one composition each, 0-padded to ``p_max``) and, indexed by
    ``[p, m]``, the first row and the number of rows of that ``(p, m)``.
    """
    rows: list[tuple[int, ...]] = []
    start = np.zeros((p_max + 1, n_max + 1), dtype=np.int64)
    count = np.zeros_like(start)
    for p in range(1, p_max + 1):
        for m in range(p, n_max + 1):
            start[p, m] = len(rows)
            for cuts in itertools.combinations(range(1, m), p - 1):
                bounds = (0, *cuts, m)
                rows.append(tuple(b - a for a, b in itertools.pairwise(bounds)))
            count[p, m] = len(rows) - start[p, m]
    table = np.zeros((max(len(rows), 1), p_max), dtype=np.int64)
    for r, parts in enumerate(rows):
        table[r, :len(parts)] = parts
    for arr in (table, start, count):
        arr.setflags(write=False)
    return table, start, count
