"""Wear paths between spindle and base at the tooth-passing harmonics (issue 12).

Every expected value here is derived in this file from the mechanism: the modes' analytic
receptances (continuous-time modal FRFs), the rigid-tool forces of ``static_forces`` and
an independent ball sum of the bearing law; the kernel's time integration is only what
is measured.

1. Direction of the resultant force: the wear land adds a radial load growing with VB,
   the x and y modes differ (``tool_modes_y``, ``work_modes_y``), so the base/spindle
   ratio ``H = Y/U = -(n . A_w F) / (n . A_t F)`` at ``k TPF`` depends on the force
   direction, i.e. on VB; process damping (growing with VB^2) changes the force
   harmonics on the flexible structure too, derived by harmonic balance.
2. Spindle bearings: the mean force moves the bearings' operating point; the
   nonlinearity index ``|H_bearing / H_linearised| - 1`` follows the tangent
   compliance of the Hertzian ball sum at the mean bearing load.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from toolwatch.simulate import MillingConfig
from toolwatch.simulate._experiment import SENSOR_AXIS
from toolwatch.simulate._forces import edge_loads, process_damping
from toolwatch.simulate._kernel import integrate_cut, tooth_force
from toolwatch.simulate._structure import build_structure, linear_config

HARMONICS = (1, 2, 3)
VBS = (100.0, 200.0, 300.0, 400.0)
RUN_IN_S = 0.4  # the cut is 20-25 % below its stability limit: slow transients
RECORD_S = 0.5


def _simulate(cfg, vb, linear_bearings=False):
    """Noise-free cut (no background, jitter, runout): sensor-axis accelerations, force."""
    fs = cfg.fs
    n = int((RUN_IN_S + RECORD_S) * fs)
    dt = 1 / fs
    st, ex = cfg.immersion_angles()
    kb = 2 * math.tan(math.radians(cfg.helix_deg)) / cfg.diameter_mm
    s = build_structure(cfg, 0.0, linear_bearings=linear_bearings)
    kte, kre = edge_loads(cfg, vb)
    acc = np.zeros((n, 4))
    force = np.zeros((n, 2))
    integrate_cut(n, dt, 0.0, np.full(n, 2 * math.pi * cfg.rpm / 60), cfg.flutes, st, ex,
                  kb, kb * cfg.axial_depth_mm, cfg.feed_mm_min / 60, np.zeros(cfg.flutes),
                  cfg.ktc, cfg.krc, kte, kre, process_damping(cfg, vb), cfg.pd_friction,
                  s.tool, s.tool_sensor, s.work, s.work_sensor, s.bearing, s.bearing_table,
                  np.zeros((n, 4)), acc, force)
    keep = slice(int(RUN_IN_S * fs), None)
    ax, ay = SENSOR_AXIS
    u = ax * acc[keep, 0] + ay * acc[keep, 1]
    y = ax * acc[keep, 2] + ay * acc[keep, 3]
    return u, y, force[keep]


@functools.lru_cache(maxsize=2)
def _fit_matrix(n, fs, tpf, n_fit):
    t = np.arange(n) / fs
    w = 2 * math.pi * tpf
    cols = [np.ones_like(t)]
    for k in range(1, n_fit + 1):
        cols += [np.cos(k * w * t), -np.sin(k * w * t)]
    return np.linalg.pinv(np.stack(cols, axis=1))


def _harmonics(x, cfg, orders=HARMONICS, n_fit=40):
    """Complex amplitudes X_k (x ~ Re sum X_k e^{j k w t}), least squares on k = 1..n_fit
    (the record is not a whole number of periods, so the others leak a little)."""
    coef = _fit_matrix(x.shape[0], cfg.fs, cfg.tooth_passing_hz, n_fit) @ x
    return np.array([coef[2 * k - 1] + 1j * coef[2 * k] for k in orders])


def _tooth_period_spectrum(fn, cfg, n_angles=720):
    """FFT over one tooth period of fn(theta) -> (..., 2) summed over the teeth."""
    pitch = 2 * math.pi / cfg.flutes
    thetas = np.linspace(0.0, pitch, n_angles, endpoint=False)
    return np.fft.fft(np.array([fn(t) for t in thetas]), axis=0) / n_angles


def _process_damping_matrix(cfg, vb):
    """M(theta): process-damping force on the tool per relative velocity (N s/mm per
    mm/s), columns vx, vy, from the force law ``tooth_force`` with no chip."""
    st, ex = cfg.immersion_angles()
    kb = 2 * math.tan(math.radians(cfg.helix_deg)) / cfg.diameter_mm
    c_pd = process_damping(cfg, vb)
    pitch = 2 * math.pi / cfg.flutes

    def m(theta):
        out = np.zeros((2, 2))
        for col, (px, py) in enumerate(((c_pd, 0.0), (0.0, c_pd))):
            for j in range(cfg.flutes):
                fx, fy, _ = tooth_force(theta + j * pitch, kb * cfg.axial_depth_mm, st, ex,
                                        kb, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, px, py,
                                        cfg.pd_friction)
                out[:, col] += (fx, fy)
        return out

    return m


def _receptance(modes, w):
    """Cutting-point displacement per force (m/N), sum of modes."""
    return sum(1 / (m.k - m.k / (2 * math.pi * m.fn) ** 2 * w**2
                    + 1j * w * 2 * m.zeta * m.k / (2 * math.pi * m.fn)) for m in modes)


def _dynamic_harmonics(cfg, vb, orders=HARMONICS, n_h=40):
    """Force harmonics F_k of the worn edge on the flexible structure (harmonic balance).

    At tooth-period harmonics the regenerative chip variation r(t - tau) - r(t) is zero;
    what the vibration adds is the process-damping force M(theta) v_rel, linear in the
    relative velocity with tooth-periodic coefficients. With
    ``v_rel,k = j w_k (Phi_t + Phi_w)(w_k) F_k`` the harmonics obey
    ``F_k - sum_m M_m j w_(k-m) Phi_rel(w_(k-m)) F_(k-m) = F_static,k`` (k = -n_h..n_h),
    one dense linear solve.
    """
    fs = _tooth_period_spectrum(lambda t: _static_at(cfg, vb, t), cfg)
    mm = _tooth_period_spectrum(_process_damping_matrix(cfg, vb), cfg)
    ks = np.arange(-n_h, n_h + 1)
    w0 = 2 * math.pi * cfg.tooth_passing_hz
    n = ks.size
    a = np.eye(2 * n, dtype=complex)
    for i, k in enumerate(ks):
        for j, q in enumerate(ks):  # F_q contributes to F_k through M_(k-q)
            m_kq = mm[(k - q) % mm.shape[0]]
            w = w0 * q
            phi = np.diag([_receptance(cfg.tool_modes, w) + _receptance(cfg.work_modes, w),
                           _receptance(cfg.tool_modes_y, w)
                           + _receptance(cfg.work_modes_y, w)]) * 1e3  # mm/N
            a[2 * i:2 * i + 2, 2 * j:2 * j + 2] -= m_kq @ (1j * w * phi)
    rhs = np.concatenate([fs[k % fs.shape[0]] for k in ks])
    f = np.linalg.solve(a, rhs).reshape(n, 2)
    # to the one-sided amplitudes of ``_harmonics``: X_k = 2 F_k
    return np.array([2 * f[n_h + k] for k in orders])


def _static_at(cfg, vb, theta):
    """Rigid-tool force (Fx, Fy) at spindle angle theta (the teeth summed)."""
    st, ex = cfg.immersion_angles()
    kb = 2 * math.tan(math.radians(cfg.helix_deg)) / cfg.diameter_mm
    kte, kre = edge_loads(cfg, vb)
    pitch = 2 * math.pi / cfg.flutes
    out = np.zeros(2)
    for j in range(cfg.flutes):
        fx, fy, _ = tooth_force(theta + j * pitch, kb * cfg.axial_depth_mm, st, ex, kb,
                                cfg.feed_per_tooth_mm, 0.0, 0.0, cfg.ktc, cfg.krc, kte, kre,
                                0.0, 0.0, cfg.pd_friction)
        out += (fx, fy)
    return out


def _accelerance(modes, w, compliance=None):
    """Sensor acceleration per force, sum of modes: -w^2 s / (k - m w^2 + j w c)."""
    out = 0.0
    for i, m in enumerate(modes):
        wn = 2 * math.pi * m.fn
        mass = m.k / wn**2
        c = 2 * m.zeta * math.sqrt(m.k * mass)
        k = m.k if compliance is None or i not in compliance else 1 / compliance[i]
        out = out + -w**2 * m.sensor / (k - mass * w**2 + 1j * w * c)
    return out


def _predicted_h(cfg, fk, orders=HARMONICS):
    """H = Y/U at k TPF for force harmonics fk (k, 2): -(n . A_w F) / (n . A_t F)."""
    n = np.array(SENSOR_AXIS)
    out = []
    for k, f in zip(orders, fk, strict=True):
        w = 2 * math.pi * cfg.tooth_passing_hz * k
        at = np.array([_accelerance(cfg.tool_modes, w), _accelerance(cfg.tool_modes_y, w)])
        aw = np.array([_accelerance(cfg.work_modes, w), _accelerance(cfg.work_modes_y, w)])
        out.append(-(n @ (aw * f)) / (n @ (at * f)))
    return np.array(out)


@pytest.fixture(scope="module")
def runs():
    """Default structure with linearised bearings (mechanism 1 alone), with the bearings,
    and the control with both mechanisms off, at VB = 100..400 um."""
    cfg = MillingConfig()
    out = {}
    for vb in VBS:
        u, y, f = _simulate(cfg, vb, linear_bearings=True)
        ub, yb, fb = _simulate(cfg, vb)
        uc, yc, _ = _simulate(linear_config(cfg), vb)
        out[vb] = {
            "h_lin": _harmonics(y, cfg) / _harmonics(u, cfg),
            "f_lin": np.stack([_harmonics(f[:, 0], cfg), _harmonics(f[:, 1], cfg)], axis=1),
            "h_brg": _harmonics(yb, cfg) / _harmonics(ub, cfg),
            "h_off": _harmonics(yc, cfg) / _harmonics(uc, cfg),
            "f_mean": fb.mean(axis=0),
        }
    return cfg, out


def test_structure_responds_as_the_analytic_receptances(runs):
    # with the force the kernel produced, the ratio is the receptances' to 1 %
    cfg, out = runs
    for vb in VBS:
        pred = _predicted_h(cfg, out[vb]["f_lin"])
        np.testing.assert_allclose(out[vb]["h_lin"], pred, rtol=1e-2)


def test_force_direction_and_process_damping_move_the_transfer_as_derived(runs):
    cfg, out = runs
    mag = np.array([np.abs(out[vb]["h_lin"]) for vb in VBS])  # (vb, harmonic)
    # derived: the worn edge's force harmonics on the flexible structure (harmonic
    # balance with process damping) through the analytic receptances
    pred = np.array([np.abs(_predicted_h(cfg, _dynamic_harmonics(cfg, vb))) for vb in VBS])
    for vb, m, p in zip(VBS, mag, pred, strict=True):  # the figures of docs/simulator.md (-s)
        print(f"VB {vb:3.0f} um: |H| at k TPF {np.round(m, 4)}, derived {np.round(p, 4)}")
    np.testing.assert_allclose(mag, pred, rtol=5e-3)  # ZOH, transients: < 0.5 %
    # the mechanism is not negligible: |H| at 2 TPF moves by more than 2 % over VB 100-400
    assert np.max(np.abs(pred[-1] / pred[0] - 1)) > 0.02
    # every step between the VB values goes the derived way where the derivation moves
    # by more than 0.2 % (the derived curves are not all monotonic: docs/simulator.md)
    dm, dp = np.diff(mag, axis=0), np.diff(pred, axis=0)
    big = np.abs(dp) > 2e-3 * pred[:-1]
    assert np.any(big)
    np.testing.assert_array_equal(np.sign(dm[big]), np.sign(dp[big]))


def test_no_wear_path_when_the_structure_is_isotropic_and_linear(runs):
    cfg, out = runs
    h0 = out[VBS[0]]["h_off"]
    for vb in VBS[1:]:
        np.testing.assert_allclose(np.abs(out[vb]["h_off"]), np.abs(h0), rtol=1e-4)
    # and it is the fixed ratio -A_w / A_t of the receptances
    n = len(HARMONICS)
    pred = _predicted_h(linear_config(cfg), np.ones((n, 2)))
    np.testing.assert_allclose(h0, pred, rtol=1e-2)


def _ball_sum(cfg, delta, approach, n_psi=8000):
    """Radial load of the bearing set, ball sum over a fine grid (independent route)."""
    psi = np.linspace(0, 2 * math.pi, n_psi, endpoint=False)
    c = math.cos(math.radians(cfg.bearing_contact_deg)) * np.cos(psi)
    dn = np.maximum(approach + delta * c, 0.0)
    return (cfg.bearing_count * cfg.bearing_balls * cfg.bearing_hertz_n_m15
            * np.mean(dn**1.5 * c))


def _bearing_compliance(cfg, load):
    """Tangent (along the load) and secant (across) compliance of the bearings at a load."""
    alpha = math.radians(cfg.bearing_contact_deg)
    approach = (cfg.bearing_preload_n / (cfg.bearing_balls * math.sin(alpha))
                / cfg.bearing_hertz_n_m15) ** (2 / 3)

    def deflection(f):
        lo, hi = 0.0, 1e-3
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _ball_sum(cfg, mid, approach) < f else (lo, mid)
        return 0.5 * (lo + hi)

    k0 = (_ball_sum(cfg, 1e-9, approach) - _ball_sum(cfg, -1e-9, approach)) / 2e-9
    d = deflection(load)
    h = 0.02 * load
    tangent = (deflection(load + h) - deflection(load - h)) / (2 * h)
    return 1 / k0, tangent, d / load


def test_bearing_nonlinearity_index_follows_the_mean_load_as_derived(runs):
    cfg, out = runs
    ib = cfg.bearing_mode
    lever2 = cfg.bearing_lever**2
    index, index_pred = [], []
    for vb in VBS:
        index.append(np.abs(out[vb]["h_brg"] / out[vb]["h_lin"]) - 1)
        # linearised about the mean bearing load lever x |mean force|
        fbar = out[vb]["f_mean"]
        c0, ct, cs = _bearing_compliance(cfg, cfg.bearing_lever * np.hypot(*fbar))
        nvec = fbar / np.hypot(*fbar)
        pred = []
        for k in HARMONICS:
            w = 2 * math.pi * cfg.tooth_passing_hz * k
            # bearing mode as a 2x2 receptance (x-y coupled by the load direction)
            mx, my = cfg.tool_modes[ib], cfg.tool_modes_y[ib]
            rest = np.diag([1 / mx.k - lever2 * c0, 1 / my.k - lever2 * c0])
            cb = ct * np.outer(nvec, nvec) + cs * (np.eye(2) - np.outer(nvec, nvec))
            kmat = np.linalg.inv(rest + lever2 * cb)
            mass = mx.k / (2 * math.pi * mx.fn) ** 2
            damp = np.diag([2 * m.zeta * math.sqrt(m.k * mass) for m in (mx, my)])
            r = np.linalg.inv(kmat - mass * w**2 * np.eye(2) + 1j * w * damp)
            others = [i for i in range(len(cfg.tool_modes)) if i != ib]
            at_lin = np.diag([_accelerance([cfg.tool_modes[i] for i in others], w),
                              _accelerance([cfg.tool_modes_y[i] for i in others], w)])
            at = at_lin + -w**2 * mx.sensor * r
            at0 = np.diag([_accelerance(cfg.tool_modes, w), _accelerance(cfg.tool_modes_y, w)])
            aw = np.diag([_accelerance(cfg.work_modes, w), _accelerance(cfg.work_modes_y, w)])
            f = out[vb]["f_lin"][HARMONICS.index(k)]
            n = np.array(SENSOR_AXIS)
            h_nl = -(n @ aw @ f) / (n @ at @ f)
            h_l = -(n @ aw @ f) / (n @ at0 @ f)
            pred.append(abs(h_nl / h_l) - 1)
        index_pred.append(pred)
    index, index_pred = np.array(index), np.array(index_pred)
    for vb, m, p in zip(VBS, index, index_pred, strict=True):  # docs/simulator.md (-s)
        print(f"VB {vb:3.0f} um: bearing index {np.round(m, 5)}, derived {np.round(p, 5)}, "
              f"|H| with bearings {np.round(np.abs(out[vb]['h_brg']), 4)}")
    np.testing.assert_allclose(index, index_pred, rtol=0.1, atol=1e-4)
    # the index grows in magnitude with the wear (the mean force rises with VB)
    assert np.all(np.diff(np.abs(index), axis=0) > 0), index

