"""What every command shares: the Typer app, the consoles and the output helpers."""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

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


def emit_json(obj: Any) -> None:
    """Print ``obj`` as one JSON document on stdout (NumPy scalars and arrays allowed)."""
    typer.echo(json.dumps(obj, indent=2, default=_json_default))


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
