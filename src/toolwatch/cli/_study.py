"""The paper's experiment: ``study``, ``demo``, ``report``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from toolwatch._errors import FileFormatError, ToolwatchError
from toolwatch.cli._common import app, console, emit_json, err_console


def _study_bar(disable: bool) -> Any:
    """A Rich progress bar on stderr and a ``progress(stage, done, total)`` feeding it."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    bar = Progress("{task.description}", BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), console=err_console, transient=True,
                   disable=disable or not err_console.is_terminal)
    tasks: dict[str, Any] = {}

    def progress(stage: str, done: int, total: int) -> None:
        if stage not in tasks:
            tasks[stage] = bar.add_task(stage, total=total or None)
        bar.update(tasks[stage], completed=done, total=total or None)

    return bar, progress


def _show_study(result: Any, report: Path | None, as_json: bool, compare_paper: bool) -> None:
    """Print Table II, what happened, timings and where the outputs are."""
    from rich.table import Table

    from toolwatch.study import summarize

    lines = summarize(result, compare_paper=compare_paper)
    if as_json:
        emit_json({"table_ii": result.table.to_dict(orient="records"), "summary": lines,
                   "gaps": result.gaps, "warnings": result.warnings,
                   "timings_s": result.timings,
                   "disk_bytes": result.config.get("disk_bytes"),
                   "out_dir": result.out_dir, "report": report})
        return
    paper_cols = [c for c in result.table.columns
                  if c == "tool" or c.startswith(("VB", "NOFRF alarm", "NOFRF VB",
                                                  "signal features"))]
    table = Table(*paper_cols, title="Table II (the paper's charts)", title_justify="left")
    for row in result.table[paper_cols].itertuples(index=False):
        table.add_row(*map(str, row))
    console.print(table)
    alt = result.alarms[~result.alarms["chart"].isin(["nofrf", "stats"])]
    if len(alt):
        table = Table("tool", "chart", "alarm", "VB there (µm)", "rounds after VB ≥ limit",
                      "ARL0 (bootstrap)", title="Other charts", title_justify="left")
        for a in alt.itertuples(index=False):
            arl = "" if a.arl0 != a.arl0 else f"{'≥ ' if a.arl0_censored else ''}{a.arl0:.0f}"
            table.add_row(str(a.tool), a.label, a.alarm_round or "no alarm",
                          "" if a.alarm_wear_um != a.alarm_wear_um else f"{a.alarm_wear_um:.1f}",
                          "" if a.rounds_after_vb != a.rounds_after_vb
                          else f"{a.rounds_after_vb:+.0f}", arl)
        console.print(table)
    for line in lines:
        console.print(f"- {line}", highlight=False, soft_wrap=True)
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
    input_ch: str | None = typer.Option(None, "--input", help="Input (spindle) channel."),
    output_ch: str | None = typer.Option(None, "--output", help="Output (base) channel."),
    fs: float | None = typer.Option(None, "--fs", help="Sampling rate in Hz, if not stored."),
    workers: int = typer.Option(2, "--workers", help="Local worker processes (1: serial)."),
    no_report: bool = typer.Option(False, "--no-report", help="Skip the HTML report."),
    as_json: bool = typer.Option(False, "--json", help="Print the results as JSON."),
) -> None:
    """The paper's experiment on your recordings: features, charts per tool, Table II, report."""
    from toolwatch.parallel import get_executor
    from toolwatch.report import write_report
    from toolwatch.study import run_study

    if (input_ch is None) != (output_ch is None):
        raise ToolwatchError("give both --input and --output, or neither")
    channels = None if input_ch is None or output_ch is None else (input_ch, output_ch)
    sets = tuple(s.strip() for s in features.split(",") if s.strip())
    bar, progress = _study_bar(as_json)
    kind = "serial" if workers <= 1 else "processes"
    with get_executor(kind, n_workers=max(workers, 1)) as executor, bar:
        result = run_study(manifest, out, train_where=train_where, feature_sets=sets,
                           channels=channels, fs=fs, executor=executor, progress=progress)
    report = None if no_report else write_report(result, out)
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
    from toolwatch.report import write_report
    from toolwatch.study import disk_usage, run_demo, save_study, wear_variant

    wear_variant(constant_wear, freeze_wear_after)  # bad values: one line before any work
    for folder, option in ((out, "--out"), (cache, "--cache")):
        if folder.exists() and not folder.is_dir():
            raise FileFormatError(f"{folder} is a file; give a folder for {option}")
    bar, progress = _study_bar(as_json)
    with bar:
        result = run_demo(out, quick=quick, cache_dir=cache, tools=tools, n_workers=workers,
                          progress=progress, constant_wear_um=constant_wear,
                          freeze_wear_after=freeze_wear_after)
    report = write_report(result, out, compare_paper=True)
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
    bar, progress = _study_bar(as_json)
    kind = "serial" if workers == 1 else "processes"
    with get_executor(kind, n_workers=workers) as executor, bar:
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
