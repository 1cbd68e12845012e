"""Routes an operator uses beside the monitoring API (alarm handling, tool change, export).

The service includes :func:`operator_router` in :func:`toolwatch.service.create_app`;
handlers reach the engine as ``request.app.state.engine`` and check write access with
:data:`toolwatch.service._deps.Writer`.
"""

from __future__ import annotations

from fastapi import APIRouter


def operator_router() -> APIRouter:
    """The operator routes, mounted under the service's API prefix."""
    return APIRouter()
