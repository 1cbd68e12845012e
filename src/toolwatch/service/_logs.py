"""Structured one-line logs of the service: one JSON object (or one text line) per record.

Every record is one line, whatever it carries: a multi-line message is joined and cut at
:data:`MAX_MESSAGE` characters (a reader library may log a whole damaged header), a
Python warning (``logging.captureWarnings``) keeps its first line (category, message and
where), and an exception attached to a record below ERROR is reduced to ``Type: message``. Only
an ERROR or worse keeps the traceback, as one escaped JSON string (``"traceback"``) or,
in the text format, with its line breaks written as ``\\n``.

The access log (logger ``toolwatch.access``) carries ``method``, ``path``, ``status``,
``duration_ms``, ``machine`` and ``client``; the service never puts a token into it
(:func:`toolwatch.service._security.redacted_query`).
"""

from __future__ import annotations

import json
import logging
import sys
import time
import traceback
from typing import Any, TextIO

ACCESS_LOGGER = "toolwatch.access"

#: Record attributes that :class:`OneLineFormatter` writes as fields when present.
FIELDS = ("method", "path", "query", "status", "duration_ms", "machine", "client", "route",
          "error")

_FORMATS = ("json", "text")


def _one_line(text: str) -> str:
    """``text`` on one line, control characters written as ``\\xNN``."""
    joined = " ".join(text.split())
    if joined.isprintable():
        return joined
    return "".join(c if c.isprintable() else f"\\x{ord(c):02x}" for c in joined)


#: Longest message a record keeps (a library may log a whole hostile header).
MAX_MESSAGE = 2000


def _clip(text: str) -> str:
    if len(text) <= MAX_MESSAGE:
        return text
    return f"{text[:MAX_MESSAGE]}... ({len(text) - MAX_MESSAGE} more characters)"


def _exc_summary(exc: BaseException) -> str:
    where = ""
    tb = exc.__traceback__
    if tb is not None:
        last = traceback.extract_tb(tb)[-1]
        where = f" (at {last.filename.rsplit('/', 1)[-1]}:{last.lineno})"
    return _one_line(f"{type(exc).__name__}: {exc}")[:500] + where


class OneLineFormatter(logging.Formatter):
    """A formatter whose every record is exactly one line.

    Parameters
    ----------
    style : {"json", "text"}
        One JSON object per line (``time``, ``level``, ``logger``, ``message``, the access
        fields, ``exc``, ``traceback``), or ``time LEVEL logger: message key=value ...``.
    """

    def __init__(self, style: str = "json") -> None:
        super().__init__()
        if style not in _FORMATS:
            raise ValueError(f"log format must be one of {_FORMATS}, got {style!r}")
        self.style = style

    def format(self, record: logging.LogRecord) -> str:
        message = record.getMessage()
        if record.name == "py.warnings":  # formatwarning: "file:line: Category: msg\n  src"
            message = message.strip().splitlines()[0] if message.strip() else message
        entry: dict[str, Any] = {
            "time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
                    + f".{int(record.msecs):03d}Z",
            "level": record.levelname,
            "logger": record.name,
            "message": _clip(_one_line(message)),
        }
        for name in FIELDS:
            value = record.__dict__.get(name)
            if value is not None:
                entry[name] = value
        if record.exc_info and record.exc_info[1] is not None:
            exc = record.exc_info[1]
            entry["exc"] = _exc_summary(exc)
            if record.levelno >= logging.ERROR:
                entry["traceback"] = "".join(traceback.format_exception(exc)).rstrip()
        if self.style == "json":
            return json.dumps(entry, ensure_ascii=True, default=str)
        head = f"{entry.pop('time')} {entry.pop('level')} {entry.pop('logger')}: "
        text = head + entry.pop("message")
        tb = entry.pop("traceback", None)
        text += "".join(f" {k}={_one_line(str(v))}" for k, v in entry.items())
        text = _one_line(text)
        if tb is not None:
            text += " traceback=" + tb.replace("\\", "\\\\").replace("\n", "\\n")
        return text


def configure_logging(style: str = "json", level: int = logging.INFO,
                      stream: TextIO | None = None) -> logging.Handler:
    """Send every log record of the process to ``stream`` (stderr), one line each.

    Replaces the root logger's handlers, routes Python warnings into the log
    (``logging.captureWarnings``) and lets uvicorn's loggers propagate to the root, so
    its start-up and error messages get the same format. Returns the handler.
    """
    handler = logging.StreamHandler(stream if stream is not None else sys.stderr)
    handler.setFormatter(OneLineFormatter(style))
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level)
    logging.captureWarnings(True)
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access", "uvicorn.asgi"):
        log = logging.getLogger(name)
        log.handlers.clear()
        log.propagate = True
    # uvicorn's own access log repeats ours and would carry query strings unredacted
    logging.getLogger("uvicorn.access").disabled = True
    return handler
