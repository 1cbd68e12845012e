"""The paper's experiment: per tool, train the charts on early layers and monitor the rest."""

from __future__ import annotations

import json
import logging
import platform
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import DataError, ToolwatchError
from toolwatch.features import FeatureExtractor, read_features, write_features
from toolwatch.parallel import SerialExecutor
from toolwatch.study._extract import META_COLUMNS, extract_features, extraction_config
from toolwatch.study._manifest import read_manifest
from toolwatch.study._table import alarm_rows, table_ii
from toolwatch.study._types import ChartTrace

logger = logging.getLogger(__name__)

FORMAT = "toolwatch.study/1"

#: The paper's chart (Sec. III.B): PCA to 99 % variance, moving window w = 20, KDE limit
#: at the 0.1 % significance level (Eq. 16), alarm on 7 successive points above it.
PAPER_CHART: dict[str, Any] = {"chart": "t2", "n_components": 0.99, "window": 20,
                               "limit": "kde", "alpha": 0.001, "run_length": 7}

#: ARL0 by block bootstrap of the training stream (monitor's estimate), 30 streams.
_ARL = {"arl": True, "arl_reps": 30}

#: Charts run per tool. ``features`` names the feature set; ``label`` is the report's name;
#: ``table`` says whether the chart has columns in Table II; the rest goes to Monitor.
DEFAULT_CHARTS: dict[str, dict[str, Any]] = {
    "nofrf": {"features": "nofrf", "label": "NOFRF", "table": True,
              **PAPER_CHART, "pca": True, **_ARL},
    "stats": {"features": "stats", "label": "signal features", "table": True,
              **PAPER_CHART, "pca": False, **_ARL},
    "nofrf_window1": {"features": "nofrf", "label": "NOFRF, no moving window", "table": False,
                      **PAPER_CHART, "pca": True, "window": 1, "arl": False},
    "nofrf_mewma": {"features": "nofrf", "label": "NOFRF MEWMA", "table": True,
                    **PAPER_CHART, "pca": True, "chart": "mewma", **_ARL},
    "stats_mewma": {"features": "stats", "label": "signal MEWMA", "table": True,
                    **PAPER_CHART, "pca": False, "chart": "mewma", **_ARL},
    "nofrf_bootstrap": {"features": "nofrf", "label": "NOFRF bootstrap UCL", "table": True,
                        **PAPER_CHART, "pca": True, "limit": "bootstrap", **_ARL},
    "stats_bootstrap": {"features": "stats", "label": "signal bootstrap UCL", "table": True,
                        **PAPER_CHART, "pca": False, "limit": "bootstrap", **_ARL},
    # Eq. 15 with the subgroup-size scaling: the growing-window points no longer dominate
    # the KDE limit (docs/monitoring.md, "calibration")
    "nofrf_subgroup": {"features": "nofrf", "label": "NOFRF subgroup-scaled T²", "table": True,
                       **PAPER_CHART, "pca": True, "scale": "subgroup", **_ARL},
    "stats_subgroup": {"features": "stats", "label": "signal subgroup-scaled T²",
                       "table": True, **PAPER_CHART, "pca": False, "scale": "subgroup",
                       **_ARL},
}

