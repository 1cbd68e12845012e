"""An OPC UA server publishing each tool's monitoring state, modelled after OPC 40501-1.

The address space follows the structure of the OPC UA for Machine Tools companion
specification [1]_ as far as a tool monitor can fill it (docs/protocols.md lists what is
followed and what is not)::

    Objects/Machines/<machine>                     one object per machine
        Monitoring/<tool>                          one element per tool (ElementMonitoringType-like)
            Name, State, StateCode, OpenAlarms, Operation, Life, Phase, Statistic,
            Limit, Run, Above, Alarm, Seq, SegmentId, LastUpdate
            LastAlarm/ Time, SegmentId, Operation, Life, Statistic, Limit, Run
        Notification/Messages                      event notifier (MessagesType-like)
        CncConnection/ State, Endpoint, Error, Tool, Operation, Program
                                                   toolwatch's CNC client (if one runs)

Every variable is read-only and has the string node id
``ns=<toolwatch>;s=<machine>/<path>`` (e.g. ``M1/Monitoring/T1/State``), so a PLC can
be configured with fixed node ids; browse names are in the toolwatch namespace
:data:`NAMESPACE_URI`. ``Messages`` sends an ``AlertType`` event (subtype of
``AlarmConditionType``, ``ErrorCode`` property) when an alarm becomes active (Severity
800, OPC 40501-1's range of errors) and when it is no longer active, and a
``NotificationEventType`` event (``Identifier`` property, Severity 200) for a new, trained
or retired tool life and an acknowledged alarm.

``State`` is the dashboard's state of the tool's newest life
(``MonitoringEngine.tool_states``: learning, ok, warning, alarm (latched until
acknowledged), acknowledged, failed, retired), read again after each batch of events;
the chart values come with the events themselves.

The server is a listener of :class:`~toolwatch.service.MonitoringEngine` events (append
it to ``engine.listeners``) with an async :meth:`OpcUaServer.start` / :meth:`~OpcUaServer.stop`
run on the service's event loop; events from scoring threads are handed to that loop and
applied in order by one task.

References
----------
.. [1] OPC Foundation / VDMA, "OPC 40501-1: OPC UA for Machine Tools - Part 1: Machine
       Monitoring and Job Management", 1.02.0, 2024, sections 8.3 (Monitoring) and 8.6
       (Notification), 9.1 (AlertType), 9.3 (NotificationEventType).
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from toolwatch._errors import ToolwatchError

logger = logging.getLogger(__name__)

#: The namespace of toolwatch's nodes.
NAMESPACE_URI = "urn:toolwatch:opcua"
#: Default endpoint of ``toolwatch serve --opcua-endpoint``.
DEFAULT_ENDPOINT = "opc.tcp://0.0.0.0:4840/toolwatch/"

#: The state of a tool and its number in ``StateCode`` (for PLCs that compare integers).
STATE_CODES = {"retired": 0, "learning": 1, "ok": 2, "warning": 3, "alarm": 4,
               "acknowledged": 5, "failed": 6}
#: Longest delay (s) of a published value under a steady stream of events.
_MAX_DELAY = 1.0
#: OPC 40501-1 8.6.2: errors Severity 667-1000 (AlertType), messages <= 333.
ALARM_SEVERITY = 800
MESSAGE_SEVERITY = 200

_VARIABLES: dict[str, Any] = {
    "Name": "", "State": "retired", "StateCode": 0, "OpenAlarms": 0, "Operation": "", "Life": 0,
    "Phase": "retired", "Statistic": math.nan, "Limit": math.nan, "Run": 0, "Above": False,
    "Alarm": False, "Seq": 0, "SegmentId": "", "LastUpdate": None,
}
_CNC_VARIABLES = {"State": "state", "Endpoint": "endpoint", "Error": "error", "Tool": "tool",
                  "Operation": "operation", "Program": "program"}
_ALARM_VARIABLES: dict[str, Any] = {
    "Time": None, "SegmentId": "", "Operation": "", "Life": 0, "Statistic": math.nan,
    "Limit": math.nan, "Run": 0,
}


@dataclass
class _Tool:
    """What the server knows of one tool: its current life and last chart point."""

    values: dict[str, Any] = field(default_factory=lambda: dict(_VARIABLES))
    last_alarm: dict[str, Any] = field(default_factory=lambda: dict(_ALARM_VARIABLES))
    nodes: dict[str, Any] = field(default_factory=dict)
    alarm_nodes: dict[str, Any] = field(default_factory=dict)


class OpcUaServer:
    """Publish per machine and tool the state, T², limit and last alarm over OPC UA.

    Parameters
    ----------
    engine : MonitoringEngine
        Read once at start for the current state of every tool; its events (this object
        is one of ``engine.listeners``) update it afterwards.
    endpoint : str
        ``opc.tcp://host:port/path`` to listen on.
    name : str
        The server's application name.
    namespace : str
        Namespace URI of toolwatch's nodes.
    refresh : float
        Seconds without a new event after which the states of the machines the events
        touched are read from the engine (``tool_states``) and published.

    Notes
    -----
    Security policy ``None`` (no signing, no encryption, anonymous): every node is
    read-only, so a client can read the monitor's state but change nothing. Put the
    endpoint on the machine network only.
    """

    def __init__(self, engine: Any, endpoint: str = DEFAULT_ENDPOINT, name: str = "toolwatch",
                 namespace: str = NAMESPACE_URI, refresh: float = 0.05) -> None:
        if not endpoint.startswith("opc.tcp://"):
            raise ToolwatchError(f"the OPC UA endpoint must be an opc.tcp:// URL, got "
                                 f"{endpoint!r} (e.g. {DEFAULT_ENDPOINT})")
        self.engine = engine
        self.endpoint = endpoint
        self.name = name
        self.namespace = namespace
        self.refresh = refresh
        self.ns = 0
        self._server: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._queue: asyncio.Queue[dict[str, Any] | None] | None = None
        self._task: asyncio.Task[None] | None = None
        self._machines: dict[str, dict[str, Any]] = {}
        self._tools: dict[tuple[str, str], _Tool] = {}
        self._alert_type: Any = None
        self._message_type: Any = None
        self._touched: set[str] = set()
        self._refreshing = False

    # ------------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        """Start listening and publish the state of every tool in the database."""
        from asyncua import Server, ua

        from toolwatch.service._opcua_client import one_line_asyncua_logs

        one_line_asyncua_logs()
        self._loop = asyncio.get_running_loop()
        self._queue = asyncio.Queue()
        server = Server()
        await server.init()
        server.set_endpoint(self.endpoint)
        server.set_server_name(self.name)
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
        await server.set_application_uri(f"{self.namespace}:server")
        self.ns = await server.register_namespace(self.namespace)
        self._alert_type = await server.create_custom_event_type(
            self.ns, "AlertType", ua.ObjectIds.AlarmConditionType,
            [("ErrorCode", ua.VariantType.String)])
        self._message_type = await server.create_custom_event_type(
            self.ns, "NotificationEventType", ua.ObjectIds.BaseEventType,
            [("Identifier", ua.VariantType.String)])
        self._folder = await server.nodes.objects.add_folder(
            self._id("Machines"), ua.QualifiedName("Machines", self.ns))
        self._server = server
        try:
            await server.start()
        except OSError as exc:
            self._server = self._loop = self._queue = None  # take no events
            raise ToolwatchError(f"cannot listen on {self.endpoint} ({exc}); choose another "
                                 "port with --opcua-endpoint") from exc
        snapshot = await asyncio.to_thread(self._snapshot)
        for machine, tools in snapshot.items():
            await self._machine(machine)
            for tool, (values, last_alarm) in tools.items():
                entry = await self._tool(machine, tool)
                entry.values.update(values)
                entry.last_alarm.update(last_alarm)
                await self._publish(entry)
        self._task = asyncio.create_task(self._drain(), name="opcua-server events")
        logger.info("OPC UA server on %s (namespace %s)", self.endpoint, self.namespace)

    async def stop(self) -> None:
        """Apply the events already handed over, then stop listening."""
        if self._task is not None and self._queue is not None:
            self._queue.put_nowait(None)
            await self._task
            self._task = None
        if self._server is not None:
            await self._server.stop()
            self._server = None
        self._loop = None

    def __call__(self, event: dict[str, Any]) -> None:
        """Take one engine event (from any thread); it is applied on the server's loop.

        Events taken while :meth:`start` reads the engine's state are applied after it
        (a segment older than the one read is skipped), so appending the server to
        ``engine.listeners`` before :meth:`start` loses nothing.
        """
        loop, q = self._loop, self._queue
        if loop is None or q is None or event.get("type") not in (
                "segment", "alarm", "wear_alarm", "life", "ack", "cnc"):
            return
        try:
            loop.call_soon_threadsafe(q.put_nowait, event)
        except RuntimeError:  # the loop closed: the server is stopping
            pass

    def cnc_status(self, status: dict[str, Any]) -> None:
        """Publish a CNC client's :meth:`~CncClient.status` (its ``on_status`` callback)."""
        self({"type": "cnc", **status})

    async def flush(self) -> None:
        """Wait until the events handed over so far are published with their states."""
        if self._queue is None:
            return
        await asyncio.sleep(0)  # events handed over from this thread are queued by now
        await self._queue.join()
        while (self._touched or self._refreshing) and self._task is not None \
                and not self._task.done():
            await asyncio.sleep(0.01)

    def state(self, machine: str, tool: str) -> dict[str, Any]:
        """The values published for one tool (what a client reads), as a dict."""
        entry = self._tools.get((machine, tool))
        if entry is None:
            raise ToolwatchError(f"the OPC UA server publishes no tool {tool!r} of machine "
                                 f"{machine!r}")
        return {**entry.values, "LastAlarm": dict(entry.last_alarm)}

    # ------------------------------------------------------------------ the engine's state
    def _snapshot(self) -> dict[str, dict[str, tuple[dict[str, Any], dict[str, Any]]]]:
        """Each machine's tools: the newest life's last point and state, the last alarm."""
        out: dict[str, dict[str, tuple[dict[str, Any], dict[str, Any]]]] = {}
        for machine in self.engine.overview():
            name = machine["machine"]
            last_alarms: dict[str, dict[str, Any]] = {}
            for alarm in reversed(self.engine.alarm_list(name, limit=10000)):
                last_alarms[alarm["tool"]] = _alarm_values(alarm)
            tools: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {}
            for status in self.engine.tool_states(name):
                values = _life_values(status["tool"], status["operation"], int(status["life"]),
                                      status["phase"])
                if status["n_segments"]:
                    history = self.engine.history(name, status["tool"], status["operation"],
                                                  life=int(status["life"]),
                                                  after_seq=int(status["n_segments"]) - 1,
                                                  limit=1)
                    for seg in history["segments"]:
                        values.update(_point_values(seg))
                values.update(_state_values(status))
                tools[status["tool"]] = (values, last_alarms.get(status["tool"], {}))
            out[name] = tools
        return out

    async def _drain(self) -> None:
        """Apply events in order; read the touched machines' states once no event came
        for ``refresh`` seconds (one read per burst of segments, not one per segment),
        and at least every ``_MAX_DELAY`` seconds under a steady stream."""
        assert self._queue is not None
        loop = asyncio.get_running_loop()
        due = 0.0  # the latest time the touched machines' states are published
        while True:
            try:
                if self._touched:
                    wait = min(self.refresh, due - loop.time())
                    if wait <= 0:
                        raise TimeoutError
                    event = await asyncio.wait_for(self._queue.get(), wait)
                else:
                    event = await self._queue.get()
                    due = loop.time() + _MAX_DELAY
            except TimeoutError:
                await self._refresh()
                continue
            try:
                if event is None:
                    await self._refresh()
                    return
                await self._apply(event)
                self._touched.add(str(event["machine"]))
            except Exception:  # one bad event must not stop the publishing
                logger.exception("OPC UA server: could not publish a %s event",
                                 event.get("type") if event else None)
            finally:
                self._queue.task_done()

    async def _apply(self, event: dict[str, Any]) -> None:
        kind = event["type"]
        if kind == "cnc":
            await self._cnc(event)
            return
        machine, tool = str(event["machine"]), str(event["tool"])
        entry = await self._tool(machine, tool)
        if kind == "segment":
            life, seq = int(event["life"]), int(event["seq"])
            if (life, seq) < (entry.values["Life"], entry.values["Seq"]):
                return  # older than what is published (an event queued during start)
            _enter_life(entry, life)
            entry.values.update(_life_values(tool, event["operation"], life, event["phase"]))
            entry.values.update(_point_values(event))
        elif kind in ("alarm", "wear_alarm"):
            entry.last_alarm.update(_alarm_values(event))
            await self._alert(machine, tool, event, active=True)
        elif kind == "life":
            life, phase = int(event["life"]), str(event["phase"])
            if life >= entry.values["Life"]:  # not an older life of the tool
                _enter_life(entry, life)
                entry.values.update(_life_values(tool, event.get("operation")
                                                 or entry.values["Operation"], life, phase))
            await self._message(machine, tool, f"LIFE_{phase.upper()}",
                                f"tool {tool} on {machine}: life {life} {phase}")
        elif kind == "ack":
            await self._message(machine, tool, "ALARM_ACKNOWLEDGED",
                                f"tool {tool} on {machine}: {event.get('kind', 'chart')} alarm "
                                f"{event.get('alarm')} acknowledged by {event.get('by')} "
                                f"({event.get('reason')})")

    async def _refresh(self) -> None:
        """Publish the touched machines' tools with their states from the engine."""
        machines, self._touched = sorted(self._touched), set()
        self._refreshing = True
        try:
            await self._refresh_machines(machines)
        finally:
            self._refreshing = False

    async def _refresh_machines(self, machines: list[str]) -> None:
        for machine in machines:
            try:
                states = await asyncio.to_thread(self.engine.tool_states, machine)
            except Exception:  # the database away: the next event reads them again
                logger.exception("OPC UA server: could not read the tools' states of %s",
                                 machine)
                continue
            for status in states:
                entry = await self._tool(machine, str(status["tool"]))
                before = entry.values["State"]
                if int(status["life"]) >= entry.values["Life"]:
                    _enter_life(entry, int(status["life"]))
                    entry.values.update(_state_values(status))
                if before in ("alarm", "acknowledged") and \
                        entry.values["State"] not in ("alarm", "acknowledged"):
                    await self._alert(machine, str(status["tool"]), None, active=False)
                await self._publish(entry)

    # ------------------------------------------------------------------ address space
    async def _machine(self, machine: str) -> dict[str, Any]:
        from asyncua import ua

        known = self._machines.get(machine)
        if known is not None:
            return known
        node = await self._folder.add_object(self._id(machine),
                                             ua.QualifiedName(machine, self.ns))
        monitoring = await node.add_object(self._id(machine, "Monitoring"),
                                           ua.QualifiedName("Monitoring", self.ns))
        notification = await node.add_object(self._id(machine, "Notification"),
                                             ua.QualifiedName("Notification", self.ns))
        messages = await notification.add_object(self._id(machine, "Notification", "Messages"),
                                                 ua.QualifiedName("Messages", self.ns))
        await messages.set_event_notifier([ua.EventNotifier.SubscribeToEvents])
        for etype in (self._alert_type, self._message_type):
            await messages.add_reference(etype.nodeid, ua.ObjectIds.GeneratesEvent)
        known = {
            "node": node, "monitoring": monitoring, "messages": messages,
            "alert": await self._server.get_event_generator(self._alert_type, messages),
            "message": await self._server.get_event_generator(self._message_type, messages),
        }
        self._machines[machine] = known
        return known

    async def _tool(self, machine: str, tool: str) -> _Tool:
        from asyncua import ua

        entry = self._tools.get((machine, tool))
        if entry is not None:
            return entry
        parent = (await self._machine(machine))["monitoring"]
        entry = _Tool()
        entry.values["Name"] = tool
        node = await parent.add_object(self._id(machine, "Monitoring", tool),
                                       ua.QualifiedName(tool, self.ns))
        for name, value in entry.values.items():
            entry.nodes[name] = await node.add_variable(
                self._id(machine, "Monitoring", tool, name), ua.QualifiedName(name, self.ns),
                *_variant(name, value))
        alarm = await node.add_object(self._id(machine, "Monitoring", tool, "LastAlarm"),
                                      ua.QualifiedName("LastAlarm", self.ns))
        for name, value in entry.last_alarm.items():
            entry.alarm_nodes[name] = await alarm.add_variable(
                self._id(machine, "Monitoring", tool, "LastAlarm", name),
                ua.QualifiedName(name, self.ns), *_variant(name, value))
        self._tools[(machine, tool)] = entry
        return entry

    async def _cnc(self, status: dict[str, Any]) -> None:
        from asyncua import ua

        machine = str(status["machine"])
        known = await self._machine(machine)
        if "cnc" not in known:
            node = await known["node"].add_object(self._id(machine, "CncConnection"),
                                                  ua.QualifiedName("CncConnection", self.ns))
            known["cnc"] = {name: await node.add_variable(
                self._id(machine, "CncConnection", name), ua.QualifiedName(name, self.ns), "")
                for name in _CNC_VARIABLES}
        for name, key in _CNC_VARIABLES.items():
            value = status.get(key)
            await known["cnc"][name].write_value(ua.Variant("" if value is None else str(value),
                                                            ua.VariantType.String))

    async def _publish(self, entry: _Tool) -> None:
        for nodes, values in ((entry.nodes, entry.values), (entry.alarm_nodes, entry.last_alarm)):
            for name, node in nodes.items():
                await node.write_value(*_variant(name, values[name]))

    async def _alert(self, machine: str, tool: str, event: dict[str, Any] | None,
                     active: bool) -> None:
        from asyncua import ua

        gen = (await self._machine(machine))["alert"]
        e = gen.event
        kind = "WEAR" if event is not None and event["type"] == "wear_alarm" else "CHART"
        e.ErrorCode = f"TOOLWATCH_{kind}_ALARM"
        e.Severity = ALARM_SEVERITY
        e.SourceName = f"{machine}/{tool}"
        e.ConditionName = f"{machine}/{tool}"
        e.Retain = active
        e.ActiveState = ua.LocalizedText("Active" if active else "Inactive")
        setattr(e, "ActiveState/Id", active)
        e.AckedState = ua.LocalizedText("Unacknowledged" if active else "Acknowledged")
        setattr(e, "AckedState/Id", not active)
        if event is not None:
            what = "wear estimate" if kind == "WEAR" else "T²"
            message = (f"tool {tool} ({event['operation']}) on {machine}: alarm, {what} above "
                       f"the limit, run {event.get('run')} at segment {event['segment_id']}")
        else:
            message = f"tool {tool} on {machine}: alarm no longer active"
        await gen.trigger(message=message)

    async def _message(self, machine: str, tool: str, identifier: str, text: str) -> None:
        gen = (await self._machine(machine))["message"]
        gen.event.Identifier = identifier
        gen.event.Severity = MESSAGE_SEVERITY
        gen.event.SourceName = f"{machine}/{tool}"
        await gen.trigger(message=text)

    def _id(self, *path: str) -> Any:
        from asyncua import ua

        return ua.NodeId(ua.String("/".join(path)), ua.Int16(self.ns))


