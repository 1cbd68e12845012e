"""Replication over seeds with null lives, and the pre-registered outcome measures.

``replicate(seeds=K)`` simulates K seeds of the wear experiment and, per seed, two
constant-wear null lives (VB held at :data:`NULL_WEAR_UM`), extracts every feature set
once per snapshot, runs every feature set × chart on every life, and writes the measures
that docs/study.md pre-registered to ``DIR/replication.json`` with a figure.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import ToolwatchError
from toolwatch.parallel import SerialExecutor
from toolwatch.study._lifecharts import GRID, QUICK_GRID, ChartJob, run_life_charts
from toolwatch.study._lives import Life, LifeJob, fingerprint, life_config, life_done, run_life
from toolwatch.study._measures import null_summary, wear_summary
from toolwatch.study._spawn import pool_errors, refuse_in_spawned_import

logger = logging.getLogger(__name__)

FORMAT = "toolwatch.replication/1"

#: VB (µm) of the null lives: the simulator's break-in wear (a new tool after break-in)
#: and half the 300 µm end-of-life criterion; fixed before any replication (docs/study.md).
NULL_WEAR_UM = (100.0, 150.0)

#: Full scale: the paper's 30 snapshots of 1 s per round cut; quick: 4 of 0.25 s, 2 tools.
REPLICATE_SCALES: dict[str, dict[str, Any]] = {
    "full": {"tools": 3, "snapshots": 30, "snapshot_s": 1.0},
    "quick": {"tools": 2, "snapshots": 4, "snapshot_s": 0.25},
}

#: The charts of every feature set (PCA 99 % for the NOFRF sets, none for the others).
REPLICATE_CHARTS: dict[str, dict[str, Any]] = {
    "paper": {"chart": "t2", "window": 20, "limit": "kde", "alpha": 0.001, "run_length": 7,
              "arl": True, "arl_reps": 30},
    "mewma": {"chart": "mewma", "window": 20, "limit": "kde", "alpha": 0.001,
              "run_length": 7, "arl": True, "arl_reps": 30},
}


#: ARL settings of the quick mode (CI): fewer, shorter bootstrap streams than a chart's
#: default report, so that ``--quick`` stays within a test's time; full scale keeps the
#: monitor's defaults beside ``arl_reps=30`` (as the study's charts).
QUICK_ARL: dict[str, Any] = {"arl_reps": 10, "arl_max_len": 2000, "arl_boot": 10,
                             "arl_boot_reps": 10}


def recommended_chart() -> dict[str, Any] | None:
    """The recommended chart of the calibration issue, or None where the monitor lacks it.

    ``toolwatch.monitor.RECOMMENDED_CHART`` where the monitor exports one; otherwise the
    paper's chart with the between-round covariance (``scale="rounds"``) where the
    monitor knows that scale.
    """
    import toolwatch.monitor as monitor

    spec = getattr(monitor, "RECOMMENDED_CHART", None)
    if isinstance(spec, dict):
        return {**REPLICATE_CHARTS["paper"], **spec}
    try:
        from toolwatch.monitor._charts import T2_SCALES
    except ImportError:
        return None
    if "rounds" not in T2_SCALES:
        return None
    return {**REPLICATE_CHARTS["paper"], "scale": "rounds"}


def replication_extractors(config: Any) -> dict[str, Any]:
    """Feature set name -> extractor: NOFRFs, the 8 statistics and the two baselines.

    ``nofrf``: the paper's per-snapshot structure; ``nofrf_life``: the terms chosen once
    per life from its training snapshots (:func:`toolwatch.features.select_structure`),
    the coefficients fitted per snapshot; both with the extractor's default excitation
    amplitude and |G_n| (not log) features.
    """
    from toolwatch.features import NofrfExtractor, SignalStatsExtractor
    from toolwatch.study._baselines import ChannelRmsExtractor, HarmonicAmplitudeExtractor

    return {"nofrf": NofrfExtractor(), "nofrf_life": NofrfExtractor(structure="life"),
            "stats": SignalStatsExtractor(channel="output"),
            "harmonics": HarmonicAmplitudeExtractor(config.tooth_passing_hz),
            "rms": ChannelRmsExtractor()}


def _positive_int(value: Any, name: str, hint: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ToolwatchError(f"{name} must be a positive integer, got {value!r}; {hint}")
    return int(value)


def plan_lives(seeds: int, tools: int) -> list[Life]:
    """Per seed: the wear lives of tools 1..``tools``, then the null lives (tool 1)."""
    return [life for s in range(seeds)
            for life in ([Life(s, t) for t in range(1, tools + 1)]
                         + [Life(s, 1, vb) for vb in NULL_WEAR_UM])]


def replicate(
    seeds: int = 10,
    tools: int | None = None,
    quick: bool = False,
    out_dir: str | Path = "replication",
    *,
    executor: Any = None,
    grid: bool = True,
    config: Any = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict[str, Any]:
    """Replicate the study over seeds with null lives; write ``replication.json``.

    Parameters
    ----------
    seeds : int
        K: seeds 0 … K-1 of the wear experiment, each with one null life at every VB of
        :data:`NULL_WEAR_UM`.
    tools : int, optional
        Wear lives per seed (tools 1 … N; default 3, quick 2).
    quick : bool
        4 snapshots of 0.25 s per round cut instead of 30 of 1 s, a lighter ARL
        bootstrap (:data:`QUICK_ARL`) and a smaller grid (``QUICK_GRID``).
    out_dir : str or Path
        Results folder: ``lives/<life>/`` (feature tables; an interrupted run resumes
        from them: lives already done are not recomputed), ``outcomes.parquet``,
        ``grid.parquet``, ``replication.json`` and ``replication.png``.
    executor : toolwatch.parallel.Executor, optional
        Runs the lives (simulation and features, then charts); serial by default. Each
        work item limits BLAS to one thread.
    grid : bool
        Run the sensitivity grid (:data:`toolwatch.study._lifecharts.GRID`).
    config : MillingConfig, optional
        The simulator's configuration (default ``MillingConfig()``).
    progress : callable, optional
        ``progress(stage, done, total)`` after each life.

    Returns
    -------
    dict
        The document written to ``replication.json`` (every pre-registered measure).

    Raises
    ------
    ToolwatchError
        ``seeds`` or ``tools`` not a positive integer, ``out_dir`` a file.
    """
    from toolwatch.simulate import MillingConfig

    seeds = _positive_int(seeds, "seeds", "give the number of seeds to replicate, e.g. 10")
    scale = dict(REPLICATE_SCALES["quick" if quick else "full"])
    if tools is not None:
        scale["tools"] = _positive_int(tools, "tools", "give the wear lives per seed, e.g. 3")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ToolwatchError(f"{out} is a file; give a folder for the replication's results")
    base = MillingConfig() if config is None else config
    if quick:
        base = base.replace(snapshot_s=scale["snapshot_s"])
    refuse_in_spawned_import("replicate")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    ex = executor if executor is not None else SerialExecutor()
    extractors = replication_extractors(base)
    lives = plan_lives(seeds, scale["tools"])
    jobs, reused = [], []
    for life in lives:
        cfg = life_config(base, life)
        key = fingerprint(life, cfg, scale["snapshots"], extractors)
        folder = out / "lives" / life.name
        if life_done(folder, key):
            reused.append(life.name)
        else:
            jobs.append(LifeJob(life, cfg, scale["snapshots"], extractors, str(folder), key))
    done_docs = []
    if progress is not None:
        progress("lives", 0, len(jobs))
    with pool_errors("replicate"):
        for doc in ex.map(run_life, jobs):
            done_docs.append(doc)
            if progress is not None:
                progress("lives", len(done_docs), len(jobs))
    timings["lives"] = time.perf_counter() - t0
    life_info = {d["life"]: d for d in done_docs}
    for name in reused:
        life_info[name] = json.loads((out / "lives" / name / "done.json").read_text())

    t0 = time.perf_counter()
    charts = dict(REPLICATE_CHARTS)
    rec = recommended_chart()
    if rec is not None:
        charts["recommended"] = rec
    if quick:
        charts = {name: {**spec, **QUICK_ARL} for name, spec in charts.items()}
    grid_spec = dict(QUICK_GRID if quick else GRID) if grid else None
    if grid_spec is not None and rec is not None and rec.get("scale") not in grid_spec["scale"]:
        grid_spec["scale"] = (*grid_spec["scale"], rec["scale"])
    sets = {name: name.startswith("nofrf") for name in extractors}
    chart_jobs = [ChartJob(life, str(out / "lives" / life.name), sets, charts, grid_spec)
                  for life in lives]
    outcomes, grid_rows, scatter, notes = [], [], [], []
    chart_cpu: dict[str, float] = {}
    if progress is not None:
        progress("charts", 0, len(chart_jobs))
    for i, res in enumerate(ex.map(run_life_charts, chart_jobs), start=1):
        chart_cpu[chart_jobs[i - 1].life.name] = float(res["cpu_s"])
        outcomes += res["outcomes"]
        grid_rows += res["grid"]
        scatter += res["scatter"]
        notes += res["notes"]
        if progress is not None:
            progress("charts", i, len(chart_jobs))
    timings["charts"] = time.perf_counter() - t0
    outcome_table = pd.DataFrame(outcomes)
    grid_table = pd.DataFrame(grid_rows)
    outcome_table.to_parquet(out / "outcomes.parquet", index=False)
    if len(grid_table):
        grid_table.to_parquet(out / "grid.parquet", index=False)

    doc = build_document(outcome_table, grid_table, pd.DataFrame(scatter), charts=charts,
                         extractors=extractors, scale=scale, seeds=seeds, quick=quick,
                         config=base, lives=lives, life_info=life_info, reused=reused,
                         notes=notes, timings=timings, out_dir=out, chart_cpu=chart_cpu)
    t0 = time.perf_counter()
    from toolwatch.study._figure import plot_replication

    fig = plot_replication(outcome_table)
    fig.savefig(out / "replication.png", dpi=110)
    doc["figure"] = str(out / "replication.png")
    doc["timings_s"]["figure"] = time.perf_counter() - t0
    (out / "replication.json").write_text(json.dumps(doc, indent=2, default=_json_default))
    return doc


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return str(value)


def grid_summary(grid_table: pd.DataFrame) -> list[dict[str, Any]]:
    """The sensitivity grid as a table: one row per feature set × configuration.

    Median VB at alarm over the wear lives that alarmed; shares of wear lives alarmed in
    layer 3, in [250, 320] µm and never; share of null lives with a false alarm; the
    number of fits the monitor refused.
    """
    if grid_table.empty:
        return []
    keys = ["features", "window", "alpha", "run_length", "scale", "pca", "train"]
    table = grid_table.assign(pca=grid_table["pca"].astype(float).fillna(-1.0))
    codes = table.groupby(keys, sort=False).ngroup().to_numpy()
    first = np.unique(codes, return_index=True)[1]
    is_wear = (table["kind"] == "wear").to_numpy()
    alarm = table["alarm"].to_numpy(dtype=bool)
    vb_all = table["alarm_vb_um"].to_numpy(dtype=float)
    layer = table["alarm_layer"].to_numpy(dtype=float)
    refused = (table["error"] != "").to_numpy()
    order = np.argsort(codes, kind="stable")
    bounds = np.searchsorted(codes[order], np.arange(len(first) + 1))
    out = []
    for g, start in enumerate(first):
        rows = order[bounds[g]:bounds[g + 1]]
        wear, null = rows[is_wear[rows]], rows[~is_wear[rows]]
        vb = vb_all[wear[alarm[wear]]]
        row = {k: table[k].iloc[start] for k in keys}
        row = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in row.items()}
        row["pca"] = None if row["pca"] == -1.0 else float(row["pca"])
        n = max(len(wear), 1)
        row.update({
            "median_vb_at_alarm_um": float(np.median(vb)) if vb.size else None,
            "share_alarmed_layer3": float(np.sum(layer[wear] == 3) / n),
            "share_in_window": float(np.sum((vb >= 250) & (vb <= 320)) / n),
            "share_never": float(np.sum(~alarm[wear]) / n),
            "share_null_false_alarm": float(alarm[null].mean()) if null.size else None,
            "refused": int(refused[rows].sum()),
        })
        out.append(row)
    return out


def scatter_summary(scatter: pd.DataFrame) -> list[dict[str, Any]]:
    """Within-round SD of log10 mean |G_n|: median, min, max over round cuts.

    One entry per NOFRF set × life kind × order, with the number of round cuts and of
    snapshots left out because their mean |G_n| was zero.
    """
    if scatter.empty:
        return []
    out = []
    for (features, kind, order), sel in scatter.groupby(["features", "kind", "order"],
                                                        sort=True):
        sd = sel["sd_log10"].to_numpy(dtype=float)
        sd = sd[np.isfinite(sd)]
        out.append({"features": features, "lives": kind, "order": int(order),
                    "rounds": int(sd.size),
                    "median_sd_log10": float(np.median(sd)) if sd.size else None,
                    "min_sd_log10": float(sd.min()) if sd.size else None,
                    "max_sd_log10": float(sd.max()) if sd.size else None,
                    "snapshots_zero": int(sel["n_zero"].sum())})
    return out


def build_document(outcomes: pd.DataFrame, grid_table: pd.DataFrame, scatter: pd.DataFrame,
                   **info: Any) -> dict[str, Any]:
    """Assemble ``replication.json`` from the tables and the run's information."""
    from toolwatch.study._run import software_versions
    from toolwatch.study._wearcheck import wear_estimate_check

    null = null_summary(outcomes)
    charts = info["charts"]
    arl_check = [{k: e[k] for k in ("features", "chart", "null_vb_um", "arl0_observed",
                                    "arl0_observed_is_lower_bound", "arl0_plugin",
                                    "arl0_conditional", "plugin_verdict",
                                    "conditional_verdict")} for e in null]
    lives: list[Life] = info["lives"]
    life_info = info["life_info"]
    doc: dict[str, Any] = {
        "format": FORMAT,
        "config": {
            "seeds": info["seeds"], "tools": info["scale"]["tools"], "quick": info["quick"],
            "snapshots_per_round": info["scale"]["snapshots"],
            "snapshot_s": info["scale"]["snapshot_s"], "null_wear_um": list(NULL_WEAR_UM),
            "train": "layers 1-2", "monitor": "layers 3-6",
            "feature_sets": {k: e.to_config() for k, e in info["extractors"].items()},
            "charts": charts, "recommended_chart_available": "recommended" in charts,
            "grid": {k: list(v) for k, v in (QUICK_GRID if info["quick"] else GRID).items()},
            "simulator_config_hash": info["config"].config_hash(),
        },
        "lives": [{"life": life.name, "seed": life.seed, "tool": life.tool,
                   "kind": life.kind, "constant_wear_um": life.constant_wear_um,
                   "reused": life.name in info["reused"],
                   "simulate_s": life_info.get(life.name, {}).get("simulate_s"),
                   "extract_s": life_info.get(life.name, {}).get("extract_s"),
                   "cpu_s": life_info.get(life.name, {}).get("cpu_s"),
                   "charts_cpu_s": info["chart_cpu"].get(life.name),
                   "rejected_snapshots": life_info.get(life.name, {}).get("rejected")}
                  for life in lives],
        "wear": wear_summary(outcomes),
        "null": null,
        "arl0_check": arl_check,
        "grid": grid_summary(grid_table),
        "scatter": scatter_summary(scatter),
        "wear_estimate": wear_estimate_check(info["lives"], info["out_dir"],
                                             list(info["extractors"])),
        "refused_charts": [{"life": r.life, "features": r.features, "chart": r.chart,
                            "error": r.error} for r in outcomes.itertuples() if r.error],
        "notes": sorted(set(info["notes"]))[:50],
        "timings_s": dict(info["timings"]),
        "versions": software_versions(),
    }
    doc["done_when"] = done_when(doc)
    return doc


