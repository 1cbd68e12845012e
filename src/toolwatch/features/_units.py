"""Declared units of the NOFRF features: channel scaling and the operating-point level.

``G_n`` has the units of ``y / u^n``: scaling both channels by ``s`` leaves ``G_1`` and
divides ``G_n`` by ``s^(n-1)``, so a sensor-gain change moves the higher-order features
as much as wear does unless the signals are in stated physical units first.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from toolwatch._errors import DataError

__all__ = ["SENSITIVITY_KEYS", "band_level", "channel_scale", "check_scaling"]

#: Channel properties holding a sensor sensitivity in mV per g (case-insensitive), as the
#: simulator's and NI DAQmx-style TDMS files write them.
SENSITIVITY_KEYS = ("sensitivity_mv_per_g", "sensitivity_mv_g")

#: Volts per recorded unit, by the channel's unit string (empty: the file does not say,
#: taken as volts).
_VOLTS_PER_UNIT = {"v": 1.0, "": 1.0, "mv": 1e-3}


def check_scaling(scaling: Any) -> str | tuple[float, float]:
    """``"none"``, ``"metadata"`` or two positive factors ``(s_u, s_y)``; else a DataError."""
    if isinstance(scaling, str):
        if scaling in ("none", "metadata"):
            return scaling
        raise DataError(f"scaling must be 'none', 'metadata' or two positive numbers "
                        f"(s_u, s_y) to divide the channels by, got {scaling!r}")
    try:
        pair = tuple(float(v) for v in scaling)
    except (TypeError, ValueError):
        pair = ()
    if len(pair) != 2 or not all(math.isfinite(v) and v > 0 for v in pair):
        raise DataError(f"scaling must be 'none', 'metadata' or two positive numbers "
                        f"(s_u, s_y) to divide the channels by, got {scaling!r}")
    return (pair[0], pair[1])


def _sensitivity(props: Mapping[str, Any], which: str) -> float:
    folded = {str(k).casefold(): v for k, v in props.items()}
    for key in SENSITIVITY_KEYS:
        if key in folded:
            try:
                value = float(folded[key])
            except (TypeError, ValueError):
                value = math.nan
            if not (math.isfinite(value) and value > 0):
                raise DataError(f"the {which} channel's {key} is {folded[key]!r}, not a "
                                "positive number of mV/g; fix the file's channel properties")
            unit = str(folded.get("unit", "")).strip().casefold()
            if unit not in _VOLTS_PER_UNIT:
                raise DataError(f"the {which} channel is in {folded.get('unit')!r}, but a "
                                "sensitivity in mV/g converts volts only; record in V or mV "
                                "or declare the scaling as two numbers")
            return value * 1e-3 / _VOLTS_PER_UNIT[unit]  # recorded units per g
    raise DataError(f"scaling='metadata' but the {which} channel has no sensor sensitivity "
                    f"({' or '.join(SENSITIVITY_KEYS)}) in the file; declare the scaling as "
                    "two numbers (s_u, s_y) or use scaling='none'")


def channel_scale(scaling: str | tuple[float, float],
                  channel_properties: Mapping[str, Mapping[str, Any]] | None
                  ) -> tuple[float, float]:
    """Factors ``(s_u, s_y)`` the recorded channels are divided by.

    Parameters
    ----------
    scaling : "none", "metadata" or (float, float)
        ``"none"``: (1, 1), the recorded units; ``"metadata"``: each channel's sensitivity
        in recorded units per g (``sensitivity_mV_per_g`` of a channel in volts gives
        ``mV_per_g / 1000``), so the scaled signals are in g; two numbers: declared.
    channel_properties : mapping, optional
        ``{"u": {...}, "y": {...}}``: each channel's properties and ``"unit"`` (needed
        for ``"metadata"``).
    """
    if scaling == "none":
        return (1.0, 1.0)
    if isinstance(scaling, tuple):
        return scaling
    if not channel_properties or "u" not in channel_properties \
            or "y" not in channel_properties:
        raise DataError("scaling='metadata' needs the channels' properties from the "
                        "recording (extract through toolwatch.extract, or pass "
                        "channel_properties={'u': ..., 'y': ...})")
    return (_sensitivity(channel_properties["u"], "input"),
            _sensitivity(channel_properties["y"], "output"))


def band_level(u: np.ndarray, fs: float, band: Sequence[float]) -> float:
    """RMS of ``u`` over ``[f1, f2]`` Hz: ``sqrt(2 sum_k |U_k|^2) / n`` over the band's bins.

    By Parseval, the mean square of the part of ``u`` whose DFT bins lie in the band (the
    positive and negative frequencies together).
    """
    u = np.asarray(u, dtype=float)
    n = u.size
    spectrum = np.fft.rfft(u)
    freqs = np.fft.rfftfreq(n, 1.0 / fs)
    inside = (freqs >= band[0]) & (freqs <= band[1]) & (freqs > 0) & (freqs < fs / 2)
    return float(math.sqrt(2.0 * float(np.sum(np.abs(spectrum[inside]) ** 2))) / n)
