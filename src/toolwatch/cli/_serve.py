"""``serve``: the online monitoring service and its dashboard; its tokens."""

from __future__ import annotations

import logging
import time
from typing import Any

import typer

from toolwatch._errors import ToolwatchError
from toolwatch.cli._common import app, emit_json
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
    role: str = typer.Option("write", help="With --issue-token: write (posts, settings and "
                             "reads) or read (reads only; scope '*')."),
    list_tokens: bool = typer.Option(False, "--list-tokens", help="List the stored tokens "
                                     "(id, role, scope, created, digest prefix) and exit."),
    revoke_token: str = typer.Option(None, help="Delete the token with this id, digest "
                                     "prefix or value, and exit."),
    read_auth: bool = typer.Option(False, "--read-auth", help="Reads (API, event stream, "
                                   "/metrics) need a token too."),
    access_log: bool = typer.Option(True, "--access-log/--no-access-log", help="One log "
                                    "line per request (method, path, status, duration, "
                                    "machine)."),
    log_format: str = typer.Option("json", help="Log lines as json or text (one line each)."),
    json_out: bool = typer.Option(False, "--json", help="With --issue-token, --list-tokens, "
                                  "--revoke-token: JSON output."),
    sqlite_sync: str = typer.Option("normal", help="SQLite synchronous: normal (survives a "
                                    "crash of the service) or full (also a power loss)."),
    opcua_endpoint: str = typer.Option(None, help="Publish each tool's state over OPC UA "
                                       "here, e.g. opc.tcp://0.0.0.0:4840/toolwatch/."),
    cnc_opcua: str = typer.Option(None, help="OPC UA endpoint of a CNC whose active tool "
                                  "and programme drive tool changes (opc.tcp://HOST:PORT)."),
    cnc_machine: str = typer.Option(None, help="With --cnc-opcua: the machine's name."),
    cnc_tool_node: str = typer.Option(None, help="With --cnc-opcua: node id of the active "
                                      "tool number (e.g. 'ns=2;s=Channel1.ActiveTool')."),
    cnc_program_node: str = typer.Option(None, help="With --cnc-opcua: node id of the "
                                         "active programme's name (the operation)."),
    cnc_identity_node: str = typer.Option(None, help="With --cnc-opcua: node id of the "
                                          "physical tool's identity; a new life starts only "
                                          "when it changes."),
    cnc_tool_format: str = typer.Option("{}", help="Tool name from the CNC's number, e.g. "
                                        "'T{}'."),
    cnc_program_operation: list[str] = typer.Option([], help="PROGRAM=OPERATION: the operation "
                                                    "of a programme (repeatable)."),
    cnc_mode: str = typer.Option("subscribe", help="Follow the CNC by subscribe or poll."),
    cnc_interval: float = typer.Option(0.5, help="CNC publishing or polling interval (s)."),
) -> None:
    """Run the online monitoring service and its dashboard (FastAPI + Uvicorn)."""
    if log_format not in ("json", "text"):
        raise ToolwatchError(f"--log-format must be json or text, got {log_format!r}")
    if role not in ("write", "read"):
        raise ToolwatchError(f"--role must be write or read, got {role!r}")
    url = _database_url(db)
    storage = _open_storage(url)
    if issue_token or list_tokens or revoke_token:
        _tokens(storage, issue_token, role, list_tokens, revoke_token, json_out)
        return
    import uvicorn

    from toolwatch.parallel import get_executor
    from toolwatch.service import ServiceConfig, UploadLimits, create_app
    from toolwatch.service._logs import configure_logging

    storage.engine.dispose()  # it opens; the service opens its own
    limits = UploadLimits(max_bytes=int(max_upload_mb * 2**20))
    pool = None if executor == "serial" else get_executor(executor, address=dask_address)
    cnc = []
    if cnc_opcua is not None:
        from toolwatch.service._opcua_service import CncSettings, parse_operations

        if not cnc_machine or not cnc_tool_node:
            raise ToolwatchError("--cnc-opcua needs --cnc-machine and --cnc-tool-node")
        cnc.append(CncSettings(cnc_opcua, cnc_machine, cnc_tool_node,
                               program_node=cnc_program_node, identity_node=cnc_identity_node,
                               operations=parse_operations(cnc_program_operation),
                               tool_format=cnc_tool_format, mode=cnc_mode,
                               interval=cnc_interval))
    config = ServiceConfig(database=url, limits=limits, webhooks=list(webhook), mqtt=mqtt,
                           mqtt_prefix=mqtt_prefix, executor=pool, synchronous=sqlite_sync,
                           read_auth=read_auth, access_log=access_log,
                           opcua_endpoint=opcua_endpoint, cnc=cnc)
    configure_logging(log_format)
    logging.getLogger("toolwatch.service").info(
        "toolwatch serve: http://%s:%d/ (database %s%s)", host, port, url,
        ", reads need a token" if read_auth else "")
    # keep-alive well above a DAQ's posting period (uvicorn's 5 s default races a machine
    # posting every 5 s: the connection closes just as the next request is sent)
    uvicorn.run(create_app(config), host=host, port=port, log_level="warning",
                log_config=None, access_log=False, timeout_graceful_shutdown=2,
                timeout_keep_alive=75)


def _database_url(db: str | None) -> str:
    from toolwatch.service import default_url

    return db or default_url()


def _tokens(storage: Any, issue: str | None, role: str, list_all: bool,
            revoke: str | None, json_out: bool) -> None:
    """``--issue-token``, ``--list-tokens`` and ``--revoke-token``."""
    from toolwatch.service import issue_token as new_token
    from toolwatch.service._auth import list_tokens, revoke_token

    if sum(bool(x) for x in (issue, list_all, revoke)) > 1:
        raise ToolwatchError("give one of --issue-token, --list-tokens and --revoke-token")
    if issue:
        token = new_token(storage, issue, role)
        if json_out:
            emit_json({"machine": issue, "role": role, "token": token})
        else:
            typer.echo(token)
    elif list_all:
        entries = list_tokens(storage)
        if json_out:
            emit_json(entries)
        else:
            for e in entries:
                created = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(float(e["created"])))
                typer.echo(f"{e['id']}\t{e['role']}\t{e['scope']}\t{created}\t{e['digest']}")
    elif revoke:
        gone = revoke_token(storage, revoke)
        if json_out:
            emit_json({"revoked": gone})
        else:
            typer.echo(f"revoked token {gone['id']} ({gone['role']}, {gone['scope']}, digest "
                       f"{gone['digest']})")
