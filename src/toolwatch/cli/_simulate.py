"""``toolwatch simulate``: the milling run-to-failure simulator as TDMS files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from toolwatch.cli._common import app, emit_json, err_console
from toolwatch.cli._progress import stage_progress


@app.command()
def simulate(
    out_dir: Path = typer.Argument(..., help="Folder for the TDMS files and manifest.csv."),
    tools: int = typer.Option(3, "--tools", help="Number of tools (the paper: 3)."),
    layers: int = typer.Option(6, "--layers", help="Layers per tool (1-6)."),
    rounds: int = typer.Option(6, "--rounds", help="Round cuts per layer (1-6)."),
    snapshots: int = typer.Option(30, "--snapshots", help="1-s snapshots per round cut."),
    seed: int = typer.Option(0, "--seed", help="Random seed (same seed, same files)."),
    quick: bool = typer.Option(False, "--quick", help="0.25-s snapshots, 6 per round."),
    workers: int = typer.Option(1, "--workers", help="Processes simulating in parallel."),
    constant_wear: float | None = typer.Option(
        None, "--constant-wear", metavar="VB_UM",
        help="Null experiment: flank wear held at VB_UM um for the whole life (every "
             "nuisance and drift goes on)."),
    freeze_wear_after: int | None = typer.Option(
        None, "--freeze-wear-after", metavar="LAYER",
        help="Counterfactual: the wear follows its curve to the end of LAYER, then stays."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Simulate the milling run-to-failure experiment (physics-based) as TDMS files."""
    import time

    from toolwatch.parallel import get_executor
    from toolwatch.simulate import simulate_experiment

    start = time.perf_counter()
    executor = get_executor("serial" if workers == 1 else "processes", n_workers=workers)
    stage = "simulating round cuts"
    with executor, stage_progress(err_console) as progress:
        progress(stage, 0, tools * layers * rounds)
        manifest = simulate_experiment(
            out_dir, tools=tools, layers=layers, rounds=rounds, snapshots=snapshots,
            quick=quick, seed=seed, executor=None if workers == 1 else executor,
            progress=lambda n: progress.advance(stage, n), constant_wear_um=constant_wear,
            freeze_wear_after=freeze_wear_after)
    files = [out_dir / line.split(",")[0] for line in manifest.read_text().splitlines()[1:]]
    summary: dict[str, Any] = {"manifest": str(manifest), "files": len(files),
               "bytes": sum(f.stat().st_size for f in files),
               "seconds": round(time.perf_counter() - start, 2)}
    if as_json:
        emit_json(summary)
    else:
        typer.echo(f"{summary['files']} round cuts, {summary['bytes'] / 1e6:.1f} MB, "
                   f"{summary['seconds']:g} s: {manifest}")
