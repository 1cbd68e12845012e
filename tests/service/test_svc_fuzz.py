"""The service fuzz test: damaged uploads and settings get a 4xx with one JSON line, never
a 500, and every acknowledged segment is stored.

The bodies come from :mod:`toolwatch.io._fuzz` (valid files written by NumPy, npTDMS and
the other formats' own libraries, then bit flips, truncations, splices, inserts, deletes,
huge declared sizes); the JSON bodies are valid settings and feature posts damaged by the
same :func:`~toolwatch.io._fuzz.mutate`.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import func, select

from toolwatch.io._fuzz import FS, corpus, mutate, seeds
from toolwatch.service import ServiceConfig, Storage, UploadLimits, create_app, issue_token
from toolwatch.service._settings import monitor_keywords
from toolwatch.service._storage import segments

SETTINGS = {"extractor": {"kind": "signal_stats", "channel": "output"},
            "monitor": {"arl": False, "window": 5, "run_length": 3},
            "teach_in_segments": 100000, "channels": ["spindle", "base"]}


@pytest.fixture
def client(sqlite_url: str):
    storage = Storage(sqlite_url)
    token = issue_token(storage, "M1")
    app = create_app(ServiceConfig(database=sqlite_url,
                                   limits=UploadLimits(max_bytes=1_000_000,
                                                       max_samples=100_000)))
    with TestClient(app, raise_server_exceptions=True) as c:
        c.headers["Authorization"] = f"Bearer {token}"
        r = c.put("/api/v1/machines/M1/operations/op", json=SETTINGS)
        assert r.status_code == 200, r.text
        c.storage = storage  # type: ignore[attr-defined]
        yield c
    storage.dispose()


def _check_answer(r, what: str) -> None:
    assert r.status_code < 500, f"{what}: {r.status_code} {r.text[:300]}"
    body = r.json()
    if r.status_code >= 400:
        detail = body["detail"]
        assert isinstance(detail, str) and detail and "\n" not in detail, (what, body)
        assert r.headers.get("connection") == "close", what


def _n_stored(storage: Storage) -> int:
    with storage.read() as conn:
        return int(conn.execute(select(func.count()).select_from(segments)).scalar_one())


def test_fuzzed_uploads_never_get_a_500_and_acknowledged_ones_are_stored(client):
    bodies = [*corpus("npy", 240, seed=11), *corpus("tdms", 120, seed=12),
              *[item for kind in ("npz", "wav", "h5", "mat5", "csv")
                for item in corpus(kind, 12, seed=13)],
              *seeds("npy"), *seeds("tdms")]
    acknowledged = set()
    statuses: dict[int, int] = {}
    for i, (name, body) in enumerate(bodies):
        r = client.post("/api/v1/machines/M1/segments", content=body,
                        params={"tool": "T1", "operation": "op", "segment_id": f"f{i}",
                                "fs": FS})
        _check_answer(r, name)
        statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
        if r.status_code == 200:
            assert r.json()["segment_id"] == f"f{i}"
            acknowledged.add(f"f{i}")
    # the valid seeds are accepted, most damaged files refused, none lost
    assert statuses.get(200, 0) >= len(seeds("npy")) - 1 + len(seeds("tdms"))
    assert sum(n for code, n in statuses.items() if 400 <= code < 500) > len(bodies) // 2
    assert _n_stored(client.storage) == len(acknowledged)
    with client.storage.read() as conn:
        stored = set(conn.execute(select(segments.c.segment_id)).scalars())
    assert stored == acknowledged


def test_fuzzed_settings_and_feature_posts_never_get_a_500(client):
    rng = np.random.default_rng(21)
    settings = json.dumps(SETTINGS).encode()
    features = json.dumps({"tool": "T9", "operation": "op2", "segment_id": "x",
                           "features": [0.5, 1.5, -2.0, 3.25]}).encode()
    r = client.put("/api/v1/machines/M1/operations/op2",
                   json={**SETTINGS, "channels": None, "teach_in_segments": 1000})
    assert r.status_code == 200, r.text
    accepted = 0
    for _ in range(150):
        body = mutate(settings, rng)
        r = client.put("/api/v1/machines/M1/operations/fz", content=body,
                       headers={"content-type": "application/json"})
        _check_answer(r, f"settings {body[:80]!r}")
        accepted += r.status_code == 200
    for i in range(100):
        body = mutate(features, rng).replace(b'"x"', f'"x{i}"'.encode())
        r = client.post("/api/v1/machines/M1/features", content=body,
                        headers={"content-type": "application/json"})
        _check_answer(r, f"features {body[:80]!r}")
    # the service still works after the fuzzing
    r = client.post("/api/v1/machines/M1/features",
                    json={"tool": "T9", "operation": "op2", "segment_id": "after",
                          "features": [1.0, 2.0, 3.0, 4.0]})
    assert r.status_code == 200, r.text
    assert accepted < 150  # the mutations do damage (most settings are refused)


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner,
                                                                max_size=4),
    max_leaves=20)
_KEYS = st.sampled_from(["extractor", "monitor", "teach_in_segments", "teach_in_seconds",
                         "channels", "wear", "window", "kind", "channel", "arl"])


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory):
    url = f"sqlite:///{tmp_path_factory.mktemp('fz') / 'toolwatch.db'}"
    storage = Storage(url)
    token = issue_token(storage, "M1")
    with TestClient(create_app(ServiceConfig(database=url))) as c:
        c.headers["Authorization"] = f"Bearer {token}"
        yield c
    storage.dispose()


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(body=st.dictionaries(_KEYS, _JSON, max_size=5) | _JSON | st.fixed_dictionaries(
    {"extractor": st.just(SETTINGS["extractor"]),
     "monitor": st.dictionaries(st.sampled_from(monitor_keywords()), _JSON, max_size=4)},
    optional={"teach_in_segments": _JSON, "teach_in_seconds": _JSON}),
       route=st.sampled_from(["operations", "features", "wear"]))
def test_random_json_bodies_never_get_a_500(shared, body, route):
    path = {"operations": "/api/v1/machines/M1/operations/h",
            "features": "/api/v1/machines/M1/features",
            "wear": "/api/v1/machines/M1/tools/T1/wear"}[route]
    text = json.dumps(body, allow_nan=True)  # NaN/Infinity literals as a client may send
    method = shared.put if route == "operations" else shared.post
    r = method(path, content=text, headers={"content-type": "application/json"})
    _check_answer(r, f"{route} {text[:120]}")


def test_fuzzed_posts_and_reads_never_get_a_500_on_postgresql(pg_url):
    """PostgreSQL refuses what SQLite stores (NUL in text, Inf/NaN in JSON): the corpus
    once more on it, smaller, with reads whose names hold NUL and control characters."""
    storage = Storage(pg_url)
    token = issue_token(storage, "M1")
    rng = np.random.default_rng(31)
    try:
        with TestClient(create_app(ServiceConfig(database=pg_url))) as c:
            c.headers["Authorization"] = f"Bearer {token}"
            assert c.put("/api/v1/machines/M1/operations/op", json=SETTINGS).status_code == 200
            acknowledged = set()
            for i, (name, body) in enumerate([*corpus("npy", 60, seed=41),
                                              *corpus("tdms", 20, seed=42), *seeds("npy")]):
                r = c.post("/api/v1/machines/M1/segments", content=body,
                           params={"tool": "T1", "operation": "op", "segment_id": f"p{i}",
                                   "fs": FS})
                _check_answer(r, name)
                if r.status_code == 200:
                    acknowledged.add(f"p{i}")
            settings_body = json.dumps(SETTINGS).encode()
            for _ in range(40):
                body = mutate(settings_body, rng)
                r = c.put("/api/v1/machines/M1/operations/fz", content=body,
                          headers={"content-type": "application/json"})
                _check_answer(r, f"settings {body[:80]!r}")
            for target in ("/api/v1/machines/M1/tools/%00/history",
                           "/api/v1/machines/M1/tools/a%1Bb/features",
                           "/api/v1/alarms?machine=a%00b", "/api/v1/machines/%00/tools/T1/history"):
                _check_answer(c.get(target), target)
            r = c.post("/api/v1/machines/M1/features", json={
                "tool": "T1", "operation": "op", "segment_id": "nul\u0000", "features": [1.0]})
            _check_answer(r, "NUL segment id")
        assert _n_stored(storage) == len(acknowledged) >= len(seeds("npy")) - 1
    finally:
        storage.dispose()
