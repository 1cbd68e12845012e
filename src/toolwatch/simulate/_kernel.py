"""Time integration of the coupled tool/workpiece milling dynamics (numba).

Each structural mode is a second-order oscillator ``m q'' + c q' + k q = F`` (mode shape
1 at the cutting point), one per direction (x feed, y normal, each with its own
frequency and stiffness), discretised exactly for a force held over the step
(zero-order hold): ``s[k+1] = Phi s[k] + Gamma F[k]`` with ``s = (q, q')``. The tool
modes carry the cutting force ``F``; the workpiece modes carry ``-F``; the chip sees
their relative displacement, so the cut couples the two sides. One tool mode may stand
on nonlinear (Hertzian) spindle bearings: their nonlinearity enters as a correction
force (``integrate_cut``, Notes).

The end mill is helical: a point at height ``z`` on tooth ``j`` sits at the angle
``phi = phi_j - k_beta z`` with ``k_beta = 2 tan(beta) / D``. Every term of the force
density is linear in ``sin phi``, ``cos phi`` and 1, so the force of a tooth is integrated
over its engaged angle in closed form (no axial slices).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.linalg import expm

from toolwatch.simulate._config import Mode


@njit(cache=True, inline="always", error_model="numpy")
def _arc_integrals(
    p0: float, s0: float, c0: float, p1: float, s1: float, c1: float,
) -> tuple[float, float, float, float, float]:
    """Integrals of sin, cos, sin^2, cos^2, sin cos over [p0, p1] from the end values."""
    i_s = c0 - c1
    i_c = s1 - s0
    # sin^2 = (1 - cos 2p)/2, cos^2 = (1 + cos 2p)/2, sin cos = sin 2p / 2
    s2 = (s1 * c1 - s0 * c0) * 0.5
    d = 0.5 * (p1 - p0)
    return i_s, i_c, d - s2, d + s2, (s1 * s1 - s0 * s0) * 0.5


@njit(cache=True, inline="always", error_model="numpy")
def _tooth(
    hi: float, s_hi: float, c_hi: float, lag: float, s_lo: float, c_lo: float,
    st: float, s_st: float, c_st: float, ex: float, s_ex: float, c_ex: float,
    k_beta: float, a: float, b: float, c: float,
    ktc: float, krc: float, kte: float, kre: float,
    pdx: float, pdy: float, mu_pd: float,
) -> tuple[float, float, float]:
    """``tooth_force`` with the sines and cosines of the end angles given."""
    two_pi = 2.0 * math.pi
    lo = hi - lag
    # the immersion window copy that can overlap [lo, hi]: st or st - 2 pi
    w0, w1 = st, ex
    if w0 >= hi:
        w0 -= two_pi
        w1 -= two_pi
    if lo >= w1 or hi <= w0:
        return 0.0, 0.0, 0.0
    if lo > w0:
        p0, s0, c0 = lo, s_lo, c_lo
    else:
        p0, s0, c0 = w0, s_st, c_st
    if hi < w1:
        p1, s1, c1 = hi, s_hi, c_hi
    else:
        p1, s1, c1 = w1, s_ex, c_ex
    # contact terms over [p0, p1]
    i_s, i_c, i_ss, i_cc, i_sc = _arc_integrals(p0, s0, c0, p1, s1, c1)
    at = mu_pd * pdx
    bt = mu_pd * pdy
    fx = -(at * i_sc + bt * i_cc + kte * i_c + pdx * i_ss + pdy * i_sc + kre * i_s)
    fy = at * i_ss + bt * i_sc + kte * i_s - pdx * i_sc - pdy * i_cc - kre * i_c
    # chip-forming terms where h = a sin + b cos + c > 0. The h <= 0 arc is longer than
    # the contact (about pi against at most the immersion), so h > 0 at both ends means
    # h > 0 throughout and h <= 0 at both ends means no chip.
    h0 = a * s0 + b * c0 + c
    h1 = a * s1 + b * c1 + c
    if h0 <= 0.0 and h1 <= 0.0:
        return fx / k_beta, fy / k_beta, 0.0
    if h0 <= 0.0 or h1 <= 0.0:
        # h changes sign once in [p0, p1]: Newton from the end where h <= 0 (the root is
        # usually within a few mrad of a window edge), sines rotated by Taylor series;
        # exact atan2/asin solution if a step is not small.
        start = h0 <= 0.0
        if start:
            p, s, co, hv = p0, s0, c0, h0
        else:
            p, s, co, hv = p1, s1, c1, h1
        exact = False
        for _ in range(4):
            dh = a * co - b * s
            if dh == 0.0:
                exact = True
                break
            d = -hv / dh
            if abs(d) > 0.05:
                exact = True
                break
            d2 = d * d
            sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0))
            cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0)
            s, co = s * cd + co * sd, co * cd - s * sd
            p += d
            hv = a * s + b * co + c
            if abs(d) < 1e-12:
                break
        if exact:
            r = math.hypot(a, b)
            psi = math.atan2(b, a)
            g = math.asin(min(1.0, max(-1.0, -c / r)))
            # h rises through zero at phi = g - psi and falls at phi = pi - g - psi
            p = (g - psi) if start else (math.pi - g - psi)
            mid = 0.5 * (p0 + p1)
            p += two_pi * math.floor((mid - p) / two_pi + 0.5)
            s, co = math.sin(p), math.cos(p)
        if (start and p >= p1) or (not start and p <= p0):
            return fx / k_beta, fy / k_beta, 0.0
        if start and p > p0:
            p0, s0, c0 = p, s, co
        elif not start and p < p1:
            p1, s1, c1 = p, s, co
        i_s, i_c, i_ss, i_cc, i_sc = _arc_integrals(p0, s0, c0, p1, s1, c1)
    at = ktc * a
    bt = ktc * b
    dt = ktc * c
    ar = krc * a
    br = krc * b
    dr = krc * c
    fx -= at * i_sc + bt * i_cc + dt * i_c + ar * i_ss + br * i_sc + dr * i_s
    fy += at * i_ss + bt * i_sc + dt * i_s - ar * i_sc - br * i_cc - dr * i_c
    return fx / k_beta, fy / k_beta, p1 - p0


@njit(cache=True, error_model="numpy")
def tooth_force(
    phi_j: float, lag: float, st: float, ex: float, k_beta: float,
    a: float, b: float, c: float,
    ktc: float, krc: float, kte: float, kre: float,
    pdx: float, pdy: float, mu_pd: float,
) -> tuple[float, float, float]:
    """Force (Fx, Fy) on the tool from one helical tooth, and its cutting angle.

    The tooth's bottom end is at angle ``phi_j``; it spans ``[phi_j - lag, phi_j]``.
    Its edge is in contact with the material over the part of that span inside the
    immersion window ``[st, ex]``; it forms a chip where, in addition, the chip
    thickness ``h = a sin(phi) + b cos(phi) + c`` is positive (Eq. S2). Force densities
    per unit height (Eq. S1, S3, S4)::

        dFt/dz = ktc h [h > 0] + kte + mu_pd (pdx sin + pdy cos)
        dFr/dz = krc h [h > 0] + kre + (pdx sin + pdy cos)
        dFx = -dFt cos(phi) - dFr sin(phi),   dFy = dFt sin(phi) - dFr cos(phi)

    with ``dz = dphi / k_beta``: the chip-forming term acts where ``h > 0``; the edge
    (ploughing), wear-land and process-damping terms act over the whole contact.
    ``pdx, pdy`` are the process-damping coefficient times the relative velocity.
    The third value returned is the angle over which the tooth cuts (0: out of cut).
    """
    hi = phi_j % (2.0 * math.pi)
    lo = hi - lag
    return _tooth(hi, math.sin(hi), math.cos(hi), lag, math.sin(lo), math.cos(lo),
                  st, math.sin(st), math.cos(st), ex, math.sin(ex), math.cos(ex),
                  k_beta, a, b, c, ktc, krc, kte, kre, pdx, pdy, mu_pd)


def discretise_modes(modes: tuple[Mode, ...], dt: float) -> np.ndarray:
    """Exact ZOH discretisation of each mode.

    Returns
    -------
    ndarray, shape (n_modes, 9)
        Per mode: Phi (row-major, 4), Gamma (2, per newton), m, c, k.
    """
    out = np.zeros((len(modes), 9))
    for i, mode in enumerate(modes):
        wn = 2.0 * math.pi * mode.fn
        m = mode.k / wn**2
        c = 2.0 * mode.zeta * math.sqrt(mode.k * m)
        aug = np.zeros((3, 3))
        aug[0, 1] = 1.0
        aug[1, 0] = -mode.k / m
        aug[1, 1] = -c / m
        aug[1, 2] = 1.0 / m
        e = expm(aug * dt)
        out[i, :4] = e[:2, :2].reshape(-1)
        out[i, 4:6] = e[:2, 2]
        out[i, 6:] = (m, c, mode.k)
    return out


@njit(cache=True, error_model="numpy")
def integrate_cut(
    n_steps: int, dt: float, theta0: float, omega: np.ndarray, flutes: int,
    st: float, ex: float, k_beta: float, lag: float, feed_mm_s: float,
    runout_mm: np.ndarray, ktc: float, krc: float, kte: float, kre: float,
    c_pd: float, mu_pd: float,
    tool: np.ndarray, tool_sensor: np.ndarray, work: np.ndarray, work_sensor: np.ndarray,
    bearing: np.ndarray, bearing_table: np.ndarray,
    ext: np.ndarray, acc: np.ndarray, force: np.ndarray,
) -> None:
    """Integrate ``n_steps`` steps; fill sensor accelerations and cutting forces.

    Parameters
    ----------
    omega : ndarray (n_steps,)
        Spindle speed in rad/s at every step (nominal plus jitter).
    runout_mm : ndarray (flutes,)
        Radial runout of each tooth.
    ktc, krc, kte, kre : float
        Coefficients (N/mm^2, N/mm); ``kte``/``kre`` include the wear-land loads.
    c_pd : float
        Process-damping coefficient per edge length, N s/mm^2.
    tool, work : ndarray (2, n_modes, 9)
        Discretised modes (``discretise_modes``), x direction then y.
    tool_sensor, work_sensor : ndarray (2, n_modes)
        Mode-shape ratios sensor / cutting point, x then y.
    bearing : ndarray (3,)
        Index of the tool mode on the spindle bearings (< 0: none), the lever
        (bearing load = lever x the mode's restoring force; the cutting point moves
        lever x the bearing deflection) and the step of ``bearing_table`` in N.
    bearing_table : ndarray (n,)
        Excess deflection ``e(F) = D(F) - F / k_b`` of the bearings (m) at loads
        ``0, step, ...`` (``_bearing.bearing_excess_table``); linear beyond the end.
    acc : ndarray (n_steps, 4), output
        Accelerations in m/s^2: spindle x, spindle y, base x, base y.
    force : ndarray (n_steps, 2), output
        Cutting force on the tool (x feed, y normal), N.

    Notes
    -----
    Bearing mode. Its cutting-point displacement is ``q = K^-1 f + lever e(lever f)``
    (the linear rest of the mode in series with the bearings, ``K = diag(k_x, k_y)``,
    ``f`` its restoring force, ``e`` along the bearing load), so
    ``m q'' + c q' + K q = F + b`` with the correction force ``b = K lever e(lever f)``.
    ``b`` is held over each step like ``F``, evaluated at the mid-step displacement
    ``q + q' dt / 2`` with one fixed-point pass ``f = K q - b_prev``: the ZOH stays exact
    for the linear part; the correction carries a local error O(dt^2) of ``b`` (its
    mid-step value) and the fixed-point error, ``|b - b_prev|`` times the bearings'
    relative excess stiffness (a few per cent), i.e. well under 1e-3 of ``b`` at the
    harmonics of the cut.
    """
    nt = tool.shape[1]
    nw = work.shape[1]
    # modal states per mode and direction: displacement q and velocity v
    tq = np.zeros((nt, 2))
    tv = np.zeros((nt, 2))
    wq = np.zeros((nw, 2))
    wv = np.zeros((nw, 2))
    # per mode and direction: Phi, Gamma and the sensor ratio / dt
    tp = np.empty((2, nt, 9))
    wp = np.empty((2, nw, 9))
    for side, src, sens in ((tp, tool, tool_sensor), (wp, work, work_sensor)):
        for d in range(2):
            for i in range(src.shape[1]):
                for c in range(6):
                    side[d, i, c] = src[d, i, c]
                side[d, i, 6] = sens[d, i] / dt
                side[d, i, 7] = 0.0
                side[d, i, 8] = 0.0
    ib = int(bearing[0])
    lever = bearing[1]
    inv_step = 1.0 / bearing[2]
    n_tab = bearing_table.shape[0]
    kbx = tool[0, max(ib, 0), 8]
    kby = tool[1, max(ib, 0), 8]
    half = 0.5 * dt
    bx = 0.0  # bearing correction force on mode ib, N
    by = 0.0
    pitch = 2.0 * math.pi / flutes
    n_buf = 1
    max_delay = pitch / np.min(omega) / dt + 2.0
    while n_buf < max_delay + 2:
        n_buf *= 2
    mask = n_buf - 1
    hist_x = np.zeros(n_buf)  # relative displacement tool - work, mm
    hist_y = np.zeros(n_buf)
    two_pi = 2.0 * math.pi
    theta = theta0 % two_pi
    s_jp = np.empty(flutes)
    c_jp = np.empty(flutes)
    step_c = np.empty(flutes)  # runout step between a tooth and the one before it
    for j in range(flutes):
        s_jp[j] = math.sin(j * pitch)
        c_jp[j] = math.cos(j * pitch)
        step_c[j] = runout_mm[j] - runout_mm[(j - 1) % flutes]
    s_lag, c_lag = math.sin(lag), math.cos(lag)
    s_st, c_st = math.sin(st), math.cos(st)
    s_ex, c_ex = math.sin(ex), math.cos(ex)
    for k in range(n_steps):
        # relative displacement (mm) and velocity (mm/s) at the cutting point
        rx = 0.0
        ry = 0.0
        vx = 0.0
        vy = 0.0
        for i in range(nt):
            rx += tq[i, 0]
            ry += tq[i, 1]
            vx += tv[i, 0]
            vy += tv[i, 1]
        for i in range(nw):
            rx -= wq[i, 0]
            ry -= wq[i, 1]
            vx -= wv[i, 0]
            vy -= wv[i, 1]
        rx *= 1e3
        ry *= 1e3
        vx *= 1e3
        vy *= 1e3
        # one tooth period back (Eq. S2), linear interpolation in the history
        tau = pitch / omega[k]
        d = tau / dt
        di = int(d)
        fr = d - di
        if k - di - 1 >= 0 and di + 1 < n_buf:
            i0 = (k - di) & mask
            i1 = (k - di - 1) & mask
            px = (1.0 - fr) * hist_x[i0] + fr * hist_x[i1]
            py = (1.0 - fr) * hist_y[i0] + fr * hist_y[i1]
        else:
            px = 0.0
            py = 0.0
        a = feed_mm_s * tau + (px - rx)
        b = py - ry
        fx = 0.0
        fy = 0.0
        engaged = 0.0
        s_t = math.sin(theta)
        c_t = math.cos(theta)
        pdx = c_pd * vx
        pdy = c_pd * vy
        for j in range(flutes):
            hi = theta + j * pitch
            if hi >= two_pi:
                hi -= two_pi
            s_hi = s_t * c_jp[j] + c_t * s_jp[j]
            c_hi = c_t * c_jp[j] - s_t * s_jp[j]
            s_lo = s_hi * c_lag - c_hi * s_lag
            c_lo = c_hi * c_lag + s_hi * s_lag
            tx, ty, e = _tooth(hi, s_hi, c_hi, lag, s_lo, c_lo, st, s_st, c_st, ex, s_ex,
                               c_ex, k_beta, a, b, step_c[j], ktc, krc, kte, kre, pdx, pdy,
                               mu_pd)
            fx += tx
            fy += ty
            engaged += e
        force[k, 0] = fx
        force[k, 1] = fy
        # the surface the next tooth meets: where this tooth cut, else the older surface
        if engaged > 0.0:
            hist_x[k & mask] = rx
            hist_y[k & mask] = ry
        else:
            hist_x[k & mask] = px
            hist_y[k & mask] = py
        # sensor accelerations from the modal equations, then advance the modes
        if ib >= 0:
            # restoring force of the bearing mode at mid-step, previous correction
            rfx = kbx * (tq[ib, 0] + half * tv[ib, 0]) - bx
            rfy = kby * (tq[ib, 1] + half * tv[ib, 1]) - by
            fm = math.hypot(rfx, rfy)
            if fm > 0.0:
                xi = fm * lever * inv_step
                j0 = min(int(xi), n_tab - 2)
                e = bearing_table[j0] + (xi - j0) * (bearing_table[j0 + 1]
                                                      - bearing_table[j0])
                g = lever * e / fm
                bx = kbx * g * rfx
                by = kby * g * rfy
            else:
                bx = 0.0
                by = 0.0
        gx = fx + ext[k, 0]
        gy = fy + ext[k, 1]
        acc[k, 0], acc[k, 1] = _advance(tp, tq, tv, gx, gy, ib, bx, by)
        gx = -fx + ext[k, 2]
        gy = -fy + ext[k, 3]
        acc[k, 2], acc[k, 3] = _advance(wp, wq, wv, gx, gy, -1, 0.0, 0.0)
        theta += omega[k] * dt
        if theta >= two_pi:
            theta -= two_pi


@njit(cache=True, inline="always", error_model="numpy")
def _advance(p: np.ndarray, q: np.ndarray, v: np.ndarray, gx: float, gy: float,
             ib: int, bx: float, by: float) -> tuple[float, float]:
    """One ZOH step of one side under forces (gx, gy); the sensor acceleration.

    ``p`` is (2, n_modes, 9), x then y; mode ``ib`` also carries the force (bx, by).
    The acceleration returned is the mean over the step, ``sensor (v[k+1] - v[k]) / dt``
    per mode: exactly the motion simulated, centred at mid-step like the held force
    (evaluating ``(F - c v - k q) / m`` at the step start instead would mix the held
    force with states half a step older: at 172 Hz that put 0.4 rad of phase error on
    the stiff modes' share of the signal).
    """
    sx = 0.0
    sy = 0.0
    for i in range(p.shape[1]):
        hx = gx
        hy = gy
        if i == ib:
            hx += bx
            hy += by
        q0 = q[i, 0]
        v0 = v[i, 0]
        q[i, 0] = p[0, i, 0] * q0 + p[0, i, 1] * v0 + p[0, i, 4] * hx
        v[i, 0] = p[0, i, 2] * q0 + p[0, i, 3] * v0 + p[0, i, 5] * hx
        sx += p[0, i, 6] * (v[i, 0] - v0)
        q0 = q[i, 1]
        v0 = v[i, 1]
        q[i, 1] = p[1, i, 0] * q0 + p[1, i, 1] * v0 + p[1, i, 4] * hy
        v[i, 1] = p[1, i, 2] * q0 + p[1, i, 3] * v0 + p[1, i, 5] * hy
        sy += p[1, i, 6] * (v[i, 1] - v0)
    return sx, sy


@njit(cache=True, inline="always", error_model="numpy")
def _section(c: tuple[float, float, float, float, float], v: float, z0: float,
             z1: float) -> tuple[float, float, float]:
    """One second-order section, transposed direct form II: output and new states for
    input ``v``, coefficients ``c = (b0, b1, b2, a1, a2)`` (scipy layout, a0 = 1)."""
    y = c[0] * v + z0
    return y, c[1] * v - c[3] * y + z1, c[2] * v - c[4] * y


@njit(cache=True, inline="always", error_model="numpy")
def _coefs(sos: np.ndarray, s: int) -> tuple[float, float, float, float, float]:
    """Section ``s`` of ``sos`` as :func:`_section` takes it."""
    return sos[s, 0], sos[s, 1], sos[s, 2], sos[s, 4], sos[s, 5]


@njit(cache=True, error_model="numpy")
def sos_filter(sos: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """Second-order sections (scipy layout, a0 = 1), transposed direct form II, zero
    initial state: the same recursion as ``scipy.signal.sosfilt``."""
    ns = sos.shape[0]
    z = np.zeros((ns, 2))
    for k in range(x.size):
        v = x[k]
        for s in range(ns):
            v, z[s, 0], z[s, 1] = _section(_coefs(sos, s), v, z[s, 0], z[s, 1])
        out[k] = v


@njit(cache=True, error_model="numpy")
def background_forces(
    white: np.ndarray, spindle_sos: np.ndarray, floor_sos: np.ndarray,
    spindle_n: float, floor_n: float, pump_n: float, pump_w: float, phase: float,
    t0: float, dt: float, ext: np.ndarray,
) -> None:
    """Fill ``ext`` (n, 4) with the background forces from unit white noise (4, n).

    Tool side (columns 0, 1): ``spindle_n`` times low-passed noise; workpiece side
    (2, 3): ``floor_n`` times low-passed noise plus the pump line
    ``pump_n sin(pump_w t + phase)`` in both directions.

    With one section per filter (the default noise bands) the four recursions run side by
    side with their states in registers, the same operations in the same order as
    :func:`sos_filter` (so the same values, bit for bit: tested), about 2.5 times faster
    than four passes through memory; other filters take :func:`sos_filter`.
    """
    n = white.shape[1]
    if spindle_sos.shape[0] == 1 and floor_sos.shape[0] == 1:
        a = _coefs(spindle_sos, 0)
        b = _coefs(floor_sos, 0)
        p0 = p1 = q0 = q1 = r0 = r1 = s0 = s1 = 0.0
        for k in range(n):
            y0, p0, p1 = _section(a, white[0, k], p0, p1)
            y1, q0, q1 = _section(a, white[1, k], q0, q1)
            y2, r0, r1 = _section(b, white[2, k], r0, r1)
            y3, s0, s1 = _section(b, white[3, k], s0, s1)
            ext[k, 0] = spindle_n * y0
            ext[k, 1] = spindle_n * y1
            ext[k, 2] = floor_n * y2
            ext[k, 3] = floor_n * y3
    else:
        tmp = np.empty(n)
        for i in range(2):
            sos_filter(spindle_sos, white[i], tmp)
            for k in range(n):
                ext[k, i] = spindle_n * tmp[k]
            sos_filter(floor_sos, white[2 + i], tmp)
            for k in range(n):
                ext[k, 2 + i] = floor_n * tmp[k]
    for k in range(n):
        pump = pump_n * math.sin(pump_w * (t0 + k * dt) + phase)
        ext[k, 2] += pump
        ext[k, 3] += pump


@njit(cache=True, error_model="numpy")
def sensor_output(
    acc: np.ndarray, col: int, axis_x: float, axis_y: float, sos: np.ndarray,
    volts_per_ms2: float, out: np.ndarray,
) -> None:
    """Sensor voltage: acceleration along the sensor axis through the sensor filter.

    A two-section filter (the default sensor model) runs in one pass with its states in
    registers, the same operations in the same order as :func:`sos_filter` (the same
    values, bit for bit: tested); other filters take :func:`sos_filter`.
    """
    n = acc.shape[0]
    if sos.shape[0] == 2:
        c0, c1 = _coefs(sos, 0), _coefs(sos, 1)
        p0 = p1 = q0 = q1 = 0.0
        for k in range(n):
            v = (axis_x * acc[k, col] + axis_y * acc[k, col + 1]) * volts_per_ms2
            v, p0, p1 = _section(c0, v, p0, p1)
            out[k], q0, q1 = _section(c1, v, q0, q1)
        return
    a = np.empty(n)
    for k in range(n):
        a[k] = (axis_x * acc[k, col] + axis_y * acc[k, col + 1]) * volts_per_ms2
    sos_filter(sos, a, out)
