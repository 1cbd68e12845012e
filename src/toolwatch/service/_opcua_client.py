"""An OPC UA client that follows a CNC's active tool and programme and drives tool changes.

The CNC's own OPC UA server (any vendor's; OPC 40501-1 calls the programme
``Production/ActiveProgram/Name`` and a tool's number in the controller
``ControlIdentifier1``) is read at configurable node ids, by subscription (default) or by
polling. What the client does with what it reads:

* the **context** of the machine — the active tool and the operation (the programme name,
  or what ``operations`` maps it to) — is :attr:`CncClient.context`, for the service to
  file segments posted without a tool or operation under;
* a **tool change** — the active tool number changes (or, with ``identity_node``, the
  physical tool behind a number changes: a replaced tool, another sister tool) — calls
  :meth:`MonitoringEngine.tool_change` for the incoming tool: its current lives are
  retired and its next segment starts a new life (teach-in when the operation is
  configured).

Connection handling: an unreachable or lost endpoint is retried with exponential back-off
(``retry_initial`` doubling up to ``retry_max`` seconds) while :meth:`CncClient.status`
says ``"disconnected"``, with the error and the next try. Nothing is lost: tool changes
wait in order in a queue until the engine has taken them (a failing database is retried
the same way), and after a reconnection the values are read again and compared with the
last ones seen, so a change made while the endpoint was unreachable is applied then.
Changes undone before the reconnection (T1 -> T2 -> T1 while disconnected) are invisible
without ``identity_node``; with it, the replacement of T1 is still seen.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from toolwatch._errors import ToolwatchError

logger = logging.getLogger(__name__)

#: Tool numbers that mean "no tool in the spindle".
EMPTY_TOOLS = ("", "0", "None")


#: asyncua's loggers whose records on a lost connection (or a busy port) carry a traceback.
_ASYNCUA_LOGGERS = ("asyncua.client.ua_session", "asyncua.client.ua_session.UaSession",
                    "asyncua.client.client", "asyncua.client.ua_client.UaClient",
                    "asyncua.client.ua_client.UASocketProtocol", "asyncua.common.subscription",
                    "asyncua.server.server", "asyncua.server.binary_server_asyncio")


class _OneLine(logging.Filter):
    """Fold a record's traceback into its message: a lost CNC is one log line."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.exc_info and record.exc_info[1] is not None:
            exc = record.exc_info[1]
            record.msg = f"{record.getMessage()}: {type(exc).__name__}: {exc}"
            record.args = None
            record.exc_info = None
            record.exc_text = None
        return True


_ONE_LINE = _OneLine()


def one_line_asyncua_logs() -> None:
    """Log asyncua's failures (a CNC unreachable or lost, a port in use) without
    tracebacks, one line each."""
    for name in _ASYNCUA_LOGGERS:
        log = logging.getLogger(name)
        if _ONE_LINE not in log.filters:
            log.addFilter(_ONE_LINE)


@dataclass(frozen=True)
class CncContext:
    """What the CNC is doing: the active tool and operation (None until read)."""

    tool: str | None
    operation: str | None
    program: str | None
    since: float | None


