"""What the service sends and checks for a shop network: security headers, read access.

Every response carries :data:`SECURITY_HEADERS` (the dashboard loads only same-origin
scripts, styles and data; it may not be framed). With read authentication on
(``ServiceConfig.read_auth``, ``toolwatch serve --read-auth``) every read of the API, the
event stream and ``/metrics`` needs a token issued by the service: a read-only token
(``--issue-token '*' --role read``) or any write token. The token comes in
``Authorization: Bearer <token>``; for the browser's ``EventSource``, which cannot set
headers, a GET may carry it as the ``access_token`` query parameter (RFC 6750, 2.3),
which the access log never shows (:func:`redacted_query`).
"""

from __future__ import annotations

from urllib.parse import parse_qsl, urlencode

#: Content Security Policy of every response except the API browser (``/docs``).
CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
       "connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; "
       "form-action 'self'; frame-ancestors 'none'")

#: ``/docs`` and ``/redoc`` (FastAPI's API browsers) load their scripts from a CDN and
#: start with an inline script: they get this policy instead (no data is on them).
DOCS_CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; "
            "style-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; "
            "img-src 'self' data: https://fastapi.tiangolo.com; connect-src 'self'; "
            "object-src 'none'; base-uri 'none'; frame-ancestors 'none'")

SECURITY_HEADERS: dict[str, str] = {
    "content-security-policy": CSP,
    "x-frame-options": "DENY",
    "x-content-type-options": "nosniff",
    "referrer-policy": "no-referrer",
    "cross-origin-opener-policy": "same-origin",
    "permissions-policy": "camera=(), microphone=(), geolocation=()",
}

DOCS_PATHS = ("/docs", "/docs/oauth2-redirect", "/redoc")

#: Paths open even with read authentication: liveness, the caller's own access, the
#: dashboard's files (no data in them) and the API schema.
OPEN_PATHS = ("/health", "/api/v1/health", "/api/v1/whoami", "/openapi.json", *DOCS_PATHS)

#: Query parameters that can hold a secret; the access log shows them as ``***``.
SECRET_PARAMS = frozenset({"access_token", "token"})


def headers_for(path: str) -> dict[str, str]:
    """The security headers of a response to ``path``."""
    if path in DOCS_PATHS:
        return {**SECURITY_HEADERS, "content-security-policy": DOCS_CSP}
    return SECURITY_HEADERS


def needs_read_token(method: str, path: str) -> bool:
    """Whether a request reads data that read authentication protects."""
    if method not in ("GET", "HEAD") or path in OPEN_PATHS:
        return False
    return path.startswith("/api/") or path == "/metrics"


def bearer(authorization: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header, or None."""
    if not authorization:
        return None
    scheme, _, value = authorization.partition(" ")
    value = value.strip()
    return value if scheme.lower() == "bearer" and value else None


def query_token(query_string: bytes) -> str | None:
    """The ``access_token`` query parameter of a request, or None."""
    try:
        pairs = parse_qsl(query_string.decode("latin-1"), keep_blank_values=True)
    except ValueError:
        return None
    for name, value in pairs:
        if name == "access_token" and value:
            return value
    return None


def redacted_query(query_string: bytes, limit: int = 300) -> str:
    """The query string for the access log: secrets as ``***``, at most ``limit`` chars."""
    if not query_string:
        return ""
    try:
        pairs = parse_qsl(query_string.decode("latin-1"), keep_blank_values=True)
    except ValueError:
        return "<unparsable>"
    shown = [(k, "***" if k.lower() in SECRET_PARAMS else v) for k, v in pairs]
    text = urlencode(shown, safe="*")
    return text if len(text) <= limit else text[:limit] + "..."
