"""Figures like the paper's Figs 3-7, drawn with matplotlib's object API (no pyplot state)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from toolwatch.parallel import Executor
from toolwatch.study import META_COLUMNS, ChartTrace, StudyResult, round_label

TRAIN_COLOR = "tab:green"
MONITOR_COLOR = "tab:red"
WEAR_COLOR = "tab:blue"

#: Title height in axes units, given explicitly: matplotlib then keeps it there instead of
#: measuring every tick label of the axes and its twin at each draw to move the title
#: above them (40 % of the figures' drawing time). Nothing of these figures sits under a
#: title: no top ticks or labels, and a y offset text ("1e5") stays at the left end.
TITLE_Y = 1.0


def plot_nofrf_magnitudes(features: pd.DataFrame, train: np.ndarray, tool: str,
                          *, train_label: str = "training", monitor_label: str = "monitoring"
                          ) -> Figure:
    """Fig. 3 of the paper: every NOFRF feature vector of one tool, training vs monitoring.

    Parameters
    ----------
    features : DataFrame
        The tool's NOFRF feature table (metadata columns then ``|G_n|`` values, orders
        one after the other).
    train : ndarray of bool
        Which rows are training segments (left panel); the others go right.
    tool : str
        Tool name for the title.
    train_label, monitor_label : str
        Panel titles (e.g. ``"layers 1-2"``, ``"layers 3-6"``).

    Returns
    -------
    Figure
        Two panels sharing a logarithmic magnitude axis.
    """
    values = features.drop(columns=[c for c in META_COLUMNS if c in features]).to_numpy(float)
    idx = np.arange(values.shape[1])
    fig = Figure(figsize=(10, 3.8))
    fig.subplots_adjust(left=0.08, right=0.98, top=0.9, bottom=0.14, wspace=0.06)
    axes = fig.subplots(1, 2, sharey=True)
    boundaries = _order_boundaries(list(features.columns[len(META_COLUMNS):]))
    for ax, rows, color, label in ((axes[0], values[train], TRAIN_COLOR, train_label),
                                   (axes[1], values[~train], MONITOR_COLOR, monitor_label)):
        positive = np.where(rows > 0, rows, np.nan)
        # one line per order of each vector: no jump drawn from |G_n| to |G_n+1|
        cuts = [0, *boundaries, len(idx)]
        segs = [np.column_stack([idx[a:b], r[a:b]]) for r in positive
                for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
        ax.add_collection(LineCollection(segs, colors=color, linewidths=0.4,
                                         alpha=min(1.0, 20.0 / max(len(positive), 1))))
        ax.set_yscale("log")
        ax.set_xlim(0, max(len(idx) - 1, 1))
        ax.set_title(f"{tool_name(tool)}: {label} ({len(rows)} feature vectors)", fontsize=10,
                     y=TITLE_Y)
        ax.set_xlabel("frequency index (|G1|, |G2|, |G3| one after the other)")
        for b in boundaries:
            ax.axvline(b - 0.5, color="0.6", linewidth=0.6, linestyle=":")
        ax.grid(True, which="major", alpha=0.3)
    finite = values[np.isfinite(values) & (values > 0)]
    if finite.size:
        axes[0].set_ylim(finite.min() / 2, finite.max() * 2)
    axes[0].set_ylabel("NOFRF magnitude |G_n|")
    return fig


def tool_name(tool: str) -> str:
    """``"tool 1"`` for a bare number, the name itself otherwise (``"T1"``)."""
    return f"tool {tool}" if str(tool).isdigit() else str(tool)


def _order_boundaries(names: Sequence[str]) -> list[int]:
    """Column positions where the NOFRF order changes (names like ``G2@344Hz``)."""
    prefixes = [n.split("@")[0].split("_")[0] for n in names]
    return [i for i in range(1, len(prefixes)) if prefixes[i] != prefixes[i - 1]]


def draw_chart(ax: Axes, trace: ChartTrace, title: str, *, threshold: float = 300.0,
               log: bool = True) -> None:
    """One control chart on ``ax``: statistic, UCL, alarm, wear on a second axis.

    Training points are green, monitoring points red; the dashed line is the upper
    control limit, the vertical line the alarm (7th successive point above the limit);
    the blue step line on the right axis is the measured flank wear VB with the wear
    threshold dotted. Layer boundaries are marked on the x axis.
    """
    rows = trace.rows
    k = np.arange(len(rows))
    stat = rows["statistic"].to_numpy(float)
    train = (rows["phase"] == "train").to_numpy()
    ax.plot(k[train], stat[train], ".", ms=2.5, color=TRAIN_COLOR, label="training")
    ax.plot(k[~train], stat[~train], ".", ms=2.5, color=MONITOR_COLOR, label="monitoring")
    ax.plot(k, rows["limit"].to_numpy(float), "--", color="k", linewidth=1,
            label="control limit")
    if log and np.nanmin(np.where(stat > 0, stat, np.nan), initial=np.inf) < np.inf:
        ax.set_yscale("log")
    if trace.alarm is not None:
        a = rows.iloc[trace.alarm]
        ax.axvline(trace.alarm, color="darkorange", linewidth=1.5,
                   label=f"alarm {round_label(a['layer'], a['round'])}")
    layers = rows["layer"].to_numpy()
    starts = [0] + [i for i in range(1, len(layers)) if layers[i] != layers[i - 1]]
    ax.set_xticks(starts, [f"L{layers[i]}" for i in starts])
    ax.set_xlim(0, max(len(rows) - 1, 1))
    ax.grid(True, axis="x", alpha=0.3)
    ax.set_ylabel(f"{_statistic_name(trace)}")
    ax.set_title(title, fontsize=10, y=TITLE_Y)
    wear = rows["wear"].to_numpy(float)
    twin = ax.twinx()
    if np.isfinite(wear).any():
        twin.step(k, wear, where="post", color=WEAR_COLOR, linewidth=1.2, label="VB")
        twin.axhline(threshold, color=WEAR_COLOR, linestyle=":", linewidth=1,
                     label=f"VB = {threshold:g} µm")
        twin.set_ylim(0, max(np.nanmax(wear), threshold) * 1.1)
    twin.set_ylabel("flank wear VB (µm)", color=WEAR_COLOR)
    twin.tick_params(axis="y", colors=WEAR_COLOR)
    handles, labels = ax.get_legend_handles_labels()
    h2, l2 = twin.get_legend_handles_labels()
    ax.legend(handles + h2, labels + l2, loc="upper left", fontsize=7, markerscale=3,
              framealpha=0.85)


def _stacked(n: int) -> Figure:
    """A figure for ``n`` charts one above the other, margins fixed (cheaper than layout)."""
    height = 3.2 * n
    fig = Figure(figsize=(10, height))
    fig.subplots_adjust(left=0.08, right=0.91, top=1 - 0.35 / height,
                        bottom=0.55 / height, hspace=0.45)
    return fig


def _statistic_name(trace: ChartTrace) -> str:
    return "MEWMA T²" if "mewma" in trace.chart else "T²"


def plot_tool_charts(traces: Sequence[ChartTrace], titles: Sequence[str], tool: str,
                     *, threshold: float = 300.0) -> Figure:
    """Figs 4-6 of the paper: the charts of one tool stacked, e.g. (a) NOFRF, (b) signal."""
    fig = _stacked(len(traces))
    axes = np.atleast_1d(fig.subplots(len(traces), 1))
    for i, (ax, trace, title) in enumerate(zip(axes, traces, titles, strict=True)):
        draw_chart(ax, trace, f"({chr(97 + i)}) {tool_name(tool)}, {title}",
                   threshold=threshold)
    axes[-1].set_xlabel("sample (segment) index; ticks at the start of each layer")
    return fig


def plot_charts_by_tool(traces: Sequence[ChartTrace], title: str,
                        *, threshold: float = 300.0) -> Figure:
    """Fig. 7 of the paper: one chart kind (e.g. without moving window), one panel per tool."""
    fig = _stacked(len(traces))
    axes = np.atleast_1d(fig.subplots(len(traces), 1))
    for i, (ax, trace) in enumerate(zip(axes, traces, strict=True)):
        draw_chart(ax, trace, f"({chr(97 + i)}) {tool_name(trace.tool)}, {title}",
                   threshold=threshold)
    axes[-1].set_xlabel("sample (segment) index; ticks at the start of each layer")
    return fig


@dataclass(frozen=True)
class FigureJob:
    """One figure to draw and save as PNG (a picklable work item of :func:`make_figures`).

    Attributes
    ----------
    key : str
        The figure's key in the report (``fig3_<tool>``, ``charts_<tool>``, ...).
    plot : callable
        The function drawing it (:func:`plot_nofrf_magnitudes`, :func:`plot_tool_charts`,
        :func:`plot_charts_by_tool`), called with ``args`` and ``kwargs``.
    path : Path
        The PNG file.
    dpi : int
    cost : int
        Rough drawing cost, in chart panels (a Fig. 3, thousands of lines, counts 4): the
        costlier figures go to the workers first, so that the last ones end together.
    """

    key: str
    plot: Callable[..., Figure]
    args: tuple[Any, ...]
    kwargs: dict[str, Any]
    path: Path
    dpi: int
    cost: int


def draw_figure(job: FigureJob) -> Path:
    """Draw one figure and save it (in this process, or in a worker of an executor)."""
    job.plot(*job.args, **job.kwargs).savefig(job.path, dpi=job.dpi)
    return job.path


def figure_jobs(result: StudyResult, out_dir: str | Path, *, dpi: int = 110
                ) -> list[FigureJob]:
    """The figures of a study as work items, in the order the report shows them."""
    out = Path(out_dir)
    threshold = float(result.config.get("wear_threshold_um", 300.0))
    specs = result.config.get("charts", {})
    label = {name: spec.get("label", name) for name, spec in specs.items()}
    jobs: list[FigureJob] = []

    def add(key: str, plot: Callable[..., Figure], cost: int, *args: Any,
            **kwargs: Any) -> None:
        jobs.append(FigureJob(key, plot, args, kwargs, out / f"{key}.png", dpi, cost))

    train_where = result.config.get("train_where", "layer <= 2")
    nofrf = result.features.get("nofrf")
    for tool in result.tools:
        if nofrf is not None:
            table = nofrf[nofrf["tool"].astype(str) == str(tool)]
            if len(table):
                train = np.asarray(table.eval(train_where), dtype=bool)
                add(f"fig3_{tool}", plot_nofrf_magnitudes, 4, table, train, str(tool),
                    train_label=_layers(table[train]), monitor_label=_layers(table[~train]))
        main = [c for c in ("nofrf", "stats") if (tool, c) in result.charts]
        if main:
            add(f"charts_{tool}", plot_tool_charts, len(main),
                [result.charts[(tool, c)] for c in main], [label.get(c, c) for c in main],
                str(tool), threshold=threshold)
    no_window = [result.charts[(t, "nofrf_window1")] for t in result.tools
                 if (t, "nofrf_window1") in result.charts]
    if no_window:
        add("fig7", plot_charts_by_tool, len(no_window), no_window,
            label.get("nofrf_window1", "no moving window"), threshold=threshold)
    alt = [c for c in specs if c not in ("nofrf", "stats", "nofrf_window1")]
    for tool in result.tools:
        have = [c for c in alt if (tool, c) in result.charts]
        if have:
            add(f"alternatives_{tool}", plot_tool_charts, len(have),
                [result.charts[(tool, c)] for c in have], [label.get(c, c) for c in have],
                str(tool), threshold=threshold)
    return jobs


def make_figures(result: StudyResult, out_dir: str | Path, *, dpi: int = 110,
                 executor: Executor | None = None) -> dict[str, Path]:
    """Draw every figure of a study and save it as PNG under ``out_dir``.

    Parameters
    ----------
    result : StudyResult
    out_dir : str or Path
    dpi : int
    executor : toolwatch.parallel.Executor, optional
        Draws the figures, one per work item, the largest first (e.g. the study's pool of
        worker processes: each figure is drawn with Agg where it is computed); in this
        process by default. The files are the same either way.

    Returns
    -------
    dict of str to Path
        Figure key (``fig3_<tool>``, ``charts_<tool>``, ``fig7``, ``alternatives_<tool>``)
        -> PNG file, in the order the report shows them.
    """
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    jobs = figure_jobs(result, out_dir, dpi=dpi)
    if executor is None or len(jobs) < 2:
        return {job.key: draw_figure(job) for job in jobs}
    largest = sorted(jobs, key=lambda job: -job.cost)
    drawn = dict(zip((job.key for job in largest),
                     executor.map(draw_figure, largest, chunksize=1), strict=True))
    return {job.key: drawn[job.key] for job in jobs}


def _layers(table: pd.DataFrame) -> str:
    layers = sorted(set(int(v) for v in table["layer"]))
    if not layers:
        return "no segments"
    if layers == list(range(layers[0], layers[-1] + 1)) and len(layers) > 1:
        return f"layers {layers[0]}-{layers[-1]}"
    return ("layer " if len(layers) == 1 else "layers ") + ", ".join(map(str, layers))
