"""Outputs a controller or MES can act on: webhook, MQTT, and the live event stream.

Webhook and MQTT outputs are listeners of :class:`~toolwatch.service.MonitoringEngine`
events, called after the segment's transaction committed, in the replica that scored the
segment (so once per segment however many replicas share the database). They hand the
event to a background thread, so a slow or absent receiver never delays scoring.

The live stream (Server-Sent Events) is fed from the database instead
(:class:`EventFeed`): every replica polls the shared database for new results, alarm
onsets, life changes and wear entries, so a viewer connected to any replica sees the
events of all of them.

MQTT topics (``prefix`` default ``toolwatch``), payloads UTF-8 JSON::

    {prefix}/{machine}/{tool}/{operation}/state       retained, QoS 1: the latest result
    {prefix}/{machine}/{tool}/{operation}/alarm       QoS 1: an onset of the chart's alarm
    {prefix}/{machine}/{tool}/{operation}/wear_alarm  QoS 1: an onset of the wear alarm

The payloads are described by JSON Schema files shipped with the package
(``toolwatch/service/schemas/mqtt-state.schema.json`` for ``state``,
``mqtt-alarm.schema.json`` for ``alarm`` and ``wear_alarm``; :func:`mqtt_schema` loads
them), documented in docs/protocols.md.
"""

from __future__ import annotations

import asyncio
import json
import logging
import queue
import threading
from importlib import resources
from typing import Any

from sqlalchemy import Select, func, or_, select

from toolwatch._errors import ToolwatchError
from toolwatch.service._storage import (
    Storage,
    alarms,
    lives,
    machines,
    segments,
    wear,
    wear_alarms,
    wear_estimates,
)
from toolwatch.service._wear import stored_wear, wear_columns

logger = logging.getLogger(__name__)

_STOP = object()

#: The JSON Schema file of each MQTT topic kind (the last level of the topic).
MQTT_SCHEMAS = {"state": "mqtt-state.schema.json", "alarm": "mqtt-alarm.schema.json",
                "wear_alarm": "mqtt-alarm.schema.json"}


def mqtt_schema(topic: str) -> dict[str, Any]:
    """The JSON Schema of the payloads published on an MQTT topic.

    Parameters
    ----------
    topic : str
        A full topic (``toolwatch/M1/T1/op/alarm``) or its last level (``"state"``,
        ``"alarm"``, ``"wear_alarm"``).

    Returns
    -------
    dict
        The schema (JSON Schema draft 2020-12).
    """
    kind = topic.rstrip("/").rsplit("/", 1)[-1]
    if kind not in MQTT_SCHEMAS:
        raise ToolwatchError(f"toolwatch publishes no MQTT topic ending in {kind!r}; the "
                             f"topics end in {', '.join(MQTT_SCHEMAS)}")
    text = resources.files("toolwatch.service").joinpath("schemas", MQTT_SCHEMAS[kind])
    return dict(json.loads(text.read_text(encoding="utf-8")))


class _Worker:
    """A daemon thread draining a bounded queue of events."""

    def __init__(self, name: str, maxsize: int = 10000) -> None:
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=maxsize)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def __call__(self, event: dict[str, Any]) -> None:
        if not self.wants(event):
            return
        try:
            self._queue.put_nowait(event)
        except queue.Full:
            logger.error("%s: queue full, dropped a %s event", self._thread.name,
                         event.get("type"))

    def wants(self, event: dict[str, Any]) -> bool:
        return True

    def handle(self, event: dict[str, Any]) -> None:
        raise NotImplementedError

    def _run(self) -> None:
        while True:
            event = self._queue.get()
            if event is _STOP:
                return
            try:
                self.handle(event)
            except Exception:  # a receiver's failure is logged, never raised into scoring
                logger.exception("%s failed on a %s event", self._thread.name, event.get("type"))

    def close(self, timeout: float = 5.0) -> None:
        """Send what is queued, then stop the thread."""
        self._queue.put(_STOP)
        self._thread.join(timeout)


class WebhookNotifier(_Worker):
    """POST each alarm onset as JSON to ``url``: the chart's (``"type": "alarm"``) and the
    wear estimate's (``"type": "wear_alarm"``).

    Parameters
    ----------
    url : str
        Receiver URL.
    retries : int
        Further tries after a failed POST (connection error or 5xx), 1 s apart.
    timeout : float
        Seconds per POST.
    """

    def __init__(self, url: str, retries: int = 3, timeout: float = 5.0) -> None:
        import httpx

        self.url = url
        self.retries = retries
        self._client = httpx.Client(timeout=timeout)
        self._stop = threading.Event()
        super().__init__(name=f"webhook {url}")

    def wants(self, event: dict[str, Any]) -> bool:
        return event.get("type") in ("alarm", "wear_alarm")

    def handle(self, event: dict[str, Any]) -> None:
        import httpx

        for attempt in range(self.retries + 1):
            try:
                response = self._client.post(self.url, json=event)
                if response.status_code < 500:
                    if response.status_code >= 400:
                        logger.error("webhook %s refused the alarm: HTTP %d", self.url,
                                     response.status_code)
                    return
            except httpx.HTTPError as exc:
                logger.warning("webhook %s: %s (try %d)", self.url, exc, attempt + 1)
            if self._stop.wait(1.0):
                return
        logger.error("webhook %s: alarm not delivered after %d tries", self.url,
                     self.retries + 1)

    def close(self, timeout: float = 5.0) -> None:
        super().close(timeout)
        self._stop.set()
        self._client.close()


