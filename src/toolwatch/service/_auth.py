"""API tokens: random secrets stored only as SHA-256 digests, each scoped to one machine.

A token is 32 random bytes (URL-safe base64), so a plain SHA-256 digest is enough to keep
the stored value useless to a reader of the database (no dictionary to attack, unlike a
password). The scope ``"*"`` is the administrator's: every machine, and the creation of
machines and tokens. A read-only token (role ``"read"``) has the scope :data:`READ_SCOPE`,
which no machine name can equal (names hold no ``/``): it reads every machine and writes
none. Any token reads when the service requires read authentication.

Rotation and revocation (docs/security.md): issue the new token, switch the client,
then :func:`revoke_token` the old one by its id or digest prefix (:func:`list_tokens`).
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import time
from typing import Any

from sqlalchemy import Connection, delete, insert, select

from toolwatch._errors import ToolwatchError
from toolwatch.service._storage import Storage, machines, tokens

ADMIN_SCOPE = "*"
READ_SCOPE = "/read"
ROLES = ("write", "read")


class AuthError(ToolwatchError):
    """A write without a token, or with a token that does not cover the machine."""


class ScopeError(AuthError):
    """A token valid for another machine than the one written to."""


def hash_token(token: str) -> str:
    """SHA-256 hex digest of ``token``: what the database keeps."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def check_name(value: str, what: str) -> str:
    """Machine, tool, operation and segment names: 1-128 printable characters, no '/'."""
    if not value or len(value) > 128 or not value.isprintable() or "/" in value:
        shown = f"{value[:40]!r}..." if len(value) > 40 else repr(value)
        raise ToolwatchError(f"{what} {shown} ({len(value)} characters) is not a valid name; "
                             "use 1-128 printable characters without '/'")
    return value


def ensure_machine(storage: Storage, machine: str) -> None:
    """Create ``machine`` if it does not exist yet."""
    check_name(machine, "machine")
    with storage.write() as (conn, _):
        exists = conn.execute(
            select(machines.c.id).where(machines.c.name == machine)
        ).scalar_one_or_none()
        if exists is None:
            conn.execute(insert(machines).values(name=machine, created=time.time()))


def issue_token(storage: Storage, scope: str, role: str = "write") -> str:
    """Create a token and return it (only once: the database keeps its digest).

    Parameters
    ----------
    scope : str
        A machine name (created if new) or ``"*"``: what a write token may write to.
        A read token reads every machine and takes ``"*"``.
    role : {"write", "read"}
        ``"write"``: posts, settings and reads; ``"read"``: reads only.
    """
    if role not in ROLES:
        raise ToolwatchError(f"role must be one of {ROLES}, got {role!r}")
    if role == "read":
        if scope != ADMIN_SCOPE:
            raise ToolwatchError(f"a read token reads every machine; issue it with scope "
                                 f"'*', not {scope!r}")
        scope = READ_SCOPE
    elif scope != ADMIN_SCOPE:
        ensure_machine(storage, scope)
    token = secrets.token_urlsafe(32)
    with storage.write() as (conn, _):
        conn.execute(insert(tokens).values(token_hash=hash_token(token), scope=scope,
                                           created=time.time()))
    return token


def token_scope(storage: Storage, token: str | None) -> str | None:
    """The scope of ``token``, or None when it is missing or unknown."""
    if not token:
        return None
    with storage.read() as conn:
        return _scope(conn, token)


def _scope(conn: Connection, token: str) -> str | None:
    digest = hash_token(token)
    row = conn.execute(
        select(tokens.c.token_hash, tokens.c.scope).where(tokens.c.token_hash == digest)
    ).first()
    if row is None or not hmac.compare_digest(row.token_hash, digest):
        return None
    return str(row.scope)


def require_scope(storage: Storage, token: str | None, machine: str) -> int | None:
    """Raise :class:`AuthError` unless ``token`` may write to ``machine``.

    Returns the machine's id, or None when the machine is unknown (one query round).
    """
    if not token:
        raise AuthError("this request writes and needs a token: send 'Authorization: Bearer "
                        "<token>' with a token issued for the machine")
    with storage.read() as conn:
        scope = _scope(conn, token)
        machine_id = conn.execute(
            select(machines.c.id).where(machines.c.name == machine)
        ).scalar_one_or_none()
    if scope is None:
        raise AuthError("the token is not known to this service; issue one with "
                        "'toolwatch serve --issue-token MACHINE'")
    if scope == READ_SCOPE:
        raise ScopeError("the token is read-only; writes need a token issued for machine "
                         f"{machine!r} (or '*')")
    if scope not in (ADMIN_SCOPE, machine):
        raise ScopeError(f"the token is scoped to machine {scope!r}, not {machine!r}; use a "
                        f"token issued for {machine!r}")
    return None if machine_id is None else int(machine_id)


def role_of(scope: str) -> str:
    """``"admin"``, ``"write"`` or ``"read"`` for a stored scope."""
    if scope == ADMIN_SCOPE:
        return "admin"
    return "read" if scope == READ_SCOPE else "write"


def list_tokens(storage: Storage) -> list[dict[str, Any]]:
    """Every stored token: id, role, scope, creation time and a digest prefix (no secret)."""
    with storage.read() as conn:
        rows = conn.execute(select(tokens.c.id, tokens.c.token_hash, tokens.c.scope,
                                   tokens.c.created).order_by(tokens.c.id)).all()
    return [{"id": int(r.id), "role": role_of(str(r.scope)),
             "scope": "*" if r.scope == READ_SCOPE else str(r.scope),
             "created": float(r.created), "digest": str(r.token_hash)[:12]} for r in rows]


def revoke_token(storage: Storage, key: str) -> dict[str, Any]:
    """Delete one token, named by its id, its digest prefix (8+ hex) or the token itself.

    Returns the revoked token's :func:`list_tokens` entry; raises a one-line
    :class:`ToolwatchError` when ``key`` matches no token or several.
    """
    key = key.strip()
    entries = list_tokens(storage)
    if key.isdigit():
        found = [e for e in entries if e["id"] == int(key)]
    else:
        digest = hash_token(key)
        with storage.read() as conn:
            full = conn.execute(select(tokens.c.id, tokens.c.token_hash)).all()
        ids = {int(r.id) for r in full if hmac.compare_digest(str(r.token_hash), digest)}
        if not ids and len(key) >= 8 and all(c in "0123456789abcdef" for c in key.lower()):
            ids = {int(r.id) for r in full if str(r.token_hash).startswith(key.lower())}
        found = [e for e in entries if e["id"] in ids]
    if not found:
        raise ToolwatchError(f"no token matches {key[:16]!r}; give an id or a digest prefix "
                             "from 'toolwatch serve --list-tokens', or the token itself")
    if len(found) > 1:
        raise ToolwatchError(f"{len(found)} tokens match {key[:16]!r}; give more digest "
                             "characters or the id")
    with storage.write() as (conn, _):
        conn.execute(delete(tokens).where(tokens.c.id == found[0]["id"]))
    return found[0]
