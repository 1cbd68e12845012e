"""Clipping and quantisation of a channel: samples at the rails beyond what the signal's
distribution predicts, and the number of distinct ADC levels.

A healthy signal reaches its extreme value about as often as the level next to it, or
less: its distribution falls off towards the tails. (A sine's arcsine distribution peaks
at its extremes: near the peak P(x > A - w) ~ sqrt(2 w / A) / pi, so the extreme level
of a finely quantised sine holds at most 1 / (sqrt(2) - 1) = 2.41 times the samples of
the next level.) A continuous-valued signal reaches its extreme once. A clipped signal
piles up at the rail: the mass beyond the ADC or sensor range sits on the extreme level,
in runs of samples. So:

    excess = sum over both rails of max(0, n_rail - ALLOWANCE * n_next)

where ``n_rail`` counts the samples at the rail (within ``1e-9 * (max - min)``),
``n_next`` those at the nearest level inside it (1 for a continuous-valued signal) and
:data:`ALLOWANCE` is 3. The channel is *clipped* when the
excess is over :data:`toolwatch._checks.MAX_CLIPPED` of its samples and over
:data:`~toolwatch._checks.MIN_AT_RAILS` samples. Its min and max samples alone never
count, and an unclipped signal with few ADC levels (a quiet air cut, 8 levels) is not
clipped: it is *quantised*, reported when it has at most :data:`QUANTISED_LEVELS`
distinct values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from toolwatch._checks import MAX_CLIPPED, MIN_AT_RAILS

#: Relative tolerance of "at the rail" (that of :func:`toolwatch._checks.clipped_fraction`).
RAIL_TOL = 1e-9
#: Samples at a rail allowed per sample at the nearest level inside (above the sine's 2.41).
ALLOWANCE = 3
#: A channel with at most this many distinct values is reported as quantised.
QUANTISED_LEVELS = 32
#: Distinct values counted at most (beyond this a channel is not quantised).
_LEVEL_CAP = 4 * QUANTISED_LEVELS


class LevelCounter:
    """Distinct finite values of a channel, chunk by chunk, counted up to a cap."""

    def __init__(self) -> None:
        self._values: np.ndarray = np.empty(0)
        self.over = False

    def update(self, x: np.ndarray) -> None:
        """Add the finite values of one chunk."""
        if self.over:
            return
        values = np.union1d(self._values, np.unique(x[np.isfinite(x)]))
        if values.size > _LEVEL_CAP:
            self.over, self._values = True, np.empty(0)
        else:
            self._values = values

    @property
    def levels(self) -> int | None:
        """Number of distinct finite values, None when over the cap."""
        return None if self.over else int(self._values.size)

    @property
    def step(self) -> float | None:
        """Smallest spacing between two levels (the ADC step), None if unknown."""
        if self.over or self._values.size < 2:
            return None
        return float(np.min(np.diff(self._values)))


@dataclass
class RailScan:
    """Counts at the rails ``lo``, ``hi`` and at the nearest levels inside, chunk by chunk.

    Parameters
    ----------
    lo, hi : float
        The channel's finite min and max (``lo < hi``).
    """

    lo: float
    hi: float
    at_rail: list[int] = field(default_factory=lambda: [0, 0])
    next_value: list[float] = field(default_factory=lambda: [np.inf, -np.inf])
    next_count: list[int] = field(default_factory=lambda: [0, 0])

    def update(self, x: np.ndarray) -> None:
        """Add one chunk of samples (non-finite ones are ignored; no copy of ``x``)."""
        tol = RAIL_TOL * (self.hi - self.lo)
        low, high = x <= self.lo + tol, x >= self.hi - tol
        finite = np.isfinite(x)
        low &= finite
        high &= finite
        self.at_rail[0] += int(np.count_nonzero(low))
        self.at_rail[1] += int(np.count_nonzero(high))
        inner = ~(low | high) & finite
        if not inner.any():
            return
        lo_in = float(np.min(x, where=inner, initial=np.inf))
        hi_in = float(np.max(x, where=inner, initial=-np.inf))
        for side, value in ((0, lo_in), (1, hi_in)):
            count = int(np.count_nonzero(x == value))
            better = value < self.next_value[0] if side == 0 else value > self.next_value[1]
            if better:
                self.next_value[side], self.next_count[side] = value, count
            elif value == self.next_value[side]:
                self.next_count[side] += count

    @property
    def excess(self) -> int:
        """Samples at the rails beyond what the distribution predicts (both rails)."""
        if not any(self.next_count):  # two levels only: nothing to predict from
            return 0
        pairs = zip(self.at_rail, self.next_count, strict=True)
        return sum(max(0, n - ALLOWANCE * max(1, m)) for n, m in pairs)


def rail_problem(label: str, excess: int, n: int, lo: float, hi: float) -> str | None:
    """The clipping message for ``excess`` of ``n`` samples beyond prediction, or None."""
    if excess > MAX_CLIPPED * n and excess > MIN_AT_RAILS:
        return (f"{label} is clipped: {100 * excess / n:.2f}% of its samples sit at the "
                f"rails [{lo:g}, {hi:g}] beyond what its distribution predicts; lower the "
                "sensor gain or widen the DAQ range")
    return None


def quantised_note(label: str, levels: int | None, step: float | None, n: int) -> str | None:
    """The quantisation message for a channel of ``levels`` distinct values, or None."""
    if levels is None or levels > QUANTISED_LEVELS or levels < 2 or n <= levels:
        return None
    return (f"{label} is quantised: {levels} distinct levels over {n} samples (step "
            f"{step:g}); raise the sensor gain or use a finer DAQ range for more resolution")


def rail_check(x: np.ndarray, label: str, levels: bool = True
               ) -> tuple[list[str], list[str]]:
    """Problems (clipping) and notes (quantisation, if ``levels``) of one in-memory signal.

    The same arithmetic as ``toolwatch info`` applies to a whole channel, chunk by chunk.
    """
    finite = np.isfinite(x)
    if not finite.any():
        return [], []
    lo = float(np.min(x, where=finite, initial=np.inf))
    hi = float(np.max(x, where=finite, initial=-np.inf))
    if lo == hi:
        return [], []
    n = int(np.count_nonzero(finite))
    scan = RailScan(lo, hi)
    scan.update(x)
    problem = rail_problem(label, scan.excess, n, lo, hi)
    note = None
    if levels:
        counter = LevelCounter()
        counter.update(x)
        note = quantised_note(label, counter.levels, counter.step, n)
    return ([] if problem is None else [problem]), ([] if note is None else [note])
