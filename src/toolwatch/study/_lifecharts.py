"""The replication's charts: every feature set × chart on one life, and the grid.

Each life is its own experiment: the charts are trained on its layers 1-2 and monitor
layers 3-6, the stream continuing from the end of training (as in the paper's study).
One work item per life (:class:`ChartJob`), so the executor spreads the lives.
"""

from __future__ import annotations

import functools
import inspect
import itertools
import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import ToolwatchError
from toolwatch.study._lives import LIFE_META, ROUNDS, Life, read_life
from toolwatch.study._measures import VB_LIMIT_UM, count_alarms, round_scatter

#: Factors of the sensitivity grid (docs/study.md); ``scale`` gains the monitor's
#: recommended value where it has one, ``pca`` applies to the NOFRF sets only.
GRID: dict[str, tuple[Any, ...]] = {
    "window": (5, 10, 20, 40),
    "alpha": (0.01, 0.001),
    "run_length": (1, 3, 7, 15),
    "scale": ("paper", "subgroup"),
    "pca": (0.90, 0.99),
    "train": ("L1-L2", "L2"),
}

#: The grid of ``--quick`` (CI): fewer windows and one PCA share, the other factors whole.
QUICK_GRID: dict[str, tuple[Any, ...]] = {**GRID, "window": (5, 20), "pca": (0.99,)}

#: Training layers of each ``train`` value of the grid.
TRAIN_LAYERS: dict[str, tuple[int, ...]] = {"L1-L2": (1, 2), "L2": (2,)}

#: Columns of the per-life grid rows.
GRID_COLUMNS = ("life", "kind", "null_vb_um", "features", "window", "alpha", "run_length",
                "scale", "pca", "train", "alarm", "alarm_vb_um", "alarm_layer", "error")


@dataclass(frozen=True)
class ChartJob:
    """The charts of one life (a picklable work item).

    Attributes
    ----------
    life : Life
    folder : str
        The life's folder of feature tables.
    sets : dict of str to bool
        Feature set -> whether its charts project on principal components (PCA 99 %).
    charts : dict of str to dict
        Chart name -> :class:`toolwatch.monitor.Monitor` parameters (``pca`` and
        ``n_components`` come from the set).
    grid : dict or None
        The sensitivity grid's factors (:data:`GRID`), or None to skip it.
    """

    life: Life
    folder: str
    sets: dict[str, bool]
    charts: dict[str, dict[str, Any]]
    grid: dict[str, tuple[Any, ...]] | None = None


