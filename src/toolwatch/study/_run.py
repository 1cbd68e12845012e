"""The paper's experiment: per tool, train the charts on early layers and monitor the rest."""

from __future__ import annotations

import logging
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import DataError, ToolwatchError
from toolwatch.features import FeatureExtractor
from toolwatch.parallel import SerialExecutor
from toolwatch.study._extract import (
    META_COLUMNS,
    extract_features,
    extraction_config,
    study_extractors,
)
from toolwatch.study._manifest import read_manifest
from toolwatch.study._persist import FORMAT, load_study, save_study, software_versions
from toolwatch.study._plan import check_tools, train_mask
from toolwatch.study._spawn import pool_errors, refuse_in_spawned_import
from toolwatch.study._table import alarm_rows, alternatives_table, table_ii
from toolwatch.study._types import ChartTrace, Skipped, StudyResult

logger = logging.getLogger(__name__)

#: The paper's chart (Sec. III.B): PCA to 99 % variance, moving window w = 20, KDE limit
#: at the 0.1 % significance level (Eq. 16), alarm on 7 successive points above it.
PAPER_CHART: dict[str, Any] = {"chart": "t2", "n_components": 0.99, "window": 20,
                               "limit": "kde", "alpha": 0.001, "run_length": 7}

#: ARL0 by block bootstrap of the training stream (monitor's estimate), 30 streams. The
#: study reports that one only, so neither the monitor's conditional ARL0 (``arl_boot``
#: refits on resampled training rounds, 70 % of a chart's CPU) nor its other plug-in
#: estimates (ARL0 by simulation and ARL1, about half of the rest) are computed (the
#: replication, which reports the conditional one, sets its own charts).
_ARL = {"arl": True, "arl_reps": 30, "arl_boot": 0, "arl_estimates": "arl0_bootstrap"}

#: Charts run per tool. ``features`` names the feature set; ``label`` is the report's name;
#: ``table`` says where the chart's alarm is tabulated: ``"paper"`` (Table II, the paper's
#: two charts), ``"alternatives"`` (the alternatives table), False (neither; True means
#: ``"paper"`` for the charts named ``nofrf`` and ``stats``, else ``"alternatives"``); the
#: rest goes to Monitor.
DEFAULT_CHARTS: dict[str, dict[str, Any]] = {
    "nofrf": {"features": "nofrf", "label": "NOFRF", "table": "paper",
              **PAPER_CHART, "pca": True, **_ARL},
    "stats": {"features": "stats", "label": "signal features", "table": "paper",
              **PAPER_CHART, "pca": False, **_ARL},
    "nofrf_window1": {"features": "nofrf", "label": "NOFRF, no moving window", "table": False,
                      **PAPER_CHART, "pca": True, "window": 1, "arl": False},
    "nofrf_mewma": {"features": "nofrf", "label": "NOFRF MEWMA", "table": "alternatives",
                    **PAPER_CHART, "pca": True, "chart": "mewma", **_ARL},
    "stats_mewma": {"features": "stats", "label": "signal MEWMA", "table": "alternatives",
                    **PAPER_CHART, "pca": False, "chart": "mewma", **_ARL},
    "nofrf_bootstrap": {"features": "nofrf", "label": "NOFRF bootstrap UCL",
                        "table": "alternatives", **PAPER_CHART, "pca": True,
                        "limit": "bootstrap", **_ARL},
    "stats_bootstrap": {"features": "stats", "label": "signal bootstrap UCL",
                        "table": "alternatives", **PAPER_CHART, "pca": False,
                        "limit": "bootstrap", **_ARL},
    # Eq. 15 with the subgroup-size scaling: the growing-window points no longer dominate
    # the KDE limit (docs/monitoring.md, "calibration")
    "nofrf_subgroup": {"features": "nofrf", "label": "NOFRF subgroup-scaled T²",
                       "table": "alternatives", **PAPER_CHART, "pca": True,
                       "scale": "subgroup", **_ARL},
    "stats_subgroup": {"features": "stats", "label": "signal subgroup-scaled T²",
                       "table": "alternatives", **PAPER_CHART, "pca": False,
                       "scale": "subgroup", **_ARL},
}

_CHART_KEYS = ("features", "label", "table")


def default_extractors() -> dict[str, FeatureExtractor]:
    """The paper's two feature sets: NOFRFs (orders 1-3, 243 values) and 8 statistics."""
    from toolwatch.features import NofrfExtractor, SignalStatsExtractor

    return {"nofrf": NofrfExtractor(), "stats": SignalStatsExtractor(channel="output")}


