"""What the monitor returns: a scored stream, one streamed point, contributions; input checks."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolwatch._errors import DataError


class CalibrationWarning(UserWarning):
    """The training set is too small to place the control limit where it claims to be."""


class TrainingDriftWarning(UserWarning):
    """The training data drift over their rounds: they are not in control (break-in)."""


@dataclass
class ChartResult:
    """A monitored stream: statistic, limit, exceedances and the alarm.

    Attributes
    ----------
    statistic : ndarray, shape (n,)
        The chart statistic of every sample; higher is more anomalous.
    limit : float
        The upper control limit ``ucl_``.
    above : ndarray of bool, shape (n,)
        ``statistic > limit``.
    run_length_at : ndarray of int, shape (n,)
        The run rule's count at each point (successive points above the limit so far).
    alarm_index : int or None
        0-based index of the first point at which the rule fires.
    alarm_time : float or None
        ``times[alarm_index]`` when times were given.
    index : ndarray of int, shape (n,)
        Position of each sample in the tool's stream (training samples come first).
    times : ndarray or None
        The times passed to ``score``.
    """

    statistic: np.ndarray
    limit: float
    above: np.ndarray
    run_length_at: np.ndarray
    alarm_index: int | None
    alarm_time: float | None
    index: np.ndarray
    times: np.ndarray | None = None
    chart: str = "t2"
    run_length: int = 7

    @property
    def alarm(self) -> bool:
        """Whether the rule fired anywhere in the stream."""
        return self.alarm_index is not None

    def to_dict(self) -> dict[str, Any]:
        return {
            "chart": self.chart,
            "limit": self.limit,
            "run_length": self.run_length,
            "alarm_index": self.alarm_index,
            "alarm_time": self.alarm_time,
            "statistic": self.statistic.tolist(),
            "above": self.above.tolist(),
            "run_length_at": self.run_length_at.tolist(),
            "index": self.index.tolist(),
            "times": None if self.times is None else self.times.tolist(),
        }


@dataclass(frozen=True)
class PointResult:
    """One streamed sample: its statistic, the limit, and the rule's state after it."""

    statistic: float
    limit: float
    above: bool
    run: int
    alarm: bool
    index: int
    time: float | None = None


@dataclass
class Contributions:
    """Per-feature contributions to the chart statistic of every monitored sample.

    ``values[i, j]`` is feature ``j``'s share of ``statistic[i]``; each row sums to the
    statistic. ``index`` is the point they are read at by default (the alarm).
    """

    values: np.ndarray
    names: list[str]
    statistic: np.ndarray
    index: int | None = None
    chart: str = "t2"
    extra: dict[str, Any] = field(default_factory=dict)

    def at(self, index: int | None = None) -> np.ndarray:
        """Contributions at ``index`` (default: the alarm, else the largest statistic)."""
        i = self.index if index is None else index
        if i is None:
            i = int(np.argmax(self.statistic))
        return self.values[i]

    def top(self, n: int = 10, index: int | None = None) -> list[tuple[str, float]]:
        """The ``n`` largest contributions at ``index`` as ``(name, value)`` pairs."""
        c = self.at(index)
        order = np.argsort(c)[::-1][:n]
        return [(self.names[j], float(c[j])) for j in order]


def check_matrix(X: object, name: str = "X") -> np.ndarray:
    try:
        arr = np.asarray(X, dtype=float)
    except (TypeError, ValueError):
        raise DataError(f"{name} must be a numeric feature matrix") from None
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise DataError(
            f"{name} must be 2-D (samples x features), got shape {arr.shape}; "
            "reshape a single sample with x.reshape(1, -1)"
        )
    bad = ~np.isfinite(arr)
    if bad.any():
        r, c = (int(v[0]) for v in np.nonzero(bad))
        raise DataError(
            f"{name} has {int(bad.sum())} NaN/Inf value(s), the first at row {r}, feature {c}; "
            "drop or re-extract those segments"
        )
    return arr


def check_times(times: object, n: int) -> np.ndarray | None:
    if times is None:
        return None
    t = np.asarray(times, dtype=float).reshape(-1)
    if t.size != n:
        raise DataError(f"times has {t.size} entries but X has {n} samples")
    return t


def is_number(x: object) -> bool:
    return isinstance(x, int | float | np.number) and not isinstance(x, bool)

