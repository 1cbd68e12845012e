"""Figure of a wear-estimate stream: estimate, prediction interval, limit, alarm, VB."""

from __future__ import annotations

from typing import Any

import numpy as np

from toolwatch.monitor._wear import WearResult


def plot_wear(result: WearResult, measured: np.ndarray | None = None, ax: Any = None,
              title: str | None = None) -> Any:
    """Draw the VB estimate with its interval, the wear limit and the alarm; return the Axes.

    Parameters
    ----------
    result : WearResult
        From :meth:`WearEstimator.score`.
    measured : ndarray, optional
        Measured VB of the same rows (µm; NaN where not measured), drawn as dots.
    ax : matplotlib Axes, optional
    title : str, optional
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(9, 3.5))
    n = result.estimate.size
    t = result.times
    by_time = t is not None and bool(np.all(np.diff(t) > 0))  # else times restart per file
    x = t if by_time and t is not None else np.arange(n)
    finite = np.isfinite(result.lower) & np.isfinite(result.upper)
    if finite.any():
        ax.fill_between(x, np.where(finite, result.lower, np.nan),
                        np.where(finite, result.upper, np.nan), color="C2", alpha=0.2, lw=0,
                        label=f"{result.coverage:.0%} interval")
    ax.plot(x, result.estimate, color="C2", lw=1, label="VB estimate")
    if measured is not None:
        ax.plot(x, measured, ".", color="C1", ms=3, label="measured VB")
    ax.axhline(result.limit, color="C3", ls="--", lw=1, label=f"limit {result.limit:g} µm")
    if result.alarm_index is not None:
        xa = x[result.alarm_index]
        ax.axvline(xa, color="C3", lw=1.5)
        ax.plot([xa], [result.estimate[result.alarm_index]], "o", color="C3",
                label=f"wear alarm at {xa:g}")
    ax.set_xlabel("time" if by_time else "segment")
    ax.set_ylabel("VB (µm)")
    if title:
        ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    return ax