def _enter_life(entry: _Tool, life: int) -> None:
    """A newer life of the tool: no chart point yet (its last alarm stays)."""
    if life > entry.values["Life"]:
        entry.values.update(Life=life, Statistic=math.nan, Limit=math.nan, Run=0,
                            Above=False, Alarm=False, Seq=0, SegmentId="", LastUpdate=None)


def _life_values(tool: str, operation: str | None, life: int, phase: str) -> dict[str, Any]:
    return {"Name": tool, "Operation": operation or "", "Life": life, "Phase": phase}


def _point_values(seg: dict[str, Any]) -> dict[str, Any]:
    return {
        "Phase": seg["phase"],
        "Statistic": _double(seg.get("statistic")), "Limit": _double(seg.get("limit")),
        "Run": int(seg.get("run") or 0), "Above": bool(seg.get("above")),
        "Alarm": bool(seg.get("alarm")), "Seq": int(seg["seq"]),
        "SegmentId": str(seg["segment_id"]), "LastUpdate": _time(seg.get("time")),
    }


def _state_values(status: dict[str, Any]) -> dict[str, Any]:
    state = str(status["state"])
    return {"Life": int(status["life"]), "Phase": str(status["phase"]), "State": state,
            "StateCode": STATE_CODES.get(state, -1),
            "OpenAlarms": int(status.get("open_alarms") or 0)}