def done_when(doc: dict[str, Any]) -> dict[str, Any]:
    """Issue 13's "done when" checks, computed from the measures (None: not measurable)."""
    out: dict[str, Any] = {}
    rec = [e for e in doc["null"] if e["chart"] == "recommended"]
    out["recommended_false_alarm_share_le_5pct"] = (
        None if not rec else {f"{e['features']} @ {e['null_vb_um']:g} um":
                              e["share_false_alarm"] <= 0.05 for e in rec})
    out["reported_arl0_within_2x"] = {
        f"{e['features']} {e['chart']} @ {e['null_vb_um']:g} um":
            {"plugin": e["plugin_verdict"], "conditional": e["conditional_verdict"]}
        for e in doc["arl0_check"]}
    per_mode: dict[str, dict[tuple[str, int], float]] = {}
    for e in doc["scatter"]:
        if e["median_sd_log10"] is not None:
            per_mode.setdefault(e["features"], {})[(e["lives"], e["order"])] = \
                e["median_sd_log10"]
    if "nofrf" in per_mode and "nofrf_life" in per_mode:
        out["fixed_structure_scatter_ratio"] = {
            f"{kind} G{order}": per_mode["nofrf_life"][(kind, order)] / value
            for (kind, order), value in per_mode["nofrf"].items()
            if (kind, order) in per_mode["nofrf_life"] and value > 0}
    else:
        out["fixed_structure_scatter_ratio"] = None
    out["wear_estimate"] = doc["wear_estimate"]
    return out


