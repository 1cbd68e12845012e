"""The numba kernels of :mod:`toolwatch.narx`: the sequential loops, one function each.

The modules that use them get them through :func:`toolwatch._aot.kernel` (the
ahead-of-time compiled module when present and current, else these JIT dispatchers with
``cache=True``); this module is imported only for the JIT or to build the AOT module.
Each kernel takes exactly the types of its entry in :data:`toolwatch._aot.KERNELS`
(C-contiguous arrays, int64 indices), checked before every call.

- :func:`_walk`, :func:`_pair_ranks`, :func:`_product_sums`: the product-sum plan and
  sums of :func:`toolwatch.narx.lagged_gram`;
- :func:`_select`: the FROLS selection loop of :func:`toolwatch.narx.frols`;
- :func:`_simulate_kernel`: :meth:`toolwatch.narx.NarxModel.simulate`;
- :func:`_free_run_errors`: the free runs of the λ search.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def _walk(n_base: int, top: int, count: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """Degree and last factor of every monomial of degree <= ``top``, depth first: the
    non-decreasing factor sequences in lexicographic order, each prefix first."""
    depth = np.empty(count, dtype=np.int64)
    var = np.empty(count, dtype=np.int64)
    seq = np.zeros(top + 1, dtype=np.int64)
    depth[0], var[0] = 0, -1
    d, k = 0, 1
    while True:
        if d < top:  # first child: repeat the last factor (or the first signal)
            seq[d] = seq[d - 1] if d > 0 else 0
            d += 1
        else:  # next sibling, climbing while the last factor is the last signal
            while d > 0 and seq[d - 1] == n_base - 1:
                d -= 1
            if d == 0:
                break
            seq[d - 1] += 1
        depth[k], var[k] = d, seq[d - 1]
        k += 1
    return depth, var


@numba.njit(inline="always")
def _merged_rank(factors: np.ndarray, i: int, li: int, j: int, lj: int,
                 before: np.ndarray) -> int:  # pragma: no cover - compiled
    """Position in :func:`_walk`'s order of the product of the first ``li`` factors of row
    ``i`` and the first ``lj`` of row ``j``: merge the two sorted lists and add, factor by
    factor, one step down and the subtrees skipped at that depth (``before``)."""
    a, b, rank, prev = 0, 0, 0, 0
    for k in range(li + lj):
        if b >= lj or (a < li and factors[i, a] <= factors[j, b]):
            s = factors[i, a]
            a += 1
        else:
            s = factors[j, b]
            b += 1
        rank += 1 + before[k + 1, s] - before[k + 1, prev]
        prev = s
    return rank


@numba.njit(cache=True)
def _pair_ranks(factors: np.ndarray, lengths: np.ndarray, before: np.ndarray,
                pair: np.ndarray, column: np.ndarray) -> None:  # pragma: no cover
    """Position in :func:`_walk`'s order of each column's monomial and of each product of
    two columns (:func:`_merged_rank`)."""
    m = factors.shape[0]
    for i in range(m):
        column[i] = _merged_rank(factors, i, lengths[i], i, 0, before)
        for j in range(i, m):
            rank = _merged_rank(factors, i, lengths[i], j, lengths[j], before)
            pair[i, j] = rank
            pair[j, i] = rank


@numba.njit(fastmath={"reassoc", "contract"}, inline="always")
def _dot(a: np.ndarray, b: np.ndarray, n: int) -> float:  # pragma: no cover - compiled
    acc = 0.0
    for t in range(n):
        acc += a[t] * b[t]
    return acc


@numba.njit(fastmath={"reassoc", "contract"}, inline="always")
def _times_sum(out: np.ndarray, a: np.ndarray, b: np.ndarray,
               n: int) -> float:  # pragma: no cover - compiled
    acc = 0.0
    for t in range(n):
        p = a[t] * b[t]
        out[t] = p
        acc += p
    return acc


@numba.njit(fastmath={"reassoc", "contract"}, inline="always")
def _leaves4(
    a: np.ndarray, b: np.ndarray, c0: np.ndarray, c1: np.ndarray, c2: np.ndarray,
    c3: np.ndarray, n: int,
) -> tuple[float, float, float, float, float]:  # pragma: no cover - compiled
    """``Σ p`` and ``Σ p c_i`` for ``p = a b``: a node one degree below the top and four of
    its leaves in one pass (``p`` stays in a register instead of being stored and read back
    once per leaf)."""
    s = 0.0
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    for t in range(n):
        p = a[t] * b[t]
        s += p
        s0 += p * c0[t]
        s1 += p * c1[t]
        s2 += p * c2[t]
        s3 += p * c3[t]
    return s, s0, s1, s2, s3


@numba.njit(fastmath={"reassoc", "contract"}, inline="always")
def _leaves2(a: np.ndarray, b: np.ndarray, c0: np.ndarray, c1: np.ndarray,
             n: int) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """:func:`_leaves4` for two leaves."""
    s = 0.0
    s0 = 0.0
    s1 = 0.0
    for t in range(n):
        p = a[t] * b[t]
        s += p
        s0 += p * c0[t]
        s1 += p * c1[t]
    return s, s0, s1


@numba.njit(fastmath={"reassoc", "contract"}, inline="always")
def _leaves1(a: np.ndarray, b: np.ndarray, c0: np.ndarray,
             n: int) -> tuple[float, float]:  # pragma: no cover - compiled
    """:func:`_leaves4` for one leaf."""
    s = 0.0
    s0 = 0.0
    for t in range(n):
        p = a[t] * b[t]
        s += p
        s0 += p * c0[t]
    return s, s0


@numba.njit(fastmath={"reassoc", "contract"}, cache=True)
def _product_sums(
    base: np.ndarray, target: np.ndarray, depth: np.ndarray, var: np.ndarray,
    is_column: np.ndarray, top: int, block: int, shift: np.ndarray, shift_y: int,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Sums over the rows of every monomial of :func:`_product_plan`, and of each column
    monomial times ``target``; rows in blocks of ``block`` (see :func:`lagged_gram`).

    ``base`` and ``target`` come scaled by ``2^-shift`` and ``2^-shift_y``; each sum is
    scaled back by its factors' powers of two at the end (exact: powers of two).

    A monomial one degree below the top that is not a column is never stored: its leaves
    (the top-degree monomials under it, the next ``n_base - var`` entries of the
    depth-first order, last factors ``var .. n_base - 1``) are summed with it in passes of
    up to four (:func:`_leaves4`), each product formed once per pass and kept in a
    register. More than half of the monomials are such leaves (1716 of 3003 for eight
    signals at degree 3), and each now costs one load per row instead of two.
    """
    n_base, n = base.shape
    count = depth.shape[0]
    sums = np.zeros(count)
    sums_y = np.zeros(count)
    stack = np.empty((top, block))
    chunk = np.empty((n_base, block))
    chunk_y = np.empty(block)
    for t0 in range(0, n, block):
        b = min(block, n - t0)
        for v in range(n_base):
            for t in range(b):
                chunk[v, t] = base[v, t0 + t]
        for t in range(b):
            chunk_y[t] = target[t0 + t]
            stack[0, t] = 1.0
        sums[0] += b
        if is_column[0]:
            sums_y[0] += _dot(stack[0], chunk_y, b)
        k = 1
        while k < count:
            d = depth[k]
            if d == top - 1 and not is_column[k]:
                a = stack[d - 1]
                f = chunk[var[k]]
                w = var[k]
                leaf = k + 1
                node = 0.0
                while n_base - w >= 4:
                    node, s0, s1, s2, s3 = _leaves4(a, f, chunk[w], chunk[w + 1], chunk[w + 2],
                                                    chunk[w + 3], b)
                    sums[leaf] += s0
                    sums[leaf + 1] += s1
                    sums[leaf + 2] += s2
                    sums[leaf + 3] += s3
                    leaf += 4
                    w += 4
                if n_base - w >= 2:
                    node, s0, s1 = _leaves2(a, f, chunk[w], chunk[w + 1], b)
                    sums[leaf] += s0
                    sums[leaf + 1] += s1
                    leaf += 2
                    w += 2
                if n_base - w == 1:
                    node, s0 = _leaves1(a, f, chunk[w], b)
                    sums[leaf] += s0
                    leaf += 1
                sums[k] += node
                k = leaf
                continue
            if d == top:
                sums[k] += _dot(stack[d - 1], chunk[var[k]], b)
            else:
                sums[k] += _times_sum(stack[d], stack[d - 1], chunk[var[k]], b)
                if is_column[k]:
                    sums_y[k] += _dot(stack[d], chunk_y, b)
            k += 1
    power = np.zeros(top + 1, dtype=np.int64)  # power of two of the monomial at each degree
    sums_y[0] = math.ldexp(sums_y[0], shift_y)
    for k in range(1, count):
        d = depth[k]
        power[d] = power[d - 1] + shift[var[k]]
        sums[k] = math.ldexp(sums[k], power[d])
        if is_column[k]:
            sums_y[k] = math.ldexp(sums_y[k], power[d] + shift_y)
    return sums, sums_y