@dataclass
class _Stream:
    """One life's usable rows of one feature set, in stream order."""

    x: np.ndarray
    layer: np.ndarray
    rounds: np.ndarray  # round cut of every row, 0 = L1-R1
    wear: np.ndarray

    @classmethod
    def of(cls, table: pd.DataFrame) -> _Stream:
        ok = table[table["status"] == "ok"].sort_values(["layer", "round", "segment"],
                                                        kind="stable")
        feats = [c for c in ok.columns if c not in LIFE_META]
        layer = ok["layer"].to_numpy(dtype=int)
        return cls(ok[feats].to_numpy(dtype=float), layer,
                   (layer - 1) * ROUNDS + ok["round"].to_numpy(dtype=int) - 1,
                   ok["wear"].to_numpy(dtype=float))

    def split(self, train_layers: tuple[int, ...]
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Training features and their round cuts; monitored features (layers 3-6) and
        their row positions."""
        train = np.isin(self.layer, train_layers)
        monitor = np.flatnonzero(self.layer >= 3)
        return self.x[train], self.rounds[train], self.x[monitor], monitor




def reported_arl0(monitor: Any) -> dict[str, Any]:
    """The in-control ARL0 a fitted monitor reported for itself.

    ``arl0_plugin`` (the chart taken as the truth: ``Monitor.arl0_plugin_``, or the
    block-bootstrap figure of ``arl_report_`` for a monitor without it),
    ``arl0_plugin_censored`` (some bootstrap streams never alarmed: a lower bound) and
    ``arl0_conditional`` (10 % quantile of the conditional ARL0 over round-bootstrap
    refits, ``Monitor.arl0_q10_``; NaN when the monitor has none).
    """
    report = getattr(monitor, "arl_report_", None) or {}
    boot = report.get("arl0_bootstrap") or {}
    plugin = getattr(monitor, "arl0_plugin_", None)
    if plugin is None:
        plugin = boot.get("arl", math.nan)
    cond = report.get("arl0_conditional")
    censored = bool(boot.get("n_censored", 0))
    if isinstance(cond, Mapping) and isinstance(cond.get("plugin"), Mapping):
        censored = bool(cond["plugin"].get("n_censored", 0))
    q10 = getattr(monitor, "arl0_q10_", math.nan)
    return {"arl0_plugin": float(plugin), "arl0_plugin_censored": censored,
            "arl0_conditional": float(q10)}


@functools.cache
def _no_training_check() -> dict[str, Any]:
    """``training_check=False`` where the monitor has that option (the grid's fits: the
    trend test changes neither statistic nor limit, and was 90 % of the grid's time).

    Asked on first use, not at import: importing the study (every extraction worker does)
    then does not import the monitor."""
    from toolwatch.monitor import Monitor

    return ({"training_check": False}
            if "training_check" in inspect.signature(Monitor).parameters else {})


def _fit(monitor: Any, x: np.ndarray, rounds: np.ndarray) -> Any:
    """Fit with the training rounds as ``groups`` where the monitor takes them."""
    if "groups" in inspect.signature(monitor.fit).parameters:
        return monitor.fit(x, groups=rounds)
    return monitor.fit(x)


def _vb300_ordinal(table: pd.DataFrame) -> float:
    rounds = table.drop_duplicates(["layer", "round"]).sort_values(["layer", "round"])
    hit = rounds[rounds["round_wear"] >= VB_LIMIT_UM]
    if hit.empty:
        return math.nan
    first = hit.iloc[0]
    return float((int(first["layer"]) - 1) * ROUNDS + int(first["round"]) - 1)


def _outcome(job: ChartJob, features: str, chart: str, params: dict[str, Any],
             table: pd.DataFrame, stream: _Stream) -> tuple[dict[str, Any], list[str]]:
    from toolwatch.monitor import Monitor

    life = job.life
    x_train, train_rounds, x_mon, mon_pos = stream.split(TRAIN_LAYERS["L1-L2"])
    rec: dict[str, Any] = {
        "life": life.name, "seed": life.seed, "tool": life.tool, "kind": life.kind,
        "null_vb_um": (math.nan if life.constant_wear_um is None
                       else float(life.constant_wear_um)),
        "features": features, "chart": chart, "n_monitor": len(x_mon), "alarm": math.nan,
        "alarm_vb_um": math.nan, "alarm_layer": math.nan, "alarm_ordinal": math.nan,
        "vb300_ordinal": _vb300_ordinal(table), "n_alarms": 0, "arl0_plugin": math.nan,
        "arl0_plugin_censored": False, "arl0_conditional": math.nan, "error": ""}
    if life.kind == "wear":  # the reported ARL0 is compared with the null lives only
        params = {**params, "arl": False}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            monitor = _fit(Monitor(**params), x_train, train_rounds)
            scored = monitor.score(x_mon)
        except ToolwatchError as exc:
            rec["error"] = " ".join(str(exc).split())
            return rec, []
    notes = sorted({" ".join(str(w.message).split()) for w in caught
                    if issubclass(w.category, UserWarning)})
    rec["n_alarms"], _ = count_alarms(scored.above, int(params.get("run_length", 7)))
    if scored.alarm_index is not None:
        i = int(scored.alarm_index)
        at = mon_pos[i]
        rec.update(alarm=float(i), alarm_vb_um=float(stream.wear[at]),
                   alarm_layer=float(stream.layer[at]), alarm_ordinal=float(stream.rounds[at]))
    if params.get("arl", True):
        rec.update(reported_arl0(monitor))
    return rec, notes


def _grid_rows(job: ChartJob, features: str, use_pca: bool,
               stream: _Stream) -> list[dict[str, Any]]:
    from toolwatch.monitor import Monitor, kde_limit

    assert job.grid is not None
    grid = job.grid
    life = job.life
    base = {"life": life.name, "kind": life.kind,
            "null_vb_um": (math.nan if life.constant_wear_um is None
                           else float(life.constant_wear_um)), "features": features}
    rows = []
    shares: Sequence[Any] = grid["pca"] if use_pca else (None,)
    for share, window, scale, train_where in itertools.product(
            shares, grid["window"], grid["scale"], grid["train"]):
        x_train, train_rounds, x_mon, mon_pos = stream.split(TRAIN_LAYERS[train_where])
        cfg = {**base, "window": window, "scale": scale, "pca": share, "train": train_where}
        params = {"chart": "t2", "pca": use_pca, "window": window, "scale": scale,
                  "limit": "kde", "alpha": 0.001, "arl": False, **_no_training_check()}
        if share is not None:
            params["n_components"] = share
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                monitor = _fit(Monitor(**params), x_train, train_rounds)
                stat = np.asarray(monitor.score(x_mon).statistic, dtype=float)
                limits = {0.001: float(monitor.ucl_)}
                train_stat = np.asarray(monitor.train_statistic_, dtype=float)
                for alpha in grid["alpha"]:
                    if alpha not in limits:  # Eq. 16 at another significance level
                        limits[alpha] = kde_limit(train_stat, 1.0 - alpha, monitor.bandwidth)
            except ToolwatchError as exc:
                for alpha, k in itertools.product(grid["alpha"], grid["run_length"]):
                    rows.append({**cfg, "alpha": alpha, "run_length": k, "alarm": False,
                                 "alarm_vb_um": math.nan, "alarm_layer": math.nan,
                                 "error": " ".join(str(exc).split())})
                continue
        for alpha, k in itertools.product(grid["alpha"], grid["run_length"]):
            _, first = count_alarms(stat > limits[alpha], k)
            rec = {**cfg, "alpha": alpha, "run_length": k, "alarm": first is not None,
                   "alarm_vb_um": math.nan, "alarm_layer": math.nan, "error": ""}
            if first is not None:
                rec["alarm_vb_um"] = float(stream.wear[mon_pos[first]])
                rec["alarm_layer"] = float(stream.layer[mon_pos[first]])
            rows.append(rec)
    return rows


def run_life_charts(job: ChartJob) -> dict[str, Any]:
    """Every feature set × chart on one life, the grid, and the NOFRF round scatter.

    Returns
    -------
    dict
        ``outcomes`` (one record per set × chart, see :mod:`toolwatch.study._measures`),
        ``grid`` (records of :data:`GRID_COLUMNS`), ``scatter`` (records of
        :func:`round_scatter` with ``features``), ``notes`` (the monitors' warnings) and
        ``cpu_s`` (CPU seconds of the work item).
    """
    from threadpoolctl import threadpool_limits

    folder = Path(job.folder)
    cpu0 = time.process_time()
    outcomes, grid, scatter, notes = [], [], [], []
    with threadpool_limits(limits=1):
        for features, use_pca in job.sets.items():
            table = read_life(folder, features)
            stream = _Stream.of(table)
            for chart, spec in job.charts.items():
                params = {**spec, "pca": use_pca}
                if use_pca:
                    params.setdefault("n_components", 0.99)
                rec, found = _outcome(job, features, chart, params, table, stream)
                outcomes.append(rec)
                notes += [f"{job.life.name}, {features} {chart}: {n}" for n in found]
            if job.grid is not None:
                grid += _grid_rows(job, features, use_pca, stream)
            names = [c for c in table.columns if c.startswith("G") and "@" in c]
            if names:
                ok = table[table["status"] == "ok"]
                scat = round_scatter(ok, names)
                scat["features"] = features
                scat["kind"] = job.life.kind
                scatter += scat.to_dict(orient="records")
    return {"outcomes": outcomes, "grid": grid, "scatter": scatter, "notes": notes,
            "cpu_s": time.process_time() - cpu0}
