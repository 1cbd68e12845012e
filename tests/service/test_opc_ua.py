"""OPC UA against real asyncua servers and clients started here.

A CNC-like asyncua server changes its active tool; toolwatch's :class:`CncClient` picks
it up and the engine starts a new life; toolwatch's :class:`OpcUaServer` publishes the
state and the alarm, read by an independent asyncua client by browse path. An
unreachable endpoint (a TCP relay in front of the CNC, closed and reopened) is retried
with back-off, shown as ``"disconnected"``, and the tool change made meanwhile is applied
after the reconnection, also when the engine refuses it at first.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
from svc_helpers import MONITOR, STATS, feature_stream, free_port

from toolwatch._errors import ToolwatchError
from toolwatch.service import issue_token
from toolwatch.service._opcua_client import CncClient
from toolwatch.service._opcua_server import NAMESPACE_URI, OpcUaServer
from toolwatch.service._upload import features_digest

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
N_TRAIN = 60
CNC_NS = "urn:test:cnc"


async def cnc_server(port: int, tool: int = 1, program: str = "O1000") -> tuple[Any, Any, Any]:
    """A CNC-like OPC UA server: the active tool number and programme of channel 1."""
    from asyncua import Server, ua

    server = Server()
    await server.init()
    server.set_endpoint(f"opc.tcp://127.0.0.1:{port}/cnc/")
    server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
    ns = await server.register_namespace(CNC_NS)
    channel = await server.nodes.objects.add_object(ua.NodeId("Channel1", ns), "Channel1")
    tool_var = await channel.add_variable(ua.NodeId("Channel1.ActiveTool", ns), "ActiveTool",
                                          ua.Variant(tool, ua.VariantType.UInt32))
    program_var = await channel.add_variable(ua.NodeId("Channel1.ActiveProgram", ns),
                                             "ActiveProgram", program)
    await server.start()
    return server, tool_var, program_var


async def until(check: Callable[[], bool], timeout: float = 15.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while not check():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.05)


class Events:
    """asyncua event handler of the independent client."""

    def __init__(self) -> None:
        self.got: list[Any] = []

    def event_notification(self, event: Any) -> None:
        self.got.append(event)


def test_cnc_tool_change_starts_a_life_and_the_state_is_published(engine):
    from asyncua import Client, ua

    issue_token(engine.storage, "M1")
    engine.configure_operation("M1", "op", STATS, MONITOR, teach_in_segments=N_TRAIN)
    X = feature_stream(11, N_TRAIN, 40, shift_at=5, drift=0.3)

    async def scenario() -> None:
        cnc_port, tw_port = free_port(), free_port()
        cnc, tool_var, _ = await cnc_server(cnc_port)
        tw = OpcUaServer(engine, f"opc.tcp://127.0.0.1:{tw_port}/toolwatch/")
        client = CncClient(engine, f"opc.tcp://127.0.0.1:{cnc_port}/cnc/", "M1",
                           tool_node="ns=2;s=Channel1.ActiveTool",
                           program_node="ns=2;s=Channel1.ActiveProgram",
                           operations={"O1000": "op"}, tool_format="T{}", interval=0.05,
                           settle=0.05, retry_initial=0.2, on_status=tw.cnc_status)
        reader = Client(f"opc.tcp://127.0.0.1:{tw_port}/toolwatch/")
        try:
            await client.start()
            await until(lambda: client.context.tool == "T1", what="the CNC's tool")
            assert client.status()["state"] == "connected"
            assert (client.context.operation, client.context.program) == ("op", "O1000")

            def post(rows: Any, prefix: str, start: int = 0) -> list[Any]:
                ctx = client.context  # filed under the tool and operation the CNC reports
                return [engine.score_features("M1", ctx.tool, ctx.operation, f"{prefix}-{i}",
                                              x, features_digest(x), at=float(i))
                        for i, x in enumerate(rows, start)]

            # the server starts on a database with a taught-in tool: it publishes its state
            early = await asyncio.to_thread(post, X[:N_TRAIN + 3], "T1")
            engine.listeners.append(tw)
            await tw.start()
            await reader.connect()
            ns = await reader.get_namespace_index(NAMESPACE_URI)

            async def read(*path: str) -> Any:
                node = await reader.nodes.objects.get_child(
                    [f"{ns}:{p}" for p in ("Machines", "M1", "Monitoring", *path)])
                return await node.read_value()

            messages = await reader.nodes.objects.get_child(
                [f"{ns}:Machines", f"{ns}:M1", f"{ns}:Notification", f"{ns}:Messages"])
            alert_type = await reader.nodes.root.get_child(
                ["0:Types", "0:EventTypes", "0:BaseEventType", "0:ConditionType",
                 "0:AcknowledgeableConditionType", "0:AlarmConditionType", f"{ns}:AlertType"])
            events = Events()
            sub = await reader.create_subscription(50, events)
            await sub.subscribe_events(messages, alert_type)

            assert await read("T1", "Seq") == N_TRAIN + 3
            assert math.isclose(await read("T1", "Statistic"), early[-1].statistic)
            assert await read("T1", "State") == engine.tool_states("M1")[0]["state"]
            assert await read("T1", "State") in ("ok", "warning")
            results = early + await asyncio.to_thread(post, X[N_TRAIN + 3:], "T1", N_TRAIN + 3)
            await tw.flush()
            onset = next(r for r in results if r.alarm)
            last = results[-1]
            assert last.alarm and last.phase == "monitoring"
            assert await read("T1", "State") == "alarm"
            assert await read("T1", "OpenAlarms") == 1
            assert await read("T1", "StateCode") == 4
            assert await read("T1", "Operation") == "op"
            assert math.isclose(await read("T1", "Statistic"), last.statistic, rel_tol=1e-12)
            assert math.isclose(await read("T1", "Limit"), last.limit, rel_tol=1e-12)
            assert await read("T1", "Run") == last.run
            assert await read("T1", "SegmentId") == last.segment_id
            assert await read("T1", "LastAlarm", "SegmentId") == onset.segment_id
            assert math.isclose(await read("T1", "LastAlarm", "Statistic"), onset.statistic)
            await until(lambda: len(events.got) >= 1, what="the alarm event")
            alert = events.got[0]
            assert alert.Severity == 800 and alert.ErrorCode == "TOOLWATCH_CHART_ALARM"
            assert getattr(alert, "ActiveState/Id") is True
            assert onset.segment_id in alert.Message.Text
            first_life = last.life

            # the CNC loads T2, then T1 again: each load is a new life of the incoming tool
            await tool_var.write_value(ua.Variant(2, ua.VariantType.UInt32))
            await until(lambda: client.status()["tool_changes"] == 1, what="change to T2")
            assert client.context.tool == "T2"
            await tw.flush()
            cnc_path = [f"{ns}:Machines", f"{ns}:M1", f"{ns}:CncConnection"]
            state_node = await reader.nodes.objects.get_child([*cnc_path, f"{ns}:State"])
            tool_node = await reader.nodes.objects.get_child([*cnc_path, f"{ns}:Tool"])
            assert (await state_node.read_value(), await tool_node.read_value()) == \
                ("connected", "T2")
            t2 = await asyncio.to_thread(post, X[:3], "T2")
            assert {r.phase for r in t2} == {"learning"}
            # the operator acknowledges: still above the limit, so "acknowledged"
            alarm_id = engine.alarm_list("M1")[0]["id"]
            await asyncio.to_thread(engine.acknowledge, "M1", alarm_id, "worn", "opc test")
            await tw.flush()
            assert await read("T1", "State") == "acknowledged"
            assert await read("T1", "OpenAlarms") == 0
            await tool_var.write_value(ua.Variant(1, ua.VariantType.UInt32))
            await until(lambda: client.status()["tool_changes"] == 2, what="change to T1")
            await tw.flush()
            new_life = await read("T1", "Life")
            assert new_life != first_life
            assert await read("T1", "State") == "learning"
            assert math.isnan(await read("T1", "Statistic"))
            assert await read("T1", "LastAlarm", "Life") == first_life  # kept for the record
            await until(lambda: len(events.got) >= 2, what="the alarm's end")
            assert getattr(events.got[1], "ActiveState/Id") is False
            again = await asyncio.to_thread(post, X[:1], "T1-new")
            await tw.flush()
            assert again[0].phase == "learning" and again[0].life == new_life
            assert await read("T1", "Seq") == 1
            assert await read("T2", "State") == "learning"
        finally:
            await reader.disconnect()
            await client.stop()
            await tw.stop()
            await cnc.stop()
        lives = {life["id"]: life for life in engine.overview()[0]["lives"]
                 if life["tool"] == "T1"}
        assert lives[first_life]["phase"] == "retired" and not lives[first_life]["active"]
        assert lives[again[0].life]["active"] and len(lives) == 2

    asyncio.run(scenario())


class Relay:
    """A TCP relay in front of the CNC: closed, the endpoint is unreachable."""

    def __init__(self, port: int, target: int) -> None:
        self.port, self.target = port, target
        self.server: asyncio.base_events.Server | None = None
        self.writers: list[asyncio.StreamWriter] = []

    async def open(self) -> None:
        self.server = await asyncio.start_server(self._pipe, "127.0.0.1", self.port)

    async def close(self) -> None:
        assert self.server is not None
        self.server.close()
        for w in self.writers:
            w.close()
        self.writers.clear()
        await self.server.wait_closed()

    async def _pipe(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.target)
        self.writers += [writer, up_writer]

        async def copy(src: asyncio.StreamReader, dst: asyncio.StreamWriter) -> None:
            try:
                while data := await src.read(65536):
                    dst.write(data)
                    await dst.drain()
            except (ConnectionError, OSError):
                pass
            finally:
                dst.close()

        await asyncio.gather(copy(reader, up_writer), copy(up_reader, writer))


class FlakyEngine:
    """The engine, refusing its first ``fail`` tool changes (a database away)."""

    def __init__(self, engine: Any, fail: int) -> None:
        self.engine, self.fail = engine, fail
        self.calls: list[str] = []
        self.pending: list[int] = []
        self.client: CncClient | None = None
        self.lock = threading.Lock()

    def tool_change(self, machine: str, tool: str, operation: str | None = None) -> list[int]:
        with self.lock:
            self.calls.append(tool)
            if self.client is not None:
                self.pending.append(self.client.status()["pending_tool_changes"])
            if len(self.calls) <= self.fail:
                raise RuntimeError("database is locked")
        return self.engine.tool_change(machine, tool, operation)


@pytest.mark.parametrize("mode", ["poll", "subscribe"])
def test_unreachable_cnc_is_retried_with_back_off_and_nothing_is_lost(engine, mode):
    from asyncua import ua

    issue_token(engine.storage, "M1")
    engine.configure_operation("M1", "op", STATS, MONITOR, teach_in_segments=N_TRAIN)
    X = feature_stream(3, 5, 0, shift_at=0)
    life_t2 = engine.score_features("M1", "T2", "op", "t2-0", X[0], features_digest(X[0])).life
    flaky = FlakyEngine(engine, fail=2)

    async def scenario() -> None:
        cnc_port, relay_port = free_port(), free_port()
        cnc, tool_var, _ = await cnc_server(cnc_port, tool=1)
        relay = Relay(relay_port, cnc_port)
        seen: list[dict[str, Any]] = []
        client = CncClient(flaky, f"opc.tcp://127.0.0.1:{relay_port}/cnc/", "M1",
                           tool_node="ns=2;s=Channel1.ActiveTool", tool_format="T{}",
                           mode=mode, interval=0.05, retry_initial=0.1, retry_max=0.4,
                           timeout=1.0, on_status=seen.append)
        flaky.client = client
        try:
            await client.start()  # returns although nothing listens there
            await until(lambda: sum(s["state"] == "disconnected" for s in seen) >= 4,
                        what="four failed tries")
            status = client.status()
            assert status["state"] == "disconnected"
            assert status["tool"] is None and status["error"]
            # seconds to the next try, None while a try is under way
            assert status["retry_in_s"] is None or 0 <= status["retry_in_s"] <= 0.4
            assert seen[0]["state"] == "connecting"
            waits = [s["retry_in_s"] for s in seen if s["state"] == "disconnected"][:4]
            assert waits == pytest.approx([0.1, 0.2, 0.4, 0.4], abs=0.05)  # doubling, capped

            await relay.open()
            await until(lambda: client.state == "connected", what="the connection")
            assert client.context.tool == "T1"
            await relay.close()  # the endpoint goes away mid-session
            await until(lambda: client.state == "disconnected", what="the loss")
            await tool_var.write_value(ua.Variant(2, ua.VariantType.UInt32))  # meanwhile
            await asyncio.sleep(0.3)
            assert flaky.calls == [] and client.context.tool == "T1"
            await relay.open()
            await until(lambda: client.status()["tool_changes"] == 1, what="the tool change")
            assert client.context.tool == "T2"
            assert flaky.calls == ["T2", "T2", "T2"]  # refused twice, taken the third time
            assert flaky.pending == [1, 1, 1]  # kept as pending while refused
            assert client.status()["pending_tool_changes"] == 0
        finally:
            await client.stop()
            if relay.server is not None and relay.server.is_serving():
                await relay.close()
            await cnc.stop()
        assert client.state == "stopped"

    asyncio.run(scenario())
    life = next(li for li in engine.overview()[0]["lives"] if li["id"] == life_t2)
    assert life["phase"] == "retired"


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"url": "http://cnc:4840"}, "opc.tcp:// URL"),
    ({"tool_node": "Channel1.ActiveTool"}, "tool_node 'Channel1.ActiveTool' is not an OPC UA"),
    ({"mode": "push"}, "mode must be 'subscribe' or 'poll'"),
    ({"retry_initial": 0}, "retry_initial must be a positive"),
    ({"retry_max": 0.5}, r"retry_max \(0.5\) must be at least retry_initial"),
    ({"tool_format": "T"}, "tool_format must contain"),
])
def test_cnc_client_refuses_bad_settings(engine, kwargs, match):
    args: dict[str, Any] = {"url": "opc.tcp://127.0.0.1:4840", "machine": "M1",
                            "tool_node": "ns=2;s=T", **kwargs}
    with pytest.raises(ToolwatchError, match=match):
        CncClient(engine, **args)


def test_server_refuses_a_bad_endpoint(engine):
    with pytest.raises(ToolwatchError, match="opc.tcp:// URL"):
        OpcUaServer(engine, "tcp://0.0.0.0:4840")
