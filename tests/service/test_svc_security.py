"""Security a shop network expects: headers, read authentication, read-only tokens,
revocation, an access log without tokens, one-line logs (warnings without tracebacks)."""

from __future__ import annotations

import io
import json
import logging
import warnings
from html.parser import HTMLParser
from importlib import resources

import pytest
from fastapi.testclient import TestClient

from toolwatch.cli import main
from toolwatch.service import ServiceConfig, Storage, create_app, issue_token
from toolwatch.service._auth import list_tokens, revoke_token
from toolwatch.service._logs import ACCESS_LOGGER, OneLineFormatter, configure_logging

STATS = {"kind": "signal_stats", "channel": "output"}


@pytest.fixture
def service(sqlite_url: str):
    """A service with read authentication, and its tokens."""
    storage = Storage(sqlite_url)
    tokens = {"write": issue_token(storage, "M1"), "read": issue_token(storage, "*", "read"),
              "admin": issue_token(storage, "*")}
    with TestClient(create_app(ServiceConfig(database=sqlite_url, read_auth=True))) as c:
        c.tokens = tokens  # type: ignore[attr-defined]
        c.storage = storage  # type: ignore[attr-defined]
        yield c
    storage.dispose()


def _auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def _csp(value: str) -> dict[str, list[str]]:
    out = {}
    for part in value.split(";"):
        words = part.split()
        if words:
            out[words[0]] = words[1:]
    return out


# ---------------------------------------------------------------- headers
@pytest.mark.parametrize("path", ["/dashboard/", "/dashboard/dashboard.js", "/health",
                                  "/api/v1/whoami", "/api/v1/machines", "/metrics",
                                  "/api/v1/no-such-route", "/openapi.json"])
def test_every_answer_carries_the_security_headers(service, path):
    r = service.get(path)
    assert r.headers["x-frame-options"] == "DENY"
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["referrer-policy"] == "no-referrer"
    csp = _csp(r.headers["content-security-policy"])
    assert csp["default-src"] == ["'self'"]
    assert csp["script-src"] == ["'self'"]  # no inline script, no CDN
    assert csp["style-src"] == ["'self'"]
    assert csp["frame-ancestors"] == ["'none'"]
    assert csp["object-src"] == ["'none'"]


def test_only_the_api_browser_may_load_its_cdn_scripts(service):
    r = service.get("/docs")
    assert r.status_code == 200
    csp = _csp(r.headers["content-security-policy"])
    assert "https://cdn.jsdelivr.net" in csp["script-src"]
    assert csp["frame-ancestors"] == ["'none'"]
    assert r.headers["x-frame-options"] == "DENY"


