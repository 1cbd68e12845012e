"""The paper's experiment: ``study``, ``demo``, ``report``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import typer

from toolwatch._errors import FileFormatError, ToolwatchError
from toolwatch.cli._common import (
    AmplitudeFractionOpt,
    AmplitudeOpt,
    BandOpt,
    ConfigOpt,
    DegreeOpt,
    DurationOpt,
    EveryOpt,
    FsOpt,
    InputOpt,
    LagsOpt,
    LengthOpt,
    LogOpt,
    ModelRateOpt,
    OrdersOpt,
    OutputOpt,
    ResolutionOpt,
    ScalingOpt,
    StatsChannelOpt,
    StructureOpt,
    TermsOpt,
    app,
    console,
    emit_json,
    err_console,
    quiet_logger,
)
from toolwatch.cli._progress import stage_progress


def _show_study(result: Any, report: Path | None, as_json: bool, compare_paper: bool) -> None:
    """Print Table II, what happened, timings and where the outputs are."""
    from rich.table import Table

    from toolwatch.study import summarize

    lines = summarize(result, compare_paper=compare_paper)
    if as_json:
        emit_json({"table_ii": result.table.to_dict(orient="records"),
                   "alternatives": result.alternatives.to_dict(orient="records"),
                   "skipped": [s.to_dict() for s in result.skipped], "summary": lines,
                   "gaps": result.gaps, "warnings": result.warnings,
                   "timings_s": result.timings,
                   "disk_bytes": result.config.get("disk_bytes"),
                   "out_dir": result.out_dir, "report": report})
        return
    table = Table(*map(str, result.table.columns), title="Table II (the paper's charts)",
                  title_justify="left")
    for row in result.table.itertuples(index=False):
        table.add_row(*map(str, row))
    console.print(table)
    alt = result.alternatives
    if len(alt):
        cols = [c for c in alt.columns if c != "note" or alt[c].astype(str).str.len().any()]
        table = Table(*cols, title="Alternative charts", title_justify="left")
        for row in alt[cols].itertuples(index=False):
            table.add_row(*map(str, row))
        console.print(table)
    for line in lines:
        console.print(f"- {line}", highlight=False, soft_wrap=True)
    for skip in result.skipped:
        what = f"tool {skip.tool}, {skip.chart} chart" if skip.chart else f"tool {skip.tool}"
        err_console.print(f"skipped {what}: {skip.reason}", highlight=False, soft_wrap=True)
    for note in result.notes[:3]:
        err_console.print(f"calibration: {note}", highlight=False, soft_wrap=True)
    for gap in result.gaps[:10]:
        err_console.print(f"gap: {gap}", highlight=False, soft_wrap=True)
    if len(result.gaps) > 10:
        err_console.print(f"... and {len(result.gaps) - 10} more gaps (see the report)",
                          highlight=False)
    console.print("timings: " + ", ".join(f"{k} {v:.1f} s" for k, v in result.timings.items()),
                  highlight=False, soft_wrap=True)
    disk = result.config.get("disk_bytes")
    if disk:
        console.print("disk use: " + ", ".join(f"{k} {v / 2**20:.1f} MiB"
                                               for k, v in disk.items()), highlight=False)
    console.print(f"results: {result.out_dir}" + (f"; report: {report}" if report else ""),
                  highlight=False)


@app.command()
def study(
    manifest: Path = typer.Argument(..., help="CSV listing file, tool, layer, round, wear_um."),
    out: Path = typer.Option(Path("toolwatch-out"), "--out", "-o", help="Results folder."),
    train_where: str = typer.Option("layer <= 2", help="Condition selecting training "
                                    "segments (columns tool, layer, round, segment, wear)."),
    features: str = typer.Option("nofrf,stats", help="Feature sets, comma-separated."),
    config: ConfigOpt = None,
    band: BandOpt = None,
    orders: OrdersOpt = None,
    model_rate: ModelRateOpt = None,
    amplitude: AmplitudeOpt = None,
    amplitude_fraction: AmplitudeFractionOpt = None,
    lags: LagsOpt = None,
    degree: DegreeOpt = None,
    terms: TermsOpt = None,
    structure: StructureOpt = None,
    log: LogOpt = None,
    scaling: ScalingOpt = None,
    resolution: ResolutionOpt = None,
    duration: DurationOpt = None,
    stats_channel: StatsChannelOpt = None,
    length: LengthOpt = None,
    every: EveryOpt = None,
    input_ch: InputOpt = None,
    output_ch: OutputOpt = None,
    fs: FsOpt = None,
    strict: bool = typer.Option(False, "--strict", help="Stop when a tool cannot be trained "
                                "(default: skip it, with the reason in the table and report)."),
    workers: int = typer.Option(2, "--workers", help="Local worker processes (1: serial)."),
    no_report: bool = typer.Option(False, "--no-report", help="Skip the HTML report."),
    as_json: bool = typer.Option(False, "--json", help="Print the results as JSON."),
) -> None:
    """The paper's experiment on your recordings: features, charts per tool, Table II, report.

    The NOFRF features take the extractor configuration of 'toolwatch extract' (--config
    TOML and the same flags; the model rate adapts to the recordings, a band that cannot
    fit is refused before any extraction). Each tool's training size and condition are
    checked from the files' lengths before any extraction; a tool that cannot be trained
    is skipped with the reason (--strict stops instead).
    """
    from toolwatch.extract import config_from_cli
    from toolwatch.parallel import get_executor
    from toolwatch.report import write_report
    from toolwatch.study import run_study

    sets = tuple(s.strip() for s in features.split(",") if s.strip())
    cfg = config_from_cli(
        config, band=band, orders=orders, model_rate=model_rate, amplitude=amplitude,
        amplitude_fraction=amplitude_fraction, lags=lags, degree=degree, terms=terms,
        structure=structure, log=log, scaling=scaling, resolution=resolution,
        duration=duration, stats_channel=stats_channel, length=length, every=every,
        input=input_ch, output=output_ch, fs=fs)
    kind = "serial" if workers <= 1 else "processes"
    with quiet_logger("toolwatch.study"), quiet_logger("toolwatch.extract"), \
            get_executor(kind, n_workers=max(workers, 1)) as executor, \
            stage_progress(err_console) as progress:
        result = run_study(manifest, out, train_where=train_where, feature_sets=sets,
                           config=cfg, executor=executor, progress=progress, strict=strict)
        # the figures are drawn on the same workers, before the pool closes
        report = None if no_report else write_report(result, out, executor=executor)
    _show_study(result, report, as_json, compare_paper=False)


@app.command()
def demo(
    out: Path = typer.Option(Path("toolwatch-out"), "--out", "-o", help="Results folder."),
    cache: Path = typer.Option(Path("cache"), "--cache", help="Simulation cache folder."),
    quick: bool = typer.Option(False, "--quick", help="A smaller run (2 tools, 6 snapshots "
                               "per round cut) instead of the paper's full scale."),
    tools: int | None = typer.Option(None, "--tools", help="Tools to simulate [default: 3, "
                                     "quick 2]."),
    workers: int = typer.Option(2, "--workers", help="Local worker processes."),
    constant_wear: float | None = typer.Option(
        None, "--constant-wear", metavar="VB_UM", help="Null experiment: hold the flank "
        "wear at this VB (µm) for the whole life, training included; nuisances go on."),
    freeze_wear_after: int | None = typer.Option(
        None, "--freeze-wear-after", metavar="LAYER", help="Counterfactual: the wear grows "
        "until the end of this layer, then stays."),
    as_json: bool = typer.Option(False, "--json", help="Print the results as JSON."),
) -> None:
    """Simulate the paper's milling experiment (cached), run the study, write the report."""
    from toolwatch.study import disk_usage, run_demo, save_study, wear_variant

    wear_variant(constant_wear, freeze_wear_after)  # bad values: one line before any work
    for folder, option in ((out, "--out"), (cache, "--cache")):
        if folder.exists() and not folder.is_dir():
            raise FileFormatError(f"{folder} is a file; give a folder for {option}")
    figures: dict[str, Path] = {}

    def draw_figures(result: Any, executor: Any) -> None:
        """The report's figures, drawn on the demo's workers before its pool closes."""
        from toolwatch.report import make_figures

        t0 = time.perf_counter()
        figures.update(make_figures(result, out / "figures", executor=executor))
        result.timings["figures"] = time.perf_counter() - t0

    with quiet_logger("toolwatch.study"), quiet_logger("toolwatch.extract"), \
            stage_progress(err_console) as progress:
        result = run_demo(out, quick=quick, cache_dir=cache, tools=tools, n_workers=workers,
                          progress=progress, constant_wear_um=constant_wear,
                          freeze_wear_after=freeze_wear_after, with_pool=draw_figures)
    from toolwatch.report import write_report

    report = write_report(result, out, compare_paper=True, figures=figures)
    result.config["disk_bytes"]["outputs"] = disk_usage(out)
    save_study(result, out, tables=False)
    _show_study(result, report, as_json, compare_paper=True)


