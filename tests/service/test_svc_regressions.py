"""Regression tests of the service defects of the hardening issue (each was a 500 or an
accepted bad value), and of the boundary checks that replace them."""

from __future__ import annotations

import io
import json
import logging

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import given, settings
from hypothesis import strategies as st
from sqlalchemy import func, select
from svc_helpers import STATS, npy_bytes, segment

from toolwatch._errors import DataError, FileFormatError, ToolwatchError
from toolwatch.service import ServiceConfig, Storage, UploadLimits, create_app, issue_token
from toolwatch.service._settings import MAX_DEPTH, load_json, monitor_keywords
from toolwatch.service._storage import segments, wear
from toolwatch.service._upload import UploadTooLarge, _parse_npy

FS = 6400.0
LIMITS = UploadLimits(max_bytes=400_000, max_samples=20_000)


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory):
    """One service for the module: no test here stores a segment or a wear entry."""
    sqlite_url = f"sqlite:///{tmp_path_factory.mktemp('svc') / 'toolwatch.db'}"
    storage = Storage(sqlite_url)
    token = issue_token(storage, "M1")
    app = create_app(ServiceConfig(database=sqlite_url, limits=LIMITS))
    with TestClient(app) as client:
        client.headers["Authorization"] = f"Bearer {token}"
        client.storage = storage  # type: ignore[attr-defined]
        r = client.put("/api/v1/machines/M1/operations/op1",
                       json={"extractor": STATS, "teach_in_segments": 30,
                             "monitor": {"arl": False}})
        assert r.status_code == 200, r.text
        yield client
    storage.dispose()


def _rows(client, table) -> int:
    with client.storage.read() as conn:
        return int(conn.execute(select(func.count()).select_from(table)).scalar_one())


def _post(client, body: bytes, sid: str = "s"):
    return client.post("/api/v1/machines/M1/segments", content=body,
                       params={"tool": "T1", "operation": "op1", "segment_id": sid, "fs": FS})


def _npy_with_header(header: str) -> bytes:
    pad = 118 - len(header)
    text = (header + " " * pad + "\n").encode("latin-1")
    return b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") + text


def _one_error(r, status: int, pattern: str) -> str:
    assert r.status_code == status, r.text
    assert r.headers["connection"] == "close"
    detail = r.json()["detail"]
    assert isinstance(detail, str) and "\n" not in detail
    assert pattern in detail, detail
    return detail


# ---------------------------------------------------------------- uploads
def test_a_npy_header_declaring_a_huge_shape_is_413_before_any_allocation(api):
    body = _npy_with_header("{'descr': '<f8', 'fortran_order': False, 'shape': (2, "
                            "1099511627776), }")
    _one_error(_post(api, body), 413, "1099511627776 samples per channel exceeds")
    assert _rows(api, segments) == 0


def test_a_npy_header_with_an_unbalanced_parenthesis_is_415(api):
    body = _npy_with_header("{'descr': '<f8', 'fortran_order': False, 'shape': (2, 100, }")
    _one_error(_post(api, body + bytes(1600)), 415, "header is malformed")


@pytest.mark.parametrize(("header", "status", "pattern"), [
    ("{'descr': '<f8', 'fortran_order': False, 'shape': (2, -5), }", 415, "declares shape"),
    ("{'descr': '<f8', 'fortran_order': False, 'shape': 'abc', }", 415, "malformed"),
    ("{'descr': 'x9', 'fortran_order': False, 'shape': (2, 100), }", 415, "malformed"),
    ("{'descr': '<f8', 'fortran_order': False, 'shape': (2, 100), }", 415, "truncated"),
    ("[1, 2]", 415, "malformed"),
])
def test_bad_npy_headers_are_refused(api, header, status, pattern):
    _one_error(_post(api, _npy_with_header(header)), status, pattern)


def test_a_npy_upload_with_trailing_bytes_is_refused(api):
    body = npy_bytes(segment(np.random.default_rng(0))) + b"extra"
    _one_error(_post(api, body), 415, "longer than declared")


@settings(max_examples=60, deadline=None)
@given(n=st.integers(64, 300), dtype=st.sampled_from(["<f8", ">f8", "<f4", ">f4", "<f2"]),
       columns=st.booleans(), fortran=st.booleans())