def run_study(
    manifest: str | Path | pd.DataFrame,
    out_dir: str | Path | None = None,
    *,
    train_where: str = "layer <= 2",
    feature_sets: Sequence[str] = ("nofrf", "stats"),
    extractors: Mapping[str, FeatureExtractor] | None = None,
    charts: Mapping[str, Mapping[str, Any]] | None = None,
    wear_threshold: float = 300.0,
    length: float | None = None,
    every: float | None = None,
    channels: Sequence[str] | None = None,
    fs: float | None = None,
    executor: Any = None,
    progress: Callable[[str, int, int], None] | None = None,
    strict: bool = False,
    config: Any = None,
) -> StudyResult:
    """Run the paper's experiment on a manifest of round-cut recordings.

    For every round cut, 1-s snapshots every 5 s are featurised (NOFRFs and the 8 signal
    statistics); per tool, each chart is trained on the segments selected by
    ``train_where`` and monitors the others in time order, continuing the moving window
    from the end of training. Table II compares the alarm round with the round where the
    measured flank wear first reaches ``wear_threshold``.

    Parameters
    ----------
    manifest : str, Path or DataFrame
        CSV listing ``file, tool, layer, round, wear_um`` (see :func:`read_manifest`), or
        an already read manifest.
    out_dir : str or Path, optional
        Where to save the feature tables (Parquet), chart traces, Table II and the
        configuration (``study.json``); nothing is written when None.
    train_where : str
        Condition on the feature table's metadata columns (``tool, layer, round,
        segment, time, wear, file``; ``wear`` is VB in µm) selecting the training
        segments, evaluated by :meth:`pandas.DataFrame.eval` (paper: layers 1-2).
    feature_sets : sequence of str
        Which feature sets to compute; charts on other sets are skipped.
    extractors : mapping, optional
        Feature set name -> extractor; default: those of ``config``, else
        :func:`default_extractors`.
    charts : mapping, optional
        Chart name -> ``{"features": set, "label": str, "table": bool, **Monitor
        parameters}``; default :data:`DEFAULT_CHARTS`.
    wear_threshold : float
        Flank wear VB (µm) taken as the end of tool life (paper: 300 µm).
    length, every : float, optional
        Snapshot length and spacing in seconds; default ``config``'s, else 1 and 5.
    channels, fs : optional
        Passed to :func:`toolwatch.io.read`; default ``config``'s.
    executor : toolwatch.parallel.Executor, optional
        Runs the feature extraction; serial by default.
    progress : callable, optional
        ``progress(stage, done, total)``: once with ``done = 0`` when a stage starts (so
        its total is known at once), then after each unit of work.
    config : toolwatch.extract.ExtractConfig, optional
        The extractor configuration (the same object as ``toolwatch extract --config``
        and its flags): the NOFRF extractor (band, orders, model rate adapted to the
        recordings, lags, ...), the statistics' channel, the snapshots and the channels.
    strict : bool
        Stop at the first tool that cannot be trained. By default such a tool (too few
        training segments, a ``train_where`` selecting none or all of its segments, no
        usable segment) is left out with the reason in ``StudyResult.skipped``, Table II
        and the report; the training size and condition are checked per tool from the
        files' lengths *before* any extraction.

    Returns
    -------
    StudyResult

    Raises
    ------
    ToolwatchError
        Bad manifest, a ``train_where`` that is not a condition on those columns, no tool
        that can be trained (or, ``strict``, one that cannot), or worker processes that
        stopped (e.g. a script without an ``if __name__ == "__main__":`` guard).

    Notes
    -----
    With a process executor (``toolwatch.parallel.get_executor("processes")``) the
    workers start by spawn and import the calling script again: call ``run_study``
    under ``if __name__ == "__main__":``. Without the guard, the workers stop with one
    line saying so and ``run_study`` raises a :class:`ToolwatchError` with the fix,
    instead of ``BrokenProcessPool``. Without an executor the study runs serially and
    needs no guard.
    """
    refuse_in_spawned_import("run_study")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    gaps: list[str]
    if isinstance(manifest, pd.DataFrame):
        table, gaps = manifest, []
        source = None
    else:
        source = str(manifest)
        table, gaps = read_manifest(manifest)
    if config is not None:
        length = config.length if length is None else length
        every = config.every if every is None else every
        channels = config.channels if channels is None else channels
        fs = config.fs if fs is None else fs
    length = 1.0 if length is None else float(length)
    every = 5.0 if every is None else float(every)
    all_extractors = dict(extractors) if extractors is not None else None
    if all_extractors is None and config is not None:
        all_extractors = study_extractors(config, feature_sets, list(table["file"]))
    if all_extractors is None:
        all_extractors = default_extractors()
    unknown = [s for s in feature_sets if s not in all_extractors]
    if unknown:
        raise ToolwatchError(f"unknown feature set(s) {', '.join(unknown)}; choose from "
                             f"{', '.join(all_extractors)}")
    chosen = {name: all_extractors[name] for name in feature_sets}
    chart_specs = {name: dict(spec) for name, spec in (charts or DEFAULT_CHARTS).items()
                   if spec["features"] in chosen}
    _check_train_where(train_where, table)
    skipped = check_tools(table, train_where, chart_specs, chosen, length=length,
                          every=every, channels=channels, fs=fs, strict=strict)
    left_out = {s.tool for s in skipped if s.chart is None}
    work = table[~table["tool"].astype(str).isin(left_out)].reset_index(drop=True)
    timings["manifest"] = time.perf_counter() - t0

    with pool_errors("run_study"):
        features, extract_gaps, extract_seconds, warned = extract_features(
            work, chosen, work_dir=out_dir, length=length, every=every, channels=channels,
            fs=fs, executor=executor, progress=progress, train_where=train_where)
        gaps = gaps + extract_gaps
        timings.update(extract_seconds)
        t0 = time.perf_counter()
        traces = _run_charts(work, chart_specs, features, train_where, skipped, strict,
                             executor, progress)
        timings["charts"] = time.perf_counter() - t0
    skipped = _merge_skips(skipped, chart_specs)
    if not traces:
        raise DataError(f"no tool can be trained: {skipped[0].reason}"
                        + (f" (and {len(skipped) - 1} more problem(s))" if len(skipped) > 1
                           else ""))

    config = {"format": FORMAT, "manifest": source, "train_where": train_where,
              "feature_sets": list(feature_sets), "wear_threshold_um": wear_threshold,
              "extraction": extraction_config(length, every, channels, fs),
              "extractors": {name: ex.to_config() for name, ex in chosen.items()},
              "charts": chart_specs, "strict": strict,
              "executor": type(executor).__name__ if executor is not None else "serial"}
    alarms = alarm_rows(traces, table, chart_specs, wear_threshold)
    result = StudyResult(
        manifest=table, features=features, charts=traces,
        table=table_ii(alarms, table, chart_specs, wear_threshold, skipped=skipped),
        alarms=alarms, gaps=gaps, timings=timings, config=config,
        versions=software_versions(), warnings=warned, skipped=skipped,
        alternatives=alternatives_table(alarms, table, chart_specs, wear_threshold,
                                        skipped=skipped))
    if out_dir is not None:
        t0 = time.perf_counter()
        save_study(result, out_dir)
        result.timings["save"] = time.perf_counter() - t0
        save_study(result, out_dir, tables=False)
    return result


