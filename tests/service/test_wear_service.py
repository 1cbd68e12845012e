"""The wear estimate in the service: scored, stored and served like the chart."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from svc_helpers import STATS

from toolwatch.monitor import Monitor
from toolwatch.monitor._wear import WearEstimator
from toolwatch.service import ServiceConfig, Storage, create_app, issue_token
from toolwatch.service._notify import EventFeed
from toolwatch.service._upload import features_digest

# short training sets on purpose: the monitor rightly warns that its limit extrapolates
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

N_TRAIN, N_LIFE, DIM = 30, 90, 4


def wear_lives(seed: int = 3, K: int = 13):
    """K lives of N_LIFE rows whose 4 features follow VB (100 -> 400 µm) plus noise."""
    rng = np.random.default_rng(seed)
    w = rng.standard_normal(DIM)
    vb = np.tile(np.linspace(100, 400, N_LIFE), K) + rng.normal(0, 3, K * N_LIFE)
    X = 0.1 * vb[:, None] * w + rng.standard_normal((K * N_LIFE, DIM))
    return X, vb, np.repeat([f"L{k}" for k in range(K)], N_LIFE)


@pytest.fixture
def trained():
    """A monitor trained on the new tool's first rows, with a wear estimate from 12 others."""
    X, vb, lives = wear_lives()
    new = lives == "L12"
    est = WearEstimator(n_components=DIM, limit=300.0, run_length=3)
    est.fit(X[~new], vb[~new], lives[~new])
    mon = Monitor(window=5, arl=False).fit(X[new][:N_TRAIN])
    mon.wear_estimate_ = est.to_dict()
    return mon, est, X[new][N_TRAIN:], vb[new][N_TRAIN:]


def stream(engine, X, tool="T1"):
    return [engine.score_features("M1", tool, "op", f"{tool}-{i}", x, features_digest(x),
                                  at=float(i)) for i, x in enumerate(X)]


def test_each_segment_gets_the_offline_estimate_interval_and_alarm(engine, trained):
    mon, est, X, vb = trained
    issue_token(engine.storage, "M1")
    events = []
    engine.listeners.append(events.append)
    engine.register_monitor("M1", "T1", "op", json.dumps(mon.to_dict()), extractor=STATS)
    results = stream(engine, X)
    offline = est.score(X)
    np.testing.assert_allclose([r.wear_um for r in results], offline.estimate, rtol=1e-12)
    np.testing.assert_allclose([r.wear_lower_um for r in results], offline.lower, rtol=1e-12)
    np.testing.assert_allclose([r.wear_upper_um for r in results], offline.upper, rtol=1e-12)
    assert [r.wear_run for r in results] == offline.run_length_at.tolist()
    assert offline.alarm_index is not None and vb[offline.alarm_index] > 250
    first = next(i for i, r in enumerate(results) if r.wear_alarm)
    assert first == offline.alarm_index
    assert results[-1].wear_alarm  # the worn end of the life stays in alarm (dashboard test)
    # the chart is scored as before, beside the estimate
    chart = mon.score(X)
    np.testing.assert_allclose([r.statistic for r in results], chart.statistic, rtol=1e-12)

    onsets = engine.alarm_list("M1", kind="wear")
    assert [a["segment_id"] for a in onsets] == [f"T1-{first}"]
    assert onsets[0]["wear_lower_um"] >= onsets[0]["limit"] == 300.0
    assert [e["seq"] for e in events if e["type"] == "wear_alarm"] == [results[first].seq]
    history = engine.history("M1", "T1")
    assert history["wear_estimate"]["limit_um"] == 300.0
    assert [s["wear_um"] for s in history["segments"]] == [r.wear_um for r in results]
    again = engine.score_features("M1", "T1", "op", "T1-5", X[5], features_digest(X[5]))
    assert again.duplicate and again.wear_um == results[5].wear_um
    assert again.wear_run == results[5].wear_run