def _alarm_values(alarm: dict[str, Any]) -> dict[str, Any]:
    return {"Time": _time(alarm.get("time")), "SegmentId": str(alarm["segment_id"]),
            "Operation": str(alarm.get("operation") or ""), "Life": int(alarm["life"]),
            "Statistic": _double(alarm.get("statistic")), "Limit": _double(alarm.get("limit")),
            "Run": int(alarm.get("run") or 0)}


def _double(value: Any) -> float:
    return math.nan if value is None else float(value)


def _time(value: Any) -> datetime | None:
    return None if value is None else datetime.fromtimestamp(float(value), tz=UTC)


_TYPES = {"StateCode": "Int32", "Run": "Int32", "Life": "Int64", "Seq": "Int64",
          "Statistic": "Double", "Limit": "Double", "Above": "Boolean", "Alarm": "Boolean",
          "OpenAlarms": "Int32", "LastUpdate": "DateTime", "Time": "DateTime"}


def _variant(name: str, value: Any) -> tuple[Any, Any]:
    """A node's value and its OPC UA type (a time not yet known is a null DateTime)."""
    from asyncua import ua

    vtype = getattr(ua.VariantType, _TYPES.get(name, "String"))
    if vtype == ua.VariantType.DateTime and value is None:
        return ua.Variant(None, vtype), vtype
    return ua.Variant(value, vtype), vtype
