"""Spindle bearings (Hertzian ball contacts, position preload) and the spindle warm-up.

The tool-side mode ``config.bearing_mode`` is the spindle shaft on its front bearing
set. Its compliance at the cutting point is the bearings' ``lever^2 / k_b`` in series
with the rest of the mode's (shaft, holder) compliance; the bearings' load-deflection
law is nonlinear, so the mode's stiffness depends on its load (the mean cutting force
moves the operating point) and on the preload (the warm-up raises it).
"""

from __future__ import annotations

import math

import numpy as np

from toolwatch._errors import ToolwatchError
from toolwatch.simulate._config import MillingConfig, Mode

# ball positions over half the circle (the integrand is even in psi): trapezoid weights
_PSI = np.linspace(0.0, math.pi, 181)
_W = np.full(_PSI.size, 1.0 / (_PSI.size - 1))
_W[[0, -1]] *= 0.5


def preload_approach(config: MillingConfig) -> float:
    """Normal approach of each ball-race contact under the axial preload, in m.

    ``Q_0 = F_pre / (Z sin alpha)`` per ball, ``delta_0 = (Q_0 / K_n)^(2/3)`` (Hertz).
    """
    alpha = math.radians(config.bearing_contact_deg)
    q0 = config.bearing_preload_n / (config.bearing_balls * math.sin(alpha))
    return float((q0 / config.bearing_hertz_n_m15) ** (2.0 / 3.0))


def bearing_load(config: MillingConfig, delta_m: np.ndarray | float,
                 approach_m: float) -> np.ndarray:
    """Radial load (N) of the bearing set at radial deflection ``delta_m`` (m).

    Parameters
    ----------
    config : MillingConfig
    delta_m : float or array
        Radial deflection of the shaft in the bearings, m (>= 0).
    approach_m : float
        Normal approach of each contact with no radial load (preload plus warm-up), m.

    Returns
    -------
    ndarray
        Radial load, same shape as ``delta_m``.

    Notes
    -----
    Jones-Harris quasi-static ball-sum with the balls spread evenly around the pitch
    circle (the direction of the load does not matter) [16]_: ball at angle psi is
    compressed by ``delta_n = delta_0 + delta cos(alpha) cos(psi)`` and carries
    ``Q = K_n [delta_n]_+^(3/2)``, so

    .. math:: F_r(\\delta) = n_b \\frac{Z}{2\\pi} \\int_0^{2\\pi}
              K_n [\\delta_0 + \\delta \\cos\\alpha \\cos\\psi]_+^{3/2}
              \\cos\\alpha \\cos\\psi \\, d\\psi

    (``n_b`` bearings of ``Z`` balls, contact angle alpha, axial position fixed). For
    ``delta cos(alpha) < delta_0`` every ball stays loaded and the law softens slightly
    (the unloading balls lose stiffness faster than the loaded ones gain it); beyond,
    balls lift off and it stiffens towards ``delta^(3/2)``.

    References
    ----------
    .. [16] T. A. Harris, M. N. Kotzalas, *Rolling Bearing Analysis*, 5th ed., CRC
       Press, 2006 (Hertz contact, load distribution; after A. B. Jones, 1960).
    """
    alpha = math.radians(config.bearing_contact_deg)
    d = np.asarray(delta_m, dtype=float)
    c = math.cos(alpha) * np.cos(_PSI)
    dn = np.maximum(approach_m + d[..., None] * c, 0.0)
    mean = (dn * np.sqrt(dn) * c) @ _W
    return config.bearing_count * config.bearing_balls * config.bearing_hertz_n_m15 * mean


def bearing_stiffness(config: MillingConfig, approach_m: float) -> float:
    """Radial stiffness of the bearing set at zero radial load, N/m.

    ``k_b = n_b (3/2) K_n delta_0^(1/2) cos^2(alpha) Z / 2`` (derivative of
    :func:`bearing_load` at zero; the mean of cos^2 over the balls is 1/2).
    """
    alpha = math.radians(config.bearing_contact_deg)
    return (config.bearing_count * 1.5 * config.bearing_hertz_n_m15 * math.sqrt(approach_m)
            * math.cos(alpha) ** 2 * config.bearing_balls / 2.0)