def _run_charts(
    manifest: pd.DataFrame, chart_specs: Mapping[str, Mapping[str, Any]],
    features: Mapping[str, pd.DataFrame], train_where: str, skipped: list[Skipped],
    strict: bool, executor: Any, progress: Callable[[str, int, int], None] | None,
) -> dict[tuple[str, str], ChartTrace]:
    """Fit and score every chart of every tool; what cannot be trained joins ``skipped``."""
    done = {(s.tool, s.chart) for s in skipped}
    tasks = []
    streams: dict[tuple[str, str], ChartTask | DataError] = {}  # one split per tool and set
    for tool in dict.fromkeys(manifest["tool"].astype(str)):
        for name, spec in chart_specs.items():
            if (tool, name) in done:
                continue
            key = (tool, str(spec["features"]))
            if key not in streams:
                try:
                    streams[key] = _chart_task(tool, name, spec, features[key[1]],
                                               train_where)
                except DataError as exc:
                    streams[key] = exc
            split = streams[key]
            if isinstance(split, DataError):
                if strict:
                    raise split
                skipped.append(Skipped(tool, str(split), name))
                continue
            tasks.append(ChartTask(tool, name, dict(spec), split.x_train, split.x_monitor,
                                   split.rows))
    if progress is not None:
        progress("charts", 0, len(tasks))
    ex = executor if executor is not None else SerialExecutor()
    traces: dict[tuple[str, str], ChartTrace] = {}
    for n, out in enumerate(ex.map(_chart_or_skip, tasks), 1):
        if isinstance(out, Skipped):
            if strict:
                raise DataError(out.reason)
            skipped.append(out)
        else:
            traces[(out.tool, out.chart)] = out
        if progress is not None:
            progress("charts", n, len(tasks))
    return traces


