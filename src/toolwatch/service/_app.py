"""The HTTP service (FastAPI): segments in; T², limit, alarm state and latency out.

Writes need ``Authorization: Bearer <token>`` with a token scoped to the machine; reads
(history, alarms, the event stream, ``/metrics``) are open, or need a token with
``ServiceConfig.read_auth``. The dashboard's files, ``/health`` and the OpenAPI schema
(``/openapi.json``, browsable at ``/docs``) are always open. Every request passes the
:class:`~toolwatch.service._middleware.ServiceMiddleware` (read access, JSON checks,
security headers, last-resort errors, metrics, access log); every error is one JSON
line ``{"detail": ...}`` with a 4xx status.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from importlib import resources
from typing import Annotated, Any

from fastapi import FastAPI, File, Form, Query, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse, Response, StreamingResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field

from toolwatch._errors import DataError, FileFormatError, ToolwatchError
from toolwatch.parallel import Executor
from toolwatch.service._auth import AuthError, ScopeError, check_name, role_of, token_scope
from toolwatch.service._deps import OperationName, ToolName, Writer
from toolwatch.service._engine import MonitoringEngine
from toolwatch.service._metrics import ServiceMetrics
from toolwatch.service._middleware import ServiceMiddleware
from toolwatch.service._notify import EventFeed, EventHub, MqttNotifier, WebhookNotifier
from toolwatch.service._opcua_service import CncSettings, OpcUaService, opcua_router
from toolwatch.service._operator import operator_router
from toolwatch.service._results import Conflict, NotFound
from toolwatch.service._security import bearer, query_token
from toolwatch.service._settings import check_extractor, check_operation, load_json
from toolwatch.service._storage import Storage
from toolwatch.service._upload import (
    UploadLimits,
    UploadTooLarge,
    check_features,
    features_digest,
    parse_segment,
)

logger = logging.getLogger(__name__)

API = "/api/v1"

#: How often an open event stream checks its token again under read authentication (s).
STREAM_RECHECK_S = 30.0


@dataclass
class ServiceConfig:
    """Everything ``toolwatch serve`` configures.

    Attributes
    ----------
    database : str
        SQLAlchemy URL (SQLite file by default, PostgreSQL for replicas).
    limits : UploadLimits
        Upload size and shape limits.
    webhooks : list of str
        URLs receiving each alarm onset as a JSON POST.
    mqtt : str, optional
        ``host:port`` of an MQTT broker for state and alarm messages.
    mqtt_prefix : str
        MQTT topic prefix.
    executor : toolwatch.parallel.Executor, optional
        Where feature extraction runs (default in the service process).
    synchronous : {"NORMAL", "FULL"}
        SQLite's ``synchronous`` setting (see :class:`Storage`).
    event_poll_s : float
        How often the live stream polls the database for new events (s).
    read_auth : bool
        Whether reads (API, event stream, ``/metrics``) need a token (any issued one).
    access_log : bool
        Whether each request writes one access-log line (logger ``toolwatch.access``).
    opcua_endpoint : str, optional
        Where the OPC UA server publishes each tool's state (docs/protocols.md).
    cnc : list of CncSettings
        CNCs whose active tool and programme drive tool changes (docs/protocols.md).
    """

    database: str
    limits: UploadLimits = field(default_factory=UploadLimits)
    webhooks: list[str] = field(default_factory=list)
    mqtt: str | None = None
    mqtt_prefix: str = "toolwatch"
    executor: Executor | None = None
    synchronous: str = "NORMAL"
    event_poll_s: float = 0.5
    read_auth: bool = False
    access_log: bool = True
    opcua_endpoint: str | None = None
    cnc: list[CncSettings] = field(default_factory=list)


class OperationConfig(BaseModel):
    """How new tools doing one operation on one machine are taught in."""

    extractor: dict[str, Any] = Field(
        description="Feature extractor configuration, e.g. {'kind': 'signal_stats'}")
    monitor: dict[str, Any] = Field(default_factory=dict,
                                    description="toolwatch.monitor.Monitor keyword arguments")
    teach_in_segments: int | None = Field(None, description="Teach-in length in segments")
    teach_in_seconds: float | None = Field(None, description="Teach-in length in seconds")
    channels: list[str] | None = Field(None, description="TDMS input and output channel")
    wear: dict[str, Any] | None = Field(
        None, description="Wear estimate (toolwatch.wear/1) for the tools taught in")


class FeaturePost(BaseModel):
    """A feature vector computed at the machine (edge extraction)."""

    tool: str | None = None
    operation: str | None = None
    segment_id: str
    features: list[float]
    time: float | None = None


class WearPost(BaseModel):
    """A flank-wear measurement."""

    vb_um: float = Field(description="Flank wear VB in micrometres")
    time: float | None = None


class SegmentOut(BaseModel):
    """The result of one segment."""

    machine: str
    tool: str
    operation: str
    life: int
    segment_id: str
    seq: int
    time: float
    phase: str = Field(description="'learning' during teach-in, then 'monitoring'")
    statistic: float | None = Field(description="T² (Eq. 15); null while learning")
    limit: float | None = Field(description="UCL (Eq. 16); null while learning")
    above: bool | None
    run: int | None = Field(description="Successive points above the limit")
    alarm: bool
    latency_ms: float
    duplicate: bool
    wear_um: float | None = Field(None, description="Wear estimate VB (µm); null without one")
    wear_lower_um: float | None = Field(
        None, description="Lower bound of its prediction interval; null if unbounded")
    wear_upper_um: float | None = Field(
        None, description="Upper bound of its prediction interval; null if unbounded")
    wear_run: int | None = Field(None, description="Successive lower bounds >= the limit")
    wear_alarm: bool | None = Field(None, description="Alarm on the wear estimate")


_STATUS = ((ScopeError, 403), (AuthError, 401), (NotFound, 404), (Conflict, 409),
           (UploadTooLarge, 413), (DataError, 422), (FileFormatError, 415))


def _status(exc: ToolwatchError) -> int:
    for cls, code in _STATUS:
        if isinstance(exc, cls):
            return code
    return 400


_WHERE = {"query": "query parameter", "path": "path parameter", "body": "body field",
          "header": "header", "cookie": "cookie"}


def validation_detail(exc: RequestValidationError) -> str:
    """FastAPI's list of validation errors as one line: the first error, and a count."""
    errors = list(exc.errors())
    if not errors:
        return "the request does not match the API; see /docs"
    first = errors[0]
    loc = [str(part) for part in first.get("loc", ())]
    where = _WHERE.get(loc[0], loc[0]) if loc else "request"
    name = ".".join(loc[1:])
    shown = first.get("input")
    got = "" if isinstance(shown, dict | list) or shown is None else f" (got {shown!r:.60})"
    more = f"; and {len(errors) - 1} more" if len(errors) > 1 else ""
    text = f"{where} {name!r}: " if name else f"{where}: "
    return " ".join(f"{text}{first.get('msg', 'invalid')}{got}{more}".split())


