"""Types shared by the study's modules (the run, Table II, the replication)."""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd

__all__ = ["ChartTrace"]


@dataclass
class ChartTrace:
    """One control chart over one tool's life: training then monitoring, point by point.

    Attributes
    ----------
    tool, chart, features : str
        Tool, chart name (a key of the study's charts) and feature set.
    rows : DataFrame
        One row per point: ``layer, round, segment, wear, phase`` (``"train"`` or
        ``"monitor"``), ``statistic`` and ``limit`` (the UCL at that point).
    alarm : int or None
        Position in ``rows`` of the point where the run rule first fired, or None.
    arl0 : float or None
        In-control average run length (points) by block bootstrap of the training
        stream, as the monitor estimated it when fitting.
    notes : list of str
        Calibration warnings of the monitor (e.g. too few training points for the tail).
    arl0_censored : bool
        Some bootstrap streams ran to the length cap without an alarm, so ``arl0`` is a
        lower bound.
    """

    tool: str
    chart: str
    features: str
    rows: pd.DataFrame
    alarm: int | None
    arl0: float | None = None
    notes: list[str] = field(default_factory=list)
    arl0_censored: bool = False

    @property
    def n_train(self) -> int:
        """Number of training points."""
        return int((self.rows["phase"] == "train").sum())