class MqttNotifier(_Worker):
    """Publish every result as the tool's retained state, and alarm onsets as events
    (``.../alarm`` for the chart's, ``.../wear_alarm`` for the wear estimate's); the
    payloads follow the schemas of :func:`mqtt_schema`.

    Parameters
    ----------
    host, port : str, int
        The broker (e.g. Mosquitto).
    prefix : str
        Topic prefix.
    client_id : str, optional
        MQTT client id.
    """

    def __init__(self, host: str, port: int = 1883, prefix: str = "toolwatch",
                 client_id: str | None = None) -> None:
        import paho.mqtt.client as mqtt

        self.prefix = prefix.rstrip("/")
        self._client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2,
                                   client_id=client_id or "")
        self._client.connect_async(host, port)
        self._client.loop_start()
        super().__init__(name=f"mqtt {host}:{port}")

    def wants(self, event: dict[str, Any]) -> bool:
        return event.get("type") in ("segment", "alarm", "wear_alarm")

    def topic(self, event: dict[str, Any], kind: str) -> str:
        return f"{self.prefix}/{event['machine']}/{event['tool']}/{event['operation']}/{kind}"

    def handle(self, event: dict[str, Any]) -> None:
        payload = json.dumps(event)
        if event["type"] == "segment":
            info = self._client.publish(self.topic(event, "state"), payload, qos=1, retain=True)
        else:
            info = self._client.publish(self.topic(event, str(event["type"])), payload, qos=1)
        info.wait_for_publish(timeout=10)

    def close(self, timeout: float = 5.0) -> None:
        super().close(timeout)
        self._client.disconnect()
        self._client.loop_stop()


class EventHub:
    """Fan events out to the live streams (Server-Sent Events) of this service process."""

    @property
    def n_subscribers(self) -> int:
        """Number of connected viewers."""
        with self._lock:
            return len(self._subscribers)

    def __init__(self, maxsize: int = 1000) -> None:
        self._subscribers: set[tuple[asyncio.AbstractEventLoop, asyncio.Queue[Any]]] = set()
        self._lock = threading.Lock()
        self._maxsize = maxsize

    def subscribe(self) -> tuple[asyncio.AbstractEventLoop, asyncio.Queue[Any]]:
        """A queue receiving every later event; call from the event loop."""
        q: asyncio.Queue[Any] = asyncio.Queue(maxsize=self._maxsize)
        item = (asyncio.get_running_loop(), q)
        with self._lock:
            self._subscribers.add(item)
        return item

    def unsubscribe(self, item: tuple[asyncio.AbstractEventLoop, asyncio.Queue[Any]]) -> None:
        with self._lock:
            self._subscribers.discard(item)

    def __call__(self, event: dict[str, Any]) -> None:
        with self._lock:
            subscribers = list(self._subscribers)
        for loop, q in subscribers:
            try:
                loop.call_soon_threadsafe(_offer, q, event)
            except RuntimeError:  # the viewer's loop closed; it unsubscribes on its own
                continue


def _offer(q: asyncio.Queue[Any], event: dict[str, Any]) -> None:
    try:
        q.put_nowait(event)
    except asyncio.QueueFull:  # a stalled viewer loses events, not the service
        pass


_SEGMENT_KEYS = ("segment_id", "seq", "time", "phase", "statistic", "limit", "above", "run",
                 "alarm", "latency_ms")


