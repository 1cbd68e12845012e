"""The compiled GALEs against Eq. 8-9 written out sample by sample (equal to rounding)."""

import itertools

import numpy as np
import pytest

from toolwatch.narx import NarxModel, Term
from toolwatch.nofrf import gales


def _direct(model: NarxModel, u: np.ndarray, n_max: int) -> list[np.ndarray]:
    """y_1..y_N by the definition: per sample, every composition of every term, then Eq. 8."""
    n = len(u)
    ar = model.ar_coefficients()
    ys = np.zeros((n_max + 1, n))

    def at(x: np.ndarray, t: int) -> float:
        return float(x[t]) if t >= 0 else 0.0

    for order in range(1, n_max + 1):
        for t in range(n):
            f = 0.0
            for term, c in zip(model.terms, model.coef, strict=True):
                p, q = len(term.y_lags), len(term.u_lags)
                if p == 1 and q == 0:
                    continue  # the AR part: left-hand side of Eq. 8
                weight = c * np.prod([at(u, t - m) for m in term.u_lags])
                if p == 0:
                    f += weight if order == q else 0.0
                    continue
                for parts in itertools.product(range(1, order + 1), repeat=p):
                    if sum(parts) != order - q:
                        continue
                    f += weight * np.prod([at(ys[i], t - lag)
                                           for i, lag in zip(parts, term.y_lags, strict=True)])
            ys[order, t] = f + sum(a * at(ys[order], t - 1 - k) for k, a in enumerate(ar))
    return list(ys[1:])


@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_gales_equal_the_sample_by_sample_definition(seed):
    # every term class: AR, linear and pure input, pure output of degrees 2-4, cross terms
    # with p = 1..3 output and q = 1..2 input factors, repeated lags, lags beyond the AR part
    terms = [Term((1,)), Term((2,)), Term((), (1,)), Term((), (3,)), Term((), (1, 2)),
             Term((1, 1)), Term((1, 3)), Term((1, 2, 4)), Term((1, 1, 2, 3)),
             Term((2,), (1,)), Term((1, 1), (2,)), Term((1, 2, 2), (1,)), Term((4,), (1, 1))]
    rng = np.random.default_rng(seed)
    coef = [1.1, -0.45, 1.0, 0.3, 0.2, *rng.uniform(-0.3, 0.3, len(terms) - 5)]
    model = NarxModel(terms, coef, fs=1.0)
    u = np.r_[rng.uniform(-1, 1, 60), np.zeros(40)]  # the input ends: the support cut-off
    fast = gales(model, u, 5)
    slow = _direct(model, u, 5)
    for n, (a, b) in enumerate(zip(fast, slow, strict=True), start=1):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14 * np.max(np.abs(b)),
                                   err_msg=f"order {n}")
        assert np.any(b), f"order {n} should be non-zero for this model"
