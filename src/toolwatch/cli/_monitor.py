"""Monitoring commands: ``train`` a monitor on a feature table, ``monitor`` a table with it."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import typer

from toolwatch._errors import ToolwatchError
from toolwatch.cli._common import app, check_figure_path, emit_json


@app.command()
def train(
    features: Path = typer.Argument(..., help="Feature table (.parquet) of one tool's life."),
    train_where: str = typer.Option(..., "--train-where",
                                    help='Training rows, a pandas query, e.g. "layer <= 2".'),
    out: Path = typer.Option(Path("monitor.json"), "-o", "--out", help="Monitor file to write."),
    tool: str | None = typer.Option(None, "--tool", help="Tool to train on (several in table)."),
    chart: str = typer.Option("t2", "--chart", help="t2 (paper), mewma or spe."),
    no_pca: bool = typer.Option(False, "--no-pca", help="Standardise only (signal features)."),
    components: float = typer.Option(0.99, "--components",
                                     help="Variance fraction to keep, or a count (>= 1)."),
    window: int = typer.Option(20, "--window", help="Moving-window length w."),
    scale: str = typer.Option(
        "paper", "--scale",
        help="paper (Eq. 13-15), subgroup (factor n_k) or rounds (between-round "
             "covariance; the recommended chart, with --limit f)."),
    group_by: str = typer.Option(
        "auto", "--group-by",
        help="Column(s) naming each row's round (comma-separated), 'auto' (layer and "
             "round) or 'none' (consecutive blocks)."),
    limit: str = typer.Option("kde", "--limit", help="kde, f, chi2, bootstrap or jm."),
    alpha: float = typer.Option(0.001, "--alpha", help="Nominal false-alarm rate per point."),
    run_length: int = typer.Option(7, "--run-length", help="Successive points for an alarm."),
    singular: str = typer.Option("raise", "--singular",
                                 help="Singular in-control covariance: raise or drop."),
    arl: bool = typer.Option(True, "--arl/--no-arl",
                             help="Estimate the ARLs (simulation, bootstrap, round refits)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Train a monitor on part of a feature table and save it to one JSON file.

    The file also holds the table's extractor configuration, channels and segmentation,
    so `watch` and the service need nothing else.
    """
    from toolwatch.features import read_features_config
    from toolwatch.features._query import check_query
    from toolwatch.monitor._tables import train_on_table, train_summary

    check_query(features, train_where, "--train-where")
    n_comp = int(components) if components >= 1 else components
    mon, sel = train_on_table(features, train_where, tool, group_by, chart=chart,
                              pca=not no_pca,
                              n_components=n_comp, window=window, scale=scale, limit=limit,
                              alpha=alpha, run_length=run_length, singular=singular,
                              arl=arl)
    mon.save(out, extra={"extraction": read_features_config(features).get("extraction")})
    summary = {**train_summary(mon, sel), "monitor": str(out)}
    rep = summary["arl_report"]
    drift = mon.training_check_.get("warning")
    if as_json:
        emit_json(summary)
        for text in (drift, rep.get("warning")):
            if text:
                typer.echo(f"warning: {text}", err=True)
        return
    typer.echo(f"trained {chart} monitor on {summary['n_train']} samples of tool "
               f"{sel.tool or '-'} ({summary['n_features']} features -> "
               f"{summary['n_components']} components); UCL {summary['ucl']:.4g}; -> {out}")
    for key in ("arl0_simulation", "arl0_bootstrap", "arl1_simulation", "arl1_bootstrap"):
        if key in rep:
            e = rep[key]
            bound = ">= " if e["n_censored"] else ""
            typer.echo(f"  {key.replace('_', ' ')}: {bound}{e['arl']:.1f} samples "
                       f"(se {e['se']:.1f}, {e['n_censored']}/{e['n_reps']} censored)")
    by = summary["group_by"]
    how = ("consecutive blocks" if not by else
           "by layer and round" if by == "auto" else f"by {by}")
    typer.echo(f"  training rounds: {mon.n_rounds_} ({how})")
    c = mon.arl_report_.get("arl0_conditional")
    if c and c.get("values"):
        cap = float(c["max_len"])
        typer.echo(f"  ARL0 with estimation error ({len(c['values'])} round-bootstrap "
                   f"refits): 10 % quantile {_arl(mon.arl0_q10_, cap)}, median "
                   f"{_arl(mon.arl0_median_, cap)}; plug-in {_arl(mon.arl0_plugin_, cap)}"
                   " samples")
    for text in (drift, rep.get("warning")):
        if text:
            typer.echo(f"warning: {text}", err=True)


def _arl(value: float, cap: float) -> str:
    if value == float("inf"):
        return "never (no alarm on any stream)"
    return f">= {value:.0f}" if value >= cap else f"{value:.0f}"


