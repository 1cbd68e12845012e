"""Flank wear VB over a tool's life: break-in, steady and accelerated wear."""

from __future__ import annotations

import functools

import numpy as np
from scipy.optimize import lsq_linear

from toolwatch._errors import ToolwatchError

# The paper's measured flank wear of T1-T3 [P] as (round cuts done, VB um): the wear
# after the alarm rounds of both feature sets in Table II (signal features: L3-R3,
# L3-R1, L3-R1; NOFRFs: L4-R3, L4-R6, L4-R4), the crossing of 300 um (Table II: first
# >= 300 um at L5-R4, L5-R1, L5-R2, entered as 300 um half a round before that round's
# end) and the final wear after 36 rounds (Sec. III.A).
PAPER_POINTS: dict[int, tuple[tuple[float, float], ...]] = {
    1: ((15.0, 208.95), (21.0, 268.95), (27.5, 300.0), (36.0, 395.3)),
    2: ((13.0, 237.42), (24.0, 285.52), (24.5, 300.0), (36.0, 421.1)),
    3: ((13.0, 242.93), (22.0, 271.01), (25.5, 300.0), (36.0, 489.9)),
}
PAPER_TOOLS = tuple(PAPER_POINTS)
# Break-in (initial) wear of carbide in Ti-6Al-4V: some 0.05-0.2 mm within the first
# minutes of cutting [14]; its amplitude is fitted per tool within these bounds.
BREAK_IN_BOUNDS_UM = (50.0, 200.0)
BREAK_IN_ROUNDS = 1.5  # break-in stage over the first round cuts [14]
# End of the break-in stage: the break-in term at 95 % of VB_b (3 time constants).
BREAK_IN_END_ROUNDS = 3.0 * BREAK_IN_ROUNDS
ACCEL_POWER = 6.0  # exponent of the accelerated (tertiary) stage
LIFE_ROUNDS = 36  # 6 layers x 6 round cuts [P]


def _basis(s: np.ndarray) -> np.ndarray:
    """Columns of Eq. S5: break-in, steady, accelerated (each with unit amplitude)."""
    return np.stack([1.0 - np.exp(-s / BREAK_IN_ROUNDS), s,
                     (s / LIFE_ROUNDS) ** ACCEL_POWER], axis=-1)


@functools.lru_cache(maxsize=8)
def paper_fit(tool: int) -> tuple[float, float, float]:
    """Break-in amplitude (um), steady rate (um per round) and accelerated amplitude (um)
    of the paper's tool ``tool`` (1-3): linear least squares on ``PAPER_POINTS``,
    break-in within ``BREAK_IN_BOUNDS_UM``, rate and amplitude non-negative."""
    pts = np.array(PAPER_POINTS[tool])
    lo, hi = BREAK_IN_BOUNDS_UM
    fit = lsq_linear(_basis(pts[:, 0]), pts[:, 1],
                     bounds=([lo, 0.0, 0.0], [hi, np.inf, np.inf]), tol=1e-12)
    return float(fit.x[0]), float(fit.x[1]), float(fit.x[2])


def wear_parameters(tool: int, seed: int = 0) -> tuple[float, float, float]:
    """Break-in amplitude (um), steady rate (um per round cut), accelerated amplitude (um).

    Tools 1-3 are fitted to the paper's measured wear of T1-T3 (``paper_fit``); later
    tools are drawn, deterministically from ``seed`` and ``tool``, from a log-normal
    spread with the mean and spread of those three fits (break-in kept in its bounds).
    """
    if not isinstance(tool, int | np.integer) or tool < 1:
        raise ToolwatchError(f"tool must be a positive integer (1 = T1), got {tool!r}")
    if tool in PAPER_POINTS:
        return paper_fit(int(tool))
    fitted = np.log(np.array([paper_fit(t) for t in PAPER_TOOLS]))
    rng = np.random.default_rng([seed, int(tool), 7])
    draw = np.exp(fitted.mean(axis=0) + fitted.std(axis=0, ddof=1) * rng.standard_normal(3))
    lo, hi = BREAK_IN_BOUNDS_UM
    return float(np.clip(draw[0], lo, hi)), float(draw[1]), float(draw[2])


def wear_curve(tool: int, rounds: np.ndarray | float, seed: int = 0) -> np.ndarray:
    """Flank wear VB in micrometres after ``rounds`` round cuts (may be fractional).

    Parameters
    ----------
    tool : int
        Tool number, 1-based (1-3 are the paper's T1-T3).
    rounds : float or array
        Cumulative round cuts completed, ``(layer - 1) * 6 + round`` after a round.
    seed : int
        Seed for tools beyond the paper's three.

    Returns
    -------
    ndarray
        VB in um, same shape as ``rounds``.

    Notes
    -----
    Three stages (Eq. S5): break-in, steady and accelerated wear,

    .. math:: VB(s) = VB_b (1 - e^{-s/s_b}) + r s + A (s / S)^p

    with ``s_b = 1.5`` rounds, ``p = 6`` and ``S = 36`` rounds; ``VB_b``, ``r`` and
    ``A`` per tool (``wear_parameters``).
    """
    s = np.asarray(rounds, dtype=float)
    if np.any(s < 0) or not np.all(np.isfinite(s)):
        raise ToolwatchError("rounds must be finite and non-negative (round cuts done)")
    return _basis(s) @ np.array(wear_parameters(tool, seed))


def break_in_stage(rounds: np.ndarray | float) -> np.ndarray:
    """True where ``rounds`` (round cuts done) lie in the break-in stage of the curve."""
    return np.asarray(rounds, dtype=float) < BREAK_IN_END_ROUNDS
