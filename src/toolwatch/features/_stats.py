"""The paper's baseline features: 8 statistics of one vibration signal (Sec. III.B)."""

from __future__ import annotations

from typing import Any

import numpy as np

from toolwatch._checks import check_signal_pair
from toolwatch._errors import ToolwatchError

STAT_NAMES = ("mean", "variance", "skewness", "kurtosis", "entropy", "median", "range",
              "crest_factor")


def signal_statistics(x: np.ndarray) -> np.ndarray:
    """The 8 statistics of the paper's signal-feature baseline, in :data:`STAT_NAMES` order.

    - mean, variance (ddof=0), median, range (max - min);
    - skewness and kurtosis: the standardised third and fourth moments (kurtosis is the
      Pearson value, 3 for a Gaussian);
    - entropy: Shannon entropy (nats) of the signal's energy distribution over its
      samples, ``-sum p_i log p_i`` with ``p_i = x_i^2 / sum x^2`` (bin-free, so it does
      not depend on a histogram choice; ``log N`` for a constant-magnitude signal);
    - crest factor: peak magnitude over RMS.
    """
    x = np.asarray(x, dtype=float)
    energy = x * x
    total = energy.sum()
    # the zero-energy samples dropped (a copy) only where there are any: same values
    p = (energy if energy.min() > 0 else energy[energy > 0]) / total
    rms = np.sqrt(total / x.size)
    skewness, kurtosis = _skew_kurtosis(x)
    top, bottom = x.max(), x.min()
    return np.array([
        x.mean(),
        x.var(),
        skewness,
        kurtosis,
        -np.sum(p * np.log(p)),
        np.median(x),
        top - bottom,  # np.ptp
        max(top, -bottom) / rms,  # max |x|: negation is exact
    ])


class SignalStatsExtractor:
    """Feature extractor: :func:`signal_statistics` of the input or the output channel.

    Parameters
    ----------
    channel : {"output", "input"}
        Which vibration signal: ``"output"`` is the workpiece base (``y``), ``"input"`` the
        spindle (``u``).
    """

    kind = "signal_stats"

    def __init__(self, channel: str = "output") -> None:
        if channel not in ("output", "input"):
            raise ToolwatchError(f"channel must be 'output' or 'input', got {channel!r}")
        self.channel = channel

    @property
    def names(self) -> list[str]:
        return list(STAT_NAMES)

    def extract(self, u: np.ndarray, y: np.ndarray, fs: float) -> np.ndarray:
        ua, ya = check_signal_pair(u, y, ("input", "output"))
        return signal_statistics(ya if self.channel == "output" else ua)

    def to_config(self) -> dict[str, Any]:
        return {"kind": self.kind, "channel": self.channel}

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> SignalStatsExtractor:
        from toolwatch.features._base import unknown_key

        unknown_key(config, ("kind", "channel"), "signal-statistics option")
        return cls(channel=config.get("channel", "output"))

    def __repr__(self) -> str:
        return f"SignalStatsExtractor(channel={self.channel!r})"


def _skew_kurtosis(x: np.ndarray) -> tuple[float, float]:
    """``scipy.stats.skew(x)`` and ``scipy.stats.kurtosis(x, fisher=False)`` (biased), the
    same operations in the same order, so the same values bit for bit (tested against
    SciPy), without importing ``scipy.stats`` (about 1 s of CPU in every worker) or its
    per-call dispatch (about 2 ms a snapshot for the two): central moments about
    ``mean(x)``, ``m3`` from ``d² · d`` and ``m4`` from ``(d²)²`` as SciPy's
    exponentiation by squares forms them; NaN where the variance is zero to within
    rounding of the mean, as SciPy returns."""
    with np.errstate(all="ignore"):
        mean = np.mean(x, keepdims=True)
        d = x - mean
        d2 = d**2
        m2 = np.mean(d2)
        m3 = np.mean(d2 * d)
        m4 = np.mean(d2**2)
        if m2 <= (np.finfo(float).eps * mean[0]) ** 2:
            return float("nan"), float("nan")
        return float(m3 / m2**1.5), float(m4 / m2**2.0)