def test_a_life_without_a_wear_estimate_answers_none(engine, trained):
    mon, _, X, _ = trained
    mon.wear_estimate_ = None
    issue_token(engine.storage, "M1")
    engine.register_monitor("M1", "T1", "op", json.dumps(mon.to_dict()), extractor=STATS)
    r = stream(engine, X[:3])[-1]
    assert r.statistic is not None
    assert (r.wear_um, r.wear_lower_um, r.wear_run, r.wear_alarm) == (None, None, None, None)
    assert engine.history("M1", "T1")["wear_estimate"] is None


def test_http_answer_alarm_list_and_live_events_carry_the_estimate(sqlite_url, trained):
    mon, est, X, _ = trained
    storage = Storage(sqlite_url)
    token = issue_token(storage, "M1")
    feed = EventFeed(storage)
    app = create_app(ServiceConfig(database=sqlite_url))
    with TestClient(app) as client:
        client.headers["Authorization"] = f"Bearer {token}"
        r = client.post("/api/v1/machines/M1/monitors",
                        data={"tool": "T1", "operation": "op", "extractor": json.dumps(STATS)},
                        files={"monitor": ("m.json", json.dumps(mon.to_dict()))})
        assert r.status_code == 200, r.text
        answers = []
        for i, x in enumerate(X):
            r = client.post("/api/v1/machines/M1/features",
                            json={"tool": "T1", "operation": "op", "segment_id": f"s{i}",
                                  "features": x.tolist(), "time": float(i)})
            assert r.status_code == 200, r.text
            answers.append(r.json())
        offline = est.score(X)
        np.testing.assert_allclose([a["wear_um"] for a in answers], offline.estimate,
                                   rtol=1e-12)
        assert [a["wear_alarm"] for a in answers] == (offline.run_length_at >= 3).tolist()
        wear_alarms = client.get("/api/v1/alarms", params={"kind": "wear"}).json()
        assert [a["seq"] for a in wear_alarms] == [offline.alarm_index + 1]
        assert client.get("/api/v1/alarms", params={"kind": "nonsense"}).status_code == 422
        hist = client.get("/api/v1/machines/M1/tools/T1/history").json()
        assert hist["wear_estimate"]["coverage"] == 0.9
    events = feed.poll()
    segs = [e for e in events if e["type"] == "segment"]
    assert [e["wear_um"] for e in segs] == [a["wear_um"] for a in answers]
    assert [e["seq"] for e in events if e["type"] == "wear_alarm"] == [offline.alarm_index + 1]
    storage.dispose()


def test_a_wear_estimate_of_other_features_is_refused(engine, trained):
    mon, _, _, _ = trained
    X, vb, lives = wear_lives(K=3)
    other = WearEstimator(n_components=2, weighting="point").fit(X[:, :3], vb, lives)
    mon.wear_estimate_ = other.to_dict()
    issue_token(engine.storage, "M1")
    with pytest.raises(ValueError, match="wear estimate was trained on 3 features but the "
                                         "monitor on 4"):
        engine.register_monitor("M1", "T1", "op", json.dumps(mon.to_dict()), extractor=STATS)
    mon.wear_estimate_ = {"format": "something/1"}
    with pytest.raises(ValueError, match="not a toolwatch wear estimate"):
        engine.register_monitor("M1", "T1", "op", json.dumps(mon.to_dict()), extractor=STATS)