def _merge_skips(skipped: list[Skipped], chart_specs: Mapping[str, Any]) -> list[Skipped]:
    """One entry for a tool none of whose charts could be trained, else one per chart."""
    out: list[Skipped] = [s for s in skipped if s.chart is None]
    whole = {s.tool for s in out}
    per_tool: dict[str, list[Skipped]] = {}
    for s in skipped:
        if s.chart is not None and s.tool not in whole:
            per_tool.setdefault(s.tool, []).append(s)
    for tool, items in per_tool.items():
        if {s.chart for s in items} >= set(chart_specs):
            out.append(Skipped(tool, items[0].reason))
        else:
            out.extend(items)
    return out


def _check_train_where(train_where: str, manifest: pd.DataFrame) -> None:
    """Fail early when ``train_where`` is not a condition on the metadata columns."""
    probe = pd.DataFrame({"tool": manifest["tool"], "layer": manifest["layer"],
                          "round": manifest["round"], "segment": 0, "time": 0.0,
                          "wear": manifest["wear_um"], "file": manifest["file"],
                          "warnings": None})
    train_mask(probe, train_where)


@dataclass
class ChartTask:
    """One chart of one tool to fit and score (a picklable work item)."""

    tool: str
    chart: str
    spec: dict[str, Any]
    x_train: np.ndarray
    x_monitor: np.ndarray
    rows: pd.DataFrame


def _chart_task(tool: str, name: str, spec: Mapping[str, Any], features: pd.DataFrame,
                train_where: str) -> ChartTask:
    """Split one tool's feature table into the training and the monitored stream."""
    data = features[features["tool"] == tool].sort_values(["layer", "round", "segment"],
                                                          kind="stable")
    if data.empty:
        raise DataError(f"tool {tool} has no usable segment for the {spec['features']} "
                        "features (every round cut failed; the log lists why); fix the "
                        "recordings or leave the tool out of the manifest")
    train = train_mask(data, train_where)
    if not train.any():
        layers = sorted(set(features.loc[features["tool"] == tool, "layer"]))
        have = ", ".join(map(str, layers)) if layers else "none"
        raise DataError(f"train_where {train_where!r} selects no segment of tool {tool}, whose "
                        f"usable layers are {have}; choose layers that exist")
    if train.all():
        raise DataError(f"train_where {train_where!r} selects every segment of tool {tool}; "
                        "leave later layers for monitoring")
    x = data.drop(columns=list(META_COLUMNS)).to_numpy(dtype=float)
    ordered = pd.concat([data[train], data[~train]])
    rows = ordered[["layer", "round", "segment", "wear"]].reset_index(drop=True)
    rows["phase"] = ["train"] * int(train.sum()) + ["monitor"] * int((~train).sum())
    return ChartTask(tool, name, dict(spec), x[train], x[~train], rows)


def run_chart(task: ChartTask) -> ChartTrace:
    """Fit :class:`toolwatch.monitor.Monitor` on the training stream and score the rest.

    The monitored stream continues the training stream (the moving window of the first
    monitored points holds the last training points), as in the paper.
    """
    from toolwatch.monitor import Monitor

    spec = task.spec
    params = {k: v for k, v in spec.items() if k not in _CHART_KEYS}
    monitor = Monitor(**params)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            monitor.fit(task.x_train)
            scored = monitor.score(task.x_monitor)
        except ToolwatchError as exc:
            raise type(exc)(f"tool {task.tool}, chart {task.chart}: {exc}") from exc
    notes = list(dict.fromkeys(
        f"{task.tool}, {spec.get('label', task.chart)} chart: {' '.join(str(w.message).split())}"
        for w in caught if issubclass(w.category, UserWarning)))
    rows = task.rows.copy()
    rows["statistic"] = np.concatenate([np.asarray(monitor.train_statistic_, dtype=float),
                                        np.asarray(scored.statistic, dtype=float)])
    rows["limit"] = float(scored.limit)
    n_train = len(task.x_train)
    alarm = None if scored.alarm_index is None else n_train + int(scored.alarm_index)
    report = getattr(monitor, "arl_report_", None) or {}
    arl = report.get("arl0_bootstrap") or {}
    arl0 = arl.get("arl")
    censored = bool(arl.get("n_censored", 0))
    return ChartTrace(task.tool, task.chart, str(spec["features"]), rows, alarm,
                      None if arl0 is None else float(arl0), notes, censored)


def _chart_or_skip(task: ChartTask) -> ChartTrace | Skipped:
    """:func:`run_chart`, or the reason the chart cannot be trained (work item of a pool)."""
    try:
        return run_chart(task)
    except ToolwatchError as exc:
        return Skipped(task.tool, str(exc), task.chart)


__all__ = ["DEFAULT_CHARTS", "FORMAT", "PAPER_CHART", "ChartTask", "StudyResult",
           "default_extractors", "load_study", "run_chart", "run_study", "save_study",
           "software_versions"]
