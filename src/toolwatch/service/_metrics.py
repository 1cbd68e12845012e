"""Operations metrics of one service process in the Prometheus text format (``/metrics``).

Each :func:`~toolwatch.service.create_app` has its own registry (prometheus-client's
:class:`~prometheus_client.CollectorRegistry`), so several apps in one process (tests)
do not share counts; replicas each expose their own, to be summed by Prometheus.

Metrics
-------
toolwatch_http_requests_total            -- requests by method, route template and status
toolwatch_http_request_duration_seconds  -- request latency histogram by method and route
toolwatch_errors_total                   -- error answers by status (4xx: client, 5xx: server)
toolwatch_unhandled_exceptions_total     -- exceptions no handler knew (answered 500)
toolwatch_posts_total                    -- scored posts by machine, kind, phase, duplicate
toolwatch_segment_latency_seconds        -- request in to commit of scored posts (the
                                            answer's ``latency_ms``)
toolwatch_alarms_total                   -- alarm onsets this process raised, by machine
                                            and kind (chart, wear)
toolwatch_queue_depth                    -- posts received and not yet answered
toolwatch_requests_in_progress           -- all requests being handled
toolwatch_event_stream_clients           -- connected live-event viewers
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
)

#: Latency buckets (s): a post takes tens of milliseconds, a teach-in fit up to seconds.
BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)

#: Routes whose requests count towards the queue depth (a DAQ's posts).
POST_ROUTES = ("/segments", "/features")


class ServiceMetrics:
    """The metrics of one service app.

    Parameters
    ----------
    subscribers : callable, optional
        Returns the number of connected live-event viewers at scrape time.
    """

    content_type = CONTENT_TYPE_LATEST

    def __init__(self, subscribers: Callable[[], int] | None = None) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        r = self.registry
        self.requests = Counter("toolwatch_http_requests", "HTTP requests answered",
                                ("method", "route", "status"), registry=r)
        self.duration = Histogram("toolwatch_http_request_duration_seconds",
                                  "HTTP request latency, request in to answer sent",
                                  ("method", "route"), buckets=BUCKETS, registry=r)
        self.errors = Counter("toolwatch_errors", "Error answers (4xx client, 5xx server)",
                              ("status",), registry=r)
        self.unhandled = Counter("toolwatch_unhandled_exceptions",
                                 "Exceptions no handler knew, answered 500", registry=r)
        self.posts = Counter("toolwatch_posts", "Scored segment and feature posts",
                             ("machine", "kind", "phase", "duplicate"), registry=r)
        self.segment_latency = Histogram(
            "toolwatch_segment_latency_seconds",
            "Scored posts: request in to the commit of the result", ("kind",),
            buckets=BUCKETS, registry=r)
        self.alarms = Counter("toolwatch_alarms", "Alarm onsets raised by this process",
                              ("machine", "kind"), registry=r)
        self.queue = Gauge("toolwatch_queue_depth",
                           "Segment and feature posts received and not yet answered",
                           registry=r)
        self.in_progress = Gauge("toolwatch_requests_in_progress",
                                 "HTTP requests being handled", registry=r)
        clients = Gauge("toolwatch_event_stream_clients", "Connected live-event viewers",
                        registry=r)
        if subscribers is not None:
            clients.set_function(lambda: float(subscribers()))

    def observe_request(self, method: str, route: str, status: int, seconds: float) -> None:
        """Count one answered request."""
        self.requests.labels(method, route, str(status)).inc()
        self.duration.labels(method, route).observe(seconds)
        if status >= 400:
            self.errors.labels(str(status)).inc()

    def observe_post(self, machine: str, kind: str, result: dict[str, Any]) -> None:
        """Count one scored post from its answer (``SegmentResult.to_dict()``)."""
        self.posts.labels(machine, kind, str(result.get("phase")),
                          str(bool(result.get("duplicate"))).lower()).inc()
        latency = result.get("latency_ms")
        if isinstance(latency, int | float) and not result.get("duplicate"):
            self.segment_latency.labels(kind).observe(float(latency) / 1000.0)

    def __call__(self, event: dict[str, Any]) -> None:
        """An engine listener: counts the alarm onsets among the engine's events."""
        if event.get("type") == "alarm":
            self.alarms.labels(str(event.get("machine")), "chart").inc()
        elif event.get("type") == "wear_alarm":
            self.alarms.labels(str(event.get("machine")), "wear").inc()

    def close(self) -> None:
        """Nothing to release (the interface of the engine's outputs)."""

    def render(self) -> bytes:
        """The Prometheus text exposition of every metric."""
        return bytes(generate_latest(self.registry))
