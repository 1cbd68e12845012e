"""The numerical core of the wear estimate: input checks, per-life sums, the
principal-component ridge fit from them, and the CV+ interval's weighted quantiles.

Every fit works from per-life sums (count, ΣU, ΣUᵀU, Σy, ΣUᵀy of globally standardised
features ``U``), so the fold models of the interval and the nested leave-one-life-out cost
one p x p eigendecomposition each, not a pass over the data. The estimator built on them
is :class:`toolwatch.monitor._wear.WearEstimator`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from toolwatch._errors import DataError


class UnboundedIntervalWarning(UserWarning):
    """Too few training lives for a finite interval at the coverage asked."""


# ---------------------------------------------------------------------- input checks
def check_features(X: object, name: str = "X") -> np.ndarray:
    """A finite 2-D float matrix, or a one-line :class:`DataError`."""
    try:
        a = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name} must be a numeric matrix (samples x features): {exc}") from None
    if a.ndim != 2:
        raise DataError(f"{name} must be 2-D (samples x features), got shape {a.shape}; "
                        "reshape one sample with x.reshape(1, -1)")
    bad = ~np.isfinite(a)
    if bad.any():
        rows = np.flatnonzero(bad.any(axis=1))
        raise DataError(f"{name} has NaN or infinite values in {rows.size} rows (first: row "
                        f"{int(rows[0])}); drop or re-extract those segments")
    return a


def check_wear(vb: object, n: int, name: str = "vb") -> np.ndarray:
    """Measured flank wear, one finite non-negative value (µm) per row."""
    try:
        a = np.asarray(vb, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name} must be numbers (µm): {exc}") from None
    if a.size != n:
        raise DataError(f"{name} has {a.size} values but X has {n} rows; give one VB per row")
    missing = ~np.isfinite(a)
    if missing.any():
        raise DataError(f"{name} is missing (NaN) or infinite in {int(missing.sum())} of {n} "
                        f"rows (first: row {int(np.flatnonzero(missing)[0])}); train only on "
                        "segments with measured wear")
    if (a < 0).any():
        raise DataError(f"{name} has negative wear (min {a.min():g} µm); VB is >= 0")
    return a


def check_lives(groups: object, n: int, need: int = 2) -> tuple[np.ndarray, list[Any]]:
    """Integer codes of each row's life, and the life labels in order of first appearance."""
    if groups is None:
        raise DataError("groups (the tool life of each row) are needed: the interval's folds "
                        "are lives, e.g. fit(X, vb, groups=table['tool'])")
    g = np.asarray(groups, dtype=object).reshape(-1)
    if g.size != n:
        raise DataError(f"groups has {g.size} labels but X has {n} rows; give one life per row")
    labels: list[Any] = []
    index: dict[Any, int] = {}
    codes = np.empty(n, dtype=np.int64)
    for i, v in enumerate(g):
        key = _plain(v)
        if key is None:
            raise DataError(f"groups has a missing life label at row {i}; label every row")
        if key not in index:
            index[key] = len(labels)
            labels.append(key)
        codes[i] = index[key]
    if len(labels) < need:
        raise DataError(f"the wear data hold {len(labels)} tool life(s) ({labels}); the "
                        f"interval's folds are lives, so at least {need} are needed")
    return codes, labels


def _plain(v: Any) -> Any:
    """A JSON-native life label (int, float or str), None for a missing one."""
    if v is None:
        return None
    if isinstance(v, float | np.floating):
        return None if np.isnan(v) else (int(v) if float(v).is_integer() else float(v))
    if isinstance(v, bool | np.bool_):
        return int(v)
    if isinstance(v, int | np.integer):
        return int(v)
    s = str(v)
    return None if s in ("<NA>", "nan") else s


def _transform(X: np.ndarray, log: bool, names: list[str] | None = None) -> np.ndarray:
    if not log:
        return X
    bad = X <= 0
    if bad.any():
        col = int(np.flatnonzero(bad.any(axis=0))[0])
        what = names[col] if names is not None and col < len(names) else f"column {col}"
        raise DataError(f"log features need positive values; X has {int(bad.sum())} values "
                        f"<= 0 (first in {what}); use log=False or drop those segments")
    return np.log10(X)


