"""Does the Volterra series of a model converge at a given excitation amplitude?

The GALE orders of a model are homogeneous in the input: for the excitation ``a u*``
the n-th order output is ``a^n y_n``, so the NOFRFs ``G_n`` do not depend on ``a`` but
whether ``sum_n a^n y_n`` describes the model's response does. This module rescales a
result computed at one amplitude to another and checks it there, two ways: the growth
rate of the orders (up to the plan's ``check_orders``) and the direct simulation of the
model against the sum of the NOFRF orders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolwatch._errors import DataError
from toolwatch.narx import NarxModel
from toolwatch.nofrf._nofrf import NofrfResult, _convergence_ratios

__all__ = ["VolterraCheck", "volterra_check"]


@dataclass(frozen=True)
class VolterraCheck:
    """Convergence of one model's Volterra series at one excitation amplitude.

    Attributes
    ----------
    scale : float
        Factor ``a`` applied to the result's excitation ``u*``.
    ratios : ndarray, shape (K - 1,)
        The growth rate per order (:attr:`NofrfResult.convergence_ratios`) at ``a u*``:
        ``a`` times the ratios at ``u*``.
    ratio : float
        Their maximum: below 1, every term of ``sum a^n y_n`` up to order ``K`` is smaller
        than the one before.
    residual : float
        ``||y - sum_{n<=N} a^n y_n|| / ||y||`` with ``y`` the model's own free-run
        response to ``a u*`` (:meth:`NarxModel.simulate` over the padded record): how much
        of the response the NOFRF orders miss; ``inf`` when the simulation diverges.
    orders, check_orders : int
        ``N`` (orders summed) and ``K`` (orders in the ratio).
    """

    scale: float
    ratios: np.ndarray
    ratio: float
    residual: float
    orders: int
    check_orders: int

    @property
    def converges(self) -> bool:
        return bool(self.ratio < 1.0)


def volterra_check(model: NarxModel, result: NofrfResult, scale: float = 1.0) -> VolterraCheck:
    """Check the Volterra series of ``model`` at the excitation ``scale * u*``.

    Parameters
    ----------
    model : NarxModel
        The model ``result`` was computed for.
    result : NofrfResult
        Its NOFRFs at the excitation ``u*`` (with ``norms`` up to the check order).
    scale : float
        Amplitude factor ``a > 0`` of the excitation to check at.

    Returns
    -------
    VolterraCheck

    Notes
    -----
    Eq. 8-9 make ``y_n`` a sum of products of exactly ``n`` input samples, so the orders
    at ``a u*`` are ``a^n y_n`` and the rate per order ``||y_{n+1}|| / ||y_n||`` gains one
    factor ``a``. The residual compares the model's response to ``a u*`` with the
    truncated series ``sum_{n<=N} a^n y_n``: for a convergent series the missing part is
    of order ``a^(N+1)`` and the relative residual falls as ``a^N``; where it is of
    order 1 the NOFRFs describe a regime the model is not in.
    """
    a = float(scale)
    if not (math.isfinite(a) and a > 0):
        raise DataError(f"the excitation scale must be a positive number, got {scale!r}")
    norms = np.asarray(result.norms, dtype=float)
    if norms.size == 0:
        norms = np.array([_norm(o.y_n) for o in result.orders])
    ratios, _ = _convergence_ratios(norms)
    ratios = a * ratios
    u = a * result.excitation.padded()
    total = np.zeros_like(u)
    for o in result.orders:
        total += a ** o.order * o.y_n
    with np.errstate(over="ignore", invalid="ignore"):
        y = model.simulate(u)
        ref = _norm(y)
        miss = _norm(y - total)
    if not (math.isfinite(ref) and math.isfinite(miss)):
        residual = math.inf
    elif ref == 0.0:
        residual = 0.0 if miss == 0.0 else math.inf
    else:
        residual = miss / ref
    return VolterraCheck(scale=a, ratios=ratios,
                         ratio=float(ratios.max()) if ratios.size else 0.0,
                         residual=residual, orders=len(result.orders),
                         check_orders=int(norms.size))


def _norm(x: np.ndarray) -> float:
    """``||x||_2`` without a BLAS call: a multi-threaded BLAS spends milliseconds of CPU
    waking its threads for one 10 000-sample dot product (``inf`` or ``nan`` propagate)."""
    return float(np.sqrt(np.einsum("i,i->", x, x)))
