"""Wear commands: ``wear-train`` a VB estimate on lives with measured wear, ``wear-estimate``."""

from __future__ import annotations

import warnings
from pathlib import Path

import typer

from toolwatch.cli._common import app, emit_json


@app.command("wear-train")
def wear_train(
    features: Path = typer.Argument(..., help="Feature table (.parquet) of lives with wear."),
    wear_column: str = typer.Option("wear", "--wear-column",
                                    help="Column of measured flank wear VB (µm)."),
    lives: str = typer.Option("tool", "--lives", help="Column naming each row's tool life."),
    out: Path = typer.Option(Path("wear.json"), "-o", "--out", help="Wear file to write."),
    monitor_file: Path | None = typer.Option(
        None, "--monitor", help="Monitor file to embed the estimate in (its wear slot)."),
    where: str | None = typer.Option(None, "--where", help="Rows to train on (a query)."),
    components: float = typer.Option(0.99, "--components",
                                     help="Variance fraction to keep, or a count (>= 1)."),
    alpha: float = typer.Option(1.0, "--alpha", help="Ridge penalty on the component scores."),
    log: bool = typer.Option(False, "--log", help="Regress on log10 of the features."),
    coverage: float = typer.Option(0.9, "--coverage", help="Prediction interval coverage."),
    weighting: str = typer.Option("life", "--weighting",
                                  help="Residual pooling: life (new-tool) or point (CV+)."),
    limit: float = typer.Option(300.0, "--limit", help="Wear limit VB of the alarm (µm)."),
    run_length: int = typer.Option(7, "--run-length",
                                   help="Successive lower bounds >= limit for an alarm."),
    cv: bool = typer.Option(False, "--cv", help="Also report leave-one-life-out error and "
                            "coverage (needs 3+ lives)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Train a wear estimate (features -> VB, with a CV+ interval over lives) and save it."""
    from toolwatch.monitor import Monitor, save_monitor
    from toolwatch.monitor._wear import UnboundedIntervalWarning, WearEstimator
    from toolwatch.monitor._wear_cv import leave_one_life_out
    from toolwatch.monitor._wear_table import read_rows, training_data

    mon = None if monitor_file is None else Monitor.load(monitor_file)
    rows = read_rows(features, where)
    vb, groups = training_data(rows, wear_column, lives)
    n_comp = int(components) if components >= 1 else components
    est = WearEstimator(n_components=n_comp, alpha=alpha, log=log, coverage=coverage,
                        weighting=weighting, limit=limit, run_length=run_length)
    caught: list[warnings.WarningMessage] = []
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always", UnboundedIntervalWarning)
        est.fit(rows.X, vb, groups, feature_names=rows.names)
        caught += seen
    if mon is not None and list(mon.feature_names_in_) != list(est.feature_names_in_):
        from toolwatch._errors import DataError

        raise DataError(f"the monitor {monitor_file} was trained on other feature columns "
                        f"({mon.n_features_in_} against the table's {est.n_features_in_}); "
                        "train both on the same feature table")
    est.save(out)
    summary: dict[str, object] = {
        "wear_file": str(out), "n_rows": int(len(vb)), "lives": [str(v) for v in est.lives_],
        "n_features": est.n_features_in_, "n_components": int(est.components_.shape[1]),
        "coverage": coverage, "weighting": weighting, "limit": limit,
        "run_length": run_length, "warnings": []}
    if mon is not None and monitor_file is not None:
        save_monitor(monitor_file, mon, {"wear_estimate": est.to_dict()})
        summary["monitor"] = str(monitor_file)
    if cv:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always", UnboundedIntervalWarning)
            res = leave_one_life_out(rows.X, vb, groups, n_components=n_comp, alpha=alpha,
                                     log=log, coverage=coverage, weighting=weighting,
                                     limit=limit, run_length=run_length)
            caught += seen
        summary["leave_one_life_out"] = {k: v for k, v in res.to_dict().items()
                                         if k != "predictions"}
    notes = [str(w.message) for w in caught if issubclass(w.category, UnboundedIntervalWarning)]
    summary["warnings"] = notes
    if as_json:
        emit_json(summary)
        return
    typer.echo(f"trained wear estimate on {len(vb)} rows of {len(est.lives_)} lives "
               f"({est.n_features_in_} features -> {summary['n_components']} components); "
               f"{coverage:.0%} interval ({weighting}-weighted CV+); -> {out}"
               + (f"; embedded in {monitor_file}" if mon is not None else ""))
    if cv:
        loo = summary["leave_one_life_out"]
        assert isinstance(loo, dict)
        typer.echo(f"leave one life out: median |error| {loo['median_abs_error']:.1f} µm, "
                   f"coverage {loo['coverage']:.1%} (nominal {coverage:.0%})"
                   + (f", {loo['unbounded']:.0%} of the rows unbounded" if loo["unbounded"]
                      else ""))
        for life in loo["lives"]:
            at = "-" if life["alarm_index"] is None else (
                f"row {life['alarm_index']} (VB {life['alarm_vb']:.0f} µm)")
            typer.echo(f"  {life['life']!s:>10}  n {life['n']:5d}  median |error| "
                       f"{life['median_abs_error']:7.1f}  coverage {life['coverage']:6.1%}  "
                       f"alarm {at}")
    for note in notes:
        typer.echo(f"warning: {note}", err=True)


@app.command("wear-estimate")
def wear_estimate(
    wear_file: Path = typer.Argument(..., help="Wear file, or a monitor file holding one."),
    features: Path = typer.Argument(..., help="Feature table (.parquet) to estimate."),
    where: str | None = typer.Option(None, "--where", help="Rows to estimate (a query)."),
    wear_column: str = typer.Option("wear", "--wear-column",
                                    help="Measured VB column, compared where present."),
    points: bool = typer.Option(False, "--points", help="List every row, not only alarms."),
    png: Path | None = typer.Option(None, "--png",
                                    help="Write the estimate of each tool as PNG (one panel "
                                    "per tool)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Estimate VB with its interval for every row, each tool as one stream, and the alarm."""
    from toolwatch.cli._common import check_figure_path
    from toolwatch.monitor._wear import WearEstimator
    from toolwatch.monitor._wear_table import estimate_streams, read_rows

    check_figure_path(png, "--png")
    est = WearEstimator.load(wear_file)
    rows = read_rows(features, where)
    result, scored = estimate_streams(est, rows, "tool", wear_column)
    if png is not None:
        _figure(png, scored, [s["stream"] for s in result["streams"]])
        result["png"] = str(png)
    if as_json:
        emit_json({"wear_file": str(wear_file), **result})
        return
    if points:
        for p in result["points"]:
            lo = "-inf" if p["lower"] is None else f"{p['lower']:.1f}"
            hi = "inf" if p["upper"] is None else f"{p['upper']:.1f}"
            where_at = " ".join(f"{k} {p[k]}" for k in ("tool", "layer", "round", "segment")
                                if k in p)
            typer.echo(f"{p['row']:6d}  {where_at:32s}  VB {p['estimate']:7.1f} µm  "
                       f"[{lo}, {hi}]  run {p['run']}")
    for s in result["streams"]:
        name = s["stream"] or "-"
        extra = ""
        if "median_abs_error" in s:
            extra = (f"; against measured VB: median |error| {s['median_abs_error']:.1f} µm, "
                     f"coverage {s['coverage']:.1%}")
        if s["alarm_index"] is None:
            typer.echo(f"tool {name}: no wear alarm in {s['n']} rows (VB >= {result['limit']:g} "
                       f"µm with {result['coverage']:.0%} confidence){extra}")
        else:
            at = " ".join(f"{k} {v}" for k, v in s["alarm_at"].items())
            typer.echo(f"tool {name}: WEAR ALARM at {at} (VB >= {result['limit']:g} µm with "
                       f"{result['coverage']:.0%} confidence, {result['run_length']} in a "
                       f"row){extra}")


def _figure(path: Path, scored: list, names: list[str | None]) -> None:
    """One panel per stream: :func:`toolwatch.monitor._wear_plot.plot_wear`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from toolwatch.monitor._wear_plot import plot_wear

    fig, axes = plt.subplots(len(scored), 1, figsize=(9, 3.2 * len(scored)), squeeze=False)
    for ax, (_, res, measured), name in zip(axes[:, 0], scored, names, strict=True):
        plot_wear(res, measured, ax=ax, title=f"tool {name or '-'}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
