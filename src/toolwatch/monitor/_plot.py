"""Figures of a monitored stream: the control chart and the contributions at an alarm."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from toolwatch._errors import DataError
from toolwatch.monitor._contrib import group_contributions, is_nofrf_name
from toolwatch.monitor._monitor import ChartResult, Contributions

#: Most file names written along the top of a chart; beyond, every k-th file is named.
MAX_FILE_LABELS = 30


def seconds_text(t: float) -> str:
    """A time in seconds without float noise: ``22.00000000000002`` -> ``"22 s"``."""
    return f"{round(float(t), 6):g} s"


def point_label(row: Mapping[str, Any]) -> str:
    """Where a point of a feature table comes from, for people.

    ``{"file": "/d/T1_L3_R5.tdms", "time": 22.00000000000002, "layer": 3, "round": 5,
    "segment": 11}`` -> ``"T1_L3_R5.tdms, t = 22 s (L3-R5, segment 11)"``; missing or
    NaN entries are left out.
    """
    def has(key: str) -> bool:
        v = row.get(key)
        return v is not None and not (isinstance(v, float) and math.isnan(v)) \
            and str(v) not in ("", "nan", "<NA>", "None")

    head = []
    if has("file"):
        head.append(os.path.basename(str(row["file"])))
    if has("time"):
        head.append(f"t = {seconds_text(float(row['time']))}")
    where = []
    if has("layer") and has("round"):
        where.append(f"L{int(row['layer'])}-R{int(row['round'])}")
    if has("segment"):
        where.append(f"segment {int(row['segment'])}")
    text = ", ".join(head)
    if where:
        text = f"{text} ({', '.join(where)})" if text else ", ".join(where)
    return text or "(no metadata)"


def _tool_of(meta: Any, tool: str | None) -> str | None:
    if tool not in (None, "", "-"):
        return str(tool)
    if meta is None or "tool" not in meta.columns:
        return None
    tools = [str(t) for t in meta["tool"].dropna().unique() if str(t) not in ("", "nan")]
    return tools[0] if len(tools) == 1 else None


def plot_chart(
    result: ChartResult,
    ax: Any = None,
    train_statistic: np.ndarray | None = None,
    title: str | None = None,
    log: bool = True,
    *,
    meta: Any = None,
    train_meta: Any = None,
    tool: str | None = None,
) -> Any:
    """Draw the chart statistic, the limit and the alarm; return the Axes.

    With ``meta`` (the feature table's metadata rows of the scored points, e.g.
    ``TableSelection.meta``) the chart is drawn against the position in the tool's
    stream — training first, then monitoring, across files — with the file boundaries
    marked and named, the training part shaded, the measured wear (``wear`` column) on a
    second axis and the alarm annotated with its file and time.

    Parameters
    ----------
    result : ChartResult
        From :meth:`Monitor.score`.
    ax : matplotlib Axes, optional
    train_statistic : ndarray, optional
        The training part of the stream (``Monitor.train_statistic_``), drawn first.
    title : str, optional
        Default: ``"tool T1: t2 chart"`` (the tool from ``tool`` or ``meta``).
    log : bool, default True
        Logarithmic y axis (statistics span decades once a tool wears).
    meta : DataFrame, optional
        One row per scored point (columns such as ``file, time, layer, round, segment,
        wear, tool``).
    train_meta : DataFrame, optional
        The same for the training points (its files and wear are drawn too when it has
        one row per training point).
    tool : str, optional
        The tool's name for the title.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(10, 4) if meta is not None else (9, 3.5))
    if meta is not None:
        if len(meta) != len(result.statistic):
            raise DataError(f"meta has {len(meta)} rows but the chart {len(result.statistic)} "
                            "points; pass the metadata of the scored rows")
        return _plot_stream(result, ax, train_statistic, title, log, meta, train_meta, tool)
    times = result.times
    if times is not None and not np.all(np.diff(np.asarray(times, dtype=float)) > 0):
        times = None  # times restarting per file would zig-zag: the stream position instead
    x = result.index if times is None else times
    if train_statistic is not None and times is None:
        n0 = int(result.index[0]) - len(train_statistic) if len(result.index) else 0
        ax.plot(np.arange(n0, n0 + len(train_statistic)), train_statistic, color="0.6", lw=1,
                label="training")
    ax.plot(x, result.statistic, color="C0", lw=1, label=f"{result.chart} statistic")
    ax.axhline(result.limit, color="C3", ls="--", lw=1, label=f"UCL = {result.limit:.3g}")
    if result.alarm_index is not None:
        xa = x[result.alarm_index]
        ax.axvline(xa, color="C3", lw=1.5)
        ax.plot([xa], [result.statistic[result.alarm_index]], "o", color="C3",
                label=f"alarm at {xa:g}")
    if log and np.all(result.statistic > 0):
        ax.set_yscale("log")
    ax.set_xlabel("point in the tool's stream" if times is None else "time (s)")
    ax.set_ylabel("statistic")
    name = _tool_of(None, tool)
    ax.set_title(title or (f"tool {name}: {result.chart} chart" if name
                           else f"{result.chart} chart"))
    ax.legend(loc="upper left", fontsize=8)
    return ax