# ---------------------------------------------------------------------- the regression
@dataclass(frozen=True)
class LinearFit:
    """One principal-component ridge fit, in the coordinates of the (log-)features ``T``.

    ``predict(T) = T @ coef + intercept``; ``mean``, ``scale``, ``components`` and
    ``explained_variance`` are the standardisation and PCA it was fitted with.
    """

    coef: np.ndarray
    intercept: float
    mean: np.ndarray
    scale: np.ndarray
    components: np.ndarray
    explained_variance: np.ndarray

    def predict(self, T: np.ndarray) -> np.ndarray:
        return T @ self.coef + self.intercept


class LifeSums:
    """Per-life sums of the globally standardised features and the wear.

    ``U = (T - g) / h`` with ``g``, ``h`` the mean and standard deviation of all rows
    (a shift and scale only, so that the sums below do not cancel); per life ``k``:
    ``n_k``, ``ΣU``, ``ΣUᵀU``, ``Σy``, ``ΣUᵀy``.
    """

    def __init__(self, T: np.ndarray, y: np.ndarray, codes: np.ndarray, n_lives: int) -> None:
        self.g = T.mean(axis=0)
        h = T.std(axis=0)
        self.h = np.where(h > 0, h, 1.0)
        p = T.shape[1]
        self.n = np.zeros(n_lives)
        self.su = np.zeros((n_lives, p))
        self.suu = np.zeros((n_lives, p, p))
        self.sy = np.zeros(n_lives)
        self.suy = np.zeros((n_lives, p))
        self.rows = [np.flatnonzero(codes == k) for k in range(n_lives)]
        for k, idx in enumerate(self.rows):
            U = (T[idx] - self.g) / self.h
            self.n[k] = idx.size
            self.su[k] = U.sum(axis=0)
            self.suu[k] = U.T @ U
            self.sy[k] = y[idx].sum()
            self.suy[k] = U.T @ y[idx]
        self.total = (self.n.sum(), self.su.sum(axis=0), self.suu.sum(axis=0),
                      self.sy.sum(), self.suy.sum(axis=0))

    def without(self, *lives: int) -> tuple[Any, ...]:
        """The sums over every life but ``lives``."""
        n, su, suu, sy, suy = self.total
        for k in lives:
            n, su, suu = n - self.n[k], su - self.su[k], suu - self.suu[k]
            sy, suy = sy - self.sy[k], suy - self.suy[k]
        return n, su, suu, sy, suy

    def fit(self, sums: tuple[Any, ...], n_components: float | int, alpha: float) -> LinearFit:
        """Principal-component ridge regression from the sums (see :class:`WearEstimator`)."""
        n, su, suu, sy, suy = sums
        if n < 3:
            raise DataError(f"a wear fit needs at least 3 rows with measured wear, got {int(n)}")
        mu = su / n
        cov = (suu - n * np.outer(mu, mu)) / (n - 1)
        s = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        s = np.where(s > 1e-12 * max(1.0, float(s.max(initial=0.0))), s, 1.0)
        corr = cov / np.outer(s, s)
        eigval, eigvec = np.linalg.eigh(corr)
        order = np.argsort(eigval)[::-1]
        eigval = np.clip(eigval[order], 0.0, None)
        eigvec = eigvec[:, order]
        q = n_kept(eigval, n_components)
        V = eigvec[:, :q]
        ybar = sy / n
        zy = V.T @ ((suy - n * mu * ybar) / s)          # Zᵀ(y - ȳ)
        denom = (n - 1) * eigval[:q] + alpha            # ZᵀZ + αI = (n-1)Λ + αI
        c = np.divide(zy, denom, out=np.zeros(q), where=denom > 0)
        beta_u = (V @ c) / s
        coef = beta_u / self.h
        intercept = float(ybar - (self.g / self.h + mu) @ beta_u)
        return LinearFit(coef, intercept, self.g + self.h * mu, self.h * s, V, eigval[:q])