def test_the_npy_parser_reads_what_np_load_reads(n, dtype, columns, fortran):
    """Independent route: NumPy's own loader of the same bytes."""
    rng = np.random.default_rng(n)
    arr = rng.standard_normal((n, 2) if columns else (2, n)).astype(dtype)
    if fortran:
        arr = np.asfortranarray(arr)
    body = npy_bytes(arr)
    expected = np.load(io.BytesIO(body))
    expected = expected.T if columns else expected
    u, y = _parse_npy(body, LIMITS)
    np.testing.assert_array_equal(u, expected[0].astype(float))
    np.testing.assert_array_equal(y, expected[1].astype(float))


def test_the_npy_parser_refuses_what_the_limits_refuse():
    with pytest.raises(UploadTooLarge, match="exceeds the limit of 20000"):
        _parse_npy(npy_bytes(np.zeros((2, 20001))), LIMITS)
    with pytest.raises(DataError, match="need at least 64"):
        _parse_npy(npy_bytes(np.zeros((2, 10))), LIMITS)
    with pytest.raises(FileFormatError, match="pickle"):
        _parse_npy(npy_bytes(np.zeros((2, 100), dtype=object)).replace(b"|O", b"|O"),
                   LIMITS)


# ---------------------------------------------------------------- settings
def test_an_unknown_monitor_keyword_is_refused_on_put_with_the_nearest_name(api):
    r = api.put("/api/v1/machines/M1/operations/op2",
                json={"extractor": STATS, "teach_in_segments": 3,
                      "monitor": {"arl": False, "windw": 5}})
    _one_error(r, 422, "unknown monitor setting 'windw'; did you mean 'window'?")
    # the list of valid names is the Monitor's own signature, not a copy
    from toolwatch.monitor import Monitor

    assert set(monitor_keywords()) == set(Monitor().get_params())


@pytest.mark.parametrize(("monitor", "pattern"), [
    ({"window": "20"}, "window must be a positive integer"),
    ({"window": 10**9}, "exceeds the service's limit"),
    ({"arl": True, "arl_reps": 50_000, "arl_max_len": 100_000}, "simulated chart steps"),
    ({"alpha": [0.1]}, "must be a number, string, boolean or null"),
    ({"chart": "x" * 100}, "string of 100 characters"),
    ({"limit": "nonsense"}, "limit must be one of"),
    ("not an object", "body field 'monitor': Input should be a valid dictionary"),
])
def test_bad_monitor_values_are_refused_on_put(api, monitor, pattern):
    r = api.put("/api/v1/machines/M1/operations/op2",
                json={"extractor": STATS, "teach_in_segments": 3, "monitor": monitor})
    assert 400 <= r.status_code < 500, r.text
    assert pattern in r.json()["detail"]


@pytest.mark.parametrize("depth", [100_000, 900, MAX_DEPTH + 1])
def test_a_deeply_nested_monitor_json_is_422(api, depth):
    body = ('{"extractor": {"kind": "signal_stats"}, "monitor": {"a": ' + "[" * depth
            + "]" * depth + "}}")
    r = api.put("/api/v1/machines/M1/operations/op2", content=body,
                headers={"content-type": "application/json"})
    _one_error(r, 422, "nested too deeply")


@pytest.mark.parametrize("value", ["Infinity", "-Infinity", "NaN", "1e999"])
def test_non_finite_teach_in_seconds_is_refused(api, value):
    body = '{"extractor": {"kind": "signal_stats"}, "teach_in_seconds": ' + value + "}"
    r = api.put("/api/v1/machines/M1/operations/op2", content=body,
                headers={"content-type": "application/json"})
    _one_error(r, 422, "finite")


@pytest.mark.parametrize(("extra", "pattern"), [
    ({"teach_in_seconds": 1e300}, "teach_in_seconds must be a finite number"),
    ({"teach_in_segments": 10**12}, "teach_in_segments must be an integer"),
    ({"channels": ["a", "b\x1b"]}, "channel 'b\\x1b'"),
    ({"extractor": {"kind": "nofrf", "orders": "three"}}, "orders must be a whole number"),
    ({"extractor": {"kind": "nofrf", "band": 5}}, "extractor configuration cannot be used"),
    ({"extractor": {"kind": "nofrf", "band": [1]}}, "extractor configuration cannot be used"),
])
def test_other_bad_settings_are_refused(api, extra, pattern):
    r = api.put("/api/v1/machines/M1/operations/op2",
                json={"extractor": STATS, **extra})
    assert 400 <= r.status_code < 500, r.text
    assert pattern in r.json()["detail"]