@numba.njit(cache=True)
def _select(
    gram: np.ndarray, dty: np.ndarray, yy: float, cap: int, collinear_tol: float,
    err_tol: float,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The FROLS selection loop on the upper triangle of ``DᵀD`` (see :func:`frols`).

    Returns the selected columns and the ERR of each at its step; stops after ``cap``
    terms, when no candidate is left outside the span of the selected ones, or (with
    ``err_tol >= 0``) once ``1 - ΣERR <= err_tol``.
    """
    m = gram.shape[0]
    norms = np.empty(m)
    alive = np.empty(m, dtype=np.bool_)
    for i in range(m):
        norms[i] = math.sqrt(gram[i, i])
        alive[i] = norms[i] > 0.0
        if not alive[i]:
            norms[i] = 1.0
    root_yy = math.sqrt(yy)
    g = np.empty(m)  # correlation of each candidate's orthogonal part with y
    delta = np.empty(m)  # squared norm of each candidate's orthogonal part (normalised)
    for i in range(m):
        g[i] = dty[i] / norms[i] / root_yy
        delta[i] = 1.0 if alive[i] else 0.0
    rows = np.zeros((cap, m))
    chosen = np.empty(cap, dtype=np.int64)
    errs = np.empty(cap)
    err_sum = 0.0
    k = 0
    while k < cap:
        s = -1
        best = -1.0
        for i in range(m):
            if alive[i] and delta[i] > collinear_tol:
                e = g[i] * g[i] / delta[i]
                if e > best:
                    best, s = e, i
        if s < 0:
            break
        chosen[k] = s
        errs[k] = best
        err_sum += best
        alive[s] = False
        root = math.sqrt(delta[s])
        g_s = g[s] / root
        for i in range(m):
            # C[s, i] = G[s, i] / (‖d_s‖ ‖d_i‖), from the stored upper triangle
            c = (gram[s, i] if s <= i else gram[i, s]) / (norms[s] * norms[i])
            for j in range(k):
                c -= rows[j, s] * rows[j, i]
            r = c / root
            rows[k, i] = r
            delta[i] -= r * r
            g[i] -= r * g_s
        k += 1
        if err_tol >= 0.0 and 1.0 - err_sum <= err_tol:
            break
    return chosen[:k], errs[:k]


@numba.njit(cache=True)
def _simulate_kernel(
    u: np.ndarray, coef: np.ndarray, ylag: np.ndarray, ulag: np.ndarray, y0: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    n = u.shape[0]
    k_terms = coef.shape[0]
    lead = max(ylag.max(), ulag.max(), 0)
    # the signals behind `lead` zeros: x(t - l) = x_pad[lead + t - l], no test for t < l
    y = np.zeros(lead + n)
    u_pad = np.zeros(lead + n)
    u_pad[lead:] = u
    n0 = y0.shape[0]
    for t in range(n):
        if t < n0:
            y[lead + t] = y0[t]
            continue
        acc = 0.0
        for k in range(k_terms):
            v = coef[k]
            for j in range(ylag.shape[1]):
                lag = ylag[k, j]
                if lag == 0:
                    break
                v *= y[lead + t - lag]
            for j in range(ulag.shape[1]):
                lag = ulag[k, j]
                if lag == 0:
                    break
                v *= u_pad[lead + t - lag]
            acc += v
        y[lead + t] = acc
    return y[lead:].copy()


@numba.njit(cache=True)
def _free_run_errors(
    drive: np.ndarray, u_part: np.ndarray, y: np.ndarray, coef: np.ndarray,
    ylag: np.ndarray, n0: int, limit: float,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Free runs of ``K`` parameter vectors on the held-out part, scored as they go.

    Run ``r`` adds to the input-only part ``drive[r, t]`` the output terms
    ``coef[r, k] · u_part[t, k] · Π_j ŷ(t - ylag[k, j])`` (``u_part`` the input factors of
    each output term, ``ylag`` its output lags, 0-padded), starting from the measured
    outputs ``y[:n0]``, and sums ``(ŷ(t) - y(t))²`` over ``t >= n0``. A run stops as soon
    as ``|ŷ| > limit``: it is then unbounded and its error inf. Returns the sums and the
    boundedness flags.
    """
    n_runs, n = drive.shape
    n_terms, width = ylag.shape
    sse = np.zeros(n_runs)
    bounded = np.ones(n_runs, dtype=np.bool_)
    yhat = np.empty(n)
    for r in range(n_runs):
        for t in range(n):
            if t < n0:
                yhat[t] = y[t]
                continue
            acc = drive[r, t]
            for k in range(n_terms):
                v = coef[r, k] * u_part[t, k]
                for j in range(width):
                    lag = ylag[k, j]
                    if lag == 0:
                        break
                    v *= yhat[t - lag] if t >= lag else 0.0
                acc += v
            if not abs(acc) <= limit:
                bounded[r] = False
                sse[r] = np.inf
                break
            yhat[t] = acc
            sse[r] += (acc - y[t]) ** 2
    return sse, bounded
