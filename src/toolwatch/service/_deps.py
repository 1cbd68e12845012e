"""Request dependencies shared by the service's route modules."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, Request

from toolwatch.service._auth import require_scope
from toolwatch.service._engine import MonitoringEngine
from toolwatch.service._results import NotFound


def _writer(request: Request, machine: str,
            authorization: Annotated[str | None, Header()] = None) -> str:
    """The machine of a write request, once its bearer token is checked."""
    engine: MonitoringEngine = request.app.state.engine
    token = None
    if authorization:
        scheme, _, value = authorization.partition(" ")
        token = value.strip() if scheme.lower() == "bearer" else None
    if require_scope(engine.storage, token, machine) is None:
        raise NotFound(f"unknown machine {machine!r}; issue a token for it first")
    return machine


Writer = Annotated[str, Depends(_writer)]