def _plot_stream(result: ChartResult, ax: Any, train_statistic: np.ndarray | None,
                 title: str | None, log: bool, meta: Any, train_meta: Any,
                 tool: str | None) -> Any:
    import pandas as pd
    from matplotlib.transforms import blended_transform_factory

    train = (np.asarray(train_statistic, dtype=float) if train_statistic is not None
             else np.empty(0))
    n_train = len(train)
    start = int(result.index[0]) - n_train if len(result.index) else 0
    x_train = np.arange(start, start + n_train)
    x = np.asarray(result.index, dtype=float)
    rows = meta.reset_index(drop=True)
    if train_meta is not None and len(train_meta) == n_train:
        rows = pd.concat([train_meta.reset_index(drop=True), rows], ignore_index=True)
        x_all = np.concatenate([x_train, x])
    else:
        x_all = x
    if n_train:
        ax.axvspan(start - 0.5, start + n_train - 0.5, color="0.92", zorder=0,
                   label=f"training ({n_train} points)")
        ax.plot(x_train, train, color="0.45", lw=0.9)
    ax.plot(x, result.statistic, color="C0", lw=1, label=f"{result.chart} statistic")
    ax.axhline(result.limit, color="C3", ls="--", lw=1, label=f"UCL = {result.limit:.3g}")
    stats = np.concatenate([train, np.asarray(result.statistic, dtype=float)])
    if log and stats.size and np.all(stats > 0):
        ax.set_yscale("log")
    n_files = 0
    if "file" in rows.columns:
        # pandas 3 keeps missing values missing under astype(str): map them to ""
        files = np.array(["" if pd.isna(v) else str(v) for v in rows["file"]], dtype=object)
        starts = [0, *np.flatnonzero(files[1:] != files[:-1]) + 1]
        n_files = len(starts)
        step = max(1, math.ceil(n_files / MAX_FILE_LABELS))
        top = blended_transform_factory(ax.transData, ax.transAxes)
        for k, i in enumerate(starts):
            if i > 0:
                ax.axvline(x_all[i] - 0.5, color="0.7", lw=0.5, ls=":", zorder=1)
            if k % step == 0 and files[i]:
                ax.text(x_all[i] - 0.4, 1.0, os.path.splitext(os.path.basename(files[i]))[0],
                        transform=top, rotation=90, fontsize=6, va="bottom", ha="left",
                        color="0.35")
    if "wear" in rows.columns:
        wear = pd.to_numeric(rows["wear"], errors="coerce").to_numpy(dtype=float)
        if np.isfinite(wear).any():
            ax2 = ax.twinx()
            ax2.step(x_all, wear, where="mid", color="C2", lw=1, alpha=0.8)
            ax2.set_ylabel("flank wear VB (µm)", color="C2")
            ax2.tick_params(axis="y", colors="C2")
    if result.alarm_index is not None:
        i = int(result.alarm_index)
        xa, ya = x[i], float(result.statistic[i])
        label = point_label(meta.iloc[i].to_dict())
        ax.axvline(xa, color="C3", lw=1.2)
        ax.plot([xa], [ya], "o", color="C3", label=f"alarm: {label}")
        ax.annotate(f"alarm\n{label}", (xa, ya), xytext=(-10, 10), textcoords="offset points",
                    ha="right", fontsize=7, color="C3",
                    bbox={"boxstyle": "round", "fc": "white", "ec": "C3", "alpha": 0.85})
    ax.set_xlabel("point in the tool's stream (training, then monitoring"
                  + (f"; {n_files} files" if n_files else "") + ")")
    ax.set_ylabel(f"{result.chart} statistic")
    name = _tool_of(meta, tool)
    ax.set_title(title or (f"tool {name}: {result.chart} chart" if name
                           else f"{result.chart} chart"), pad=40 if n_files else 6)
    ax.legend(loc="upper left", fontsize=7)
    return ax


