"""Commands on recordings and models: ``info``, ``identify``, ``nofrf``, ``extract`` and
``features-report``."""

from __future__ import annotations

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
    DetrendOpt,
    DurationOpt,
    EveryOpt,
    FeaturesOpt,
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
    check_figure_path,
    console,
    emit_json,
    err_console,
    quiet_logger,
)

RECORDING_HELP = "A recording (TDMS, MAT, HDF5, WAV/FLAC, CSV, NPY/NPZ, MF4/MDF)."


@app.command()
def info(
    file: Path = typer.Argument(..., help=RECORDING_HELP),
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
                       f"clipped {100 * c.clipped_fraction:.3g}% (beyond prediction), levels "
                       f"{c.levels if c.levels is not None else '>128'}")
        rates = [c.fs for c in summary.channels if c.fs]
        if rates:
            typer.echo(_defaults_line(min(rates)))
        refused = summary.input is not None and bool(summary.problems)  # one error line
        for problem in () if refused else (p for c in summary.channels for p in c.problems):
            typer.echo(f"warning: {problem}", err=True)
        if not refused:
            for note in (n for c in summary.channels for n in c.notes):
                typer.echo(f"note: {note}", err=True)
    summary.raise_for_problems()



def _defaults_line(fs: float) -> str:
    """What `extract` would do with this rate by default: the model rate, the band fit."""
    from toolwatch.extract import ExtractConfig, model_rate_for
    from toolwatch.extract._config import BAND_FRACTION

    cfg = ExtractConfig()
    try:
        rate = model_rate_for(fs)
    except ToolwatchError as exc:
        return f"extract defaults: {exc}"
    limit = BAND_FRACTION * rate
    band = f"{cfg.band[0]:g}-{cfg.band[1]:g} Hz (orders 1-{cfg.orders})"
    fit = (f"fits (order {cfg.orders} ends at {cfg.orders * cfg.band[1]:g} Hz < "
           f"{limit:g} Hz)" if cfg.orders * cfg.band[1] < limit else
           f"does not fit: give --band F1 F2 with {cfg.orders} x F2 < {limit:g} Hz")
    return f"extract defaults: model rate {rate:g} Hz; the paper's band {band} {fit}"