def thermal_approach(config: MillingConfig, rise_k: float) -> float:
    """Extra normal approach of each contact (m) when the spindle bearings are warm.

    The inner ring runs ``bearing_ring_dt_ratio x rise_k`` warmer than the outer, so
    the inner raceway grows radially by ``alpha_th (d_m / 2) dT_io`` against the outer;
    along the contact normal that is ``cos(contact angle)`` of it.
    """
    alpha = math.radians(config.bearing_contact_deg)
    dt_io = config.bearing_ring_dt_ratio * rise_k
    return (config.bearing_expansion_per_k * config.bearing_pitch_mm * 1e-3 / 2.0
            * dt_io * math.cos(alpha))


def spindle_rise(config: MillingConfig, rounds: np.ndarray | float) -> np.ndarray:
    """Spindle bearing temperature rise (K) after ``rounds`` round cuts of a tool's life.

    Each tool's life is one shift from a cold machine: during a round cut
    (``round_cut_s``) the rise tends to ``spindle_warm_k``, during the stop after it
    (``spindle_stop_s``) to 0, both first order with ``spindle_warm_tau_s`` [19]_:
    ``T(t) = T_inf + (T_0 - T_inf) exp(-t / tau)`` piece by piece.

    References
    ----------
    .. [19] J. Mayr et al., "Thermal issues in machine tools", CIRP Annals 61(2),
       771-791, 2012.
    """
    s = np.asarray(rounds, dtype=float)
    if np.any(s < 0) or not np.all(np.isfinite(s)):
        raise ToolwatchError("rounds must be finite and non-negative (round cuts done)")
    tau = config.spindle_warm_tau_s
    run = math.exp(-config.round_cut_s / tau)
    stop = math.exp(-config.spindle_stop_s / tau)
    hot = config.spindle_warm_k
    n_max = int(np.max(np.floor(s), initial=0.0)) + 1
    start = np.zeros(n_max + 1)  # rise at the start of each round cut
    for n in range(n_max):
        start[n + 1] = (hot + (start[n] - hot) * run) * stop
    n = np.floor(s).astype(int)
    frac = s - n
    return hot + (start[n] - hot) * np.exp(-frac * config.round_cut_s / tau)


def bearing_excess_table(config: MillingConfig, approach_m: float, max_load_n: float,
                         n: int = 2048) -> tuple[float, np.ndarray]:
    """Excess deflection ``e(F) = D(F) - F / k_b`` of the bearings on a uniform load grid.

    ``D`` is the inverse of :func:`bearing_load` (monotonic), tabulated at loads
    ``0, step, ..., (n - 1) step`` with ``step = max_load_n / (n - 1)``.

    Returns
    -------
    step : float
        Grid step in N.
    table : ndarray (n,)
        ``e`` in m at each grid load.
    """
    k_b = bearing_stiffness(config, approach_m)
    # deflection grid reaching max_load_n: the law is at least as stiff as its secant
    d_top = 2.0 * max_load_n / k_b
    while float(bearing_load(config, d_top, approach_m)) < max_load_n:
        d_top *= 2.0
    d = np.linspace(0.0, d_top, 1201)
    f = bearing_load(config, d, approach_m)
    step = max_load_n / (n - 1)
    loads = np.arange(n) * step
    return step, np.interp(loads, f, d) - loads / k_b


def bearing_mode_stiffness(config: MillingConfig, mode_x: Mode, mode_y: Mode,
                           approach_m: float) -> tuple[float, float]:
    """Cutting-point stiffness (x, y) of the bearing mode at a contact approach.

    The configured stiffnesses are those of the cold spindle; the rest of the mode's
    compliance, ``1/k - lever^2 / k_b(cold)``, stays, the bearings' part follows
    ``k_b(approach)``.
    """
    lever2 = config.bearing_lever ** 2
    cold = lever2 / bearing_stiffness(config, preload_approach(config))
    warm = lever2 / bearing_stiffness(config, approach_m)
    out = []
    for mode in (mode_x, mode_y):
        rest = 1.0 / mode.k - cold
        if rest <= 0.0:
            raise ToolwatchError(
                f"the bearings alone ({1 / cold:.3g} N/m at the cutting point) are softer "
                f"than the bearing mode ({mode.k:.3g} N/m); raise the preload or the "
                "mode's stiffness, or lower bearing_lever")
        out.append(1.0 / (rest + warm))
    return out[0], out[1]
