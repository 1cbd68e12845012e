"""Spindle bearings, the warm-up over a shift, sensor drift and the break-in marks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, special

from toolwatch.simulate import MillingConfig, round_conditions, simulate_round, spindle_rise
from toolwatch.simulate._bearing import (
    bearing_excess_table,
    bearing_load,
    bearing_stiffness,
    preload_approach,
    thermal_approach,
)
from toolwatch.simulate._structure import build_structure

CFG = MillingConfig()


def test_bearing_law_without_preload_is_the_closed_form_stribeck_integral():
    # zero approach: balls over half the circle carry K (d cos a cos psi)^1.5, radial
    # component cos a cos psi: F = n Z K (d cos a)^1.5 cos a B(1/2, 7/4) / 2pi
    d = 4e-6
    alpha = math.radians(CFG.bearing_contact_deg)
    beta = special.beta(0.5, 1.75)  # integral of cos^(5/2) over (-pi/2, pi/2)
    closed = (CFG.bearing_count * CFG.bearing_balls * CFG.bearing_hertz_n_m15
              * (d * math.cos(alpha)) ** 1.5 * math.cos(alpha) * beta / (2 * math.pi))
    assert float(bearing_load(CFG, d, 0.0)) == pytest.approx(closed, rel=2e-3)


def test_bearing_stiffness_and_preload():
    a0 = preload_approach(CFG)
    alpha = math.radians(CFG.bearing_contact_deg)
    # the preload is carried by the balls' axial components: Z K a0^1.5 sin(alpha)
    assert CFG.bearing_balls * CFG.bearing_hertz_n_m15 * a0**1.5 * math.sin(alpha) == (
        pytest.approx(CFG.bearing_preload_n))
    h = 1e-9
    slope = float(bearing_load(CFG, h, a0) - bearing_load(CFG, -h, a0)) / (2 * h)
    assert bearing_stiffness(CFG, a0) == pytest.approx(slope, rel=1e-6)
    # all balls loaded up to delta cos(alpha) = a0: the law softens (tangent < secant)
    d = 0.8 * a0 / math.cos(alpha)
    tangent = float(bearing_load(CFG, d * 1.001, a0) - bearing_load(CFG, d * 0.999, a0)) / (
        0.002 * d)
    assert tangent < float(bearing_load(CFG, d, a0)) / d < bearing_stiffness(CFG, a0)
    step, table = bearing_excess_table(CFG, a0, 5000.0, n=501)
    loads = np.arange(table.size) * step
    # the tabulated excess deflection inverts the law
    back = bearing_load(CFG, loads / bearing_stiffness(CFG, a0) + table, a0)
    np.testing.assert_allclose(back, loads, rtol=1e-4, atol=1e-3)


def test_warm_up_follows_first_order_heating_and_cooling():
    tau, hot = CFG.spindle_warm_tau_s, CFG.spindle_warm_k

    def rhs(t, y):
        cycle = CFG.round_cut_s + CFG.spindle_stop_s
        running = (t % cycle) < CFG.round_cut_s
        return [((hot if running else 0.0) - y[0]) / tau]

    s = np.array([0.0, 0.5, 1.0, 5.25, 12.0, 35.9])
    cycle = CFG.round_cut_s + CFG.spindle_stop_s
    times = np.floor(s) * cycle + (s - np.floor(s)) * CFG.round_cut_s
    sol = integrate.solve_ivp(rhs, (0, times[-1]), [0.0], t_eval=times, max_step=5.0,
                              rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(spindle_rise(CFG, s), sol.y[0], atol=2e-3)
    rise = spindle_rise(CFG, np.arange(37.0))
    assert np.all(np.diff(rise) > 0) and rise[-1] < hot


def test_warm_bearings_stiffen_the_shaft_mode_as_the_series_law_says():
    ib = CFG.bearing_mode
    lever2 = CFG.bearing_lever**2
    cold = build_structure(CFG, 0.0)
    assert cold.tool_modes[ib].fn == pytest.approx(CFG.tool_modes[ib].fn)
    warm = build_structure(CFG, 15.0)
    a0 = preload_approach(CFG)
    extra = (CFG.bearing_expansion_per_k * CFG.bearing_pitch_mm * 1e-3 / 2
             * CFG.bearing_ring_dt_ratio * 15.0 * math.cos(math.radians(15.0)))
    assert thermal_approach(CFG, 15.0) == pytest.approx(extra)
    # k_b ~ sqrt(approach) (Hertz), in series with the rest of the mode
    kb0 = bearing_stiffness(CFG, a0)
    kb1 = kb0 * math.sqrt((a0 + extra) / a0)
    k = 1 / (1 / CFG.tool_modes[ib].k - lever2 / kb0 + lever2 / kb1)
    assert warm.tool_modes[ib].k == pytest.approx(k, rel=1e-9)
    assert warm.tool_modes[ib].fn == pytest.approx(
        CFG.tool_modes[ib].fn * math.sqrt(k / CFG.tool_modes[ib].k), rel=1e-9)
    assert warm.tool_modes[ib].fn > cold.tool_modes[ib].fn
    # the other modes do not move
    assert warm.tool_modes[0] == CFG.tool_modes[0]


def test_sensor_drift_is_a_slow_random_walk_of_the_stated_size():
    # log gain of the base sensor after n rounds: sigma sqrt(n) over seeds
    n_seeds = 300
    last = np.array([math.log(round_conditions(CFG, 3, 6, 6, snapshots=1, seed=s)
                              .sensor_gain[0, 1]) for s in range(n_seeds)])
    expected = CFG.sensor_drift_per_round * math.sqrt(3 * 36)
    assert np.std(last) == pytest.approx(expected, rel=0.15)
    # within a round only the spindle sensor's temperature moves it
    c = round_conditions(CFG, 1, 2, 3, snapshots=5)
    assert np.ptp(c.sensor_gain[:, 1]) == 0.0
    ratio = c.sensor_gain[:, 0] / c.sensor_gain[0, 0]
    tc = CFG.spindle_sensor_tc_per_k * CFG.housing_dt_ratio
    np.testing.assert_allclose(ratio, (1 + tc * c.spindle_rise_k) / (1 + tc * c.spindle_rise_k[0]))


def test_break_in_marks_and_round_metadata():
    first = round_conditions(CFG, 1, 1, 1, snapshots=4)
    assert first.break_in.all()
    assert not round_conditions(CFG, 1, 1, 6, snapshots=4).break_in.any()
    fifth = round_conditions(CFG, 1, 1, 5, snapshots=4)  # rounds 4-4.5 in, 4.5-5 out
    assert fifth.break_in.tolist() == [True, True, False, False]
    null = round_conditions(CFG.replace(wear_constant_um=100.0), 1, 1, 1, snapshots=4)
    assert not null.break_in.any()
    _, _, _, meta = simulate_round(CFG.replace(snapshot_s=0.05), 1, 1, 1, snapshots=2)
    assert meta["break_in"] is True and meta["snapshot_break_in"] == [True, True]
    assert meta["break_in_rounds"] == 4.5
    assert len(meta["spindle_rise_k"]) == len(meta["snapshot_vb_um"]) == 2
    assert len(meta["spindle_sensor_gain"]) == len(meta["base_sensor_gain"]) == 2
    assert meta["bearing_preload_n"] > CFG.bearing_preload_n  # warmer than cold
    assert meta["simulator_version"] >= 3


@pytest.mark.parametrize(("changes", "match"), [
    ({"bearing_preload_n": 0.0}, "bearing_preload_n must be a positive number"),
    ({"spindle_warm_tau_s": float("nan")}, "spindle_warm_tau_s must be a positive number"),
    ({"sensor_drift_per_round": -0.01}, "sensor_drift_per_round must be a non-negative"),
    ({"bearing_balls": 0}, "bearing_balls must be a positive integer"),
    ({"bearing_contact_deg": 90.0}, r"bearing_contact_deg must be in \(0, 90\)"),
    ({"bearing_lever": 0.5}, "bearing_lever .* must be at least 1"),
    ({"bearing_mode": 3}, r"bearing_mode must be None or a tool-mode index 0..2"),
    ({"bearing_mode": True}, "bearing_mode must be None or a tool-mode index"),
    ({"tool_modes_y": CFG.tool_modes[:2]}, "one y mode per x mode"),
])
def test_bad_structure_parameters(changes, match):
    from toolwatch._errors import ToolwatchError

    with pytest.raises(ToolwatchError, match=match):
        MillingConfig(**changes)


def test_bearings_softer_than_their_mode_are_refused():
    from toolwatch._errors import ToolwatchError

    with pytest.raises(ToolwatchError, match="the bearings alone .* are softer"):
        build_structure(MillingConfig(bearing_preload_n=1.0, bearing_lever=3.0))