@app.command("monitor")
def monitor_cmd(
    monitor_file: Path = typer.Argument(..., help="Monitor file written by 'toolwatch train'."),
    features: Path = typer.Argument(
        ..., help="Feature table (.parquet) to monitor, or a recording: cut into the "
                  "monitor file's snapshots and featurised with its extractor."),
    where: str | None = typer.Option(None, "--where",
                                     help="Rows to score (default: those not trained on)."),
    tool: str | None = typer.Option(None, "--tool", help="Tool to monitor (default: trained)."),
    png: Path | None = typer.Option(None, "--png", help="Write the control chart as PNG."),
    contrib_png: Path | None = typer.Option(
        None, "--contributions", help="Bar chart (PNG) of the features driving the alarm."),
    heatmap_png: Path | None = typer.Option(
        None, "--heatmap", help="Heat map (PNG) of every feature's contribution up to it."),
    points: bool = typer.Option(False, "--points", help="List every point, not only the alarm."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Score a feature table with a trained monitor: statistic, limit, alarm, causes."""
    from toolwatch.features._query import check_query
    from toolwatch.monitor import Monitor
    from toolwatch.monitor._tables import contribution_summary, monitor_summary, monitor_table

    for path, option in ((png, "--png"), (contrib_png, "--contributions"),
                         (heatmap_png, "--heatmap")):
        check_figure_path(path, option)
    mon = Monitor.load(monitor_file)
    with tempfile.TemporaryDirectory(prefix="toolwatch-monitor-") as scratch:
        if features.suffix.casefold() != ".parquet" and not features.is_dir():
            features = _featurise(mon, monitor_file, features, Path(scratch))
            where = where or "segment >= 0"  # every snapshot of the recording
        check_query(features, where, "--where")
        _check_same_extractor(mon, features, monitor_file)
        res, sel = monitor_table(mon, features, where, tool)
    summary = monitor_summary(res, sel)
    summary["contributions"], contrib = contribution_summary(mon, sel, res)
    figures = [(png, "chart"), (contrib_png, "bar"), (heatmap_png, "heatmap")]
    if any(path is not None for path, _ in figures):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from toolwatch.monitor import plot_chart, plot_contributions
        from toolwatch.monitor._plot import point_label, training_rows

        for path, kind in figures:
            if path is None:
                continue
            if kind == "chart":
                ax = plot_chart(res, train_statistic=mon.train_statistic_, meta=sel.meta,
                                train_meta=training_rows(mon, features, sel.tool),
                                tool=sel.tool)
            else:
                i = summary["contributions"]["index"]
                ax = plot_contributions(contrib, i, kind=kind,
                                        label=point_label(sel.meta.iloc[i].to_dict()))
            ax.figure.savefig(path, dpi=120, bbox_inches="tight")
            plt.close(ax.figure)
            summary["png" if kind == "chart" else f"{kind}_png"] = str(path)
    if as_json:
        emit_json(summary)
        return
    rows = summary["points"] if points else [summary["points"][i] for i in range(
        max(0, (res.alarm_index or 0) - res.run_length + 1),
        (res.alarm_index or -1) + 1)]
    for p in rows:
        where_at = " ".join(f"{k} {p[k]}" for k in ("layer", "round", "segment", "time")
                            if k in p)
        typer.echo(f"{p['index']:6d}  {where_at:32s}  {p['statistic']:12.5g}  "
                   f"{'above' if p['above'] else '     '}  run {p['run']}")
    if res.alarm_index is None:
        typer.echo(f"no alarm in {len(res.statistic)} samples (limit {res.limit:.4g})")
    else:
        from toolwatch.monitor._plot import point_label

        at = point_label(sel.meta.iloc[res.alarm_index].to_dict())
        typer.echo(f"ALARM at sample {res.alarm_index} of {len(res.statistic)} ({at}); "
                   f"limit {res.limit:.4g}, {res.run_length} successive points above")
    c = summary["contributions"]
    top = ", ".join(f"{t['feature']} {t['value']:.3g}" for t in c["top"][:5])
    typer.echo(f"largest contributions to {mon.chart} {c['statistic']:.4g} at sample "
               f"{c['index']}: {top}")


def _check_same_extractor(mon: Any, features: Path, monitor_file: Path) -> None:
    """Refuse a table extracted with another configuration than the monitor's training."""
    from toolwatch.features import read_features_config

    trained = getattr(mon, "extractor_", None)
    table = read_features_config(features).get("config")
    if not isinstance(trained, dict) or not isinstance(table, dict) or trained == table:
        return
    if trained.get("kind") != table.get("kind"):
        diff = f"features {table.get('kind')!r}, trained on {trained.get('kind')!r}"
    else:
        keys = sorted(k for k in set(trained) | set(table) if trained.get(k) != table.get(k))
        diff = "; ".join(f"{k} {table.get(k)!r}, trained on {trained.get(k)!r}"
                         for k in keys[:3])
    raise ToolwatchError(f"{features.name} was extracted with another configuration than "
                         f"{monitor_file.name} was trained on ({diff}); extract it with the "
                         "training table's settings or train on this table")


def _featurise(mon: Any, monitor_file: Path, recording: Path, folder: Path) -> Path:
    """The feature table of one recording, cut and featurised as the monitor's training."""
    from toolwatch.extract import extract_features
    from toolwatch.features import from_config

    config = getattr(mon, "extractor_", None)
    reading = getattr(mon, "extraction_", None) or {}
    if not isinstance(config, dict) or not reading.get("length"):
        missing = "extractor" if not isinstance(config, dict) else "segmentation"
        raise ToolwatchError(f"{monitor_file.name} names no {missing} (trained before "
                             "monitor files carried them); extract the recording with "
                             "`toolwatch extract` and monitor the table")
    if not recording.is_file():
        raise ToolwatchError(f"no such file: {recording}; give a feature table (.parquet) "
                             "or a recording")
    table = folder / "features.parquet"
    tool = (getattr(mon, "extra_", None) or {}).get("tool")
    summary = extract_features(
        [recording], table, from_config(config), channels=reading.get("channels"),
        fs=reading.get("fs"), length=float(reading["length"]),
        every=float(reading.get("every") or reading["length"]),
        file_meta={str(recording): {"tool": tool}} if tool is not None else None)
    if summary.n_extracted == 0:
        reasons = summary.failure_lines()
        raise ToolwatchError(f"no snapshot of {recording.name} could be featurised"
                             + (f": {reasons[0]}" if reasons else ""))
    return table
