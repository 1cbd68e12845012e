"""The service's outermost layer (pure ASGI): what every request passes through.

In order, for each HTTP request:

1. **Read access** - with read authentication on, a read of the API, the event stream or
   ``/metrics`` without a known token is answered 401 before routing.
2. **Bodies** - a POST/PUT/PATCH whose body is JSON (or has no content type, which
   FastAPI parses as JSON) is read up to the upload limit (413 beyond) and checked by
   :func:`toolwatch.service._settings.load_json` (nesting depth, finite numbers): 422
   with one line, before FastAPI parses it. Other bodies (segment uploads, multipart
   monitor files) stream through a counter: 413 past the limit, declared or not.
3. **Answer headers** - the security headers (:mod:`toolwatch.service._security`) on
   every answer, and ``Connection: close`` on every error answer (status >= 400), so a
   client never reuses a connection the server is about to drop.
4. **Last resort** - an exception no handler knew becomes one logged line and a JSON 500
   (503 when the database is unreachable, 422 when it refuses a value), never a
   traceback in the server log. A path or query with a NUL character is 400 first.
5. **Accounting** - the request's metrics (:class:`ServiceMetrics`) and one access-log
   line: method, path, redacted query, status, duration, machine, client; never a token.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
from collections.abc import Awaitable, Callable
from typing import Any

from starlette.datastructures import Headers, MutableHeaders
from starlette.exceptions import HTTPException
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from toolwatch._errors import DataError, ToolwatchError
from toolwatch.service._auth import token_scope
from toolwatch.service._logs import ACCESS_LOGGER
from toolwatch.service._metrics import POST_ROUTES, ServiceMetrics
from toolwatch.service._security import (
    bearer,
    headers_for,
    needs_read_token,
    query_token,
    redacted_query,
)
from toolwatch.service._settings import load_json
from toolwatch.service._storage import Storage

logger = logging.getLogger("toolwatch.service")
access_logger = logging.getLogger(ACCESS_LOGGER)

_MACHINE = re.compile(r"^/api/v1/machines/([^/]+)")
#: Routes whose body is not JSON: raw segment uploads and multipart monitor files.
_RAW_BODY = ("/segments", "/monitors")

Responder = Callable[[Scope, Receive, Send], Awaitable[None]]


def _error(status: int, detail: str, headers: dict[str, str] | None = None) -> Responder:
    return JSONResponse({"detail": detail}, status_code=status, headers=headers)


def _is_json_body(scope: Scope) -> bool:
    if scope["method"] not in ("POST", "PUT", "PATCH"):
        return False
    content_type = Headers(scope=scope).get("content-type")
    if content_type is None:
        return not scope["path"].endswith(_RAW_BODY)
    main = content_type.split(";", 1)[0].strip().lower()
    return main == "application/json" or main.endswith("+json")


def _nul_in_target(scope: Scope) -> Responder | None:
    """A 400 answer for a path or query holding a NUL character (PostgreSQL refuses it in
    every text comparison: a read with one was a 500)."""
    query = scope.get("query_string", b"")
    if "\x00" in scope["path"] or b"\x00" in query or b"%00" in query:
        return _error(400, "the request's path or query holds a NUL character; names are "
                           "1-128 printable characters")
    return None


class ServiceMiddleware:
    """Wrap the FastAPI app with the checks and the accounting listed above.

    Parameters
    ----------
    app : ASGI app
        The service's FastAPI application.
    storage : Storage
        The database the tokens are checked against.
    metrics : ServiceMetrics
        Where the request is counted.
    read_auth : bool
        Whether reads need a token.
    max_json_bytes : int
        Largest accepted JSON body.
    access_log : bool
        Whether to write the access-log line of each request.
    """

    def __init__(self, app: ASGIApp, *, storage: Storage, metrics: ServiceMetrics,
                 read_auth: bool, max_json_bytes: int, access_log: bool = True) -> None:
        self.app = app
        self.storage = storage
        self.metrics = metrics
        self.read_auth = read_auth
        self.max_json_bytes = max_json_bytes
        self.access_log = access_log

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        method, path = scope["method"], scope["path"]
        state: dict[str, Any] = {"status": 0, "sent": False}
        extra = headers_for(path)

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in extra.items():
                    if name not in headers:
                        headers[name] = value
                if message["status"] >= 400:
                    headers["connection"] = "close"
                state["status"] = message["status"]
                state["sent"] = True
            await send(message)

        queued = method == "POST" and path.endswith(POST_ROUTES)
        self.metrics.in_progress.inc()
        if queued:
            self.metrics.queue.inc()
        try:
            rejection = _nul_in_target(scope) or await self._admit(scope)
            if rejection is None and _is_json_body(scope):
                receive, rejection = await self._guard_json(scope, receive)
            elif rejection is None and method in ("POST", "PUT", "PATCH"):
                receive, rejection = self._limit_body(scope, receive)
            if rejection is not None:
                await rejection(scope, receive, send_with_headers)
            else:
                await self.app(scope, receive, send_with_headers)
        except Exception as exc:
            await self._last_resort(exc, scope, receive, send_with_headers, state)
        finally:
            self.metrics.in_progress.dec()
            if queued:
                self.metrics.queue.dec()
            self._account(scope, state["status"] or 500, time.perf_counter() - started)

    async def _admit(self, scope: Scope) -> Responder | None:
        """A 401 answer for a read without a known token, when reads need one."""
        if not self.read_auth or not needs_read_token(scope["method"], scope["path"]):
            return None
        challenge = {"www-authenticate": 'Bearer realm="toolwatch"'}
        token = bearer(Headers(scope=scope).get("authorization"))
        if token is None and scope["method"] == "GET":
            token = query_token(scope.get("query_string", b""))
        if token is None:
            return _error(401, "this service requires a token for reads: send "
                               "'Authorization: Bearer <token>' (a read token from 'toolwatch "
                               "serve --issue-token * --role read' or any write token)",
                          challenge)
        if await asyncio.to_thread(token_scope, self.storage, token) is None:
            return _error(401, "the token is not known to this service (revoked or never "
                               "issued); ask for a new one", challenge)
        return None

    async def _guard_json(self, scope: Scope, receive: Receive
                          ) -> tuple[Receive, Responder | None]:
        """Read a JSON body within the limit and check it; replay it to the app."""
        limit = self.max_json_bytes
        declared = Headers(scope=scope).get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            return receive, _error(413, f"JSON body of {declared} bytes exceeds the limit of "
                                        f"{limit} bytes")
        chunks: list[bytes] = []
        size = 0
        more = True
        while more:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                return receive, _error(400, "the client disconnected before the body ended")
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                return receive, _error(413, f"JSON body exceeds the limit of {limit} bytes")
            chunks.append(chunk)
            more = bool(message.get("more_body", False))
        body = b"".join(chunks)
        if body:
            try:
                load_json(body, "the JSON body")
            except ToolwatchError as exc:
                return receive, _error(422 if isinstance(exc, DataError) else 400,
                                       " ".join(str(exc).split()))
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return replay, None

    def _limit_body(self, scope: Scope, receive: Receive
                    ) -> tuple[Receive, Responder | None]:
        """Other bodies (segments, multipart monitor files): 413 once they pass the limit
        plus 64 KiB of multipart framing, declared or not (before a form is spooled)."""
        limit = self.max_json_bytes + 65536
        declared = Headers(scope=scope).get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            return receive, _error(413, f"upload of {declared} bytes exceeds the limit of "
                                        f"{self.max_json_bytes} bytes; send shorter segments")
        size = 0

        async def limited() -> Message:
            nonlocal size
            message = await receive()
            size += len(message.get("body", b""))
            if size > limit:
                raise HTTPException(413, f"upload exceeds the limit of {self.max_json_bytes} "
                                         "bytes; send shorter segments")
            return message

        return limited, None

    async def _last_resort(self, exc: Exception, scope: Scope, receive: Receive, send: Send,
                           state: dict[str, Any]) -> None:
        from sqlalchemy.exc import DataError as DatabaseDataError
        from sqlalchemy.exc import OperationalError

        if isinstance(exc, DatabaseDataError):  # a value the database cannot store
            status, detail = 422, ("the database refused a value of this request (out of "
                                   "range or not representable); check the values sent")
            logger.warning("database refused a value in %s %s: %s", scope["method"],
                           scope["path"][:200], " ".join(str(exc.orig).split())[:300])
        elif isinstance(exc, OperationalError):
            status, detail = 503, ("the database is unavailable or busy; retry in a few "
                                   "seconds")
            logger.error("database error in %s %s: %s", scope["method"], scope["path"][:200],
                         " ".join(str(exc.orig).split())[:300])
        else:
            self.metrics.unhandled.inc()
            status, detail = 500, (f"internal error ({type(exc).__name__}); the service logged "
                                   "it: report it with the time of the request")
            logger.error("unhandled %s in %s %s, answered %s", type(exc).__name__,
                         scope["method"], scope["path"][:200],
                         "500" if not state["sent"] else "nothing (answer already started)",
                         exc_info=exc)
        if not state["sent"]:
            headers = {"retry-after": "5"} if status == 503 else None
            await _error(status, detail, headers)(scope, receive, send)

    def _account(self, scope: Scope, status: int, seconds: float) -> None:
        route = getattr(scope.get("route"), "path", None) or "<unrouted>"
        method, path = scope["method"], scope["path"]
        self.metrics.observe_request(method, route, status, seconds)
        if not self.access_log or not access_logger.isEnabledFor(logging.INFO):
            return
        machine = _MACHINE.match(path)
        client = scope.get("client")
        access_logger.info(
            "%s %s %d %.1f ms", method, path[:300], status, seconds * 1000.0,
            extra={"method": method, "path": path[:300],
                   "query": redacted_query(scope.get("query_string", b"")) or None,
                   "status": status, "duration_ms": round(seconds * 1000.0, 2),
                   "machine": machine.group(1)[:128] if machine else None,
                   "client": client[0] if client else None, "route": route})