def n_kept(eigval: np.ndarray, n_components: float | int) -> int:
    """Components kept: a count, or the smallest number reaching a variance fraction."""
    r = eigval.size
    if isinstance(n_components, int | np.integer) and not isinstance(n_components, bool):
        return int(min(n_components, r))
    total = float(eigval.sum())
    if total <= 0:
        raise DataError("every feature is constant in the wear training rows; nothing to "
                        "regress VB on")
    cum = np.cumsum(eigval) / total
    return min(int(np.searchsorted(cum, float(n_components) - 1e-12)) + 1, r)


# ---------------------------------------------------------------------- the interval
def conformal_upper(mu: np.ndarray, residuals: list[np.ndarray], weights: np.ndarray,
                    level: float) -> np.ndarray:
    """Smallest ``t`` with ``Σ_k w_k #{j: μ_k + R_kj <= t} >= level``, per row of ``mu``.

    ``mu`` (m, K) are the fold models' predictions, ``residuals[k]`` the sorted
    out-of-fold absolute residuals of fold ``k`` and ``weights[k]`` the weight of each of
    them; the mass left over (``1 - Σ w_k n_k``) sits at ``+∞``. Found by bisection on
    ``t`` and then snapped to the candidate ``μ_k + R_kj`` it converged to, so the answer
    is one of the candidates (exact to the bisection's 1e-12 relative tolerance).
    """
    m, K = mu.shape
    counts = np.array([r.size for r in residuals], dtype=float)
    if float(weights @ counts) < level - 1e-12:
        return np.full(m, np.inf)
    rmin = np.array([r[0] for r in residuals])
    rmax = np.array([r[-1] for r in residuals])
    lo = (mu + rmin).min(axis=1)
    lo = lo - 1e-9 * (1.0 + np.abs(lo))
    hi = (mu + rmax).max(axis=1)
    tol = 1e-12 * (1.0 + np.abs(hi) + np.abs(lo))

    def mass(t: np.ndarray) -> np.ndarray:
        out = np.zeros(m)
        for k in range(K):
            out += weights[k] * np.searchsorted(residuals[k], t - mu[:, k], side="right")
        return out

    for _ in range(200):
        if not (hi - lo > tol).any():
            break
        mid = 0.5 * (lo + hi)
        ok = mass(mid) >= level - 1e-12
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
    best = np.full(m, -np.inf)
    for k in range(K):  # the largest candidate <= hi: the step the bisection found
        j = np.searchsorted(residuals[k], hi - mu[:, k], side="right") - 1
        cand = mu[:, k] + residuals[k][np.clip(j, 0, None)]
        best = np.where(j >= 0, np.maximum(best, cand), best)
    return np.where(np.isfinite(best), best, hi)


def cv_plus(mu: np.ndarray, residuals: list[np.ndarray], weights: np.ndarray,
            coverage: float) -> tuple[np.ndarray, np.ndarray]:
    """The CV+ interval ``[q⁻_α{μ_k(x) - R_i}, q⁺_α{μ_k(x) + R_i}]`` (Barber et al., Eq. 9)."""
    level = coverage
    hi = conformal_upper(mu, residuals, weights, level)
    lo = -conformal_upper(-mu, residuals, weights, level)
    return lo, hi


def fold_weights(counts: np.ndarray, weighting: str) -> np.ndarray:
    """Weight of each out-of-fold residual of each life: ``1/((K+1) n_k)`` or ``1/(n+1)``."""
    if weighting == "life":
        return 1.0 / ((counts.size + 1) * counts)
    return np.full(counts.size, 1.0 / (counts.sum() + 1))


def check_coverage(coverage: object) -> float:
    """A coverage in (0, 1)."""
    if not (_number(coverage) and 0.0 < float(coverage) < 1.0):  # type: ignore[arg-type]
        raise DataError(f"coverage must be in (0, 1), e.g. 0.9, got {coverage!r}")
    return float(coverage)  # type: ignore[arg-type]


def _number(x: object) -> bool:
    return isinstance(x, int | float | np.number) and not isinstance(x, bool)