def plot_contributions(
    contrib: Contributions,
    index: int | None = None,
    kind: str = "bar",
    top: int = 20,
    ax: Any = None,
    span: int = 40,
    *,
    grouped: bool | str = "auto",
    bands_per_order: int = 4,
    label: str | None = None,
) -> Any:
    """Bar chart of the contributions at one point, or a heat map around it.

    NOFRF features (``"G<n>@<f>Hz"``) are summed by order and frequency band
    (:func:`~toolwatch.monitor._contrib.group_contributions`; ``grouped="auto"``, the
    default, does so when the names are NOFRF bins): neighbouring bins are so correlated
    that one by one they give many identical bars. The grouped bar chart shows every
    group, coloured by order, with its share of the statistic; ungrouped, the ``top``
    largest features. ``kind="heatmap"`` shows every feature or group (rows) over
    ``span`` samples before the point (columns). ``label`` names the point (e.g.
    :func:`point_label` of its row).
    """
    import matplotlib.pyplot as plt

    if kind not in ("bar", "heatmap"):
        raise DataError(f"kind must be 'bar' or 'heatmap', got {kind!r}")
    if grouped not in (True, False, "auto"):
        raise DataError(f"grouped must be True, False or 'auto', got {grouped!r}")
    i = contrib.index if index is None else index
    if i is None:
        i = int(np.argmax(contrib.statistic))
    if grouped == "auto":
        grouped = any(is_nofrf_name(n) for n in contrib.names)
    shown = group_contributions(contrib, bands_per_order) if grouped else contrib
    if ax is None:
        _, ax = plt.subplots(figsize=(8, 4))
    where = label or f"point {i}"
    if kind == "bar":
        if grouped:
            names, values = list(shown.names), shown.at(i)
            colors = [f"C{_order_of(n) % 10}" for n in names]
        else:
            pairs = shown.top(top, i)
            names, values = [p[0] for p in pairs], np.array([p[1] for p in pairs])
            colors = ["C0"] * len(names)
        ax.barh(names[::-1], values[::-1], color=colors[::-1])
        total = float(contrib.statistic[i])
        if grouped and total:
            for k, v in enumerate(values[::-1]):
                ax.annotate(f"{100 * v / total:.0f} %", (v, k), xytext=(3, 0),
                            textcoords="offset points", va="center", fontsize=7)
        ax.axvline(0, color="0.5", lw=0.6)
        how = " (summed by order and band)" if grouped else ""
        ax.set_xlabel(f"contribution to {contrib.chart} = {total:.4g} at {where}{how}")
        ax.tick_params(axis="y", labelsize=7)
        return ax
    lo = max(0, i - span + 1)
    img = ax.imshow(shown.values[lo : i + 1].T, aspect="auto", origin="lower",
                    extent=(lo - 0.5, i + 0.5, -0.5, len(shown.names) - 0.5), cmap="magma")
    ax.set_xlabel(f"point (up to {where})")
    ax.set_ylabel("order and band" if grouped else "feature")
    if len(shown.names) <= 30:
        ax.set_yticks(range(len(shown.names)), shown.names, fontsize=7)
    ax.figure.colorbar(img, ax=ax, label="contribution")
    return ax


def _order_of(name: str) -> int:
    """The NOFRF order of a group label ``"G2 334-339 Hz"`` (0 for other features)."""
    head = name.split(" ", 1)[0]
    return int(head[1:]) if head.startswith("G") and head[1:].isdigit() else 0


def training_rows(mon: Any, path: str | os.PathLike[str], tool: str | None) -> Any:
    """The metadata of the rows ``mon`` was trained on, read from the table at ``path``.

    None when the monitor does not record its training condition, or when that
    condition does not select one row per training point of this table (a monitor
    trained on another table): the chart is then drawn without the training files.
    """
    from toolwatch.monitor._tables import select_rows

    extra = getattr(mon, "extra_", None) or {}
    where = extra.get("train_where")
    if not where:
        return None
    try:
        sel = select_rows(path, where, tool)
    except DataError:
        return None
    n = len(getattr(mon, "train_statistic_", ()))
    return sel.meta if len(sel.meta) == n else None

