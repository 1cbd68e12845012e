"""The dashboard with read authentication on, in real Chromium: refused without a token,
working once a read token is entered (tiles, chart, live stream through
``?access_token=``), with no Content-Security-Policy violation on the way."""

from __future__ import annotations

import httpx
import pytest
from svc_helpers import MONITOR, STATS, Server, admin_token, feature_stream, service_env
from test_dashboard import CHROMIUM_ARGS, WAIT_MS

from toolwatch.features import from_config
from toolwatch.service import Storage, issue_token

pytestmark = [pytest.mark.browser, pytest.mark.slow,
              pytest.mark.filterwarnings("ignore::UserWarning")]

DIM = len(from_config(STATS).names)


def test_the_dashboard_works_with_read_auth_once_a_token_is_entered(tmp_path, servers,
                                                                   request):
    from playwright.sync_api import sync_playwright

    chromium = service_env("TOOLWATCH_TEST_CHROMIUM")
    db = f"sqlite:///{tmp_path / 'ra.db'}"
    admin = admin_token(db)
    storage = Storage(db)
    reader = issue_token(storage, "*", "read")
    storage.dispose()
    server = Server(db, tmp_path, "--read-auth").start()
    servers.append(server)
    client = httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {admin}"},
                          timeout=60)
    request.addfinalizer(client.close)
    r = client.put("/api/v1/machines/M1/operations/op",
                   json={"extractor": STATS, "monitor": MONITOR, "teach_in_segments": 30})
    assert r.status_code == 200, r.text
    X = feature_stream(3, 30, 0, shift_at=0, dim=DIM)
    for i in range(12):
        r = client.post("/api/v1/machines/M1/features",
                        json={"tool": "T1", "operation": "op", "segment_id": f"s{i}",
                              "features": X[i].tolist()})
        assert r.status_code == 200, r.text
    violations: list[str] = []
    refused: list[int] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS,
                                    timeout=WAIT_MS)
        try:
            page = browser.new_page(viewport={"width": 1100, "height": 760})
            page.on("console", lambda m: violations.append(m.text)
                    if "Content Security Policy" in m.text else None)
            page.on("response", lambda resp: refused.append(resp.status)
                    if resp.status == 401 else None)
            page.goto(f"{server.url}/", timeout=WAIT_MS)
            page.wait_for_selector("#token", state="attached", timeout=WAIT_MS)
            page.wait_for_timeout(1000)
            assert refused, "the dashboard's reads were not refused without a token"
            assert page.locator("#tiles .tile").count() == 0
            page.fill("#token", reader)
            page.dispatch_event("#token", "change")
            page.reload(timeout=WAIT_MS)  # the token stays for the tab (sessionStorage)
            page.wait_for_selector('#tool-M1-T1[data-state="learning"]', state="attached",
                                   timeout=WAIT_MS)
            page.wait_for_selector('#chart[data-segments="12"]', state="attached",
                                   timeout=WAIT_MS)
            page.wait_for_selector("#live.on", state="attached", timeout=WAIT_MS)
            r = client.post("/api/v1/machines/M1/features",
                            json={"tool": "T1", "operation": "op", "segment_id": "s12",
                                  "features": X[12].tolist()})
            assert r.status_code == 200
            page.wait_for_selector('#chart[data-segments="13"]', state="attached",
                                   timeout=WAIT_MS)  # a live update over the stream
        finally:
            browser.close()
    assert violations == []
    log = server.log.read_text()
    assert reader not in log and admin not in log
