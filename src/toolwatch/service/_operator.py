"""Routes an operator uses beside the monitoring API (alarm handling, states, export).

The service includes :func:`operator_router` in :func:`toolwatch.service.create_app`;
handlers reach the engine as ``request.app.state.engine`` and check write access with
:data:`toolwatch.service._deps.Writer`.

- ``GET /api/v1/tools``: one entry per machine and tool, the state of its newest life
  (:data:`toolwatch.service._acks.STATES`), its error if it failed, the last point.
- ``POST /api/v1/machines/{m}/alarms/{id}/ack`` ``{"reason", "by", "note", "kind"}``:
  acknowledge an alarm onset (write token of the machine).
- ``GET /api/v1/machines/{m}/alarm-record[?operation=op]``: alarms, false alarms and the
  observed ARL0 per life beside the ARL0 its monitor reported.
- ``GET /api/v1/machines/{m}/tools/{t}/alarm-log[?life=N]``: a life's onsets with their
  acknowledgements.
- ``GET /api/v1/machines/{m}/tools/{t}/export?what=history|alarms&format=csv|parquet
  [&life=N]``: a life's history or alarm log as a file.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from pydantic import BaseModel, Field

from toolwatch.service._deps import ToolName, Writer
from toolwatch.service._engine import MonitoringEngine
from toolwatch.service._export import (
    FORMATS,
    alarm_columns,
    export_table,
    file_name,
    history_columns,
)
from toolwatch.service._queries import feature_names

API = "/api/v1"


class AckPost(BaseModel):
    """An operator's acknowledgement of an alarm onset."""

    reason: str = Field(description="worn, broken, false_alarm or other")
    by: str = Field(description="Who acknowledges (name or badge)")
    note: str | None = Field(None, description="Free text, up to 500 characters")
    kind: str = Field("chart", description="'chart' (T² alarm) or 'wear' (wear estimate)")


def _engine(request: Request) -> MonitoringEngine:
    engine: MonitoringEngine = request.app.state.engine
    return engine


def operator_router() -> APIRouter:
    """The operator routes (full paths under ``/api/v1``)."""
    router = APIRouter()

    @router.get(f"{API}/tools")
    def tool_states(request: Request, machine: str | None = None) -> list[dict[str, Any]]:
        """Each machine's tools with the state of the newest life: learning, ok, warning,
        alarm, acknowledged, failed (with the error) or retired."""
        return _engine(request).tool_states(machine)

    @router.post(f"{API}/machines/{{machine}}/alarms/{{alarm_id}}/ack")
    def acknowledge(request: Request, machine: Writer, alarm_id: int,
                    body: AckPost) -> dict[str, Any]:
        """Acknowledge an alarm onset with who, a reason and a note; stored and shown.
        ``false_alarm`` counts in the alarm record (observed ARL0)."""
        ack = _engine(request).acknowledge(machine, alarm_id, body.reason, body.by,
                                           body.note, body.kind)
        # this replica's event-stream viewers see it at once (the stream's database poll
        # relays segments, alarms and lives, not acknowledgements)
        hub = getattr(request.app.state, "hub", None)
        if hub is not None:
            hub({"type": "ack", **ack})
        return ack

    @router.get(f"{API}/machines/{{machine}}/alarm-record")
    def alarm_record(request: Request, machine: str,
                     operation: str | None = None) -> dict[str, Any]:
        """Per life: alarms, acknowledged, true and false alarms, the in-control segments
        and the observed ARL0 with its 95 % interval, beside the monitor's reported ARL0."""
        return _engine(request).alarm_record(machine, operation)

    @router.get(f"{API}/machines/{{machine}}/tools/{{tool}}/alarm-log")
    def alarm_log(request: Request, machine: str, tool: ToolName,
                  life: int | None = None) -> dict[str, Any]:
        """The alarm onsets (chart and wear) of the tool's newest life (or ``life``), with
        their acknowledgements."""
        return _engine(request).alarm_log(machine, tool, life)

    @router.get(f"{API}/machines/{{machine}}/tools/{{tool}}/export")
    def export(request: Request, machine: str, tool: ToolName,
               what: Annotated[str, Query(pattern="^(history|alarms)$")] = "history",
               format: Annotated[str, Query(pattern="^(csv|parquet)$")] = "csv",
               life: int | None = None) -> Response:
        """A life's history (one row per segment: chart, wear estimate, features) or its
        alarm log (with acknowledgements) as a CSV or Parquet file."""
        engine = _engine(request)
        if what == "history":
            history = engine.history(machine, tool, life=life, limit=10**9, with_features=True)
            columns = history_columns(history, feature_names(history["extractor"]))
            life_id = int(history["life"])
        else:
            log = engine.alarm_log(machine, tool, life)
            columns = alarm_columns(log)
            life_id = int(log["life"])
        name = file_name(machine, tool, life_id, what, format)
        return Response(export_table(columns, format), media_type=FORMATS[format],
                        headers={"content-disposition": f'attachment; filename="{name}"'})

    return router
