"""Wear curves against the paper's measured flank wear (Sec. III.A, Table II)."""

from __future__ import annotations

import numpy as np
import pytest

from toolwatch._errors import ToolwatchError
from toolwatch.simulate import wear_curve

PAPER_FINAL = {1: 395.3, 2: 421.1, 3: 489.9}


@pytest.mark.parametrize("tool", [1, 2, 3])
def test_wear_crosses_300_um_in_layer_5_and_ends_as_measured(tool):
    vb = wear_curve(tool, np.arange(37))
    first = int(np.argmax(vb >= 300.0))  # rounds completed when VB first >= 300 um
    layer = (first - 1) // 6 + 1
    assert layer == 5
    assert 390.0 <= vb[-1] <= 490.0
    assert vb[-1] == pytest.approx(PAPER_FINAL[tool], rel=0.01)


def test_three_stages():
    for tool in (1, 2, 3, 4, 5):
        vb = wear_curve(tool, np.arange(37))
        rate = np.diff(vb)
        assert np.all(rate > 0)
        assert rate[0] > 2 * rate[10]  # break-in faster than steady wear
        assert rate[-1] > 1.4 * rate[10]  # accelerated wear at the end of life
        assert np.ptp(rate[8:18]) < 0.3 * np.mean(rate[8:18])  # steady stage


def test_tool_to_tool_spread_is_deterministic_by_seed():
    s = np.arange(37)
    finals = [wear_curve(t, s)[-1] for t in range(1, 7)]
    assert len({round(f, 3) for f in finals}) == 6
    np.testing.assert_array_equal(wear_curve(5, s, seed=3), wear_curve(5, s, seed=3))
    assert wear_curve(5, 36.0, seed=3) != wear_curve(5, 36.0, seed=4)
    # the paper's tools are the published ones whatever the seed
    assert wear_curve(2, 36.0, seed=9) == wear_curve(2, 36.0, seed=0)


def test_bad_wear_arguments():
    with pytest.raises(ToolwatchError, match="tool must be a positive integer"):
        wear_curve(0, 1.0)
    with pytest.raises(ToolwatchError, match="rounds must be finite and non-negative"):
        wear_curve(1, -1.0)


# (round cuts done, measured VB um) of the paper, typed in again from Table II and
# Sec. III.A: the alarm rounds of both feature sets and the final wear
MEASURED = {1: [(15, 208.95), (21, 268.95), (36, 395.3)],
            2: [(13, 237.42), (24, 285.52), (36, 421.1)],
            3: [(13, 242.93), (22, 271.01), (36, 489.9)]}
CROSSING = {1: 28, 2: 25, 3: 26}  # Table II: first round cut with VB >= 300 um


@pytest.mark.parametrize("tool", [1, 2, 3])
def test_fit_to_the_papers_measured_wear(tool):
    from toolwatch.simulate._wear import BREAK_IN_BOUNDS_UM, wear_parameters

    s = np.array([p[0] for p in MEASURED[tool]], dtype=float)
    vb = np.array([p[1] for p in MEASURED[tool]])
    resid = wear_curve(tool, s) - vb
    assert np.max(np.abs(resid)) < 15.0  # docs/simulator.md lists every residual
    # the fit is the least-squares one: solved again here, by normal equations on the
    # free parameters (break-in fixed where the fit put it on its bound)
    pts = np.vstack([np.c_[s, vb], [CROSSING[tool] - 0.5, 300.0]])
    cols = np.stack([1 - np.exp(-pts[:, 0] / 1.5), pts[:, 0], (pts[:, 0] / 36) ** 6], axis=1)
    vb_b, rate, accel = wear_parameters(tool)
    if np.isclose(BREAK_IN_BOUNDS_UM, vb_b, rtol=1e-9).any():
        coef, *_ = np.linalg.lstsq(cols[:, 1:], pts[:, 1] - vb_b * cols[:, 0], rcond=None)
        np.testing.assert_allclose([rate, accel], coef, rtol=1e-6)
    else:
        coef, *_ = np.linalg.lstsq(cols, pts[:, 1], rcond=None)
        np.testing.assert_allclose([vb_b, rate, accel], coef, rtol=1e-6)
    # 300 um is crossed in layer 5, within one round cut of the paper's crossing
    first = int(np.argmax(wear_curve(tool, np.arange(37.0)) >= 300.0))
    assert abs(first - CROSSING[tool]) <= 1 and (first - 1) // 6 + 1 == 5
