"""Request dependencies shared by the service's route modules.

``Writer`` checks the bearer token of a write to a machine; ``ToolName`` and
``OperationName`` check a ``{tool}`` / ``{operation}`` path parameter with the service's
one name rule (:func:`toolwatch.service._auth.check_name`). Reads need nothing here: with
read authentication on, the service's middleware checks the token of every read before
routing (:mod:`toolwatch.service._security`).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, Request

from toolwatch.service._auth import check_name, require_scope
from toolwatch.service._engine import MonitoringEngine
from toolwatch.service._results import NotFound
from toolwatch.service._security import bearer


def _writer(request: Request, machine: str,
            authorization: Annotated[str | None, Header()] = None) -> str:
    """The machine of a write request, once its bearer token is checked."""
    engine: MonitoringEngine = request.app.state.engine
    if require_scope(engine.storage, bearer(authorization), machine) is None:
        raise NotFound(f"unknown machine {machine[:128]!r}; issue a token for it first")
    return machine


def _tool(tool: str) -> str:
    return check_name(tool, "tool")


def _operation(operation: str) -> str:
    return check_name(operation, "operation")


Writer = Annotated[str, Depends(_writer)]
ToolName = Annotated[str, Depends(_tool)]
OperationName = Annotated[str, Depends(_operation)]
