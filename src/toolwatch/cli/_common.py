"""What every command shares: the Typer app, the consoles and the output helpers."""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

from toolwatch import __version__
from toolwatch._errors import ToolwatchError

app = typer.Typer(
    name="toolwatch",
    help="Tool condition monitoring for CNC milling from NARX-model NOFRFs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

console = Console()
err_console = Console(stderr=True)
_state: dict[str, bool] = {"debug": False}


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"toolwatch {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Show the version."
    ),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks of errors."),
) -> None:
    """Tool condition monitoring for CNC milling from NARX-model NOFRFs."""
    _state["debug"] = debug


#: Top-level key of a ``--json`` document listing the values printed as null because
#: they were NaN or infinite (strict JSON has neither).
NONFINITE_KEY = "nonfinite_as_null"
_MAX_PATHS = 50


def emit_json(obj: Any) -> None:
    """Print ``obj`` as one strict JSON document on stdout (NumPy scalars and arrays allowed).

    NaN and infinite numbers become ``null``; a dict document then also gets
    :data:`NONFINITE_KEY`, the paths of those values (e.g. ``"channels[0].rms"``).
    """
    typer.echo(json_text(obj, indent=2))


def json_text(obj: Any, indent: int | None = None) -> str:
    """``obj`` as strict JSON text (see :func:`emit_json`); ``indent=None``: one line."""
    clean, paths = strict_json(obj)
    if paths and isinstance(clean, dict):
        shown = paths[:_MAX_PATHS]
        if len(paths) > _MAX_PATHS:
            shown.append(f"... ({len(paths)} in all)")
        clean[NONFINITE_KEY] = shown
    return json.dumps(clean, indent=indent, allow_nan=False)


def strict_json(obj: Any, path: str = "") -> tuple[Any, list[str]]:
    """JSON types only, NaN/inf as None: ``(value, paths of the values made None)``.

    The walk of :func:`toolwatch.io._util.strict_json`, with whole arrays kept and any
    other type refused (:func:`_json_default`).
    """
    from toolwatch.io._util import strict_json as walk

    return walk(obj, path, _json_leaf)


def _json_leaf(obj: Any) -> Any:
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    return _json_default(obj)


@contextmanager
def quiet_logger(name: str) -> Iterator[None]:
    """Hold back a stage's warnings that the command reports itself (shown with --debug)."""
    log = logging.getLogger(name)
    level = log.level
    if not _state["debug"]:
        log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def check_figure_path(path: Path | None, option: str) -> None:
    """Refuse a figure file whose extension matplotlib cannot write, before any work."""
    if path is None:
        return
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    if path.suffix.lstrip(".").casefold() not in formats:
        raise ToolwatchError(f"{option} {path}: cannot write '{path.suffix or path.name}' "
                             f"figures; use one of .{', .'.join(sorted(formats))}")


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot serialise {type(obj).__name__} to JSON")


# ---------------------------------------------------------------------- extractor flags
# The flags of toolwatch.extract.ExtractConfig, shared by every command that extracts or
# identifies (extract, identify, nofrf, watch, study). Each flag's default None means
# "not given": config_from_cli(config, **flags) then keeps the --config file's value or
# the default. docs/extract.md is the schema of the same keys.
ConfigOpt = Annotated[Path | None, typer.Option(
    "--config", help="Extractor configuration, a TOML file of the keys of docs/extract.md; "
                     "flags given override its keys.")]
FeaturesOpt = Annotated[str | None, typer.Option(
    "--features", help="nofrf (NOFRF features) or stats (8 signal statistics) [nofrf].")]
BandOpt = Annotated[tuple[float, float] | None, typer.Option(
    "--band", help="NOFRF excitation band F1 F2 in Hz [167 177].")]
OrdersOpt = Annotated[int | None, typer.Option("--orders", help="Highest NOFRF order [3].")]
ModelRateOpt = Annotated[float | None, typer.Option(
    "--model-rate", help="Model rate in Hz after decimation [the largest standard rate "
                         "<= the recording's: 2560, 2048, 2000, 1280, 1024, 1000, ...].")]
DetrendOpt = Annotated[str | None, typer.Option(
    "--detrend", help="Remove each segment's line (linear), mean (constant) or nothing "
                      "(none) before decimating [linear].")]
AmplitudeOpt = Annotated[str | None, typer.Option(
    "--amplitude", help="Excitation amplitude of the convergence check: operating (the "
                        "input's in-band level), paper (3/(2π)) or a number > 0 "
                        "[operating].")]
AmplitudeFractionOpt = Annotated[float | None, typer.Option(
    "--amplitude-fraction", help="Fraction of the operating level [1].")]
LagsOpt = Annotated[tuple[int, int] | None, typer.Option(
    "--lags", help="NARX maximum lags NY NU [4 4].")]
DegreeOpt = Annotated[int | None, typer.Option(
    "--degree", help="NARX polynomial degree [3].")]
TermsOpt = Annotated[int | None, typer.Option(
    "--terms", help="Most NARX terms FROLS selects [20].")]
StructureOpt = Annotated[str | None, typer.Option(
    "--structure", help="segment: terms selected per snapshot (paper); life: one term set "
                        "per tool life [segment].")]
LogOpt = Annotated[bool | None, typer.Option(
    "--log/--no-log", help="Features log10|G_n| instead of |G_n| [no-log].")]
ScalingOpt = Annotated[str | None, typer.Option(
    "--scaling", help="Channel units: none (as recorded), metadata (divide by the file's "
                      "sensitivity_mV_per_g: g) or SU,SY (divide input and output by "
                      "these) [none].")]
ResolutionOpt = Annotated[float | None, typer.Option(
    "--resolution", help="NOFRF bin spacing in Hz [0.25].")]
DurationOpt = Annotated[float | None, typer.Option(
    "--duration", help="Time span T of the Eq. 17 excitation in s [2].")]
StatsChannelOpt = Annotated[str | None, typer.Option(
    "--stats-channel", help="Channel of the signal statistics: output or input [output].")]
LengthOpt = Annotated[float | None, typer.Option(
    "--length", help="Snapshot length in seconds [1].")]
EveryOpt = Annotated[float | None, typer.Option(
    "--every", help="Seconds between snapshot starts [5].")]
InputOpt = Annotated[str | None, typer.Option(
    "--input", help="Input (spindle) channel [the file's input role].")]
OutputOpt = Annotated[str | None, typer.Option(
    "--output", help="Output (base) channel [the file's output role].")]
FsOpt = Annotated[float | None, typer.Option(
    "--fs", help="Sampling rate in Hz, if the files do not store it.")]
