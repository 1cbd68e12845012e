"""The λ search against a brute-force 1001-point grid of the same objective, computed apart.

The objective of :func:`toolwatch.narx.search_lambda` (held-out free-run NMSE plus the
stability and boundedness penalties) is evaluated here by an independent route at every
point of a 1001-point grid of ``log10(λ / σ_max²)``: ridge by least squares on the
augmented system ``[W; √λ I] α = [y; 0]``, the AR poles by ``np.roots``
(``NarxModel.stability_margin``), the free run by ``NarxModel.simulate``. The searched λ
must come within the stated tolerance of the grid's best value (docs/performance.md).
"""

import math

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from toolwatch.narx import NarxModel, identify

FS = 2560.0
LAM_BOUNDS = (1e-12, 1e-2)


def _segment(seed: int, n: int = 2560) -> tuple[np.ndarray, np.ndarray]:
    """Milling-like: tooth passing frequency and harmonics, a resonance, a polynomial."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    u = sum(a * np.sin(2 * np.pi * k * 172.41 * t + rng.uniform(0, 2 * np.pi))
            for k, a in ((1, 1.0), (2, 0.4), (3, 0.2)))
    u = u + 0.3 * rng.standard_normal(n)
    r, th = 0.9, 2 * np.pi * 600.0 / FS
    lin = np.zeros(n)
    for i in range(n):
        lin[i] = (0.5 * u[i] + (2 * r * np.cos(th) * lin[i - 1] if i else 0.0)
                  - (r * r * lin[i - 2] if i > 1 else 0.0))
    y = lin + 0.15 * lin**2 + 0.05 * lin**3 + 0.02 * rng.standard_normal(n)
    return u, y


def _objective(model: NarxModel, lam: float, W, target, u_val, y_val, lag, min_margin=1e-3):
    k = W.shape[1]
    aug = np.vstack((W, math.sqrt(lam) * np.eye(k)))
    coef = np.linalg.lstsq(aug, np.r_[target, np.zeros(k)], rcond=None)[0]
    trial = NarxModel(model.terms, coef, fs=model.fs)
    margin = trial.stability_margin
    with np.errstate(all="ignore"):
        sim = trial.simulate(u_val, y0=y_val[:lag])[lag:]
    scored = y_val[lag:]
    bounded = bool(np.all(np.abs(sim) <= 10.0 * np.max(np.abs(y_val))))
    nmse = (float(np.sum((sim - scored) ** 2) / np.sum((scored - scored.mean()) ** 2))
            if bounded else math.inf)
    infeasible = margin < min_margin or not bounded
    penalty = (10.0 + 100.0 * max(0.0, min_margin - margin) + (0.0 if bounded else 10.0)
               if infeasible else 0.0)
    return min(nmse, 10.0) + penalty


@pytest.mark.slow
def test_searched_lambda_is_within_tolerance_of_the_1001_point_grid():
    with threadpool_limits(limits=1):  # 4000 small least-squares solves: no BLAS threads
        gaps = np.array([_gap(seed) for seed in range(4)])
    assert np.all(gaps <= 0.05), gaps
    assert np.median(gaps) <= 0.01, gaps


def _gap(seed: int) -> float:
    """(J(searched λ) - min over the grid) / min over the grid, J by the route above."""
    u, y = _segment(seed)
    model = identify(u, y, fs=FS)
    lag = max(model.ny, model.nu)
    n_est = len(y) - int(round(0.2 * len(y)))
    u_est, y_est = u[:n_est], y[:n_est]
    W = np.column_stack([t.values(u_est, y_est) for t in model.terms])[lag:]
    target = y_est[lag:]
    u_val, y_val = u[n_est - lag:], y[n_est - lag:]
    smax2 = np.linalg.svd(W, compute_uv=False)[0] ** 2
    grid = 10.0 ** np.linspace(*np.log10(LAM_BOUNDS), 1001) * smax2
    best = min(_objective(model, lam, W, target, u_val, y_val, lag) for lam in grid)
    found = _objective(model, model.lam, W, target, u_val, y_val, lag)
    assert found < 10.0, "the searched λ must be feasible (stable, bounded)"
    assert math.isclose(found, model.extra["lambda_search"]["objective"], rel_tol=1e-6)
    return (found - best) / best
