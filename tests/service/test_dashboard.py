"""The dashboard in a real browser: Playwright driving Debian's Chromium."""

from __future__ import annotations

import httpx
import numpy as np
import pytest
from svc_helpers import MONITOR, STATS, Server, admin_token, feature_stream, service_env

pytestmark = [pytest.mark.browser, pytest.mark.slow,
              pytest.mark.filterwarnings("ignore::UserWarning")]

#: Upper bound of each wait for a page condition (a shared CI machine can be slow to start
#: Chromium and to render); every wait ends as soon as its condition holds.
WAIT_MS = 60000

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


def wait(page, selector: str) -> None:
    """Wait until ``selector`` matches (Playwright's selector engine, no page eval)."""
    page.wait_for_selector(selector, state="attached", timeout=WAIT_MS)


def test_chart_updates_live_after_a_post(tmp_path, servers, request):
    from playwright.sync_api import sync_playwright

    chromium = service_env("TOOLWATCH_TEST_CHROMIUM")
    db = f"sqlite:///{tmp_path / 'ui.db'}"
    token = admin_token(db)
    server = Server(db, tmp_path).start()
    servers.append(server)
    client = httpx.Client(headers={"Authorization": f"Bearer {token}"}, timeout=60)
    request.addfinalizer(client.close)
    n_train = 40
    r = client.put(f"{server.url}/api/v1/machines/M1/operations/op",
                   json={"extractor": STATS, "monitor": MONITOR, "teach_in_segments": n_train})
    assert r.status_code == 200
    X = feature_stream(21, n_train, 30, shift_at=3, drift=0.4)

    def post(i: int) -> dict:
        r = client.post(f"{server.url}/api/v1/machines/M1/features",
                        json={"tool": "T1", "operation": "op", "segment_id": f"s{i}",
                              "features": np.asarray(X[i]).tolist(), "time": float(i)})
        assert r.status_code == 200, r.text
        return r.json()

    for i in range(n_train + 5):
        post(i)
    r = client.post(f"{server.url}/api/v1/machines/M1/tools/T1/wear",
                    json={"vb_um": 120.0, "time": 10.0})
    assert r.status_code == 200, r.text
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS,
                                    timeout=WAIT_MS)
        try:
            page = browser.new_page()
            page.goto(f"{server.url}/", timeout=WAIT_MS)
            page.click("#tool-M1-T1", timeout=WAIT_MS)
            # waits by selector: the page's CSP forbids the eval of wait_for_function
            wait(page, '#chart[data-points="5"]')
            chart = page.locator("#chart")
            assert chart.locator("canvas").count() == 1  # drawn by uPlot
            assert float(chart.get_attribute("data-limit")) > 0
            assert chart.get_attribute("data-vb") == "1"
            assert page.locator("#features").get_attribute("data-lines") == "5"
            wait(page, "#live.on")
            # new segments arrive over the event stream: the chart follows without a reload
            results = [post(i) for i in range(n_train + 5, len(X))]
            wait(page, f'#chart[data-points="{len(X) - n_train}"]')
            n_alarm = sum(r["alarm"] for r in results)
            assert n_alarm > 0
            assert int(page.locator("#chart").get_attribute("data-alarms")) == n_alarm
            wait(page, "#alarms tbody tr")
            assert page.locator("#alarms tbody tr").count() == 1
            assert "ALARM" in page.locator("#status").text_content()
        finally:
            browser.close()
