"""Flank wear VB over a tool's life: break-in, steady and accelerated wear."""

from __future__ import annotations

import math

import numpy as np

from toolwatch._errors import ToolwatchError

# Published points per tool of the paper (Sec. III.A and Table II of [P]): wear after
# the alarm round (cumulative round index), the round where VB first reached 300 um,
# and the final wear after 36 rounds.
PAPER_TOOLS: dict[int, tuple[int, float, int, float]] = {
    1: (21, 268.95, 28, 395.3),  # T1: L4-R3 268.95 um, >= 300 at L5-R4, final 395.3
    2: (24, 285.52, 25, 421.1),  # T2: L4-R6 285.52 um, >= 300 at L5-R1, final 421.1
    3: (22, 271.01, 26, 489.9),  # T3: L4-R4 271.01 um, >= 300 at L5-R2, final 489.9
}
BREAK_IN_UM = 100.0  # break-in (initial) wear of carbide in Ti-6Al-4V, ~0.1 mm [14]
BREAK_IN_ROUNDS = 1.5  # break-in stage over the first round cuts [14]
# End of the break-in stage: the break-in term at 95 % of VB_b (3 time constants).
BREAK_IN_END_ROUNDS = 3.0 * BREAK_IN_ROUNDS
ACCEL_POWER = 6.0  # exponent of the accelerated (tertiary) stage
LIFE_ROUNDS = 36  # 6 layers x 6 round cuts [P]


def _basis(s: np.ndarray) -> np.ndarray:
    return np.stack([s, (s / LIFE_ROUNDS) ** ACCEL_POWER], axis=-1)


def _break_in(s: np.ndarray) -> np.ndarray:
    return BREAK_IN_UM * (1.0 - np.exp(-s / BREAK_IN_ROUNDS))


def _paper_rates(tool: int) -> tuple[float, float]:
    s_alarm, vb_alarm, s_cross, vb_final = PAPER_TOOLS[tool]
    s = np.array([s_alarm, s_cross - 0.5, LIFE_ROUNDS], dtype=float)
    target = np.array([vb_alarm, 300.0, vb_final]) - _break_in(s)
    coef, *_ = np.linalg.lstsq(_basis(s), target, rcond=None)
    return float(coef[0]), float(coef[1])


def wear_parameters(tool: int, seed: int = 0) -> tuple[float, float]:
    """Steady wear rate (um per round cut) and accelerated-stage amplitude (um) of a tool.

    Tools 1-3 are fitted (least squares) to the paper's measured wear of T1-T3; later
    tools are drawn, deterministically from ``seed`` and ``tool``, from a log-normal
    spread with the mean and spread of those three.
    """
    if not isinstance(tool, int | np.integer) or tool < 1:
        raise ToolwatchError(f"tool must be a positive integer (1 = T1), got {tool!r}")
    if tool in PAPER_TOOLS:
        return _paper_rates(int(tool))
    fitted = np.log(np.array([_paper_rates(t) for t in PAPER_TOOLS]))
    rng = np.random.default_rng([seed, int(tool), 7])
    draw = fitted.mean(axis=0) + fitted.std(axis=0, ddof=1) * rng.standard_normal(2)
    return float(math.exp(draw[0])), float(math.exp(draw[1]))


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

    with ``VB_b = 100 um``, ``s_b = 1.5`` rounds, ``p = 6`` and ``S = 36`` rounds; ``r``
    and ``A`` per tool (``wear_parameters``).
    """
    s = np.asarray(rounds, dtype=float)
    if np.any(s < 0) or not np.all(np.isfinite(s)):
        raise ToolwatchError("rounds must be finite and non-negative (round cuts done)")
    rate, accel = wear_parameters(tool, seed)
    return _break_in(s) + rate * s + accel * (s / LIFE_ROUNDS) ** ACCEL_POWER
