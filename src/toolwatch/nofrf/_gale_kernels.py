"""The numba kernel of :mod:`toolwatch.nofrf._gales`: the GALE recursions (paper Eq. 8-9).

:func:`toolwatch.nofrf.gales` gets it through :func:`toolwatch._aot.kernel` (the
ahead-of-time compiled module when present and current, else this JIT dispatcher with
``cache=True``); this module is imported only for the JIT or to build the AOT module.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _gale_kernel(
    u_pad: np.ndarray, lead: int, support: int, n_max: int, ar: np.ndarray,
    coef: np.ndarray, ylag: np.ndarray, ulag: np.ndarray, n_y: np.ndarray, n_u: np.ndarray,
    comp: np.ndarray, start: np.ndarray, count: np.ndarray,
) -> np.ndarray:  # pragma: no cover - compiled
    """Orders 1..n_max of Eq. 8-9, each behind ``lead`` zeros: ``out[i, lead + t] = y_{i+1}(t)``.

    Term ``k`` (coefficient ``coef[k]``, output lags ``ylag[k, :n_y[k]]``, input lags
    ``ulag[k, :n_u[k]]``) adds to the forcing of order ``n`` the sum, over compositions
    ``i_1 + ... + i_p = n - q``, of ``c prod_j y_{i_j}(t - l_j) prod_i u(t - m_i)``; each
    order then runs the AR recursion ``y_n(t) = f_n(t) + sum_l a_l y_n(t - l)``.
    """
    n = u_pad.shape[0] - lead
    out = np.zeros((n_max, lead + n))
    forcing = np.empty(n)
    weight = np.empty(n)
    prod = np.empty(n)
    for order in range(1, n_max + 1):
        forcing[:] = 0.0
        for k in range(coef.shape[0]):
            p, q = n_y[k], n_u[k]
            m = order - q
            if m < p or (p == 0 and m != 0):
                continue
            span = support if q > 0 else n
            c = coef[k]
            for t in range(span):
                weight[t] = c
            for j in range(q):
                base = lead - ulag[k, j]
                for t in range(span):
                    weight[t] *= u_pad[base + t]
            if p == 0:  # pure input term: forces order q only
                for t in range(span):
                    forcing[t] += weight[t]
                continue
            for r in range(start[p, m], start[p, m] + count[p, m]):
                # one fused pass per composition (p <= 3 written out: the usual degrees)
                ya = out[comp[r, 0] - 1, lead - ylag[k, 0]:]
                if p == 1:
                    for t in range(span):
                        forcing[t] += weight[t] * ya[t]
                    continue
                yb = out[comp[r, 1] - 1, lead - ylag[k, 1]:]
                if p == 2:
                    for t in range(span):
                        forcing[t] += weight[t] * ya[t] * yb[t]
                    continue
                yc = out[comp[r, 2] - 1, lead - ylag[k, 2]:]
                if p == 3:
                    for t in range(span):
                        forcing[t] += weight[t] * ya[t] * yb[t] * yc[t]
                    continue
                for t in range(span):
                    prod[t] = weight[t] * ya[t] * yb[t] * yc[t]
                for j in range(3, p):
                    yj = out[comp[r, j] - 1, lead - ylag[k, j]:]
                    for t in range(span):
                        prod[t] *= yj[t]
                for t in range(span):
                    forcing[t] += prod[t]
        y = out[order - 1]
        for t in range(n):  # Eq. 8: the AR part, left-hand side
            acc = forcing[t]
            for i in range(ar.shape[0]):
                acc += ar[i] * y[lead + t - 1 - i]
            y[lead + t] = acc
    return out
