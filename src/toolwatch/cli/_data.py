"""Commands on recordings and models: ``info``, ``identify``, ``nofrf``, ``extract``."""

from __future__ import annotations

from pathlib import Path

import typer

from toolwatch._errors import FileFormatError, ToolwatchError
from toolwatch.cli._common import (
    app,
    check_figure_path,
    console,
    emit_json,
    err_console,
    quiet_logger,
)


@app.command()
def info(
    file: Path = typer.Argument(..., help="A recording (TDMS, MAT, HDF5, WAV/FLAC, CSV, NPY/NPZ)."),
    input_ch: str | None = typer.Option(None, "--input", help="Input (spindle) channel."),
    output_ch: str | None = typer.Option(None, "--output", help="Output (base) channel."),
    fs: float | None = typer.Option(None, "--fs", help="Sampling rate in Hz, if not stored."),
    length: float | None = typer.Option(None, "--length", help="Count snapshots of this many s."),
    every: float = typer.Option(5.0, "--every", help="Seconds between snapshot starts."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Channels, sampling rate, duration and per-channel min/max/RMS, NaN and clipping."""
    from toolwatch._errors import DataError
    from toolwatch.io import describe

    if (input_ch is None) != (output_ch is None):
        raise DataError("give both --input and --output, or neither")
    channels = None if input_ch is None or output_ch is None else (input_ch, output_ch)
    summary = describe(file, channels=channels, fs=fs, length=length, every=every)
    if as_json:
        emit_json(summary.to_dict())
    else:
        typer.echo(f"{summary.path} ({summary.format}), {len(summary.channels)} channel(s)"
                   + ("" if summary.n_segments is None else
                      f", {summary.n_segments} snapshot(s) of {length:g} s every {every:g} s"))
        for c in summary.channels:
            rate = "fs unknown" if c.fs is None else f"{c.fs:g} Hz, {c.duration:g} s"
            stats = "no finite samples" if c.min is None else (
                f"min {c.min:.4g}, max {c.max:.4g}, RMS {c.rms:.4g}")
            role = f" [{c.role}]" if c.role else ""
            typer.echo(f"  {c.name}{role}: {c.n_samples} samples ({rate}), unit "
                       f"{c.unit or '-'}; {stats}; NaN {c.nan_count}, Inf {c.inf_count}, "
                       f"at rails {100 * c.clipped_fraction:.3g}%")
        refused = summary.input is not None and bool(summary.problems)  # one error line
        for problem in () if refused else (p for c in summary.channels for p in c.problems):
            typer.echo(f"warning: {problem}", err=True)
    summary.raise_for_problems()



@app.command()
def identify(
    file: Path = typer.Argument(..., help="A recording (TDMS, MAT, HDF5, WAV/FLAC, CSV, NPY/NPZ)."),
    input_ch: str = typer.Option(..., "--input", help="Input (spindle) channel u."),
    output_ch: str = typer.Option(..., "--output", help="Output (base) channel y."),
    model_out: Path | None = typer.Option(None, "-o", "--model", help="Write the model JSON."),
    fs: float | None = typer.Option(None, "--fs", help="Sampling rate in Hz, if not stored."),
    ny: int = typer.Option(4, "--ny", help="Maximum output lag."),
    nu: int = typer.Option(4, "--nu", help="Maximum input lag."),
    degree: int = typer.Option(3, "--degree", help="Polynomial degree."),
    max_terms: int = typer.Option(20, "--max-terms", help="Most terms FROLS selects."),
    criterion: str | None = typer.Option(None, "--criterion", help="aic, bic or fpe."),
    err_tol: float | None = typer.Option(None, "--err-tol", help="Stop at 1 - sum(ERR) <= tol."),
    lam: str = typer.Option("auto", "--lambda", help="Ridge λ: 'auto' (searched) or a number."),
    as_json: bool = typer.Option(False, "--json", help="Print the model as JSON."),
) -> None:
    """Identify a polynomial NARX model y <- u (FROLS + ridge) and print its term table."""
    from toolwatch.io import read
    from toolwatch.narx import identify as narx_identify

    try:
        lam_value: str | float = lam if lam == "auto" else float(lam)
    except ValueError:
        raise ToolwatchError(f"--lambda must be 'auto' or a number, got {lam!r}") from None
    rec = read(file, channels=(input_ch, output_ch), fs=fs)
    u, y = rec.data(0, rec.n_samples)
    model = narx_identify(u, y, fs=rec.fs, ny=ny, nu=nu, degree=degree, max_terms=max_terms,
                          criterion=criterion, err_tol=err_tol, lam=lam_value)
    model.extra["source"] = {"file": str(file), "input": input_ch, "output": output_ch}
    if model_out is not None:
        model.to_json(model_out)
    if as_json:
        emit_json(model.to_dict())
        return
    typer.echo(model.summary())
    if model_out is not None:
        typer.echo(f"model written to {model_out}")


@app.command()
def extract(
    files: list[Path] = typer.Argument(..., help="Recordings (TDMS, MAT, HDF5, WAV, CSV, NPY)."),
    table: Path = typer.Option(..., "-o", "--table", help="Feature table to write (.parquet)."),
    input_ch: str | None = typer.Option(None, "--input", help="Input (spindle) channel."),
    output_ch: str | None = typer.Option(None, "--output", help="Output (base) channel."),
    fs: float | None = typer.Option(None, "--fs", help="Sampling rate in Hz, if not stored."),
    length: float = typer.Option(1.0, "--length", help="Snapshot length in seconds."),
    every: float = typer.Option(5.0, "--every", help="Seconds between snapshot starts."),
    features: str = typer.Option("nofrf", "--features", help="nofrf or stats."),
    workers: int | None = typer.Option(None, "--workers", help="Local worker processes."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask tcp://HOST:PORT."),
    dask_local: bool = typer.Option(False, "--dask-local", help="Start a local Dask cluster."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Start over instead of resuming."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Extract features of every snapshot of FILES into one Parquet table (resumable)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from toolwatch.extract import extract_features, make_executor, make_extractor

    if (input_ch is None) != (output_ch is None):
        raise ToolwatchError("give both --input and --output, or neither")
    _check_recording_paths(files)
    channels = None if input_ch is None or output_ch is None else (input_ch, output_ch)
    extractor = make_extractor(features)
    with quiet_logger("toolwatch.extract"), make_executor(workers, scheduler,
                                                          dask_local) as executor, Progress(
        "{task.description}", BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
        console=err_console, disable=as_json or not err_console.is_terminal, transient=True,
    ) as bar:
        task = bar.add_task(f"extracting ({executor.n_workers} workers)", total=None)
        summary = extract_features(
            files, table, extractor, channels=channels, fs=fs, length=length, every=every,
            executor=executor, overwrite=overwrite,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    unread = [f for f in summary.failures if f["segment"] is None]
    if summary.n_extracted + summary.n_skipped == 0 and len(unread) == len(files):
        raise FileFormatError(f"none of the {len(files)} recording(s) could be read "
                              f"({unread[0]['error']})")
    if as_json:
        emit_json(summary.to_dict())
        return
    console.print(f"{summary.output}: {summary.n_segments} rows, {summary.n_extracted} "
                  f"extracted, {summary.n_skipped} already done, {summary.n_failed} failed "
                  f"({summary.segments_per_second:.1f} segments/s)", highlight=False,
                  soft_wrap=True)
    for failure in summary.failures:
        seg = "file" if failure["segment"] is None else f"segment {failure['segment']}"
        err_console.print(f"failed: {failure['file']} {seg}: {failure['error']}",
                          highlight=False, soft_wrap=True)
    for line in summary.warnings:
        err_console.print(f"warning: {line}", highlight=False, soft_wrap=True)


def _check_recording_paths(files: list[Path]) -> None:
    """Refuse a missing path, a folder or an unsupported extension before a batch starts."""
    from toolwatch.io import supported_formats

    formats = supported_formats()
    for f in files:
        if not f.exists():
            raise FileFormatError(f"no such file: {f}; check the path")
        if f.is_dir():
            raise FileFormatError(f"{f} is a folder; give the recording files in it")
        if f.suffix.casefold() not in formats:
            raise FileFormatError(f"cannot read '{f.suffix or f.name}' files ({f}); "
                                  f"supported: {', '.join(formats)}")



@app.command("nofrf")
def nofrf_cmd(
    model_file: Path = typer.Argument(..., help="NARX model file (toolwatch.narx/1 JSON)."),
    band: tuple[float, float] = typer.Option((167.0, 177.0), "--band",
                                             help="Excitation band F1 F2 in Hz (Eq. 17)."),
    orders: int = typer.Option(3, "--orders", help="Highest NOFRF order N."),
    duration: float = typer.Option(2.0, "--duration", help="Excitation span T in s."),
    amplitude: float = typer.Option(3 / (2 * 3.141592653589793), "--amplitude",
                                    help="Amplitude factor A of Eq. 17 [default: 3/(2π)]."),
    resolution: float = typer.Option(0.25, "--resolution", help="Bin spacing in Hz."),
    full: bool = typer.Option(False, "--full", help="Evaluate on all of Ω_n, not n·[F1, F2]."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    out: Path | None = typer.Option(None, "-o", "--output", help="Write G_n (.json or .csv)."),
    plot: Path | None = typer.Option(None, "--plot", help="Save |G_n| vs frequency (.png)."),
) -> None:
    """NOFRFs G_1..G_N of a NARX model by the GALEs at the Eq. 17 excitation."""
    import warnings

    from toolwatch.narx import NarxModel
    from toolwatch.nofrf import Excitation, nofrf, plot_nofrf, write_nofrf

    check_figure_path(plot, "--plot")
    model = NarxModel.from_json(model_file)
    excitation = Excitation.sinc(band[0], band[1], model.fs, duration=duration,
                                 amplitude=amplitude, resolution=resolution)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = nofrf(model, excitation, orders, bands="full" if full else "characteristic")
    if out is not None:
        write_nofrf(result, out)
    if plot is not None:
        plot_nofrf(result, plot, title=f"NOFRFs of {model_file.name}")
    if as_json:
        emit_json(result.to_dict())
    else:
        typer.echo(f"{model_file}: {model.n_terms} terms at {model.fs:g} Hz; {excitation}")
        for o in result.orders:
            k = int(o.magnitude.argmax())
            typer.echo(f"  G{o.order}: {len(o.freqs)} bins on {o.band[0]:g}-{o.band[1]:g} Hz,"
                       f" |G| {o.magnitude.min():.4g}..{o.magnitude.max():.4g}"
                       f" (peak at {o.freqs[k]:g} Hz)")
        ratios = ", ".join(f"{r:.3g}" for r in result.convergence_ratios) or "-"
        typer.echo(f"  ||y_n+1|| / ||y_n||: {ratios}")
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