def test_a_json_body_with_a_huge_integer_is_422(api):
    body = '{"extractor": {"kind": "signal_stats"}, "teach_in_segments": ' + "9" * 5000 + "}"
    r = api.put("/api/v1/machines/M1/operations/op2", content=body,
                headers={"content-type": "application/json"})
    _one_error(r, 422, "out of the 64-bit range")


def test_a_deeply_nested_monitor_file_is_refused(api):
    r = api.post("/api/v1/machines/M1/monitors", data={"tool": "T5"},
                 files={"monitor": ("m.json", b"[" * 50_000 + b"]" * 50_000)})
    _one_error(r, 422, "the monitor file is nested too deeply")


def test_nul_characters_in_json_strings_are_422(api):
    """PostgreSQL's text and JSON columns refuse NUL: refused before anything is stored."""
    r = api.put("/api/v1/machines/M1/operations/op2", content=(
        '{"extractor": {"kind": "signal_stats"}, "wear": {"a\\u0000": 1}}'),
        headers={"content-type": "application/json"})
    _one_error(r, 422, "NUL characters")
    r = api.post("/api/v1/machines/M1/features", json={
        "tool": "T1", "operation": "op1", "segment_id": "n\x00", "features": [1.0]})
    _one_error(r, 422, "NUL characters")


def test_load_json_limits():
    assert load_json(b'{"a": [1, 2.5, {"b": null}]}') == {"a": [1, 2.5, {"b": None}]}
    with pytest.raises(ToolwatchError, match="is not JSON"):
        load_json(b"{]")
    with pytest.raises(DataError, match="not UTF-8"):
        load_json(b"\xff\xfe{}")
    nested = "[" * MAX_DEPTH + "]" * MAX_DEPTH
    assert load_json(nested) == json.loads(nested)


# ---------------------------------------------------------------- names
@pytest.mark.parametrize("tool", ["x" * 300, "a%1Bb", "%7F", "%E2%80%AEevil"])
def test_wear_and_change_refuse_bad_tool_names(api, tool):
    r = api.post(f"/api/v1/machines/M1/tools/{tool}/wear", json={"vb_um": 12.0})
    _one_error(r, 400, "is not a valid name")
    r = api.post(f"/api/v1/machines/M1/tools/{tool}/change")
    _one_error(r, 400, "is not a valid name")
    assert _rows(api, wear) == 0


def test_a_bad_operation_name_on_change_is_refused(api):
    r = api.post("/api/v1/machines/M1/tools/T1/change", params={"operation": "a\x1bb"})
    _one_error(r, 400, "operation")


# ---------------------------------------------------------------- errors and logs
def test_validation_errors_are_one_line(api):
    r = api.get("/api/v1/machines/M1/tools/T1/history", params={"limit": "abc"})
    detail = _one_error(r, 422, "query parameter 'limit'")
    assert "(got 'abc')" in detail
    r = api.post("/api/v1/machines/M1/features", json={"tool": "T1"})
    _one_error(r, 422, "body field")


def test_an_unexpected_exception_is_a_logged_one_line_500(api, monkeypatch, caplog):
    engine = api.app.state.engine

    def broken(*_args, **_kwargs):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(engine, "overview", broken)
    with caplog.at_level(logging.ERROR, logger="toolwatch.service"):
        r = api.get("/api/v1/machines")
    detail = _one_error(r, 500, "internal error (RuntimeError)")
    assert "boom" not in detail  # no internals to the client
    records = [rec for rec in caplog.records if rec.name == "toolwatch.service"]
    assert len(records) == 1 and records[0].exc_info is not None
    from toolwatch.service._logs import OneLineFormatter

    line = OneLineFormatter("json").format(records[0])
    assert "\n" not in line
    entry = json.loads(line)
    assert entry["exc"].startswith("RuntimeError: boom second line")
    assert "Traceback" in entry["traceback"]
    assert api.get("/api/v1/health").status_code == 200  # still serving


def test_a_database_failure_is_503_with_retry_after(api, monkeypatch):
    from sqlalchemy.exc import OperationalError

    def locked(*_args, **_kwargs):
        raise OperationalError("SELECT 1", {}, Exception("database is locked"))

    monkeypatch.setattr(api.app.state.engine, "overview", locked)
    r = api.get("/api/v1/machines")
    _one_error(r, 503, "database is unavailable")
    assert r.headers["retry-after"] == "5"
    monkeypatch.setattr(api.app.state.engine, "machine_known", locked)
    r = api.get("/health")
    assert r.status_code == 503 and r.json()["database"] == "unreachable"


