"""What the monitor returns: a scored stream, one streamed point, contributions; input checks."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from sklearn.exceptions import NotFittedError as _SklearnNotFittedError

from toolwatch._errors import DataError, NotFittedError

if TYPE_CHECKING:
    import pandas as pd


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

    def to_frame(self) -> pd.DataFrame:
        """The stream as a pandas DataFrame, one row per sample.

        Returns
        -------
        pandas.DataFrame
            Indexed by ``index`` (the position in the tool's stream), with the columns
            ``time`` (NaN without times), ``statistic``, ``limit``, ``above``,
            ``run_length_at`` and ``alarm`` (True from ``alarm_index`` on: the rule has
            fired at or before the sample). ``attrs`` holds ``chart``, ``run_length``,
            ``alarm_index`` and ``alarm_time``.
        """
        import pandas as pd

        n = len(self.statistic)
        alarm = np.zeros(n, dtype=bool)
        if self.alarm_index is not None:
            alarm[self.alarm_index:] = True
        frame = pd.DataFrame(
            {
                "time": (np.full(n, np.nan) if self.times is None
                         else np.asarray(self.times, dtype=float)),
                "statistic": np.asarray(self.statistic, dtype=float),
                "limit": np.full(n, float(self.limit)),
                "above": np.asarray(self.above, dtype=bool),
                "run_length_at": np.asarray(self.run_length_at, dtype=np.int64),
                "alarm": alarm,
            },
            index=pd.Index(np.asarray(self.index, dtype=np.int64), name="index"),
        )
        frame.attrs.update({"chart": self.chart, "run_length": self.run_length,
                            "alarm_index": self.alarm_index, "alarm_time": self.alarm_time})
        return frame

    def to_dict(self) -> dict[str, Any]:
        """Every field as JSON types (lists for the arrays)."""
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


class MonitorNotFittedError(NotFittedError, _SklearnNotFittedError):
    """A method of an untrained monitor: toolwatch's NotFittedError, and scikit-learn's
    (what ``sklearn.utils.validation.check_is_fitted`` raises), so both catch it."""


class FeatureTypeError(DataError, TypeError):
    """A feature matrix holding values that are not numbers (a ``TypeError`` too, as
    NumPy's own conversion error is)."""


def check_matrix(X: object, name: str = "X", *, two_d: bool = False) -> np.ndarray:
    """``X`` as a finite float matrix (samples x features), or a one-line DataError.

    A 1-D ``X`` is one sample unless ``two_d`` (scikit-learn's methods), where it is
    refused with the reshape to use.
    """
    if hasattr(X, "tocsr") or type(X).__module__.startswith("scipy.sparse"):
        raise DataError(f"{name} is a sparse matrix; sparse input is not supported: pass a "
                        "dense array, e.g. X.toarray()")
    try:
        raw = np.asarray(X)
        if np.iscomplexobj(raw):
            raise DataError(f"Complex data not supported: {name} holds complex numbers; "
                            "pass real features, e.g. np.abs(X)")
        arr = np.asarray(raw, dtype=float)
    except TypeError as exc:
        raise FeatureTypeError(f"{name} must be a numeric feature matrix ({exc})") from None
    except DataError:
        raise
    except ValueError as exc:
        raise DataError(f"{name} must be a numeric feature matrix ({exc})") from None
    if arr.ndim == 1 and two_d:
        raise DataError(
            f"{name} must be 2-D (samples x features), got a 1-D array of shape "
            f"{arr.shape}; Reshape your data using x.reshape(1, -1) for a single sample"
        )
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise DataError(
            f"{name} must be 2-D (samples x features), got shape {arr.shape}; "
            "reshape a single sample with x.reshape(1, -1)"
        )
    for axis, what in ((1, "feature"), (0, "sample")):
        if arr.shape[axis] == 0:
            raise DataError(f"{name} has 0 {what}(s) (shape={arr.shape}) while a minimum of "
                            f"1 is required; pass a non-empty feature matrix")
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