def create_app(config: ServiceConfig, engine: MonitoringEngine | None = None) -> FastAPI:
    """Build the service.

    Parameters
    ----------
    config : ServiceConfig
        Database, limits and outputs.
    engine : MonitoringEngine, optional
        An engine to serve (default: one on ``config.database``).
    """
    if engine is None:
        engine = MonitoringEngine(Storage(config.database, synchronous=config.synchronous),
                                  executor=config.executor)
    limits = config.limits
    hub = EventHub()
    feed = EventFeed(engine.storage)
    outputs: list[Any] = [WebhookNotifier(url) for url in config.webhooks]
    if config.mqtt:
        host, _, port = config.mqtt.rpartition(":")
        outputs.append(MqttNotifier(host or "127.0.0.1", int(port or 1883),
                                    prefix=config.mqtt_prefix))
    engine.listeners.extend(outputs)
    metrics = ServiceMetrics(lambda: hub.n_subscribers)
    opcua = OpcUaService(engine, config.opcua_endpoint, config.cnc)
    engine.listeners.append(metrics)

    from contextlib import asynccontextmanager

    async def relay() -> None:
        while True:
            await asyncio.sleep(config.event_poll_s)
            try:
                events = await asyncio.to_thread(feed.poll)
            except Exception:  # a failed poll is retried at the next tick
                logger.exception("polling the database for live events failed")
                continue
            for event in events:
                hub(event)

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        await asyncio.to_thread(engine.warm_up)
        await opcua.start()
        relay_task = asyncio.create_task(relay())
        yield
        relay_task.cancel()
        await opcua.stop()
        for output in outputs:
            output.close()

    app = FastAPI(title="toolwatch", version="1",
                  description="Online tool condition monitoring: NOFRF features, "
                              "moving-window T² chart, run-rule alarms.", lifespan=lifespan)
    app.state.engine = engine
    app.state.hub = hub
    app.state.metrics = metrics
    app.state.opcua = opcua
    app.add_middleware(ServiceMiddleware, storage=engine.storage, metrics=metrics,
                       read_auth=config.read_auth, max_json_bytes=limits.max_bytes,
                       access_log=config.access_log)

    @app.exception_handler(ToolwatchError)
    async def _bad_input(_request: Request, exc: ToolwatchError) -> JSONResponse:
        status = _status(exc)
        headers = {"www-authenticate": 'Bearer realm="toolwatch"'} if status == 401 else None
        return JSONResponse({"detail": " ".join(str(exc).split())}, status_code=status,
                            headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": validation_detail(exc)}, status_code=422)

    @app.get("/favicon.ico", include_in_schema=False)
    def _favicon() -> RedirectResponse:
        return RedirectResponse("/dashboard/favicon.svg", status_code=308)

    @app.get("/", include_in_schema=False)
    def _root() -> RedirectResponse:
        return RedirectResponse("/dashboard/")

    @app.get("/health")
    @app.get(f"{API}/health")
    def health() -> JSONResponse:
        """Liveness and readiness: the service answers and reaches its database (else 503)."""
        try:
            engine.machine_known("")
        except Exception as exc:  # any database failure is "not ready", in one line
            logger.warning("health check: the database is unreachable: %s",
                           " ".join(str(exc).split())[:300])
            return JSONResponse({"status": "unavailable", "database": "unreachable"},
                                status_code=503)
        return JSONResponse({"status": "ok", "database": "ok",
                             "event_stream_clients": hub.n_subscribers,
                             "read_auth": config.read_auth,
                             "cnc": {c["machine"]: c["state"] for c in opcua.status()["cnc"]}})

    @app.get("/metrics", include_in_schema=False)
    def metrics_endpoint() -> Response:
        """Prometheus text exposition of this process's metrics."""
        return Response(metrics.render(), media_type=metrics.content_type)

    @app.get(f"{API}/whoami")
    async def whoami(request: Request) -> dict[str, Any]:
        """Whether reads need a token here, and the role of the one sent (if any)."""
        token = bearer(request.headers.get("authorization"))
        scope = None if token is None else await asyncio.to_thread(
            token_scope, engine.storage, token)
        return {"read_auth": config.read_auth, "authenticated": scope is not None,
                "role": None if scope is None else role_of(scope)}

    @app.put(f"{API}/machines/{{machine}}/operations/{{operation}}")
    def configure_operation(machine: Writer, operation: OperationName,
                            body: OperationConfig) -> dict[str, Any]:
        """Configure the teach-in of new tools doing ``operation`` on ``machine``."""
        extractor = check_operation(body.extractor, body.monitor, body.teach_in_segments,
                                    body.teach_in_seconds, body.channels)
        return engine.configure_operation(machine, operation, extractor, body.monitor,
                                          body.teach_in_segments, body.teach_in_seconds,
                                          body.channels, body.wear)

    @app.post(f"{API}/machines/{{machine}}/monitors")
    def register_monitor(machine: Writer, tool: Annotated[str, Form()],
                         monitor: Annotated[UploadFile, File()],
                         operation: Annotated[str, Form()] = "default",
                         extractor: Annotated[str | None, Form()] = None) -> dict[str, Any]:
        """Register a trained monitor file for a tool: a new life, monitoring at once."""
        check_name(tool, "tool")
        check_name(operation, "operation")
        raw = monitor.file.read(limits.max_bytes + 1)
        if len(raw) > limits.max_bytes:
            raise UploadTooLarge(f"monitor file exceeds {limits.max_bytes} bytes")
        extractor_config = None
        if extractor:
            extractor_config = check_extractor(load_json(extractor, "extractor"))
        text = raw.decode("utf-8", "replace")
        load_json(text, "the monitor file")  # depth and finite numbers, before the engine
        life = engine.register_monitor(machine, tool, operation, text, extractor_config)
        return {"machine": machine, "tool": tool, "operation": operation, "life": life}

    @app.post(f"{API}/machines/{{machine}}/segments", response_model=SegmentOut)
    async def post_segment(request: Request, machine: Writer,
                           segment_id: Annotated[str, Query()],
                           tool: Annotated[str | None, Query()] = None,
                           operation: Annotated[str | None, Query()] = None,
                           fs: Annotated[float | None, Query()] = None,
                           time_s: Annotated[float | None, Query(alias="time")] = None,
                           ) -> dict[str, Any]:
        """Post one segment as the raw request body: a ``.npy`` array (2, n) or a TDMS file.

        Returns T², the limit, the alarm state and the latency. A repeated post of the same
        segment id and data returns the stored result (``duplicate`` true).
        """
        started = time.perf_counter()
        tool, operation = opcua.resolve(machine, tool, operation)  # else the CNC's
        for value, what in ((tool, "tool"), (operation, "operation"),
                            (segment_id, "segment_id")):
            check_name(value, what)
        _check_time(time_s)
        payload = await _read_limited(request, limits.max_bytes)
        result = await asyncio.to_thread(_score_segment, engine, limits, machine, tool,
                                         operation, segment_id, payload, fs, time_s, started)
        metrics.observe_post(machine, "segment", result)
        return result

    @app.post(f"{API}/machines/{{machine}}/features", response_model=SegmentOut)
    def post_features(machine: Writer, body: FeaturePost) -> dict[str, Any]:
        """Post one feature vector extracted at the machine; scored like a segment."""
        started = time.perf_counter()
        tool, operation = opcua.resolve(machine, body.tool, body.operation)  # else the CNC's
        for value, what in ((tool, "tool"), (operation, "operation"),
                            (body.segment_id, "segment_id")):
            check_name(value, what)
        _check_time(body.time)
        x = check_features(body.features, limits)
        result = engine.score_features(machine, tool, operation, body.segment_id, x,
                                       features_digest(x), body.time, started).to_dict()
        metrics.observe_post(machine, "features", result)
        return result

    @app.post(f"{API}/machines/{{machine}}/tools/{{tool}}/change")
    def tool_change(machine: Writer, tool: ToolName,
                    operation: Annotated[str | None, Query()] = None) -> dict[str, Any]:
        """A tool change: the tool's current lives end; its next segment starts a new one."""
        if operation is not None:
            check_name(operation, "operation")
        return {"machine": machine, "tool": tool,
                "retired": engine.tool_change(machine, tool, operation)}

    @app.post(f"{API}/machines/{{machine}}/tools/{{tool}}/wear")
    def add_wear(machine: Writer, tool: ToolName, body: WearPost) -> dict[str, Any]:
        """Enter a flank-wear measurement VB (shown on the dashboard's chart)."""
        _check_time(body.time)
        engine.add_wear(machine, tool, body.vb_um, body.time)
        return {"machine": machine, "tool": tool, "vb_um": body.vb_um}

    @app.get(f"{API}/machines")
    def list_machines() -> list[dict[str, Any]]:
        """Machines and the lives of their tools."""
        return engine.overview()

    @app.get(f"{API}/machines/{{machine}}/tools/{{tool}}/history")
    def history(machine: str, tool: str, operation: str | None = None, life: int | None = None,
                after_seq: Annotated[int, Query(ge=0)] = 0,
                limit: Annotated[int, Query(ge=1, le=100000)] = 5000) -> dict[str, Any]:
        """The control chart of the tool's newest life (or ``life``): one entry per segment."""
        return engine.history(machine, tool, operation, life, after_seq, limit)

    @app.get(f"{API}/machines/{{machine}}/tools/{{tool}}/features")
    def last_features(machine: str, tool: str,
                      last: Annotated[int, Query(ge=1, le=100)] = 5) -> dict[str, Any]:
        """Feature vectors (e.g. NOFRF magnitudes) of the tool's last segments."""
        return engine.last_features(machine, tool, last)

    @app.get(f"{API}/alarms")
    def alarm_list(machine: str | None = None,
                   limit: Annotated[int, Query(ge=1, le=10000)] = 100,
                   kind: Annotated[str, Query(pattern="^(chart|wear)$")] = "chart",
                   ) -> list[dict[str, Any]]:
        """Alarm onsets, newest first: of the chart, or (``kind=wear``) of the wear estimate."""
        return engine.alarm_list(machine, limit, kind)

    @app.get(f"{API}/events")
    async def events(request: Request) -> StreamingResponse:
        """Server-Sent Events: every result, alarm, life change and wear entry, of every
        replica sharing the database. With read authentication the stream's token is
        checked again every :data:`STREAM_RECHECK_S` seconds: a revoked token ends it
        (a last ``revoked`` event)."""
        subscription = hub.subscribe()
        token = bearer(request.headers.get("authorization")) or query_token(
            request.url.query.encode("latin-1", "replace"))

        async def revoked() -> bool:
            if not config.read_auth:
                return False
            return await asyncio.to_thread(token_scope, engine.storage, token) is None

        async def stream() -> AsyncIterator[str]:
            checked = time.monotonic()
            try:
                yield ": connected\n\n"
                while not await request.is_disconnected():
                    if time.monotonic() - checked >= STREAM_RECHECK_S:
                        checked = time.monotonic()
                        if await revoked():
                            yield "event: revoked\ndata: {}\n\n"
                            return
                    try:
                        event = await asyncio.wait_for(
                            subscription[1].get(), timeout=min(10.0, STREAM_RECHECK_S))
                    except TimeoutError:
                        yield ": keep-alive\n\n"
                        continue
                    yield f"event: {event['type']}\ndata: {json.dumps(event)}\n\n"
            finally:
                hub.unsubscribe(subscription)

        return StreamingResponse(stream(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-cache"})

    app.include_router(operator_router())
    app.include_router(opcua_router())
    static = resources.files("toolwatch.service") / "static"
    app.mount("/dashboard", StaticFiles(directory=str(static), html=True), name="dashboard")
    return app




def _check_time(value: float | None) -> None:
    if value is not None and not math.isfinite(value):
        raise DataError(f"time must be a finite number of seconds, got {value}")


async def _read_limited(request: Request, max_bytes: int) -> bytes:
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > max_bytes:
        raise UploadTooLarge(f"upload of {declared} bytes exceeds the limit of {max_bytes} "
                             "bytes; send shorter segments")
    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > max_bytes:
            raise UploadTooLarge(f"upload exceeds the limit of {max_bytes} bytes; send "
                                 "shorter segments")
        chunks.append(chunk)
    return b"".join(chunks)


def _score_segment(engine: MonitoringEngine, limits: UploadLimits, machine: str, tool: str,
                   operation: str, segment_id: str, payload: bytes, fs: float | None,
                   at: float | None, started: float) -> dict[str, Any]:
    config = engine.life_config(machine, tool, operation)
    data = parse_segment(payload, fs, limits, config.channels)
    return engine.score_segment(machine, tool, operation, segment_id, data.u, data.y,
                                data.fs, data.digest, at, started, config).to_dict()
