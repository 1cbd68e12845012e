"""``watch``: score the segment files a DAQ writes into a folder."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from toolwatch._errors import FileFormatError, ToolwatchError
from toolwatch.cli._common import app, console, err_console
from toolwatch.cli._storage import _open_storage


@app.command()
def watch(
    directory: Path = typer.Argument(..., help="Folder the DAQ writes segment files into."),
    monitor: Path = typer.Option(..., "--monitor", help="Trained monitor file."),
    tool: str = typer.Option("T1", help="Tool id of the segments."),
    machine: str = typer.Option("local", help="Machine name."),
    operation: str = typer.Option("default", help="Operation name."),
    db: str = typer.Option(None, "--db", help="SQLAlchemy URL [default: DIR/toolwatch.db]."),
    fs: float = typer.Option(None, help="Sampling rate of .npy files in Hz."),
    extractor: str = typer.Option(None, help="Extractor config JSON, if the monitor file "
                                  "names none."),
    once: bool = typer.Option(False, help="Score the files already there, then exit."),
    json_out: bool = typer.Option(False, "--json", help="One JSON line per segment."),
) -> None:
    """Score each segment file (.npy or .tdms) written into DIR, like the service does."""
    import time

    from toolwatch.service import FolderWatcher, default_url, watch_setup
    from toolwatch.service._watcher import result_line

    if not directory.is_dir():
        raise FileFormatError(f"{directory} is not a folder; give the folder the DAQ writes "
                              "segment files into")
    try:
        extractor_config = json.loads(extractor) if extractor else None
    except json.JSONDecodeError as exc:
        raise ToolwatchError(f"--extractor is not JSON ({exc.msg}); give the extractor "
                             "configuration, e.g. '{\"kind\": \"stats\"}'") from None
    try:
        monitor_text = monitor.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError(f"{monitor} is not a monitor JSON file; give the file written "
                              "by 'toolwatch train'") from None
    url = db or default_url(directory)
    engine, _ = watch_setup(_open_storage(url), machine, tool, operation, monitor_text,
                            extractor_config)

    def show(item: Any) -> None:
        line = result_line(item)
        if json_out:
            typer.echo(json.dumps(line))
        elif "error" in line:
            err_console.print(f"{line['segment_id']}: error: {line['error']}", highlight=False)
        else:
            stat = "learning" if line["statistic"] is None else (
                f"T2 {line['statistic']:.4g} limit {line['limit']:.4g} run {line['run']}")
            console.print(f"{line['segment_id']}: {stat}{'  ALARM' if line['alarm'] else ''}",
                          highlight=False)

    watcher = FolderWatcher(engine, directory, machine, tool, operation, fs=fs,
                            on_result=show)
    if once:
        watcher.score_existing()
        return
    err_console.print(f"watching {directory} (database {url}); Ctrl-C to stop", highlight=False)
    with watcher:
        while True:
            time.sleep(1.0)
