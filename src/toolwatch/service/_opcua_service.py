"""The service's OPC UA parts together: the server, the CNC clients, their status route.

:class:`OpcUaService` is what ``create_app`` holds: it builds the
:class:`~toolwatch.service._opcua_server.OpcUaServer` (when an endpoint is configured,
as an engine listener) and one :class:`~toolwatch.service._opcua_client.CncClient` per
:class:`CncSettings`, starts them in the application's lifespan and stops them at its
end. :func:`opcua_router` serves ``GET /api/v1/cnc``: each CNC connection's state
(``connecting``, ``connected``, ``disconnected`` with the error and the next retry,
``stopped``) and the active tool and operation read from it.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from fastapi import APIRouter, Request

from toolwatch._errors import DataError, ToolwatchError
from toolwatch.service._opcua_client import CncClient

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CncSettings:
    """One CNC whose OPC UA server toolwatch follows (see :class:`CncClient`)."""

    url: str
    machine: str
    tool_node: str
    program_node: str | None = None
    identity_node: str | None = None
    operations: dict[str, str] = field(default_factory=dict)
    default_operation: str = "default"
    tool_format: str = "{}"
    mode: str = "subscribe"
    interval: float = 0.5


def parse_operations(items: Sequence[str]) -> dict[str, str]:
    """``PROGRAM=OPERATION`` items (``serve --cnc-program-operation``) as a mapping."""
    out: dict[str, str] = {}
    for item in items:
        program, sep, operation = item.partition("=")
        if not sep or not program or not operation:
            raise ToolwatchError(f"--cnc-program-operation must be PROGRAM=OPERATION, got "
                                 f"{item!r}")
        out[program] = operation
    return out


class OpcUaService:
    """The OPC UA server and CNC clients of one service process.

    Parameters
    ----------
    engine : MonitoringEngine
        The service's engine.
    endpoint : str, optional
        Where toolwatch's OPC UA server listens (``opc.tcp://0.0.0.0:4840/toolwatch/``);
        None: no server.
    cncs : sequence of CncSettings
        The CNCs to follow.
    """

    def __init__(self, engine: Any, endpoint: str | None = None,
                 cncs: Sequence[CncSettings] = ()) -> None:
        from toolwatch.service._opcua_server import OpcUaServer

        self.engine = engine
        self.server = None if endpoint is None else OpcUaServer(engine, endpoint)
        machines = [c.machine for c in cncs]
        if len(set(machines)) != len(machines):
            raise ToolwatchError(f"one CNC per machine: {machines} names a machine twice")
        on_status = None if self.server is None else self.server.cnc_status
        self.clients = [CncClient(engine, c.url, c.machine, c.tool_node,
                                  program_node=c.program_node, identity_node=c.identity_node,
                                  operations=c.operations,
                                  default_operation=c.default_operation,
                                  tool_format=c.tool_format, mode=c.mode, interval=c.interval,
                                  on_status=on_status)
                        for c in cncs]

    async def start(self) -> None:
        """Start the server (listening at once) and the clients (connecting in the
        background: an unreachable CNC does not delay the service)."""
        if self.server is not None:
            self.engine.listeners.append(self.server)  # events from now on are kept
            await self.server.start()
        for client in self.clients:
            await client.start()

    async def stop(self) -> None:
        """Stop the clients (their tool changes handed over first), then the server."""
        for client in self.clients:
            await client.stop()
        if self.server is not None:
            if self.server in self.engine.listeners:
                self.engine.listeners.remove(self.server)
            await self.server.stop()

    def status(self) -> dict[str, Any]:
        """The server's endpoint and each CNC connection's :meth:`CncClient.status`."""
        return {"server": None if self.server is None else self.server.endpoint,
                "cnc": [client.status() for client in self.clients]}

    def resolve(self, machine: str, tool: str | None,
                operation: str | None) -> tuple[str, str]:
        """The tool and operation a segment is filed under: as posted, else the CNC's.

        A post that names its tool (and operation) keeps them; one that leaves them out
        gets the active tool (and operation) the CNC of ``machine`` reports.

        Raises
        ------
        DataError
            No tool posted and none known from a CNC (no CNC configured for the
            machine, or it has not reported a tool yet: disconnected, empty spindle).
        """
        ctx = self.context(machine)
        if tool is None:
            if ctx is None or ctx.tool is None:
                why = "no CNC is followed for it (serve --cnc-opcua)" if ctx is None else \
                    f"its CNC reports no active tool (connection {self._state(machine)})"
                raise DataError(f"the post names no tool and {why}; add ?tool=... for "
                                f"machine {machine!r}")
            tool = ctx.tool
            if operation is None:
                operation = ctx.operation
        if operation is None:
            operation = ctx.operation if ctx is not None and ctx.tool == tool and \
                ctx.operation else "default"
        return tool, operation

    def _state(self, machine: str) -> str:
        return next(c.state for c in self.clients if c.machine == machine)

    def context(self, machine: str) -> Any:
        """The active tool and operation the CNC of ``machine`` reports, or None."""
        for client in self.clients:
            if client.machine == machine:
                return client.context
        return None


def opcua_router() -> APIRouter:
    """``GET /api/v1/cnc``: the OPC UA server's endpoint and every CNC connection."""
    router = APIRouter()

    @router.get("/api/v1/cnc")
    def cnc_status(request: Request) -> dict[str, Any]:
        """Each CNC connection: state (connecting, connected, disconnected, stopped),
        error, seconds to the next retry, the active tool, operation and programme."""
        service = getattr(request.app.state, "opcua", None)
        if service is None:
            return {"server": None, "cnc": []}
        return dict(service.status())

    return router
