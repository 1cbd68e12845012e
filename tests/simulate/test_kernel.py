"""Modal integration against analytic responses; the coupled cut against the rigid model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolwatch.simulate import MillingConfig, Mode, static_forces
from toolwatch.simulate._forces import edge_loads, process_damping
from toolwatch.simulate._kernel import discretise_modes, integrate_cut


def test_exact_discretisation_matches_analytic_free_and_step_response():
    mode = Mode(fn=500.0, zeta=0.03, k=2.0e7, sensor=1.0)
    dt = 1 / 51200
    d = discretise_modes((mode,), dt)[0]
    phi, gam = d[:4].reshape(2, 2), d[4:6]
    wn = 2 * math.pi * 500.0
    wd = wn * math.sqrt(1 - 0.03**2)
    n = 2000
    t = np.arange(n) * dt
    # free response from q0 = 1e-6, v0 = 0 (analytic damped oscillator)
    s = np.array([1e-6, 0.0])
    q = np.empty(n)
    for k in range(n):
        q[k] = s[0]
        s = phi @ s
    ref = 1e-6 * np.exp(-0.03 * wn * t) * (np.cos(wd * t) + 0.03 * wn / wd * np.sin(wd * t))
    np.testing.assert_allclose(q, ref, atol=1e-12)
    # a constant force settles at F / k
    s = np.zeros(2)
    for _ in range(40000):
        s = phi @ s + gam * 100.0
    assert s[0] == pytest.approx(100.0 / 2.0e7, rel=1e-6)


def _run(cfg, vb, seconds, stiff=1.0):
    fs = cfg.fs
    n = int(seconds * fs)
    dt = 1 / fs
    st, ex = cfg.immersion_angles()
    kb = 2 * math.tan(math.radians(cfg.helix_deg)) / cfg.diameter_mm

    def scaled(modes):
        return tuple(Mode(m.fn * math.sqrt(stiff), m.zeta, m.k * stiff, m.sensor)
                     for m in modes)

    tool = np.stack([discretise_modes(scaled(cfg.tool_modes), dt),
                     discretise_modes(scaled(cfg.tool_modes_y), dt)])
    work = np.stack([discretise_modes(scaled(cfg.work_modes), dt),
                     discretise_modes(scaled(cfg.work_modes_y), dt)])
    kte, kre = edge_loads(cfg, vb)
    acc = np.zeros((n, 4))
    force = np.zeros((n, 2))
    integrate_cut(n, dt, 0.0, np.full(n, 2 * math.pi * cfg.rpm / 60), cfg.flutes, st, ex,
                  kb, kb * cfg.axial_depth_mm, cfg.feed_mm_min / 60, np.zeros(cfg.flutes),
                  cfg.ktc, cfg.krc, kte, kre, process_damping(cfg, vb), cfg.pd_friction,
                  tool, np.ones((2, 3)), work, np.ones((2, 3)), np.array([-1.0, 1.0, 1.0]),
                  np.zeros(2), np.zeros((n, 4)), acc, force)
    return force, acc


def test_nearly_rigid_structure_gives_the_static_force_model():
    cfg = MillingConfig()
    force, _ = _run(cfg, 150.0, 0.2, stiff=1e4)
    per = cfg.fs / cfg.tooth_passing_hz
    theta = (np.arange(len(force)) * 2 * math.pi * cfg.rpm / 60 / cfg.fs) % (math.pi / 2)
    ref = static_forces(cfg, 150.0, n_angles=720)
    idx = np.rint(theta / (math.pi / 2) * 720).astype(int) % 720
    tail = slice(int(5 * per), None)
    np.testing.assert_allclose(force[tail], ref[idx[tail]], atol=0.02 * np.abs(ref).max())


def test_paper_cut_is_stable_and_a_deep_cut_chatters():
    cfg = MillingConfig()
    static_peak = np.hypot(*static_forces(cfg, 0.0).T).max()
    force, _ = _run(cfg, 0.0, 0.4)
    peak = np.hypot(*force[len(force) // 2:].T).max()
    assert peak < 1.5 * static_peak  # forced vibration only: the paper's production cut
    deep = cfg.replace(axial_depth_mm=40.0)
    force, _ = _run(deep, 0.0, 0.4)
    deep_static = np.hypot(*static_forces(deep, 0.0).T).max()
    assert np.hypot(*force[len(force) // 2:].T).max() > 2.0 * deep_static  # regeneration


def test_sos_filter_matches_scipy():
    from scipy import signal

    from toolwatch.simulate._kernel import sos_filter
    from toolwatch.simulate._sensors import sensor_sos

    x = np.random.default_rng(0).standard_normal(5000)
    for sos in (sensor_sos((1.0, 5000.0), 51200.0), signal.butter(4, 500.0, fs=51200.0,
                                                                   output="sos")):
        out = np.empty_like(x)
        sos_filter(sos, x, out)
        np.testing.assert_allclose(out, signal.sosfilt(sos, x), rtol=1e-9, atol=1e-12)


def test_sensor_response_is_flat_in_band_and_10_percent_up_at_the_band_edge():
    from scipy import signal

    from toolwatch.simulate._sensors import sensor_sos

    fs = 51200.0
    for band in ((1.0, 5000.0), (0.5, 3000.0)):
        f, h = signal.sosfreqz(sensor_sos(band, fs), worN=[band[0], 172.41, band[1]], fs=fs)
        assert abs(h[0]) == pytest.approx(0.9, abs=0.01)
        assert abs(h[1]) == pytest.approx(1.0, abs=0.01)
        assert abs(h[2]) == pytest.approx(1.1, abs=0.01)


def test_register_filters_equal_the_section_filter_bit_for_bit():
    """background_forces (one section per band) and sensor_output (two sections) run their
    recursions in registers; the values must be those of sos_filter's general loop."""
    import math

    from toolwatch.simulate import MillingConfig
    from toolwatch.simulate._experiment import _Plan
    from toolwatch.simulate._kernel import background_forces, sensor_output, sos_filter

    plan = _Plan.build(MillingConfig())
    assert plan.spindle_sos.shape[0] == 1 and plan.floor_sos.shape[0] == 1
    rng = np.random.default_rng(11)
    n = 5000
    white = rng.standard_normal((4, n))
    ext = np.empty((n, 4))
    background_forces(white, plan.spindle_sos, plan.floor_sos, 1.7, 2.3, 0.4,
                      2 * math.pi * 49.0, 0.3, 0.25, 1 / 51200, ext)
    want = np.empty((n, 4))
    tmp = np.empty(n)
    for i, (sos, gain) in enumerate(((plan.spindle_sos, 1.7), (plan.spindle_sos, 1.7),
                                     (plan.floor_sos, 2.3), (plan.floor_sos, 2.3))):
        sos_filter(sos, white[i], tmp)
        want[:, i] = gain * tmp
    dt = 1 / 51200
    pump = 0.4 * np.array([math.sin(2 * math.pi * 49.0 * (0.25 + k * dt) + 0.3)
                           for k in range(n)])
    want[:, 2] += pump
    want[:, 3] += pump
    np.testing.assert_array_equal(ext, want)
    # a two-section band takes the general route and gives the same as sos_filter
    two = np.vstack([plan.spindle_sos, plan.spindle_sos])
    background_forces(white, two, two, 1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1e-3, ext)
    sos_filter(two, white[0], tmp)
    np.testing.assert_array_equal(ext[:, 0], tmp)

    acc = rng.standard_normal((n, 4))
    for sos in plan.sensor_sos:
        assert sos.shape[0] == 2
        out = np.empty(n)
        sensor_output(acc, 2, 0.6, 0.8, sos, 0.01, out)
        a = (0.6 * acc[:, 2] + 0.8 * acc[:, 3]) * 0.01
        ref = np.empty(n)
        sos_filter(sos, a, ref)
        np.testing.assert_array_equal(out, ref)
    three = np.vstack([plan.sensor_sos[0], plan.spindle_sos])
    sensor_output(acc, 0, 1.0, 0.0, three, 1.0, out)
    sos_filter(three, acc[:, 0].copy(), ref)
    np.testing.assert_array_equal(out, ref)
