"""Baseline features a shop would chart: TPF-harmonic amplitudes and channel RMS.

The replication compares the NOFRFs and the paper's signal statistics with the two
features a machine shop would reach for first: the vibration amplitude at the tooth
passing frequency and its harmonics, and the overall vibration level of each channel.
Both follow the :class:`toolwatch.features.FeatureExtractor` interface.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from toolwatch._checks import check_signal_pair
from toolwatch._errors import ToolwatchError

__all__ = ["ChannelRmsExtractor", "HarmonicAmplitudeExtractor", "harmonic_amplitudes"]


def harmonic_amplitudes(x: np.ndarray, fs: float, frequencies: np.ndarray) -> np.ndarray:
    """Amplitude of ``x`` at each frequency: a Hann-windowed DFT at that exact frequency.

    .. math:: A(f) = \\frac{2 \\left| \\sum_i w_i (x_i - \\bar x) e^{-2\\pi i f t_i}
              \\right|}{\\sum_i w_i}, \\qquad t_i = i / f_s,

    with the Hann window ``w``: a sinusoid ``a cos(2π f t + φ)`` whose frequency is at
    least two bins ``fs / n`` from 0 and from ``fs / 2`` gives ``A(f) ≈ a`` (exactly
    ``a`` when ``f`` sits on a bin; within the window's scalloping loss, at most 15 %,
    between bins).

    Parameters
    ----------
    x : ndarray, shape (n,)
        One signal.
    fs : float
        Sampling rate in Hz.
    frequencies : array_like
        Frequencies in Hz, each in ``(0, fs / 2)``.

    Returns
    -------
    ndarray, shape (len(frequencies),)
        Amplitudes, in the units of ``x``.
    """
    x = np.asarray(x, dtype=float).reshape(-1)
    f = np.asarray(frequencies, dtype=float).reshape(-1)
    if not (math.isfinite(fs) and fs > 0):
        raise ToolwatchError(f"fs must be a positive number of Hz, got {fs!r}")
    if np.any(~np.isfinite(f)) or np.any(f <= 0) or np.any(f >= fs / 2):
        raise ToolwatchError(f"harmonic frequencies must lie in (0, fs/2) = (0, {fs / 2:g}) "
                             f"Hz, got {f.tolist()}; lower the number of harmonics")
    kernel = _kernel(x.size, float(fs), tuple(f.tolist()))
    return np.asarray(2.0 * np.abs(kernel @ (x - x.mean())))


@functools.lru_cache(maxsize=8)
def _kernel(n: int, fs: float, frequencies: tuple[float, ...]) -> np.ndarray:
    """Hann-weighted DFT rows ``w_i e^{-2πi f t_i} / Σ w`` (built once per layout)."""
    w = np.hanning(n + 2)[1:-1]  # no zero end points: every sample counts
    t = np.arange(n) / fs
    f = np.asarray(frequencies)
    return np.exp(-2j * np.pi * f[:, None] * t[None, :]) * (w / w.sum())[None, :]


class HarmonicAmplitudeExtractor:
    """Feature extractor: the base signal's amplitude at k·TPF, k = 1 … ``harmonics``.

    Parameters
    ----------
    tooth_passing_hz : float
        Tooth passing frequency, rpm / 60 × flutes (172.41 Hz for the paper's cut).
    harmonics : int
        Number of harmonics (default 5: 172-862 Hz).
    channel : {"output", "input"}
        ``"output"`` the workpiece base (``y``), ``"input"`` the spindle (``u``).
    """

    kind = "tpf_harmonics"

    def __init__(self, tooth_passing_hz: float, harmonics: int = 5,
                 channel: str = "output") -> None:
        if not (isinstance(tooth_passing_hz, int | float) and math.isfinite(tooth_passing_hz)
                and tooth_passing_hz > 0):
            raise ToolwatchError(f"tooth_passing_hz must be a positive number, got "
                                 f"{tooth_passing_hz!r}")
        if isinstance(harmonics, bool) or not isinstance(harmonics, int) or harmonics < 1:
            raise ToolwatchError(f"harmonics must be a positive integer, got {harmonics!r}")
        if channel not in ("output", "input"):
            raise ToolwatchError(f"channel must be 'output' or 'input', got {channel!r}")
        self.tooth_passing_hz = float(tooth_passing_hz)
        self.harmonics = harmonics
        self.channel = channel

    @property
    def names(self) -> list[str]:
        return [f"A{k}@{k * self.tooth_passing_hz:.2f}Hz" for k in range(1, self.harmonics + 1)]

    def extract(self, u: np.ndarray, y: np.ndarray, fs: float) -> np.ndarray:
        ua, ya = check_signal_pair(u, y, ("input", "output"))
        freqs = self.tooth_passing_hz * np.arange(1, self.harmonics + 1)
        return harmonic_amplitudes(ya if self.channel == "output" else ua, fs, freqs)

    def to_config(self) -> dict[str, Any]:
        return {"kind": self.kind, "tooth_passing_hz": self.tooth_passing_hz,
                "harmonics": self.harmonics, "channel": self.channel}

    def __repr__(self) -> str:
        return (f"HarmonicAmplitudeExtractor(tooth_passing_hz={self.tooth_passing_hz:g}, "
                f"harmonics={self.harmonics}, channel={self.channel!r})")


class ChannelRmsExtractor:
    """Feature extractor: the RMS of each channel about its mean, ``[rms(u), rms(y)]``."""

    kind = "channel_rms"

    @property
    def names(self) -> list[str]:
        return ["rms_input", "rms_output"]

    def extract(self, u: np.ndarray, y: np.ndarray, fs: float) -> np.ndarray:
        ua, ya = check_signal_pair(u, y, ("input", "output"))
        return np.array([float(np.std(ua)), float(np.std(ya))])

    def to_config(self) -> dict[str, Any]:
        return {"kind": self.kind}

    def __repr__(self) -> str:
        return "ChannelRmsExtractor()"
