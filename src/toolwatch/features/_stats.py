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
    p = energy[energy > 0] / total
    rms = np.sqrt(total / x.size)
    return np.array([
        x.mean(),
        x.var(),
        _stats().skew(x),
        _stats().kurtosis(x, fisher=False),
        -np.sum(p * np.log(p)),
        np.median(x),
        np.ptp(x),
        np.max(np.abs(x)) / rms,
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


def _stats() -> Any:
    """scipy.stats, imported on first use (it costs ~1 s of start-up in every worker)."""
    from scipy import stats

    return stats
