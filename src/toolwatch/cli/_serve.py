"""``serve``: the online monitoring service and its dashboard."""

from __future__ import annotations

import typer

from toolwatch.cli._common import app, emit_json, err_console
from toolwatch.cli._storage import _open_storage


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