class EventFeed:
    """New rows of the shared database as live-stream events, whichever replica wrote them.

    Each :meth:`poll` returns the events committed since the last one: ``segment`` (one
    per scored segment, the fields of the service's answer), ``alarm`` (an alarm onset),
    ``wear_alarm`` (an onset of the alarm on the wear estimate), ``life`` (a life
    started, trained, or retired) and ``wear`` (a VB entry).

    Parameters
    ----------
    storage : Storage
        The database the replicas share.
    margin : int
        How far below the newest id seen a missing id is still waited for. On PostgreSQL
        transactions of different machines can commit out of id order: an id skipped by
        a poll is a *hole*, read again by the next polls until it appears (reported
        once) or falls ``margin`` ids behind (a rolled-back insert). On SQLite writes are
        serialised, so ids commit in order and holes are rare. Each poll reads only new
        rows and holes.
    batch : int
        Most rows of one table read per poll; the rest come with the next polls.
    """

    def __init__(self, storage: Storage, margin: int = 256, batch: int = 2000) -> None:
        self.storage = storage
        self.margin = margin
        self.batch = batch
        self._top: dict[str, int] = {}
        self._holes: dict[str, set[int]] = {}
        self._phases: dict[int, str] = {}
        self._newest_life = 0
        with storage.read() as conn:
            for name, table in (("segments", segments), ("alarms", alarms), ("wear", wear),
                                ("wear_alarms", wear_alarms)):
                top = int(conn.execute(select(func.max(table.c.id))).scalar() or 0)
                self._top[name] = top
                self._holes[name] = set()
            self._newest_life = int(conn.execute(select(func.max(lives.c.id))).scalar() or 0)
            for row in conn.execute(self._lives_query().where(lives.c.active.is_(True))):
                self._phases[int(row.id)] = str(row.phase)

    def poll(self) -> list[dict[str, Any]]:
        """Events committed since the previous poll, oldest first within each kind."""
        events: list[dict[str, Any]] = []
        with self.storage.read() as conn:
            seg_query = select(machines.c.name.label("machine"), lives.c.tool,
                               lives.c.operation, segments.c.life_id.label("life"),
                               segments.c.id, *(segments.c[k] for k in _SEGMENT_KEYS),
                               *wear_columns()) \
                .join(lives, lives.c.id == segments.c.life_id) \
                .join(machines, machines.c.id == segments.c.machine_id) \
                .outerjoin(wear_estimates, wear_estimates.c.segment_row == segments.c.id)
            for row in self._fresh(conn, "segments", seg_query, segments.c.id):
                events.append({"type": "segment", **_segment_event(row)})
            alarm_query = select(machines.c.name.label("machine"), lives.c.tool,
                                 lives.c.operation, alarms.c.life_id.label("life"),
                                 alarms.c.id, *(segments.c[k] for k in _SEGMENT_KEYS)) \
                .join(segments, segments.c.id == alarms.c.segment_row) \
                .join(lives, lives.c.id == alarms.c.life_id) \
                .join(machines, machines.c.id == alarms.c.machine_id)
            for row in self._fresh(conn, "alarms", alarm_query, alarms.c.id):
                events.append({"type": "alarm", **_segment_event(row)})
            wear_alarm_query = select(machines.c.name.label("machine"), lives.c.tool,
                                      lives.c.operation, wear_alarms.c.life_id.label("life"),
                                      wear_alarms.c.id, *(segments.c[k] for k in _SEGMENT_KEYS),
                                      *wear_columns()) \
                .join(segments, segments.c.id == wear_alarms.c.segment_row) \
                .join(wear_estimates, wear_estimates.c.segment_row == segments.c.id) \
                .join(lives, lives.c.id == wear_alarms.c.life_id) \
                .join(machines, machines.c.id == wear_alarms.c.machine_id)
            for row in self._fresh(conn, "wear_alarms", wear_alarm_query, wear_alarms.c.id):
                events.append({"type": "wear_alarm", **_segment_event(row)})
            wear_query = select(wear.c.id, machines.c.name.label("machine"), wear.c.tool,
                                wear.c.vb_um, wear.c.time) \
                .join(machines, machines.c.id == wear.c.machine_id)
            for row in self._fresh(conn, "wear", wear_query, wear.c.id):
                events.append({"type": "wear", "machine": row.machine, "tool": row.tool,
                               "vb_um": row.vb_um, "time": row.time})
            changed = conn.execute(self._lives_query().where(or_(
                lives.c.active.is_(True), lives.c.id > self._newest_life - self.margin,
                lives.c.id.in_(list(self._phases))))).all()
            for row in changed:
                life_id = int(row.id)
                known = self._phases.get(life_id)
                new = life_id > self._newest_life
                if known != row.phase and (known is not None or new or row.active):
                    events.append({"type": "life", "machine": row.machine, "tool": row.tool,
                                   "operation": row.operation, "life": life_id,
                                   "phase": row.phase})
                self._phases[life_id] = str(row.phase)
                self._newest_life = max(self._newest_life, life_id)
            # a retired life does not change again: stop looking at it
            self._phases = {k: v for k, v in self._phases.items() if v != "retired"}
        return events

    @staticmethod
    def _lives_query() -> Select[Any]:
        return select(lives.c.id, lives.c.phase, lives.c.active, lives.c.tool,
                      lives.c.operation, machines.c.name.label("machine")) \
            .join(machines, machines.c.id == lives.c.machine_id)

    def _fresh(self, conn: Any, name: str, query: Select[Any], id_col: Any) -> list[Any]:
        top, holes = self._top[name], self._holes[name]
        where = id_col > top if not holes else or_(id_col > top, id_col.in_(sorted(holes)))
        rows = conn.execute(query.where(where).order_by(id_col).limit(self.batch)).all()
        if not rows:
            return []
        ids = {int(r.id) for r in rows}
        new_top = max(top, max(ids))
        holes = (holes | set(range(top + 1, new_top + 1))) - ids
        self._top[name] = new_top
        self._holes[name] = {i for i in holes if i > new_top - self.margin}
        return rows


def _segment_event(row: Any) -> dict[str, Any]:
    event = {"machine": row.machine, "tool": row.tool, "operation": row.operation,
             "life": int(row.life), **{k: getattr(row, k) for k in _SEGMENT_KEYS},
             "duplicate": False}
    event["alarm"] = bool(event["alarm"])
    if hasattr(row, "wear_um"):
        event.update(stored_wear(row))
    return event