def summarize_replication(doc: dict[str, Any]) -> list[str]:
    """Sentences saying what the replication found, computed from its document."""
    lines = []
    n_wear = sum(1 for life in doc["lives"] if life["kind"] == "wear")
    n_null = len(doc["lives"]) - n_wear
    lines.append(f"{doc['config']['seeds']} seed(s): {n_wear} wear lives, {n_null} null "
                 f"lives (VB held at {', '.join(f'{v:g}' for v in NULL_WEAR_UM)} µm); "
                 f"{sum(life['reused'] for life in doc['lives'])} lives reused from an "
                 "earlier run.")
    for e in doc["wear"]:
        vb = e["vb_at_alarm_um"]
        where = ("never alarmed" if vb["n"] == 0 else
                 f"VB at first alarm median {vb['median']:.0f} µm (10-90 %: "
                 f"{vb['q10']:.0f}-{vb['q90']:.0f}, {vb['n']} of {e['lives']} lives)")
        lines.append(f"{e['features']} {e['chart']}: {where}; in [250, 320] µm "
                     f"{e['share_in_window']:.0%}, before 250 µm {e['share_before_250']:.0%}, "
                     f"never {e['share_never']:.0%}.")
    for e in doc["null"]:
        lines.append(f"{e['features']} {e['chart']} on null lives at {e['null_vb_um']:g} µm: "
                     f"false alarm in {e['share_false_alarm']:.0%} of {e['lives']} lives, "
                     f"{e['false_alarms_per_life']:.2g} per life; plug-in ARL0 "
                     f"{e['plugin_verdict']}; conditional ARL0 {e['conditional_verdict']}.")
    lines += _comparison(doc)
    if doc["config"]["recommended_chart_available"] is False:
        lines.append("The monitor has no recommended (between-round covariance) chart yet: "
                     "its measures are absent.")
    return lines