@pytest.mark.browser
@pytest.mark.slow
def test_dashboard_draws_the_estimate_beside_the_chart(tmp_path, servers, request, trained):
    import httpx
    from playwright.sync_api import sync_playwright
    from svc_helpers import Server, admin_token, service_env
    from test_dashboard import CHROMIUM_ARGS, WAIT_MS, wait

    chromium = service_env("TOOLWATCH_TEST_CHROMIUM")
    mon, est, X, _ = trained
    db = f"sqlite:///{tmp_path / 'ui.db'}"
    token = admin_token(db)
    server = Server(db, tmp_path).start()
    servers.append(server)
    client = httpx.Client(headers={"Authorization": f"Bearer {token}"}, timeout=60)
    request.addfinalizer(client.close)
    r = client.post(f"{server.url}/api/v1/machines/M1/monitors",
                    data={"tool": "T1", "operation": "op", "extractor": json.dumps(STATS)},
                    files={"monitor": ("m.json", json.dumps(mon.to_dict()))})
    assert r.status_code == 200, r.text
    for i, x in enumerate(X):
        r = client.post(f"{server.url}/api/v1/machines/M1/features",
                        json={"tool": "T1", "operation": "op", "segment_id": f"s{i}",
                              "features": x.tolist(), "time": float(i)})
        assert r.status_code == 200, r.text
    n_alarm = int((est.score(X).run_length_at >= est.run_length).sum())
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS,
                                    timeout=WAIT_MS)
        try:
            page = browser.new_page()
            page.goto(f"{server.url}/", timeout=WAIT_MS)
            page.click("#tool-M1-T1", timeout=WAIT_MS)
            wait(page, f'#wear[data-points="{len(X)}"]')
            panel = page.locator("#wear")
            assert panel.locator("canvas").count() == 1  # drawn by uPlot
            offline = est.score(X)
            banded = int((np.isfinite(offline.lower) & np.isfinite(offline.upper)).sum())
            assert int(panel.get_attribute("data-band")) == banded > 0
            assert float(panel.get_attribute("data-limit")) == est.limit
            assert int(panel.get_attribute("data-alarms")) == n_alarm > 0
            assert "WEAR ALARM" in page.locator("#status").text_content()
            wait(page, "#alarms tbody tr")
            shots = os.environ.get("TOOLWATCH_SCREENSHOTS")
            if shots:  # docs/service.md's picture of the wear panel
                from PIL import Image

                page.set_viewport_size({"width": 1200, "height": 1000})
                page.wait_for_timeout(500)
                png = Image.open(io.BytesIO(page.screenshot())).convert("RGB")
                png.quantize(colors=128, method=Image.Quantize.FASTOCTREE).save(
                    Path(shots) / "dash-wear.png", optimize=True)
        finally:
            browser.close()


def test_an_operation_wear_estimate_goes_into_every_tool_taught_in(engine):
    from toolwatch.features import from_config

    names = list(from_config(STATS).names)
    rng = np.random.default_rng(5)
    K, n = 13, 40
    w = rng.standard_normal(len(names))
    vb = np.tile(np.linspace(100, 400, n), K)
    X = 0.1 * vb[:, None] * w + rng.standard_normal((K * n, len(names)))
    lives = np.repeat(np.arange(K), n)
    est = WearEstimator(n_components=len(names), run_length=3).fit(
        X[lives > 0], vb[lives > 0], lives[lives > 0], feature_names=names)
    issue_token(engine.storage, "M1")
    other = WearEstimator(n_components=2, weighting="point").fit(X[:, :4], vb, lives)
    with pytest.raises(ValueError, match="wear estimate was trained on 4 features"):
        engine.configure_operation("M1", "op", STATS, {"window": 5, "arl": False},
                                   teach_in_segments=N_TRAIN, wear=other.to_dict())
    engine.configure_operation("M1", "op", STATS, {"window": 5, "arl": False},
                               teach_in_segments=N_TRAIN, wear=est.to_dict())
    new = X[lives == 0]
    results = stream(engine, new)
    assert all(r.wear_um is None for r in results[:N_TRAIN])
    offline = est.score(new[N_TRAIN:])
    np.testing.assert_allclose([r.wear_um for r in results[N_TRAIN:]], offline.estimate,
                               rtol=1e-12)
    assert [r.wear_run for r in results[N_TRAIN:]] == offline.run_length_at.tolist()
    assert engine.history("M1", "T1")["wear_estimate"]["run_length"] == 3
