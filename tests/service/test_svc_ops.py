"""Operations: ``/metrics`` (read back with prometheus-client's own text parser, an
independent route from the counters), ``/health``, and the queue-depth gauge."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families
from svc_helpers import MONITOR, STATS, feature_stream

from toolwatch.features import from_config
from toolwatch.service import ServiceConfig, Storage, create_app, issue_token

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # short teach-ins

N_TRAIN = 60
DIM = len(from_config(STATS).names)


@pytest.fixture
def api(sqlite_url: str):
    storage = Storage(sqlite_url)
    token = issue_token(storage, "M1")
    with TestClient(create_app(ServiceConfig(database=sqlite_url))) as client:
        client.headers["Authorization"] = f"Bearer {token}"
        r = client.put("/api/v1/machines/M1/operations/op",
                       json={"extractor": STATS, "monitor": MONITOR,
                             "teach_in_segments": N_TRAIN})
        assert r.status_code == 200, r.text
        yield client
    storage.dispose()


def scrape(client: TestClient) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    r = client.get("/metrics")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/plain; version=")
    out = {}
    for family in text_string_to_metric_families(r.text):
        for sample in family.samples:
            out[(sample.name, tuple(sorted(sample.labels.items())))] = sample.value
    return out


def total(samples, name: str, **labels: str) -> float:
    return sum(v for (n, lab), v in samples.items()
               if n == name and all(dict(lab).get(k) == val for k, val in labels.items()))


def post(client: TestClient, x, sid: str):
    return client.post("/api/v1/machines/M1/features",
                       json={"tool": "T1", "operation": "op", "segment_id": sid,
                             "features": np.asarray(x).tolist()})


def test_metrics_count_posts_latency_alarms_and_errors(api):
    X = feature_stream(5, N_TRAIN, 60, shift_at=5, dim=DIM, drift=0.5)
    answers = []
    for i, x in enumerate(X):
        r = post(api, x, f"s{i}")
        assert r.status_code == 200, r.text
        answers.append(r.json())
    assert post(api, X[3], "s3").json()["duplicate"]          # a repeat: stored answer
    assert post(api, X[4], "s3").status_code == 409           # same id, other data
    assert api.post("/api/v1/machines/M1/features", json={"tool": "T1"}).status_code == 422
    assert api.get("/api/v1/machines", headers={"Authorization": "Bearer x"}).status_code == 200
    assert api.post("/api/v1/machines/M1/features", headers={"Authorization": "Bearer x"},
                    json={"tool": "T1", "segment_id": "a", "features": [1.0]}
                    ).status_code == 401
    m = scrape(api)
    n = len(X)
    n_learning = sum(a["phase"] == "learning" for a in answers)
    assert total(m, "toolwatch_posts_total", machine="M1", kind="features") == n + 1
    assert total(m, "toolwatch_posts_total", duplicate="true") == 1
    # the repeat of s3 is counted with the phase of its stored answer (learning)
    assert total(m, "toolwatch_posts_total", phase="learning") == n_learning + 1
    assert total(m, "toolwatch_posts_total", phase="monitoring") == n - n_learning
    # the latency histogram holds every scored, non-duplicate post, in seconds
    assert total(m, "toolwatch_segment_latency_seconds_count", kind="features") == n
    total_s = total(m, "toolwatch_segment_latency_seconds_sum", kind="features")
    assert total_s == pytest.approx(sum(a["latency_ms"] for a in answers) / 1000.0, rel=1e-6)
    # alarms: the onsets the API lists
    onsets = api.get("/api/v1/alarms", params={"machine": "M1"}).json()
    assert len(onsets) >= 1
    assert total(m, "toolwatch_alarms_total", machine="M1", kind="chart") == len(onsets)
    # errors by status, requests by route template
    assert total(m, "toolwatch_errors_total", status="409") == 1
    assert total(m, "toolwatch_errors_total", status="422") == 1
    assert total(m, "toolwatch_errors_total", status="401") == 1
    route = "/api/v1/machines/{machine}/features"
    assert total(m, "toolwatch_http_requests_total", route=route, status="200") == n + 1
    assert total(m, "toolwatch_http_request_duration_seconds_count", route=route) == n + 4
    assert total(m, "toolwatch_queue_depth") == 0
    assert total(m, "toolwatch_unhandled_exceptions_total") == 0


def test_queue_depth_counts_posts_in_flight(api, monkeypatch):
    engine = api.app.state.engine
    release = threading.Event()
    entered = threading.Event()
    original = engine.score_features

    def slow(*args, **kwargs):
        entered.set()
        release.wait(30)
        return original(*args, **kwargs)

    monkeypatch.setattr(engine, "score_features", slow)
    x = feature_stream(1, 1, 0, 0, dim=DIM)[0]
    answers = []
    workers = [threading.Thread(target=lambda i=i: answers.append(post(api, x * (i + 1),
                                                                         f"q{i}")))
               for i in range(2)]
    for w in workers:
        w.start()
    assert entered.wait(30)
    deadline = time.monotonic() + 30
    while total(scrape(api), "toolwatch_queue_depth") < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    m = scrape(api)
    assert total(m, "toolwatch_queue_depth") == 2
    assert total(m, "toolwatch_requests_in_progress") == 3  # the two posts and this scrape
    release.set()
    for w in workers:
        w.join(30)
    assert [a.status_code for a in answers] == [200, 200]
    assert total(scrape(api), "toolwatch_queue_depth") == 0


def test_health_reports_the_database(api):
    for path in ("/health", "/api/v1/health"):
        r = api.get(path)
        assert r.status_code == 200
        assert r.json()["status"] == "ok" and r.json()["database"] == "ok"