def test_error_answers_close_the_connection_and_good_ones_keep_it(api):
    ok = api.get("/api/v1/machines")
    assert ok.status_code == 200 and ok.headers.get("connection") != "close"
    for r in (api.get("/api/v1/nope"), api.post("/api/v1/machines/M1/segments"),
              api.get("/api/v1/alarms", params={"kind": "x"})):
        assert r.status_code >= 400
        assert r.headers["connection"] == "close"


def test_oversized_bodies_are_413_declared_or_chunked(api):
    big = b"x" * (LIMITS.max_bytes + 70_000)
    r = api.post("/api/v1/machines/M1/monitors", data={"tool": "T5"},
                 files={"monitor": ("m.json", big)})
    _one_error(r, 413, "exceeds the limit")

    def chunks():
        for i in range(0, len(big), 50_000):
            yield big[i:i + 50_000]

    # multipart without a declared length: counted as it streams
    boundary = "b0undary"
    form = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"tool\"\r\n\r\nT5\r\n"
            f"--{boundary}\r\nContent-Disposition: form-data; name=\"monitor\"; "
            f"filename=\"m.json\"\r\nContent-Type: application/json\r\n\r\n").encode()

    def multipart():
        yield form
        yield from chunks()
        yield f"\r\n--{boundary}--\r\n".encode()

    r = api.post("/api/v1/machines/M1/monitors", content=multipart(),
                 headers={"content-type": f"multipart/form-data; boundary={boundary}"})
    _one_error(r, 413, "exceeds the limit")
    r = api.post("/api/v1/machines/M1/segments", content=chunks(),
                 params={"tool": "T1", "operation": "op1", "segment_id": "c", "fs": FS})
    _one_error(r, 413, "exceeds the limit")
    r = api.put("/api/v1/machines/M1/operations/op3", content=chunks(),
                headers={"content-type": "application/json"})
    _one_error(r, 413, "exceeds the limit")
    assert _rows(api, segments) == 0


@pytest.mark.parametrize("fs", ["1e300", "0", "-5", "nan", "inf"])
def test_an_impossible_sampling_rate_is_422(api, fs):
    """fs = 1e300 made the NOFRF extractor's decimation ask for an impossible filter (500)."""
    r = api.put("/api/v1/machines/M1/operations/nofrf",
                json={"extractor": {"kind": "nofrf"}, "teach_in_segments": 5})
    assert r.status_code == 200, r.text
    r = api.post("/api/v1/machines/M1/segments", content=npy_bytes(segment(
        np.random.default_rng(2), n=4096)), params={"tool": "T1", "operation": "nofrf",
                                                    "segment_id": f"fs{fs}", "fs": fs})
    assert r.status_code == 422, r.text
    assert r.headers["connection"] == "close"
    assert "fs must be" in r.json()["detail"] or "finite" in r.json()["detail"]


def test_samples_that_overflow_the_features_are_422(api):
    """Samples near 1e300 passed the signal checks and gave Inf/NaN features (a 500 on
    PostgreSQL, whose JSON refuses them)."""
    arr = segment(np.random.default_rng(3)) * 1e300
    _one_error(_post(api, npy_bytes(arr), "huge"), 422, "above the limit of 1e+12")
    assert _rows(api, segments) == 0


@pytest.mark.parametrize("target", ["/api/v1/machines/M1/tools/%00/history",
                                    "/api/v1/machines/M1/tools/T1/features?operation=a%00",
                                    "/api/v1/alarms?machine=a%00b"])
def test_a_nul_character_in_a_request_is_400(api, target):
    """PostgreSQL refuses NUL in every text comparison: these reads were 500s there."""
    _one_error(api.get(target), 400, "NUL character")
    _one_error(api.post("/api/v1/machines/M1/tools/a%00b/wear", json={"vb_um": 1.0}), 400,
               "NUL character")


def test_a_value_the_database_refuses_is_422(api, monkeypatch):
    from sqlalchemy.exc import DataError as DatabaseDataError

    def refused(*_args, **_kwargs):
        raise DatabaseDataError("INSERT", {}, Exception("invalid input syntax for type json"))

    monkeypatch.setattr(api.app.state.engine, "overview", refused)
    _one_error(api.get("/api/v1/machines"), 422, "the database refused a value")