@app.command()
def identify(
    file: Path = typer.Argument(..., help=RECORDING_HELP),
    input_ch: InputOpt = None,
    output_ch: OutputOpt = None,
    model_out: Path | None = typer.Option(None, "-o", "--model", help="Write the model JSON."),
    fs: FsOpt = None,
    config: ConfigOpt = None,
    model_rate: ModelRateOpt = None,
    detrend: DetrendOpt = None,
    lags: LagsOpt = None,
    degree: DegreeOpt = None,
    terms: TermsOpt = None,
    scaling: ScalingOpt = None,
    length: LengthOpt = None,
    every: EveryOpt = None,
    segment: int | None = typer.Option(
        None, "--segment", help="Identify snapshot K (of --length s every --every s), as "
                                "extract does [the whole file]."),
    ny: int | None = typer.Option(None, "--ny", help="Maximum output lag (as --lags NY _)."),
    nu: int | None = typer.Option(None, "--nu", help="Maximum input lag (as --lags _ NU)."),
    max_terms: int | None = typer.Option(None, "--max-terms", help="Same as --terms."),
    criterion: str | None = typer.Option(None, "--criterion", help="aic, bic or fpe."),
    err_tol: float | None = typer.Option(None, "--err-tol", help="Stop at 1 - sum(ERR) <= tol."),
    lam: str = typer.Option("auto", "--lambda", help="Ridge λ: 'auto' (searched) or a number."),
    as_json: bool = typer.Option(False, "--json", help="Print the model as JSON."),
) -> None:
    """Identify a polynomial NARX model y <- u (FROLS + ridge) and print its term table.

    The signals are scaled, detrended and decimated exactly as `extract` does before its
    identification (the same --config and flags), so with --segment K the model is the
    one the extractor fits on snapshot K.
    """
    from toolwatch.extract import channel_properties, config_from_cli
    from toolwatch.features import NofrfExtractor
    from toolwatch.io import read

    try:
        lam_value: str | float = lam if lam == "auto" else float(lam)
    except ValueError:
        raise ToolwatchError(f"--lambda must be 'auto' or a number, got {lam!r}") from None
    for given, option, other, value in (
            (ny is not None or nu is not None, "--ny/--nu", "--lags", lags),
            (max_terms is not None, "--max-terms", "--terms", terms)):
        if given and value is not None:
            raise ToolwatchError(f"give {option} or {other}, not both")
    cfg = config_from_cli(config, model_rate=model_rate, detrend=detrend, lags=lags,
                          degree=degree,
                          terms=terms, scaling=scaling, length=length, every=every,
                          input=input_ch, output=output_ch, fs=fs)
    options = cfg.identify_options()
    for key, value in (("ny", ny), ("nu", nu), ("max_terms", max_terms)):
        if value is not None:
            options[key] = value
    options |= {"criterion": criterion, "err_tol": err_tol, "lam": lam_value}
    with read(file, channels=cfg.channels, fs=cfg.fs) as rec:
        extractor = NofrfExtractor(preprocess=cfg.preprocessor(rec.fs, check_band=False),
                                   identify=options, scaling=cfg.scaling)
        if segment is None:
            u, y = rec.data(0, rec.n_samples)
            rate = rec.fs
        else:
            seg = rec.segment(segment, cfg.length, cfg.every)
            if seg.problems:
                raise ToolwatchError(f"snapshot {segment} of {file.name}: "
                                     f"{'; '.join(seg.problems)}")
            u, y, rate = seg.u, seg.y, seg.fs
        model = extractor.identify_segment(u, y, rate, channel_properties(rec))
        channels = rec.channels
    model.extra["source"] = {"file": str(file), "input": channels[0], "output": channels[1],
                             "segment": segment, "length": cfg.length, "every": cfg.every,
                             "preprocess": extractor.preprocess.to_config(),
                             "scaling": cfg.to_dict()["scaling"]}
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
    files: list[Path] = typer.Argument(
        None, help="Recordings (TDMS, MAT, HDF5, WAV, CSV, NPY); without them, the files "
                   "of --manifest."),
    table: Path = typer.Option(..., "-o", "--table", help="Feature table to write (.parquet)."),
    config: ConfigOpt = None,
    features: FeaturesOpt = None,
    band: BandOpt = None,
    orders: OrdersOpt = None,
    model_rate: ModelRateOpt = None,
    detrend: DetrendOpt = None,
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
    structure_file: Path | None = typer.Option(
        None, "--structure-file", help="A model structure JSON to fit (implies life)."),
    train_where: str | None = typer.Option(
        None, "--train-where", help="With --structure life: condition on tool, layer, "
                                    "round, segment, time, wear, file picking the snapshots "
                                    "the terms are selected from [all]; the terms are "
                                    "written to TABLE.structure.json."),
    manifest: Path | None = typer.Option(
        None, "--manifest", help="CSV with file and any of tool, layer, round, wear_um and "
                                 "further columns (kept as table columns)."),
    meta_from_name: str | None = typer.Option(
        None, "--meta-from-name", help="Metadata from the file names, e.g. "
                                       "'{tool}_L{layer}_R{round}.tdms'."),
    wear_log: Path | None = typer.Option(
        None, "--wear-log", help="CSV of flank wear wear_um by file, or by time (ISO 8601 "
                                 "or s since 1970; interpolated at each snapshot)."),
    max_failed: float = typer.Option(
        1.0, "--max-failed", help="Exit 1 when more than this fraction of the segments "
                                  "failed [1: only when every segment failed]."),
    workers: int | None = typer.Option(None, "--workers", help="Local worker processes."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask tcp://HOST:PORT."),
    dask_local: bool = typer.Option(False, "--dask-local", help="Start a local Dask cluster."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Start over instead of resuming."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Extract features of every snapshot of FILES into one Parquet table (resumable).

    Exit code 1 when every segment failed (or more than --max-failed of them).
    """
    from toolwatch.extract import config_from_cli, extract_features, file_metadata, make_executor

    if not 0.0 <= max_failed <= 1.0:
        raise ToolwatchError(f"--max-failed must be a fraction in 0..1, got {max_failed:g}")
    cfg = config_from_cli(
        config, features=features, band=band, orders=orders, model_rate=model_rate,
        detrend=detrend, amplitude=amplitude, amplitude_fraction=amplitude_fraction,
        lags=lags, degree=degree, terms=terms, structure=structure, log=log,
        scaling=scaling, resolution=resolution, duration=duration,
        stats_channel=stats_channel, length=length, every=every, input=input_ch,
        output=output_ch, fs=fs)
    if cfg.features != "nofrf" and (structure_file is not None or train_where is not None):
        given = [o for o, v in (("--structure-file", structure_file),
                                ("--train-where", train_where)) if v is not None]
        raise ToolwatchError(f"{', '.join(given)} apply to the NOFRF features only; drop "
                             "them or use --features nofrf")
    if structure_file is None and cfg.structure != "life" and train_where is not None:
        raise ToolwatchError("--train-where picks the snapshots a structure is selected "
                             "from; use it with --structure life")
    _check_recording_paths(list(files or []))
    paths, file_meta = file_metadata(list(files or []), manifest=manifest,
                                     pattern=meta_from_name, wear_log=wear_log)
    recordings = [Path(p) for p in paths]
    _check_recording_paths(recordings)
    extractor = cfg.extractor_for_files(recordings)  # refused here, before any extraction
    if structure_file is not None:
        from toolwatch.narx import ModelStructure

        extractor = extractor.with_structure(ModelStructure.from_json(structure_file))
    elif cfg.structure == "life":
        extractor = _select_life(extractor, recordings, table, cfg, train_where, file_meta,
                                 quiet=as_json)
    from toolwatch.cli._progress import stage_progress

    with quiet_logger("toolwatch.extract"), make_executor(workers, scheduler,
                                                          dask_local) as executor, \
            stage_progress(err_console, enabled=not as_json) as bar:
        stage = f"extracting ({executor.n_workers} workers)"
        summary = extract_features(
            recordings, table, extractor, channels=cfg.channels, fs=cfg.fs,
            length=cfg.length, every=cfg.every, executor=executor, overwrite=overwrite,
            file_meta=file_meta,
            progress=lambda done, total: bar(stage, done, total),
        )
    unread = [f for f in summary.failures if f["segment"] is None]
    if summary.n_extracted + summary.n_skipped == 0 and len(unread) == len(recordings):
        raise FileFormatError(f"none of the {len(recordings)} recording(s) could be read "
                              f"({unread[0]['error']})")
    if as_json:
        emit_json({**summary.to_dict(), "config": cfg.to_dict(),
                   "model_rate": getattr(getattr(extractor, "preprocess", None),
                                         "target_fs", None)})
    else:
        console.print(_describe(extractor, cfg), highlight=False, soft_wrap=True)
        console.print(f"{summary.output}: {summary.n_segments} rows, {summary.n_extracted} "
                      f"extracted, {summary.n_skipped} already done, {summary.n_failed} "
                      f"failed ({summary.segments_per_second:.1f} segments/s)",
                      highlight=False, soft_wrap=True)
        for line in summary.failure_lines():
            err_console.print(f"failed: {line}", highlight=False, soft_wrap=True)
        for line in summary.warnings:
            err_console.print(f"warning: {line}", highlight=False, soft_wrap=True)
    _exit_on_failures(summary, max_failed, reasons_shown=not as_json)


def _describe(extractor: Any, cfg: Any) -> str:
    """One line saying which features were computed, at which model rate."""
    cut = f"{cfg.length:g} s every {cfg.every:g} s"
    if cfg.features == "stats":
        return f"features: 8 signal statistics of the {cfg.stats_channel}, snapshots {cut}"
    orders = "1" if cfg.orders == 1 else f"1-{cfg.orders}"
    return (f"features: NOFRF orders {orders} on {cfg.band[0]:g}-{cfg.band[1]:g} Hz "
            f"({len(extractor.names)} values), model rate "
            f"{extractor.preprocess.target_fs:g} Hz, snapshots {cut}")


def _exit_on_failures(summary: Any, max_failed: float, reasons_shown: bool) -> None:
    """Exit 1 with one line when every segment failed, or more than ``max_failed``.

    The exit code reaches the shell through ``main`` returning what the command returns
    (click's ``standalone_mode=False`` hands back a ``typer.Exit`` code).
    """
    if not (summary.all_failed or summary.failed_fraction > max_failed):
        return
    if summary.all_failed:
        what = (f"every one of the {summary.n_segments} segments failed, so the table "
                "has nothing to train on")
    else:
        what = (f"{summary.failed_fraction:.0%} of the {summary.n_segments} segments "
                f"failed, more than --max-failed {max_failed:g}")
    reasons = summary.failure_lines()
    reason = ("; the reasons are above" if reasons_shown else
              f"; {reasons[0]}" if reasons else "")
    err_console.print(f"error: {what}{reason}", highlight=False, soft_wrap=True)
    raise typer.Exit(1)


def _select_life(extractor: Any, files: list[Path], table: Path, cfg: Any,
                 train_where: str | None, file_meta: dict[str, dict[str, Any]],
                 quiet: bool) -> Any:
    """Select one structure for the recordings (one tool) and save it beside the table."""
    import pandas as pd

    from toolwatch.extract._worker import _file_meta
    from toolwatch.io import read
    from toolwatch.study._extract import select_tool_structures

    rows = []
    for f in files:
        with read(f, channels=cfg.channels, fs=cfg.fs) as rec:
            meta = {**_file_meta(rec.metadata),
                    **file_meta.get(str(f.expanduser().resolve()), {})}
        wear = meta.get("wear", float("nan"))
        rows.append({"file": str(f), "tool": str(meta.get("tool", "-")),
                     "layer": meta.get("layer", 0), "round": meta.get("round", 0),
                     "wear_um": wear if isinstance(wear, float | int) else float("nan")})
    manifest = pd.DataFrame(rows)
    tools = sorted(set(manifest["tool"]))
    if len(tools) > 1:
        raise ToolwatchError(f"--structure life selects one term set per tool, but the "
                             f"recordings hold tools {', '.join(tools)}; run extract once per "
                             "tool, or give --structure-file")
    chosen = select_tool_structures(manifest, extractor, train_where or "segment >= 0",
                                    length=cfg.length, every=cfg.every, channels=cfg.channels,
                                    fs=cfg.fs)
    structure = next(iter(chosen.values()))
    path = table.with_name(table.stem + ".structure.json")
    structure.to_json(path)
    if not quiet:
        err_console.print(f"structure: {len(structure.terms)} terms selected from "
                          f"{structure.info.get('n_snapshots')} snapshot(s), written to {path}",
                          highlight=False, soft_wrap=True)
    return extractor.with_structure(structure)


@app.command("features-report")
def features_report(
    table: Path = typer.Argument(..., help="A feature table (.parquet)."),
    wear_column: str = typer.Option("wear", "--wear-column", help="The wear column (VB, µm)."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
    out: Path | None = typer.Option(None, "-o", "--output", help="Write .html or .csv."),
) -> None:
    """Per feature and order: Spearman with wear per life, within-round spread, layer shift."""
    from toolwatch.features import read_features
    from toolwatch.report import feature_sensitivity, write_feature_report

    if out is not None and out.suffix.lower() not in (".html", ".htm", ".csv"):
        raise ToolwatchError(f"cannot write the feature report to {out.name!r}: use a .html "
                             "or .csv file")
    meta, X, names = read_features(table)
    report = feature_sensitivity(meta, X, names, wear_column=wear_column)
    if out is not None:
        write_feature_report(report, out, source=str(table))
    if as_json:
        emit_json(report.to_dict())
        return
    typer.echo(f"{table}: {len(names)} features, lives with changing wear: "
               f"{', '.join(report.lives) or 'none'}")
    for r in report.orders.itertuples():
        typer.echo(f"  {r.order}: {r.n_features} features, median |Spearman| "
                   f"{r.median_abs_spearman:.3g}, within-round SD {r.median_within_round_sd:.3g},"
                   f" |shift L_first->L_last| {r.median_abs_shift_first_last:.3g} SD")
    if out is not None:
        typer.echo(f"report written to {out}")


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
    config: ConfigOpt = None,
    band: BandOpt = None,
    orders: OrdersOpt = None,
    duration: DurationOpt = None,
    amplitude: AmplitudeOpt = None,
    resolution: ResolutionOpt = None,
    full: bool = typer.Option(False, "--full", help="Evaluate on all of Ω_n, not n·[F1, F2]."),
    check_orders: int | None = typer.Option(
        None, "--check-orders", help="Highest order of the convergence check [N + 2]."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    out: Path | None = typer.Option(None, "-o", "--output", help="Write G_n (.json or .csv)."),
    plot: Path | None = typer.Option(None, "--plot", help="Save |G_n| vs frequency (.png)."),
) -> None:
    """NOFRFs G_1..G_N of a NARX model by the GALEs at the Eq. 17 excitation.

    Band, orders, duration, amplitude and resolution as --config and the extract flags
    (the amplitude 'operating' is the paper's 3/(2π) here: a model alone has no level).
    """
    import warnings

    from toolwatch.extract import config_from_cli
    from toolwatch.narx import NarxModel
    from toolwatch.nofrf import PAPER_AMPLITUDE, Excitation, nofrf, plot_nofrf, write_nofrf

    check_figure_path(plot, "--plot")
    cfg = config_from_cli(config, band=band, orders=orders, duration=duration,
                          amplitude=amplitude, resolution=resolution)
    # a model alone has no operating level: "operating" (the default) is the paper's A
    amp = PAPER_AMPLITUDE if isinstance(cfg.amplitude, str) else float(cfg.amplitude)
    model = NarxModel.from_json(model_file)
    excitation = Excitation.sinc(cfg.band[0], cfg.band[1], model.fs, duration=cfg.duration,
                                 amplitude=amp, resolution=cfg.resolution)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = nofrf(model, excitation, cfg.orders,
                       bands="full" if full else "characteristic", check_orders=check_orders)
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
        typer.echo(f"  ||y_n+1|| / ||y_n|| (orders 1-{len(result.norms)}): {ratios}")
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
