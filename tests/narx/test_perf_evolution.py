"""The λ search's differential evolution against SciPy's (same steps, same random draws)."""

import math
import warnings

import numpy as np
import pytest
from scipy import optimize

from toolwatch.narx._evolution import evolve_1d


def _scipy(func, bounds, init, seed, maxiter, tol):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return optimize.differential_evolution(
            lambda X: func(np.asarray(X, dtype=float).reshape(-1)), [bounds], seed=seed,
            maxiter=maxiter, tol=tol, polish=False, vectorized=True, updating="deferred",
            init=np.asarray(init)[:, None])


OBJECTIVES = {
    # multimodal, flat, a plateau of equal values, a step (ties), a narrow well at an end
    "rastrigin": lambda x: x**2 + 3 * (1 - np.cos(2 * np.pi * x)),
    "flat": lambda x: 1e-3 * (x - 0.3) ** 2 + 1.0,
    "plateau": lambda x: np.where(np.abs(x) < 2, 5.0, 5.0 + np.abs(x)),
    "step": lambda x: np.floor(x),
    "well": lambda x: -np.exp(-((x - 9.9) ** 2) / 1e-3),
}


@pytest.mark.parametrize("name", sorted(OBJECTIVES))
@pytest.mark.parametrize(("seed", "size", "maxiter", "tol"),
                         [(0, 20, 2, 1e-2), (1, 5, 6, 1e-2), (7, 12, 30, 0.0), (3, 20, 50, 1e-8)])
def test_same_result_as_scipy_differential_evolution(name, seed, size, maxiter, tol):
    func = OBJECTIVES[name]
    bounds = (-4.0, 10.0)
    init = np.linspace(*bounds, size)
    calls = []

    def counted(x):
        calls.append(x.copy())
        return func(x)

    ours = evolve_1d(counted, bounds, init, seed=seed, maxiter=maxiter, tol=tol)
    ours_calls, calls[:] = list(calls), []
    ref = _scipy(counted, bounds, init, seed, maxiter, tol)
    assert ours.x == float(ref.x[0])
    assert ours.fun == float(ref.fun)
    assert len(ours_calls) == len(calls) == ours.calls
    for a, b in zip(ours_calls, calls, strict=True):  # every population, in order
        np.testing.assert_array_equal(a, b)
    assert ours.generations == ref.nit


def test_a_start_outside_the_bounds_is_clipped_and_a_small_population_refused():
    res = evolve_1d(lambda x: (x - 1) ** 2, (0.0, 2.0), np.array([-5, 0.5, 1, 1.5, 9.0]),
                    seed=0, maxiter=5, tol=0.0)
    ref = _scipy(lambda x: (x - 1) ** 2, (0.0, 2.0), [-5, 0.5, 1, 1.5, 9.0], 0, 5, 0.0)
    assert res.x == float(ref.x[0]) and math.isclose(res.x, 1.0, abs_tol=0.2)
    with pytest.raises(ValueError, match="at least 5 members"):
        evolve_1d(lambda x: x, (0.0, 1.0), np.zeros(4), seed=0, maxiter=1, tol=0.0)
