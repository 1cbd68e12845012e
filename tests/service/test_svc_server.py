"""``toolwatch serve`` as a process: error answers close the connection on the wire, good
ones keep it; the server's log is one JSON object per line, with an access line per
request and no token anywhere."""

from __future__ import annotations

import http.client
import json

import pytest
from svc_helpers import Server, admin_token

from toolwatch.service import Storage, issue_token


@pytest.mark.slow
def test_serve_logs_one_json_line_per_record_and_closes_after_errors(tmp_path, servers):
    db = f"sqlite:///{tmp_path / 'tw.db'}"
    admin = admin_token(db)
    storage = Storage(db)
    reader = issue_token(storage, "*", "read")
    storage.dispose()
    server = Server(db, tmp_path, "--read-auth", "--log-format", "json").start()
    servers.append(server)
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    try:
        conn.request("GET", "/api/v1/machines", headers={"Authorization": f"Bearer {reader}"})
        r = conn.getresponse()
        r.read()
        assert r.status == 200 and r.getheader("connection") is None
        sock = conn.sock
        conn.request("GET", f"/api/v1/alarms?access_token={admin}")  # the same connection
        r = conn.getresponse()
        r.read()
        assert r.status == 200 and conn.sock is sock
        conn.request("PUT", "/api/v1/machines/M1/operations/op",
                     body='{"extractor": {"kind": "signal_stats"}, "teach_in_seconds": '
                          'Infinity}',
                     headers={"Authorization": f"Bearer {admin}",
                              "Content-Type": "application/json"})
        r = conn.getresponse()
        detail = json.loads(r.read())["detail"]
        assert r.status == 422 and "finite" in detail
        assert r.getheader("connection") == "close"
        assert r.will_close
        conn.request("GET", "/api/v1/machines")  # http.client reconnects: the server closed
        r = conn.getresponse()
        r.read()
        assert r.status == 401
    finally:
        conn.close()
    server.stop()
    entries = [json.loads(line) for line in server.log.read_text().splitlines()]
    assert entries[0]["message"].startswith("toolwatch serve: http://127.0.0.1:")
    access = [e for e in entries if e["logger"] == "toolwatch.access"]
    assert [(e["method"], e["status"]) for e in access][-4:] == [
        ("GET", 200), ("GET", 200), ("PUT", 422), ("GET", 401)]
    assert access[-2]["machine"] == "M1"
    text = server.log.read_text()
    assert admin not in text and reader not in text
    assert "Traceback" not in text