class _Inline(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.problems: list[str] = []
        self._in_script = False

    def handle_starttag(self, tag, attrs):
        names = dict(attrs)
        if tag == "script":
            self._in_script = True
            if not names.get("src") or "//" in (names.get("src") or ""):
                self.problems.append(f"script without a same-origin src: {attrs}")
        if tag == "style":
            self.problems.append("inline <style>")
        if tag == "link" and "//" in (names.get("href") or ""):
            self.problems.append(f"external link {names['href']}")
        for name, _ in attrs:
            if name == "style" or name.startswith("on"):
                self.problems.append(f"inline {name}= on <{tag}>")

    def handle_endtag(self, tag):
        if tag == "script":
            self._in_script = False

    def handle_data(self, data):
        if self._in_script and data.strip():
            self.problems.append("inline script text")


def test_the_dashboard_page_runs_under_the_csp():
    """What the CSP blocks: inline scripts, styles and handlers, other origins."""
    static = resources.files("toolwatch.service") / "static"
    parser = _Inline()
    parser.feed((static / "index.html").read_text(encoding="utf-8"))
    assert parser.problems == []


# ---------------------------------------------------------------- read authentication
@pytest.mark.parametrize("path", ["/api/v1/machines", "/api/v1/alarms", "/metrics",
                                  "/api/v1/events", "/api/v1/machines/M1/tools/T1/history"])
def test_reads_need_a_token_when_read_auth_is_on(service, path):
    r = service.get(path)
    assert r.status_code == 401
    assert r.headers["www-authenticate"].startswith("Bearer")
    assert r.headers["connection"] == "close"
    assert "requires a token for reads" in r.json()["detail"]
    r = service.get(path, headers=_auth("not-a-token"))
    assert r.status_code == 401 and "not known" in r.json()["detail"]


def test_read_and_write_tokens_read_and_only_write_tokens_write(service):
    for role in ("read", "write", "admin"):
        assert service.get("/api/v1/machines", headers=_auth(service.tokens[role])
                           ).status_code == 200
    body = {"extractor": STATS, "teach_in_segments": 5}
    r = service.put("/api/v1/machines/M1/operations/op", json=body,
                    headers=_auth(service.tokens["read"]))
    assert r.status_code == 403 and "read-only" in r.json()["detail"]
    r = service.put("/api/v1/machines/M1/operations/op", json=body,
                    headers=_auth(service.tokens["write"]))
    assert r.status_code == 200
    who = service.get("/api/v1/whoami", headers=_auth(service.tokens["read"])).json()
    assert who == {"read_auth": True, "authenticated": True, "role": "read"}
    assert service.get("/api/v1/whoami").json()["authenticated"] is False


def test_the_event_stream_takes_the_token_as_a_query_parameter(service):
    with service.stream("GET", "/api/v1/events",
                        params={"access_token": service.tokens["read"]}) as r:
        assert r.status_code == 200
        assert next(r.iter_lines()) == ": connected"
    # a query token is for reads only, never for writes
    r = service.put("/api/v1/machines/M1/operations/op",
                    params={"access_token": service.tokens["write"]},
                    json={"extractor": STATS}, headers={"Authorization": ""})
    assert r.status_code == 401


def test_the_open_paths_stay_open(service):
    for path in ("/health", "/api/v1/health", "/dashboard/", "/openapi.json"):
        assert service.get(path).status_code == 200, path


def test_a_revoked_token_is_refused_at_once(service):
    token = service.tokens["read"]
    assert service.get("/api/v1/machines", headers=_auth(token)).status_code == 200
    entry = next(e for e in list_tokens(service.storage) if e["role"] == "read")
    assert revoke_token(service.storage, entry["digest"][:10])["id"] == entry["id"]
    assert service.get("/api/v1/machines", headers=_auth(token)).status_code == 401
    with pytest.raises(Exception, match="no token matches"):
        revoke_token(service.storage, entry["digest"][:10])


def test_reads_are_open_without_read_auth(sqlite_url):
    with TestClient(create_app(ServiceConfig(database=sqlite_url))) as c:
        assert c.get("/api/v1/machines").status_code == 200
        assert c.get("/metrics").status_code == 200


def test_token_commands(sqlite_url, capsys):
    assert main(["serve", "--db", sqlite_url, "--issue-token", "*", "--role", "read",
                 "--json"]) == 0
    issued = json.loads(capsys.readouterr().out)
    assert issued["role"] == "read" and len(issued["token"]) >= 40
    assert main(["serve", "--db", sqlite_url, "--list-tokens", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [(e["role"], e["scope"]) for e in listed] == [("read", "*")]
    assert issued["token"] not in json.dumps(listed)
    assert main(["serve", "--db", sqlite_url, "--revoke-token", issued["token"]]) == 0
    assert "revoked token" in capsys.readouterr().out
    assert main(["serve", "--db", sqlite_url, "--revoke-token", issued["token"]]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no token matches") and err.count("\n") == 1
    assert main(["serve", "--db", sqlite_url, "--issue-token", "M1", "--role", "read"]) == 2
    assert "read token reads every machine" in capsys.readouterr().err


# ---------------------------------------------------------------- logs
def test_the_access_log_has_the_request_and_never_a_token(service, caplog):
    read, write = service.tokens["read"], service.tokens["write"]
    with caplog.at_level(logging.INFO, logger=ACCESS_LOGGER):
        service.get("/api/v1/machines/M1/tools/T1/history", headers=_auth(read))
        service.get("/api/v1/alarms", params={"access_token": read, "limit": 3})
        service.put("/api/v1/machines/M1/operations/op", headers=_auth(write),
                    json={"extractor": STATS, "teach_in_segments": 5})
        service.get("/api/v1/machines", headers=_auth("wrong-" + write))
    records = [r for r in caplog.records if r.name == ACCESS_LOGGER]
    assert [(r.method, r.path, r.status) for r in records] == [
        ("GET", "/api/v1/machines/M1/tools/T1/history", 404),
        ("GET", "/api/v1/alarms", 200),
        ("PUT", "/api/v1/machines/M1/operations/op", 200),
        ("GET", "/api/v1/machines", 401)]
    assert [r.machine for r in records] == ["M1", None, "M1", None]
    assert all(r.duration_ms > 0 for r in records)
    assert records[1].query == "access_token=***&limit=3"
    for style in ("json", "text"):
        lines = [OneLineFormatter(style).format(r) for r in records]
        text = "\n".join(lines)
        assert read not in text and write not in text
        assert all("\n" not in line for line in lines)
    entry = json.loads(OneLineFormatter("json").format(records[2]))
    assert {"method", "path", "status", "duration_ms", "machine"} <= set(entry)


def _record(level: int, msg: str, exc: BaseException | None = None,
            name: str = "toolwatch.service") -> logging.LogRecord:
    exc_info = (type(exc), exc, exc.__traceback__) if exc is not None else None
    return logging.LogRecord(name, level, __file__, 1, msg, None, exc_info)


def _raised() -> BaseException:
    try:
        raise ValueError("bad\nvalue")
    except ValueError as exc:
        return exc


def test_warnings_are_one_line_without_a_traceback():
    exc = _raised()
    for style in ("json", "text"):
        line = OneLineFormatter(style).format(_record(logging.WARNING, "two\nlines", exc))
        assert "\n" not in line and "Traceback" not in line
        assert "ValueError: bad value" in line
        error = OneLineFormatter(style).format(_record(logging.ERROR, "failed", exc))
        assert "\n" not in error and "Traceback" in error
    text = OneLineFormatter("text").format(_record(logging.INFO, "esc \x1b[31m red"))
    assert "\x1b" not in text and "\\x1b" in text


def test_python_warnings_are_logged_as_one_line_each():
    stream = io.StringIO()
    root = logging.getLogger()
    saved = (list(root.handlers), root.level)
    try:
        configure_logging("json", stream=stream)
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.warn("the teach-in is short", UserWarning, stacklevel=1)
            warnings.warn("overflow", RuntimeWarning, stacklevel=1)
    finally:
        logging.captureWarnings(False)
        root.handlers[:] = saved[0]
        root.setLevel(saved[1])
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2
    entries = [json.loads(line) for line in lines]
    assert entries[0]["level"] == "WARNING" and entries[0]["logger"] == "py.warnings"
    assert entries[0]["message"].endswith("UserWarning: the teach-in is short")
    assert "RuntimeWarning: overflow" in entries[1]["message"]


def test_an_open_event_stream_ends_when_its_token_is_revoked(service, monkeypatch):
    import toolwatch.service._app as app_module

    monkeypatch.setattr(app_module, "STREAM_RECHECK_S", 0.2)
    token = service.tokens["read"]
    with service.stream("GET", "/api/v1/events", params={"access_token": token}) as r:
        lines = r.iter_lines()
        assert next(lines) == ": connected"
        entry = next(e for e in list_tokens(service.storage) if e["role"] == "read")
        revoke_token(service.storage, str(entry["id"]))
        rest = list(lines)  # the server ends the stream
    assert "event: revoked" in rest


def test_a_huge_log_message_is_cut():
    from toolwatch.service._logs import MAX_MESSAGE

    line = OneLineFormatter("json").format(_record(logging.WARNING, "b'" + "\\xec" * 50_000))
    message = json.loads(line)["message"]
    assert len(message) < MAX_MESSAGE + 60 and message.endswith("more characters)")
