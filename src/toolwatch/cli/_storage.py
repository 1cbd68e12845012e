"""The service database as the online commands open it."""

from __future__ import annotations

from typing import Any

from toolwatch._errors import ToolwatchError


def _open_storage(url: str) -> Any:
    """The service database at ``url``; one that cannot be opened is bad input (exit 2)."""
    from sqlalchemy.exc import DBAPIError

    from toolwatch.service import Storage

    try:
        return Storage(url)
    except DBAPIError as exc:
        raise ToolwatchError(f"cannot open the database {url} ({exc.orig}); give --db a "
                             "writable sqlite:///file.db or a reachable server") from None