def _comparison(doc: dict[str, Any]) -> list[str]:
    """Per chart: the NOFRF sets against the baselines, on the wear and the null lives."""
    lines = []
    null_fa: dict[tuple[str, str], float] = {}
    for e in doc["null"]:
        key = (e["features"], e["chart"])
        null_fa[key] = max(null_fa.get(key, 0.0), e["share_false_alarm"])
    for chart in dict.fromkeys(e["chart"] for e in doc["wear"]):
        per = {e["features"]: e for e in doc["wear"] if e["chart"] == chart}
        nofrf = [f for f in per if f.startswith("nofrf")]
        base = [f for f in per if not f.startswith("nofrf")]
        if not nofrf or not base:
            continue
        best_n = max(nofrf, key=lambda f: per[f]["share_in_window"])
        best_b = max(base, key=lambda f: per[f]["share_in_window"])
        n_share, b_share = per[best_n]["share_in_window"], per[best_b]["share_in_window"]
        verdict = ("better than" if n_share > b_share else
                   "no better than" if n_share == b_share else "worse than")
        lines.append(
            f"{chart} chart: the best NOFRF set ({best_n}) alarmed in [250, 320] µm for "
            f"{n_share:.0%} of the wear lives, the best baseline ({best_b}) for {b_share:.0%}: "
            f"NOFRFs did {verdict} the baselines; false alarms on null lives (worst VB): "
            f"{best_n} {null_fa.get((best_n, chart), float('nan')):.0%}, "
            f"{best_b} {null_fa.get((best_b, chart), float('nan')):.0%}.")
    return lines


