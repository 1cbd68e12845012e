"""Types shared by the study's modules (the run, Table II, the replication)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

__all__ = ["ChartTrace", "Skipped", "StudyResult"]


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


@dataclass(frozen=True)
class Skipped:
    """A tool (or one chart of a tool) that the study could not train, and why.

    Attributes
    ----------
    tool : str
    reason : str
        One line: what is wrong and what to do (e.g. too few training segments).
    chart : str or None
        The chart left out; None when every chart of the tool was.
    """

    tool: str
    reason: str
    chart: str | None = None

    def to_dict(self) -> dict[str, str | None]:
        return {"tool": self.tool, "chart": self.chart, "reason": self.reason}

    @classmethod
    def from_dict(cls, d: dict[str, str | None]) -> Skipped:
        return cls(str(d["tool"]), str(d["reason"]), d.get("chart"))


@dataclass
class StudyResult:
    """Everything the study computed; :func:`load_study` reads it back from ``out_dir``.

    Attributes
    ----------
    manifest : DataFrame
        The round cuts (file, tool, layer, round, wear_um).
    features : dict of str to DataFrame
        Feature table per feature set (one row per usable segment).
    charts : dict of (tool, chart) to ChartTrace
        Every chart of every tool.
    table : DataFrame
        Table II (see :func:`table_ii`).
    alarms : DataFrame
        One row per tool and chart: alarm round, wear there, rounds before or after the
        wear reached the threshold.
    gaps : list of str
        Problems worked around (round cuts without usable segments, wear not measured).
    timings : dict of str to float
        Seconds per stage.
    warnings : list of str
        What the feature extractors warned about, one line per feature set and warning
        category with the number of segments concerned (e.g. NOFRFs from a Volterra
        series that does not converge); each segment's own warnings are in the feature
        tables' ``warnings`` column.
    config : dict
        The configuration that produced the result.
    versions : dict of str to str
        Python and library versions.
    skipped : list of Skipped
        Tools (``chart`` None) or charts of a tool that could not be trained, with the
        reason; the study went on without them (``strict=True`` stops instead).
    alternatives : DataFrame
        The alternative charts' alarms, one row per tool and chart (see
        :func:`alternatives_table`); ``table`` holds the paper's two charts.
    """

    manifest: pd.DataFrame
    features: dict[str, pd.DataFrame]
    charts: dict[tuple[str, str], ChartTrace]
    table: pd.DataFrame
    alarms: pd.DataFrame
    gaps: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    versions: dict[str, str] = field(default_factory=dict)
    out_dir: Path | None = None
    warnings: list[str] = field(default_factory=list)
    skipped: list[Skipped] = field(default_factory=list)
    alternatives: pd.DataFrame = field(default_factory=pd.DataFrame)

    @property
    def tools(self) -> list[str]:
        """The tools, in manifest order."""
        return list(dict.fromkeys(self.manifest["tool"].astype(str)))

    @property
    def notes(self) -> list[str]:
        """The monitors' calibration warnings, chart by chart."""
        return [note for trace in self.charts.values() for note in trace.notes]