@app.command()
def report(
    results: Path = typer.Argument(..., help="Folder written by 'toolwatch study' or 'demo'."),
    as_json: bool = typer.Option(False, "--json", help="Print the report path as JSON."),
) -> None:
    """Rebuild the HTML report and figures from a study's saved results."""
    from toolwatch.report import build_report

    path = build_report(results)
    if as_json:
        emit_json({"report": path})
    else:
        console.print(f"report: {path}", highlight=False)


@app.command()
def replicate(
    seeds: int = typer.Option(..., "--seeds", help="K: seeds of the wear experiment, each "
                              "with two constant-wear null lives."),
    tools: int | None = typer.Option(None, "--tools", help="Wear lives per seed "
                                     "[default: 3, quick 2]."),
    quick: bool = typer.Option(False, "--quick", help="4 snapshots of 0.25 s per round cut "
                               "instead of 30 of 1 s, lighter ARL bootstrap."),
    workers: int = typer.Option(2, "--workers", help="Local worker processes (1: serial)."),
    no_grid: bool = typer.Option(False, "--no-grid", help="Skip the sensitivity grid."),
    out: Path = typer.Option(Path("replication"), "--out", "-o", help="Results folder "
                             "(an interrupted run resumes from it)."),
    markdown: bool = typer.Option(False, "--markdown", help="Print the measures as "
                                  "Markdown tables instead of sentences."),
    as_json: bool = typer.Option(False, "--json", help="Print replication.json."),
) -> None:
    """Replicate the study over seeds with null lives; pre-registered measures and a figure."""
    from toolwatch.parallel import get_executor
    from toolwatch.study import replicate as run_replication
    from toolwatch.study import replication_markdown, summarize_replication

    if out.exists() and not out.is_dir():
        raise FileFormatError(f"{out} is a file; give a folder for --out")
    if workers < 1:
        raise ToolwatchError(f"--workers must be at least 1, got {workers}")
    kind = "serial" if workers == 1 else "processes"
    with get_executor(kind, n_workers=workers) as executor, \
            stage_progress(err_console) as progress:
        doc = run_replication(seeds=seeds, tools=tools, quick=quick, out_dir=out,
                              executor=executor, grid=not no_grid, progress=progress)
    if as_json:
        emit_json(doc)
        return
    if markdown:
        console.print(replication_markdown(doc), highlight=False, soft_wrap=True, markup=False)
        return
    for line in summarize_replication(doc):
        console.print(f"- {line}", highlight=False, soft_wrap=True)
    console.print("timings: " + ", ".join(f"{k} {v:.1f} s" for k, v in doc["timings_s"].items()),
                  highlight=False, soft_wrap=True)
    console.print(f"results: {out / 'replication.json'}; figure: {doc['figure']}",
                  highlight=False)
