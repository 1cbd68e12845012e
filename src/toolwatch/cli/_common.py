"""What every command shares: the Typer app, the consoles and the output helpers."""

from __future__ import annotations

import json
import logging
import re
import types
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, Union, get_args, get_origin

import typer
from typer.core import TyperGroup

from toolwatch import __version__
from toolwatch._errors import ToolwatchError

try:  # Typer >= 0.2x coerces every value through a pydantic TypeAdapter
    from typer._coercion import RuntimeParam, build_runtime_param
    from typer._param_types import coerce_cli_path
except ImportError:  # pragma: no cover - an older Typer: click types, no pydantic
    RuntimeParam = None  # type: ignore[assignment,misc]

#: "Not a plain value": leave it to Typer's own coercion.
_NOT_PLAIN = object()
_FLOAT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_INT = re.compile(r"-?(?:0|[1-9]\d*)\Z")


def _plain_value(annotation: Any, value: Any, path: Any) -> Any:
    """``value`` coerced to ``annotation`` where it is plainly one, else :data:`_NOT_PLAIN`.

    A decimal number for a float or an int, any text for a str, a non-empty text for a
    Path (``path(text)``: Typer's own checks of a Path), those in an Optional, a tuple or
    a list; what pydantic would give for them. Anything else is not plain.
    """
    origin, args = get_origin(annotation), get_args(annotation)
    if origin in (Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        return _plain_value(rest[0], value, Path) if len(rest) == 1 else _NOT_PLAIN
    if origin in (list, tuple):
        if not isinstance(value, list | tuple) or (origin is tuple and (
                len(value) != len(args) or Ellipsis in args)):
            return _NOT_PLAIN
        kinds = args * len(value) if origin is list else args
        items = [_plain_value(a, v, path) for a, v in zip(kinds, value, strict=True)]
        if any(item is _NOT_PLAIN for item in items):
            return _NOT_PLAIN
        return items if origin is list else tuple(items)
    if annotation in (str, int, float, bool) and type(value) is annotation:
        return value
    if type(value) is not str:
        return _NOT_PLAIN
    if annotation is float and _FLOAT.match(value):
        return float(value)
    if annotation is int and _INT.match(value):
        return int(value)
    if annotation is Path and value:
        return path(value)
    return _NOT_PLAIN


if RuntimeParam is not None:
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class _PlainParam(RuntimeParam):
        """Typer's coercion of one parameter without pydantic for plain values.

        Importing pydantic for Typer's TypeAdapters costs about 0.1 s at every command;
        a number, a text or a path given on the command line is converted here as the
        adapter converts it, anything else (and every error) goes to the adapter.
        """

        descriptor: Any = None

        def _coerce_value(self, value: Any, param: Any, ctx: Any) -> Any:
            info = self.descriptor.parameter_info

            def path(text: str) -> Any:
                return coerce_cli_path(Path(text), info, path_type=Path, param=param, ctx=ctx)

            plain = _plain_value(self.descriptor.validation_annotation, value, path)
            if plain is not _NOT_PLAIN:
                return plain
            full = build_runtime_param(self.descriptor)
            object.__setattr__(param, "_runtime_param", full)
            return full._coerce_value(value, param=param, ctx=ctx)


def _plain_coercion(params: Sequence[Any]) -> None:
    """Give the parameters with plain types the coercion of :class:`_PlainParam`."""
    if RuntimeParam is None:
        return
    for param in params:
        desc = getattr(param, "type_descriptor", None)
        if desc is None or getattr(param, "_runtime_param", False) is not None:
            continue
        info = desc.parameter_info
        if (desc.file_annotation is not None or info.parser is not None
                or getattr(info, "click_type", None) is not None or desc.is_choice
                or info.min is not None or info.max is not None or info.allow_dash
                or info.path_type is not None or info.resolve_path):
            continue
        param._runtime_param = _PlainParam(parameter_info=info, annotation=desc.annotation,
                                           descriptor=desc)


class _Group(TyperGroup):
    """The toolwatch group: plain option values converted without pydantic."""

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        _plain_coercion(self.get_params(ctx))
        return super().parse_args(ctx, args)

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        command = super().get_command(ctx, cmd_name)
        if command is not None:
            _plain_coercion(command.get_params(ctx))
        return command


app = typer.Typer(
    cls=_Group,
    name="toolwatch",
    help="Tool condition monitoring for CNC milling from NARX-model NOFRFs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

class LazyConsole:
    """A ``rich.console.Console`` made on first use (importing Rich costs 25 ms a command).

    Attribute access and ``with`` go to the console; :meth:`resolve` gives it itself (for
    Rich objects that take a console, such as a progress bar).
    """

    def __init__(self, **options: Any) -> None:
        self._options = options
        self._console: Any = None

    def resolve(self) -> Any:
        if self._console is None:
            from rich.console import Console

            self._console = Console(**self._options)
        return self._console

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.resolve(), name)

    def __enter__(self) -> Any:
        return self.resolve().__enter__()

    def __exit__(self, *exc: object) -> None:
        self.resolve().__exit__(*exc)


console = LazyConsole()
err_console = LazyConsole(stderr=True)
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
