"""The service's OPC UA glue: an unreachable CNC is shown as "disconnected" over HTTP."""

from __future__ import annotations

import asyncio
import time
from contextlib import asynccontextmanager

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from svc_helpers import free_port

from toolwatch._errors import ToolwatchError
from toolwatch.service._opcua_service import (
    CncSettings,
    OpcUaService,
    opcua_router,
    parse_operations,
)

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def app_with(service: OpcUaService) -> FastAPI:
    @asynccontextmanager
    async def lifespan(_app: FastAPI):
        await service.start()
        yield
        await service.stop()

    app = FastAPI(lifespan=lifespan)
    app.state.opcua = service
    app.include_router(opcua_router())
    return app


def test_unreachable_cnc_is_shown_disconnected_and_the_service_answers(engine):
    url = f"opc.tcp://127.0.0.1:{free_port()}/cnc/"  # nothing listens there
    service = OpcUaService(engine, None, [CncSettings(url, "M1", "ns=2;s=ActiveTool")])
    for client in service.clients:
        client.retry_initial, client.retry_max = 0.05, 0.2
    with TestClient(app_with(service)) as http:
        deadline = time.monotonic() + 15
        while True:
            body = http.get("/api/v1/cnc").json()
            cnc = body["cnc"][0]
            if cnc["state"] == "disconnected" and cnc["attempts"] >= 2 or \
                    time.monotonic() > deadline:
                break
            time.sleep(0.05)
    assert body["server"] is None
    assert cnc["state"] == "disconnected" and cnc["machine"] == "M1"
    assert cnc["endpoint"] == url and cnc["error"]
    assert 0 <= cnc["retry_in_s"] <= 0.2
    assert cnc["tool"] is None and cnc["pending_tool_changes"] == 0
    assert service.clients[0].state == "stopped"  # the lifespan's end stopped it
    assert service.context("M1").tool is None and service.context("M2") is None


def test_a_service_without_opcua_answers_an_empty_status():
    app = FastAPI()
    app.include_router(opcua_router())
    assert TestClient(app).get("/api/v1/cnc").json() == {"server": None, "cnc": []}


def test_bad_cnc_settings_are_one_line(engine):
    assert parse_operations(["O1000=rough", "O2000=finish"]) == {"O1000": "rough",
                                                                 "O2000": "finish"}
    with pytest.raises(ToolwatchError, match="--cnc-program-operation must be PROGRAM="):
        parse_operations(["O1000"])
    twice = [CncSettings("opc.tcp://a:4840", "M1", "ns=2;s=T")] * 2
    with pytest.raises(ToolwatchError, match="one CNC per machine"):
        OpcUaService(engine, None, twice)


def test_posts_without_a_tool_take_the_cncs(engine):
    service = OpcUaService(engine, None, [CncSettings("opc.tcp://127.0.0.1:1/", "M1",
                                                      "ns=2;s=T")])
    assert service.resolve("M1", "T9", "op") == ("T9", "op")  # as posted
    assert service.resolve("M1", "T9", None) == ("T9", "default")
    with pytest.raises(ToolwatchError, match="its CNC reports no active tool .connection "
                                             "stopped."):
        service.resolve("M1", None, None)
    with pytest.raises(ToolwatchError, match="no CNC is followed for it"):
        service.resolve("M2", None, "op")
    client = service.clients[0]
    client._values = {"tool": 7, "program": "O1"}
    client._pending = asyncio.Queue()
    client._observe()  # what a read of the CNC does
    assert service.resolve("M1", None, None) == ("7", "O1")
    assert service.resolve("M1", None, "finish") == ("7", "finish")
    assert service.resolve("M1", "7", None) == ("7", "O1")


def test_a_busy_opcua_port_is_one_line(engine):
    import socket

    from toolwatch.service._opcua_server import OpcUaServer

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        endpoint = f"opc.tcp://127.0.0.1:{busy.getsockname()[1]}/toolwatch/"
        server = OpcUaServer(engine, endpoint)
        with pytest.raises(ToolwatchError, match=r"cannot listen on .* address already in "
                                                 r"use.*choose another port"):
            asyncio.run(server.start())
    server({"type": "segment", "machine": "M1"})  # a failed server takes no events
    asyncio.run(server.stop())


def observed(client, readings):
    """The tool changes ``client`` queues for a sequence of CNC readings (dicts of values
    by node key, as its reads and subscriptions store them)."""

    async def run():
        client._pending = asyncio.Queue()
        queued = []
        for values in readings:
            client._values.update(values)
            client._observe()
            while not client._pending.empty():
                queued.append(client._pending.get_nowait())
        return queued

    return asyncio.run(run())


def test_a_tool_change_is_a_new_tool_number_or_a_new_identity(engine):
    from toolwatch.service._opcua_client import CncClient

    plain = CncClient(engine, "opc.tcp://cnc:4840", "M1", "ns=2;s=T", tool_format="T{}")
    readings = [{"tool": 1}, {"tool": 1}, {"tool": 0}, {"tool": 1}, {"tool": 2.0},
                {"tool": None}, {"tool": 3}]
    # the first reading sets the context; an empty spindle in between changes nothing
    assert observed(plain, readings) == ["T2", "T3"]
    assert plain.context.tool == "T3" and plain.context.operation == "default"

    ident = CncClient(engine, "opc.tcp://cnc:4840", "M1", "ns=2;s=T", identity_node="ns=2;s=I",
                      program_node="ns=2;s=P", operations={"O1": "rough"})
    readings = [{"tool": 1, "identity": "A", "program": "O1"},
                {"tool": 2, "identity": "B"},          # T2 seen first: no change
                {"tool": 1, "identity": "A"},          # T1 back, same tool: no change
                {"tool": 1, "identity": "C", "program": "O2"},  # T1 replaced: new life
                {"tool": 2, "identity": "B"}]          # T2 back, same tool
    assert observed(ident, readings) == ["1"]
    assert (ident.context.tool, ident.context.operation, ident.context.program) == \
        ("2", "O2", "O2")


def test_with_replicas_the_server_takes_the_databases_events(engine):
    """Another replica scores; the server, fed from EventFeed, publishes its segments."""
    from svc_helpers import MONITOR, STATS, feature_stream

    from toolwatch.service import MonitoringEngine, issue_token
    from toolwatch.service._notify import EventFeed
    from toolwatch.service._opcua_server import OpcUaServer
    from toolwatch.service._upload import features_digest

    issue_token(engine.storage, "M1")
    engine.configure_operation("M1", "op", STATS, MONITOR, teach_in_segments=60)
    other = MonitoringEngine(engine.storage)  # a replica on the same database
    X = feature_stream(11, 60, 40, shift_at=5, drift=0.3)

    async def scenario():
        server = OpcUaServer(engine, f"opc.tcp://127.0.0.1:{free_port()}/toolwatch/")
        await server.start()
        feed = EventFeed(engine.storage)
        try:
            results = [other.score_features("M1", "T1", "op", f"s{i}", x, features_digest(x),
                                            at=float(i)) for i, x in enumerate(X)]
            for event in feed.poll():
                server(event)
            await server.flush()
            return results, server.state("M1", "T1")
        finally:
            await server.stop()

    results, state = asyncio.run(scenario())
    onset = next(r for r in results if r.alarm)
    assert (state["State"], state["OpenAlarms"], state["Seq"]) == ("alarm", 1, len(X))
    assert state["Statistic"] == results[-1].statistic
    assert state["LastAlarm"]["SegmentId"] == onset.segment_id
