"""Helpers shared by the readers: sampling rate from attributes or time vectors."""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._errors import FileFormatError

#: Attribute / variable names holding a sampling rate in Hz.
FS_KEYS = ("fs", "sampling_rate", "sample_rate", "samplerate", "sampling_frequency", "sfreq",
           "srate", "rate")
#: Attribute / variable names holding a sample interval in seconds (fs = 1 / value).
DT_KEYS = ("wf_increment", "dt", "sampling_interval", "sample_interval", "increment")
#: Names of time columns / vectors (seconds) from which fs is derived.
TIME_KEYS = ("time", "t", "time_s", "timestamp", "times")
#: Attribute names holding a physical unit.
UNIT_KEYS = ("unit_string", "unit", "units")


def fs_from_attrs(attrs: Mapping[str, Any]) -> float | None:
    """Sampling rate from ``fs``-like or ``dt``-like entries of ``attrs`` (case-insensitive)."""
    folded = {str(k).casefold(): v for k, v in attrs.items()}
    for key in FS_KEYS:
        value = _scalar(folded.get(key))
        if value is not None and value > 0:
            return value
    for key in DT_KEYS:
        value = _scalar(folded.get(key))
        if value is not None and value > 0:
            return 1.0 / value
    return None


def unit_from_attrs(attrs: Mapping[str, Any]) -> str:
    """Physical unit from ``unit``-like entries of ``attrs``, ``""`` if none."""
    folded = {str(k).casefold(): v for k, v in attrs.items()}
    for key in UNIT_KEYS:
        if key in folded:
            value = folded[key]
            if isinstance(value, bytes):
                value = value.decode("utf-8", "replace")
            if isinstance(value, np.ndarray) and value.size == 1:
                value = value.item()
            return str(value)
    return ""


def _scalar(value: Any) -> float | None:
    if value is None or isinstance(value, bool | str | bytes):
        return None
    arr = np.asarray(value)
    if arr.size != 1 or not np.issubdtype(arr.dtype, np.number):
        return None
    out = float(arr.reshape(-1)[0])
    return out if math.isfinite(out) else None


def is_time_name(name: str) -> bool:
    """Whether a column / variable name denotes the time axis (``time``, ``t [s]``, ...)."""
    base = name.strip().split("[")[0].split("(")[0].strip().casefold()
    return base in TIME_KEYS


def fs_from_time(t: np.ndarray, path: Path, name: str) -> float:
    """Sampling rate of a uniformly sampled time vector in seconds (Eq.: fs = 1 / Δt)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    if t.size < 2:
        raise FileFormatError(f"time column '{name}' of {path.name} has {t.size} value(s); "
                              "pass fs=... (CLI: --fs HZ)")
    dt = np.diff(t)
    step = float(np.median(dt))
    if not (math.isfinite(step) and step > 0) or np.max(np.abs(dt - step)) > 1e-3 * step:
        raise FileFormatError(
            f"time column '{name}' of {path.name} is not uniformly increasing; "
            "resample the recording or pass fs=... (CLI: --fs HZ)"
        )
    return 1.0 / step


def jsonable(value: Any) -> Any:
    """A JSON-friendly copy of a metadata value (NumPy scalars, dates, bytes)."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.datetime64):
        return str(value)
    if isinstance(value, _dt.datetime | _dt.date):
        return value.isoformat()
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist()) if value.size <= 64 else f"<array {value.shape}>"
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    return str(value)


def strict_json(value: Any, path: str = "",
                leaf: Callable[[Any], Any] = jsonable) -> tuple[Any, list[str]]:
    """A copy of ``value`` with NaN and infinite floats as None, and their paths.

    Paths read like ``"channels[0].rms"``. Dicts, lists and tuples are walked; other
    values are converted by ``leaf`` (default :func:`jsonable`), and walked again when it
    gives a list or dict.
    """
    if isinstance(value, Mapping):
        out, paths = {}, []
        for k, v in value.items():
            out[str(k)], sub = strict_json(v, f"{path}.{k}" if path else str(k), leaf)
            paths += sub
        return out, paths
    if isinstance(value, list | tuple):
        items, paths = [], []
        for j, v in enumerate(value):
            item, sub = strict_json(v, f"{path}[{j}]", leaf)
            items.append(item)
            paths += sub
        return items, paths
    value = leaf(value)
    if isinstance(value, list | dict):
        return strict_json(value, path, leaf)
    if isinstance(value, float) and not math.isfinite(value):
        return None, [path]
    return value, []
