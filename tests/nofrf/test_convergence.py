"""The convergence check: two orders beyond the highest NOFRF, and at another amplitude,
against the model's own direct simulation and against NOFRFs recomputed at that amplitude."""

import warnings

import numpy as np
import pytest

from toolwatch._errors import DataError
from toolwatch.narx import NarxModel, Term
from toolwatch.nofrf import (
    EXTRA_CHECK_ORDERS,
    Excitation,
    NofrfConvergenceWarning,
    nofrf,
    volterra_check,
)

FS = 2560.0


def resonant_ar(radius: float, freq: float = 172.41) -> list[float]:
    theta = 2 * np.pi * freq / FS
    return [2 * radius * np.cos(theta), -radius**2]


def _quadratic_model(c=0.4):
    """y = a1 y(t-1) + a2 y(t-2) + u(t-1) + c y(t-1)^2: its rate per order grows with n."""
    a1, a2 = resonant_ar(0.9)
    return NarxModel([Term((1,)), Term((2,)), Term((), (1,)), Term((1, 1))],
                     [a1, a2, 1.0, c], fs=FS)


def test_check_covers_two_orders_beyond_the_highest_nofrf():
    model = _quadratic_model()
    small = nofrf(model, Excitation.paper(FS).scaled(1e-4), orders=3)
    assert EXTRA_CHECK_ORDERS == 2 and len(small.norms) == 5
    r = small.convergence_ratios
    assert len(r) == 4 and r[3] > 1.2 * r[1]  # the series' terms shrink more slowly upwards
    scale = 1.0 / np.sqrt(r[1] * r[3])  # orders 1-3 converge, order 5 over 4 does not
    ex = Excitation.paper(FS).scaled(1e-4 * scale)
    with warnings.catch_warnings():
        warnings.simplefilter("error", NofrfConvergenceWarning)
        old = nofrf(model, ex, orders=3, check_orders=3)  # yesterday's check: silent
    assert old.converges and len(old.convergence_ratios) == 2
    with pytest.warns(NofrfConvergenceWarning, match=r"\|\|y_4\|\| / \|\|y_3\|\||"
                                                     r"\|\|y_5\|\| / \|\|y_4\|\|"):
        new = nofrf(model, ex, orders=3)
    assert not new.converges and len(new.orders) == 3
    # the NOFRFs themselves do not change with the check
    for a, b in zip(old.orders, new.orders, strict=True):
        np.testing.assert_array_equal(a.G, b.G)


@pytest.mark.parametrize("scale", [0.3, 3.0])
def test_check_at_another_amplitude_equals_the_nofrfs_computed_there(scale):
    model = _quadratic_model(0.05)
    base = Excitation.paper(FS).scaled(1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        at_base = nofrf(model, base, orders=3)
        there = nofrf(model, base.scaled(scale), orders=3)
    check = volterra_check(model, at_base, scale)
    np.testing.assert_allclose(check.ratios, there.convergence_ratios, rtol=1e-9)
    # residual by direct simulation of the model at that amplitude, independently summed
    u = base.scaled(scale).padded()
    y = model.simulate(u)
    total = sum(o.y_n for o in there.orders)
    np.testing.assert_allclose(check.residual, np.linalg.norm(y - total) / np.linalg.norm(y),
                               rtol=1e-6)
    assert check.check_orders == 5 and check.orders == 3


def test_relative_residual_falls_as_the_amplitude_to_the_power_n():
    model = _quadratic_model(0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        res = nofrf(model, Excitation.paper(FS).scaled(1e-3), orders=3)
    r1 = volterra_check(model, res, 1.0).residual
    r2 = volterra_check(model, res, 0.1).residual
    assert 0 < r2 < r1 < 0.1
    # the missing order-4 term (a^4) over the response (a): a^3
    assert 10**2.5 < r1 / r2 < 10**3.5


def test_divergent_simulation_gives_infinite_residual_and_ratio_above_one():
    model = _quadratic_model(0.4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        res = nofrf(model, Excitation.paper(FS).scaled(1e-4), orders=3)
    check = volterra_check(model, res, 1e5)
    assert check.ratio > 1 and not check.converges and check.residual > 1


def test_bad_scale_and_check_orders_are_one_line_errors():
    model = _quadratic_model()
    res = nofrf(model, Excitation.paper(FS).scaled(1e-4), orders=2)
    with pytest.raises(DataError, match="excitation scale must be a positive number"):
        volterra_check(model, res, 0.0)
    with pytest.raises(DataError, match="check_orders must be >= orders"):
        nofrf(model, Excitation.paper(FS), orders=3, check_orders=2)
