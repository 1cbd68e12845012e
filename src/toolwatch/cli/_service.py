"""Online commands: ``serve`` the service and dashboard, ``watch`` a folder."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from toolwatch._errors import FileFormatError, ToolwatchError
from toolwatch.cli._common import app, console, emit_json, err_console


def _open_storage(url: str) -> Any:
    """The service database at ``url``; one that cannot be opened is bad input (exit 2)."""
    from sqlalchemy.exc import DBAPIError

    from toolwatch.service import Storage

    try:
        return Storage(url)
    except DBAPIError as exc:
        raise ToolwatchError(f"cannot open the database {url} ({exc.orig}); give --db a "
                             "writable sqlite:///file.db or a reachable server") from None


@app.command()
def serve(
    host: str = typer.Option("127.0.0.1", help="Address to listen on."),
    port: int = typer.Option(8000, help="TCP port."),
    db: str = typer.Option(None, "--db", help="SQLAlchemy URL [default: ./toolwatch.db]."),
    webhook: list[str] = typer.Option([], help="URL receiving alarms as JSON (repeatable)."),
    mqtt: str = typer.Option(None, help="MQTT broker HOST:PORT for state and alarms."),
    mqtt_prefix: str = typer.Option("toolwatch", help="MQTT topic prefix."),
    max_upload_mb: float = typer.Option(16.0, help="Largest accepted upload in MiB."),
    executor: str = typer.Option("serial", help="Feature extraction: serial|processes|dask."),
    dask_address: str = typer.Option(None, help="Dask scheduler address (tcp://HOST:PORT)."),
    issue_token: str = typer.Option(None, help="Print a new token for this machine ('*' for "
                                    "all) and exit."),
    json_out: bool = typer.Option(False, "--json", help="With --issue-token: JSON output."),
    sqlite_sync: str = typer.Option("normal", help="SQLite synchronous: normal (survives a "
                                    "crash of the service) or full (also a power loss)."),
) -> None:
    """Run the online monitoring service and its dashboard (FastAPI + Uvicorn)."""
    import uvicorn

    from toolwatch.parallel import get_executor
    from toolwatch.service import ServiceConfig, UploadLimits, create_app, default_url
    from toolwatch.service import issue_token as new_token

    url = db or default_url()
    storage = _open_storage(url)
    if issue_token:
        token = new_token(storage, issue_token)
        if json_out:
            emit_json({"machine": issue_token, "token": token})
        else:
            typer.echo(token)
        return
    storage.engine.dispose()  # it opens; the service opens its own
    limits = UploadLimits(max_bytes=int(max_upload_mb * 2**20))
    pool = None if executor == "serial" else get_executor(executor, address=dask_address)
    config = ServiceConfig(database=url, limits=limits, webhooks=list(webhook), mqtt=mqtt,
                           mqtt_prefix=mqtt_prefix, executor=pool, synchronous=sqlite_sync)
    err_console.print(f"toolwatch serve: http://{host}:{port}/ (database {url})",
                      highlight=False)
    # keep-alive well above a DAQ's posting period (uvicorn's 5 s default races a machine
    # posting every 5 s: the connection closes just as the next request is sent)
    uvicorn.run(create_app(config), host=host, port=port, log_level="warning",
                timeout_graceful_shutdown=2, timeout_keep_alive=75)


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