class CncClient:
    """Read the active tool and programme from a CNC's OPC UA server; drive tool changes.

    Parameters
    ----------
    engine : MonitoringEngine
        Receives the tool changes (:meth:`MonitoringEngine.tool_change`).
    url : str
        The CNC's endpoint, ``opc.tcp://host:port[/path]``.
    machine : str
        toolwatch's name of the machine (a token must have been issued for it).
    tool_node : str
        Node id of the active tool number (e.g. ``"ns=2;s=Channel1.ActiveTool"``).
    program_node : str, optional
        Node id of the active programme's name; without it the operation is
        ``default_operation``.
    identity_node : str, optional
        Node id of the identity of the physical tool in the spindle (serial number,
        sister-tool number, a tool-life counter that resets on replacement). Given, a
        new life starts only when the identity seen with a tool number differs from the
        last one seen with it; without it, every change of the active tool number starts
        a new life of the incoming tool.
    operations : mapping, optional
        Programme name -> toolwatch operation; programmes not in it keep their name.
    default_operation : str
        The operation when no programme node is read or the programme name is empty.
    tool_format : str
        How a tool number becomes toolwatch's tool name (``"T{}"``: 5 -> ``"T5"``).
    mode : {"subscribe", "poll"}
        Data-change subscription (``interval`` its publishing interval) or reads every
        ``interval`` seconds.
    interval : float
        Seconds, see ``mode``.
    retry_initial, retry_max : float
        First wait after a failure, and the longest (the wait doubles up to it).
    timeout : float
        Seconds per OPC UA request; also how soon a silent server is found lost.
    settle : float
        With ``mode="subscribe"``, seconds to wait after a data change for the other
        nodes' changes of the same tool change (the CNC may write the tool number and
        the identity separately) before the context is evaluated.
    on_status : callable, optional
        Called with :meth:`status` whenever the connection state or context changes.
    """

    def __init__(
        self,
        engine: Any,
        url: str,
        machine: str,
        tool_node: str,
        program_node: str | None = None,
        identity_node: str | None = None,
        operations: Mapping[str, str] | None = None,
        default_operation: str = "default",
        tool_format: str = "{}",
        mode: str = "subscribe",
        interval: float = 0.5,
        retry_initial: float = 1.0,
        retry_max: float = 60.0,
        timeout: float = 4.0,
        settle: float = 0.2,
        on_status: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        from asyncua import ua

        if not url.startswith("opc.tcp://"):
            raise ToolwatchError(f"the CNC's OPC UA endpoint must be an opc.tcp:// URL, got "
                                 f"{url!r}")
        if mode not in ("subscribe", "poll"):
            raise ToolwatchError(f"mode must be 'subscribe' or 'poll', got {mode!r}")
        for name, value in (("interval", interval), ("retry_initial", retry_initial),
                            ("timeout", timeout)):
            if not value > 0:
                raise ToolwatchError(f"{name} must be a positive number of seconds, got {value}")
        if retry_max < retry_initial:
            raise ToolwatchError(f"retry_max ({retry_max}) must be at least retry_initial "
                                 f"({retry_initial})")
        if "{}" not in tool_format:
            raise ToolwatchError(f"tool_format must contain '{{}}' for the tool number, got "
                                 f"{tool_format!r}")
        self._nodes: dict[str, Any] = {}
        for key, node in (("tool", tool_node), ("program", program_node),
                          ("identity", identity_node)):
            if node is None:
                continue
            try:
                self._nodes[key] = ua.NodeId.from_string(node)
            except (ValueError, ua.UaStringParsingError) as exc:
                raise ToolwatchError(f"{key}_node {node!r} is not an OPC UA node id "
                                     "(e.g. 'ns=2;s=Channel1.ActiveTool', 'ns=3;i=1001')"
                                     ) from exc
        self.engine = engine
        self.url = url
        self.machine = machine
        self.operations = dict(operations or {})
        self.default_operation = default_operation
        self.tool_format = tool_format
        self.mode = mode
        self.interval = interval
        self.retry_initial = retry_initial
        self.retry_max = retry_max
        self.timeout = timeout
        self.settle = settle
        self.on_status = on_status
        self._state = "stopped"
        self._since = time.time()
        self._error: str | None = None
        self._retry_at: float | None = None
        self._attempts = 0
        self._context = CncContext(None, None, None, None)
        self._values: dict[str, Any] = {}
        self._identities: dict[str, str] = {}
        self._last_tool: str | None = None
        self._settle_handle: asyncio.TimerHandle | None = None
        self._applied = 0
        self._waiting = 0  # tool changes read, not yet taken by the engine
        self._task: asyncio.Task[None] | None = None
        self._worker: asyncio.Task[None] | None = None
        self._stopping = asyncio.Event()
        self._pending: asyncio.Queue[str] | None = None

    # ------------------------------------------------------------------ public
    @property
    def context(self) -> CncContext:
        """The active tool and operation as last read from the CNC."""
        return self._context

    @property
    def state(self) -> str:
        """``"connecting"``, ``"connected"``, ``"disconnected"`` or ``"stopped"``."""
        return self._state

    def status(self) -> dict[str, Any]:
        """The connection state, last error, next retry and context, for the service."""
        ctx = self._context
        return {
            "machine": self.machine, "endpoint": self.url, "state": self._state,
            "since": self._since, "error": self._error,
            "retry_in_s": None if self._retry_at is None
            else max(0.0, self._retry_at - time.time()),
            "attempts": self._attempts, "tool": ctx.tool, "operation": ctx.operation,
            "program": ctx.program,
            "pending_tool_changes": self._waiting,
            "tool_changes": self._applied,
        }

    async def start(self) -> None:
        """Start connecting in the background (returns at once, also when unreachable)."""
        if self._task is not None:
            return
        one_line_asyncua_logs()
        self._stopping = asyncio.Event()
        self._pending = asyncio.Queue()
        self._set_state("connecting")
        self._worker = asyncio.create_task(self._apply_changes(), name=f"cnc {self.url} changes")
        self._task = asyncio.create_task(self._run(), name=f"cnc {self.url}")

    async def stop(self, timeout: float = 10.0) -> None:
        """Disconnect; tool changes already read are handed to the engine first."""
        if self._task is None:
            return
        self._stopping.set()
        await self._task
        self._task = None
        if self._worker is not None and self._pending is not None:
            try:
                await asyncio.wait_for(self._pending.join(), timeout)
            except TimeoutError:
                logger.error("CNC %s: %d tool changes not handed to the engine at stop",
                             self.url, self._waiting)
            self._worker.cancel()
            try:
                await self._worker
            except asyncio.CancelledError:
                pass
            self._worker = None
        self._set_state("stopped")

    # ------------------------------------------------------------------ connection loop
    async def _run(self) -> None:
        delay = self.retry_initial
        while not self._stopping.is_set():
            self._attempts += 1
            try:
                await self._session()
                delay = self.retry_initial  # a session that ran resets the back-off
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # unreachable, refused, lost, bad node: retry
                self._error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                if self._state == "connected":
                    delay = self.retry_initial  # lost after a session ran: start again
                logger.warning("CNC %s: %s; retrying in %.1f s", self.url, self._error, delay)
            if self._stopping.is_set():
                return
            self._retry_at = time.time() + delay
            if self._state == "disconnected":
                self._notify()  # one status per failed try: the error and the next wait
            else:
                self._set_state("disconnected")
            try:
                await asyncio.wait_for(self._stopping.wait(), delay)
            except TimeoutError:
                pass
            self._retry_at = None
            delay = min(2.0 * delay, self.retry_max)

    async def _session(self) -> None:
        """One connection: read, then follow changes until it is lost or stopped."""
        from asyncua import Client

        client = Client(self.url, timeout=self.timeout,
                        watchdog_intervall=min(self.timeout, 1.0))
        client.session_timeout = 600_000  # what servers grant by default (asyncua's: 10 min)
        lost = asyncio.Event()

        async def on_lost(exc: Exception) -> None:
            self._error = f"connection lost: {exc}"
            lost.set()

        client.connection_lost_callback = on_lost
        await client.connect()
        try:
            nodes = {key: client.get_node(nid) for key, nid in self._nodes.items()}
            await self._read(client, nodes)  # fails here on a wrong node id: retried
            self._error = None
            self._set_state("connected")
            if self.mode == "subscribe":
                handler = _Handler(self, {node.nodeid: key for key, node in nodes.items()})
                sub = await client.create_subscription(1000.0 * self.interval, handler)
                await sub.subscribe_data_change(list(nodes.values()))
                stop = asyncio.create_task(self._stopping.wait())
                gone = asyncio.create_task(lost.wait())
                failed = asyncio.create_task(handler.failed.wait())
                await asyncio.wait({stop, gone, failed}, return_when=asyncio.FIRST_COMPLETED)
                for task in (stop, gone, failed):
                    task.cancel()
                if lost.is_set() or handler.failed.is_set():
                    raise ConnectionError(self._error or "subscription failed")
            else:
                while not self._stopping.is_set():
                    try:
                        await asyncio.wait_for(self._stopping.wait(), self.interval)
                    except TimeoutError:
                        await self._read(client, nodes)
        finally:
            if self._settle_handle is not None:
                self._settle_handle.cancel()
            try:
                await asyncio.wait_for(client.disconnect(), self.timeout)
            except Exception:  # the server is gone: nothing to close
                logger.debug("CNC %s: disconnect failed", self.url, exc_info=True)

    async def _read(self, client: Any, nodes: dict[str, Any]) -> None:
        """Read every node in one request (one consistent picture), then evaluate."""
        keys = list(nodes)
        values = await client.read_values([nodes[k] for k in keys])
        self._values.update(zip(keys, values, strict=True))
        self._observe()

    def _changed(self) -> None:
        """A data change: evaluate once the values of one change have all arrived."""
        if self._settle_handle is not None:
            self._settle_handle.cancel()
        self._settle_handle = asyncio.get_running_loop().call_later(self.settle, self._observe)

    # ------------------------------------------------------------------ what was read
    def _observe(self) -> None:
        """Update the context from the values read; queue a tool change if one happened."""
        raw_tool = self._values.get("tool")
        if isinstance(raw_tool, float) and raw_tool.is_integer():
            raw_tool = int(raw_tool)  # a tool number sent as a Double
        tool = None if raw_tool is None or str(raw_tool) in EMPTY_TOOLS \
            else self.tool_format.format(raw_tool)
        program = self._values.get("program")
        program = None if program is None else str(program)
        operation = self.operations.get(program, program) if program else None
        operation = operation or self.default_operation
        previous = self._context
        changed = False
        if tool is not None:
            if "identity" in self._nodes:
                identity = str(self._values.get("identity"))
                seen = self._identities.get(tool)
                self._identities[tool] = identity
                changed = seen is not None and seen != identity
            else:
                changed = self._last_tool is not None and tool != self._last_tool
            self._last_tool = tool
        if changed and tool is not None:
            assert self._pending is not None
            self._pending.put_nowait(tool)
            self._waiting += 1
            logger.info("CNC %s: tool change on %s to %s", self.url, self.machine, tool)
        if (tool, operation, program) != (previous.tool, previous.operation, previous.program) \
                or previous.since is None:
            self._context = CncContext(tool, operation, program, time.time())
            self._notify()

    async def _apply_changes(self) -> None:
        """Hand queued tool changes to the engine in order, retrying until taken."""
        assert self._pending is not None
        while True:
            tool = await self._pending.get()
            delay = self.retry_initial
            while True:
                try:
                    retired = await asyncio.to_thread(self.engine.tool_change, self.machine, tool)
                    break
                except Exception as exc:  # database away, machine not yet registered
                    self._error = f"tool change to {tool} not taken by toolwatch: {exc}"
                    logger.warning("CNC %s: %s; retrying in %.1f s", self.url, self._error,
                                   delay)
                    self._notify()
                    await asyncio.sleep(delay)
                    delay = min(2.0 * delay, self.retry_max)
            self._applied += 1
            self._waiting -= 1
            logger.info("CNC %s: tool change to %s on %s taken (lives retired: %s)",
                        self.url, tool, self.machine, retired or "none")
            self._pending.task_done()
            self._notify()

    def _set_state(self, state: str) -> None:
        if state != self._state:
            self._state = state
            self._since = time.time()
            self._notify()

    def _notify(self) -> None:
        if self.on_status is not None:
            try:
                self.on_status(self.status())
            except Exception:  # a failing display must not stop the client
                logger.exception("CNC %s: on_status failed", self.url)


class _Handler:
    """asyncua data-change handler: store the value and re-evaluate the context."""

    def __init__(self, client: CncClient, keys: dict[Any, str]) -> None:
        self.client = client
        self.keys = keys
        self.failed = asyncio.Event()

    def datachange_notification(self, node: Any, val: Any, data: Any) -> None:
        key = self.keys.get(node.nodeid)
        if key is None:
            return
        self.client._values[key] = val
        self.client._changed()

    def status_change_notification(self, status: Any) -> None:
        self.client._error = f"subscription status {status}"
        self.failed.set()