def _fmt(value: Any, spec: str = ".0f") -> str:
    return "—" if value is None else format(value, spec)


def replication_markdown(doc: dict[str, Any]) -> str:
    """The replication's measures as Markdown tables (docs/study.md quotes them).

    Wear lives (VB at the first alarm, round cuts from 300 µm, shares), null lives
    (false alarms, observed and reported ARL0 with the verdicts), the sensitivity grid
    summarised per feature set × scale, the within-round scatter and the wear estimate.
    """
    out = ["| features | chart | alarmed | VB at alarm, median (10-90 %) µm | round cuts from "
           "300 µm, median (10-90 %) | in [250, 320] | < 250 | > 320 | never |",
           "|---|---|---|---|---|---|---|---|---|"]
    for e in doc["wear"]:
        vb, rc = e["vb_at_alarm_um"], e["rounds_after_vb300"]
        out.append(f"| {e['features']} | {e['chart']} | {e['lives_alarmed']}/{e['lives']} | "
                   f"{_fmt(vb['median'])} ({_fmt(vb['q10'])}-{_fmt(vb['q90'])}) | "
                   f"{_fmt(rc['median'], '+.0f')} ({_fmt(rc['q10'], '+.0f')} to "
                   f"{_fmt(rc['q90'], '+.0f')}) | {e['share_in_window']:.0%} | "
                   f"{e['share_before_250']:.0%} | {e['share_after_320']:.0%} | "
                   f"{e['share_never']:.0%} |")
    out += ["", "| features | chart | null VB | lives with a false alarm | false alarms per "
            "life | observed ARL0 | plug-in ARL0 | conditional ARL0 (q10) | verdict "
            "(plug-in / conditional) |", "|---|---|---|---|---|---|---|---|---|"]
    for e in doc["null"]:
        obs = f"{'≥ ' if e['arl0_observed_is_lower_bound'] else ''}{e['arl0_observed']:.0f}"
        out.append(f"| {e['features']} | {e['chart']} | {e['null_vb_um']:g} µm | "
                   f"{e['share_false_alarm']:.0%} of {e['lives']} | "
                   f"{e['false_alarms_per_life']:.1f} | {obs} | {_fmt(e['arl0_plugin'])} | "
                   f"{_fmt(e['arl0_conditional'])} | {_short(e['plugin_verdict'])} / "
                   f"{_short(e['conditional_verdict'])} |")
    grid = pd.DataFrame(doc["grid"])
    if len(grid):
        out += ["", "| features | scale | configurations | median VB at alarm, median over "
                "configurations (range) µm | share alarmed in L3 (range) | share in "
                "[250, 320] (range) | null lives with a false alarm (range) | configurations "
                "with no null false alarm and ≥ 50 % in [250, 320] |",
                "|---|---|---|---|---|---|---|---|"]
        for (features, scale), sel in grid.groupby(["features", "scale"], sort=False):
            vb = sel["median_vb_at_alarm_um"].dropna()
            fa = sel["share_null_false_alarm"].astype(float)
            good = int(((fa == 0) & (sel["share_in_window"] >= 0.5)).sum())
            out.append(
                f"| {features} | {scale} | {len(sel)} | "
                f"{_fmt(vb.median() if len(vb) else None)} ({_fmt(vb.min() if len(vb) else None)}"
                f"-{_fmt(vb.max() if len(vb) else None)}) | "
                f"{sel['share_alarmed_layer3'].median():.0%} "
                f"({sel['share_alarmed_layer3'].min():.0%}-{sel['share_alarmed_layer3'].max():.0%})"
                f" | {sel['share_in_window'].median():.0%} ({sel['share_in_window'].min():.0%}-"
                f"{sel['share_in_window'].max():.0%}) | {fa.median():.0%} ({fa.min():.0%}-"
                f"{fa.max():.0%}) | {good} |")
    if doc["scatter"]:
        out += ["", "| features | lives | order | round cuts | within-round SD of log10 mean "
                "|G_n|, median (min-max) | snapshots with mean |G_n| = 0 |",
                "|---|---|---|---|---|---|"]
        for e in doc["scatter"]:
            out.append(f"| {e['features']} | {e['lives']} | {e['order']} | {e['rounds']} | "
                       f"{_fmt(e['median_sd_log10'], '.3f')} ({_fmt(e['min_sd_log10'], '.3f')}-"
                       f"{_fmt(e['max_sd_log10'], '.3f')}) | {e['snapshots_zero']} |")
    est = doc["wear_estimate"]
    if est.get("available"):
        out += ["", "| features | left out | median abs. error, layers 3-6 (µm) | coverage of "
                "the 90 % interval | unbounded intervals | median width (µm) |",
                "|---|---|---|---|---|---|"]
        for name, entry in est["sets"].items():
            for by in ("by_life", "by_tool"):
                e = entry.get(by, {})
                if "error" in e or not e:
                    out.append(f"| {name} | {by[3:]} | {e.get('error', '—')} | | | |")
                    continue
                out.append(f"| {name} | one {by[3:]} ({e['groups']}) | "
                           f"{e['median_abs_error_um']:.1f} | {e['coverage']:.0%} | "
                           f"{e['share_unbounded']:.0%} | {_fmt(e['median_width_um'])} |")
    return "\n".join(out) + "\n"


def _short(verdict: str) -> str:
    if verdict.startswith("within"):
        return "within 2×"
    if verdict.startswith("not within"):
        return "**not within 2×**"
    if verdict.startswith("observed is a lower bound"):
        return "lower bound, not contradicted"
    return verdict