_CHART_KEYS = ("features", "label", "table")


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

    @property
    def tools(self) -> list[str]:
        """The tools, in manifest order."""
        return list(dict.fromkeys(self.manifest["tool"].astype(str)))

    @property
    def notes(self) -> list[str]:
        """The monitors' calibration warnings, chart by chart."""
        return [note for trace in self.charts.values() for note in trace.notes]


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
    length: float = 1.0,
    every: float = 5.0,
    channels: Sequence[str] | None = None,
    fs: float | None = None,
    executor: Any = None,
    progress: Callable[[str, int, int], None] | None = None,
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
        Feature set name -> extractor; default :func:`default_extractors`.
    charts : mapping, optional
        Chart name -> ``{"features": set, "label": str, "table": bool, **Monitor
        parameters}``; default :data:`DEFAULT_CHARTS`.
    wear_threshold : float
        Flank wear VB (µm) taken as the end of tool life (paper: 300 µm).
    length, every : float
        Snapshot length and spacing in seconds.
    channels, fs : optional
        Passed to :func:`toolwatch.io.read`.
    executor : toolwatch.parallel.Executor, optional
        Runs the feature extraction; serial by default.
    progress : callable, optional
        ``progress(stage, done, total)`` after each unit of work.

    Returns
    -------
    StudyResult

    Raises
    ------
    ToolwatchError
        Bad manifest, a ``train_where`` that is not a condition on those columns or that
        selects no (or every) segment of a tool, or a chart the monitor rejects.
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    gaps: list[str]
    if isinstance(manifest, pd.DataFrame):
        table, gaps = manifest, []
        source = None
    else:
        source = str(manifest)
        table, gaps = read_manifest(manifest)
    all_extractors = dict(extractors) if extractors is not None else None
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
    timings["manifest"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    features, extract_gaps, extract_seconds, warned = extract_features(
        table, chosen, work_dir=out_dir, length=length, every=every, channels=channels,
        fs=fs, executor=executor, progress=progress)
    gaps = gaps + extract_gaps
    timings.update(extract_seconds)

    t0 = time.perf_counter()
    tools = list(dict.fromkeys(table["tool"]))
    tasks = [_chart_task(tool, name, spec, features[spec["features"]], train_where)
             for tool in tools for name, spec in chart_specs.items()]
    ex = executor if executor is not None else SerialExecutor()
    traces: dict[tuple[str, str], ChartTrace] = {}
    for trace in ex.map(run_chart, tasks):
        traces[(trace.tool, trace.chart)] = trace
        if progress is not None:
            progress("charts", len(traces), len(tasks))
    timings["charts"] = time.perf_counter() - t0

    config = {"format": FORMAT, "manifest": source, "train_where": train_where,
              "feature_sets": list(feature_sets), "wear_threshold_um": wear_threshold,
              "extraction": extraction_config(length, every, channels, fs),
              "extractors": {name: ex.to_config() for name, ex in chosen.items()},
              "charts": chart_specs,
              "executor": type(executor).__name__ if executor is not None else "serial"}
    alarms = alarm_rows(traces, table, chart_specs, wear_threshold)
    result = StudyResult(manifest=table, features=features, charts=traces,
                         table=table_ii(alarms, table, chart_specs, wear_threshold),
                         alarms=alarms, gaps=gaps, timings=timings, config=config,
                         versions=software_versions(), warnings=warned)
    if out_dir is not None:
        t0 = time.perf_counter()
        save_study(result, out_dir)
        result.timings["save"] = time.perf_counter() - t0
        save_study(result, out_dir, tables=False)
    return result


def _check_train_where(train_where: str, manifest: pd.DataFrame) -> None:
    """Fail early when ``train_where`` is not a condition on the metadata columns."""
    probe = pd.DataFrame({"tool": manifest["tool"], "layer": manifest["layer"],
                          "round": manifest["round"], "segment": 0, "time": 0.0,
                          "wear": manifest["wear_um"], "file": manifest["file"],
                          "warnings": None})
    _train_mask(probe, train_where)


def _train_mask(meta: pd.DataFrame, train_where: str) -> np.ndarray:
    try:
        mask = meta.eval(train_where)
    except Exception as exc:  # noqa: BLE001 - pandas raises many kinds for a bad expression
        raise ToolwatchError(
            f"train_where {train_where!r} is not a condition on the columns "
            f"{', '.join(META_COLUMNS)} ({type(exc).__name__}: {exc}); write e.g. 'layer <= 2'"
        ) from exc
    mask = np.asarray(mask)
    if mask.dtype != bool or mask.shape != (len(meta),):
        raise ToolwatchError(f"train_where {train_where!r} does not give one true/false per "
                             "segment; write a comparison such as 'layer <= 2'")
    return mask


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
    train = _train_mask(data, train_where)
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


def software_versions() -> dict[str, str]:
    """Versions of Python and of the libraries the study's numbers depend on."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in ("toolwatch", "numpy", "scipy", "pandas", "scikit-learn", "numba",
                 "matplotlib", "pyarrow", "npTDMS"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def save_study(result: StudyResult, out_dir: str | Path, *, tables: bool = True) -> Path:
    """Write a study's results to ``out_dir`` (the inverse of :func:`load_study`).

    Files: ``features_<set>.parquet``, ``charts.parquet`` (every chart point),
    ``table_ii.csv``, ``alarms.csv``, ``manifest.csv`` and ``study.json``
    (configuration, timings, versions, gaps, alarm points). ``tables=False`` rewrites
    only ``study.json``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if tables:
        for name, frame in result.features.items():
            feats = frame.drop(columns=list(META_COLUMNS))
            write_features(out / f"features_{name}.parquet", frame[list(META_COLUMNS)],
                           feats.to_numpy(dtype=float), list(feats.columns),
                           result.config["extractors"].get(name),
                           extraction=result.config["extraction"])
        chart_rows = [trace.rows.assign(tool=trace.tool, chart=trace.chart,
                                        features=trace.features)
                      for trace in result.charts.values()]
        if chart_rows:
            pd.concat(chart_rows, ignore_index=True).to_parquet(out / "charts.parquet",
                                                                index=False)
        result.table.to_csv(out / "table_ii.csv", index=False)
        result.alarms.to_csv(out / "alarms.csv", index=False)
        result.manifest.to_csv(out / "manifest.csv", index=False)
    doc = {"format": FORMAT, "config": result.config, "timings": result.timings,
           "versions": result.versions, "gaps": result.gaps, "warnings": result.warnings,
           "charts": [{"tool": t.tool, "chart": t.chart, "features": t.features,
                       "alarm": t.alarm, "arl0": t.arl0, "arl0_censored": t.arl0_censored,
                       "notes": t.notes}
                      for t in result.charts.values()]}
    (out / "study.json").write_text(json.dumps(doc, indent=2, default=str))
    result.out_dir = out
    return out


def load_study(out_dir: str | Path) -> StudyResult:
    """Read back what :func:`save_study` wrote.

    Raises
    ------
    FileFormatError
        ``out_dir`` holds no study results.
    """
    from toolwatch._errors import FileFormatError

    out = Path(out_dir)
    doc_path = out / "study.json"
    if not doc_path.is_file():
        raise FileFormatError(f"{out} holds no study results (no study.json); run "
                              "'toolwatch study MANIFEST --out DIR' or 'toolwatch demo' first")
    try:
        doc = json.loads(doc_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{doc_path} is not valid JSON ({exc}); rerun the study") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise FileFormatError(f"{doc_path} has format {found!r}, expected "
                              f"{FORMAT!r}; rerun the study with this version")
    features = {p.stem.removeprefix("features_"): _read_table(p)
                for p in sorted(out.glob("features_*.parquet"))}
    charts: dict[tuple[str, str], ChartTrace] = {}
    points = (pd.read_parquet(out / "charts.parquet") if (out / "charts.parquet").is_file()
              else pd.DataFrame(columns=["tool", "chart"]))
    for entry in doc["charts"]:
        sel = points[(points["tool"].astype(str) == str(entry["tool"]))
                     & (points["chart"] == entry["chart"])]
        rows = sel.drop(columns=["tool", "chart", "features"]).reset_index(drop=True)
        charts[(str(entry["tool"]), entry["chart"])] = ChartTrace(
            str(entry["tool"]), entry["chart"], entry["features"], rows, entry["alarm"],
            entry["arl0"], list(entry.get("notes", [])), bool(entry.get("arl0_censored")))
    manifest = pd.read_csv(out / "manifest.csv", dtype={"tool": str})
    return StudyResult(manifest=manifest, features=features, charts=charts,
                       table=pd.read_csv(out / "table_ii.csv", dtype=str,
                                         keep_default_na=False),
                       alarms=_read_alarms(out / "alarms.csv"),
                       gaps=list(doc["gaps"]), timings=dict(doc["timings"]),
                       config=dict(doc["config"]), versions=dict(doc["versions"]),
                       out_dir=out, warnings=list(doc.get("warnings", [])))


def _read_table(path: Path) -> pd.DataFrame:
    meta, x, names = read_features(path)
    ok = (meta["status"].astype(str) == "ok").to_numpy()
    if "warnings" not in meta.columns:  # tables written before warnings were recorded
        meta["warnings"] = pd.Series([None] * len(meta), dtype="string")
    meta = meta.loc[ok, list(META_COLUMNS)].astype({"tool": str, "layer": int, "round": int,
                                                   "segment": int, "file": str})
    return pd.concat([meta.reset_index(drop=True), pd.DataFrame(x[ok], columns=names)],
                     axis=1)


def _read_alarms(path: Path) -> pd.DataFrame:
    text = ["tool", "alarm_round", "vb_round", "first_monitor_round"]
    alarms = pd.read_csv(path, dtype=dict.fromkeys(text, str))
    alarms[text] = alarms[text].fillna("")
    return alarms
