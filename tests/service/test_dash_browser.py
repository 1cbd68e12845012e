"""The operator dashboard in real Chromium (Playwright): a tile going learning -> OK ->
alarm -> acknowledged -> new life, tick labels on both axes, export, tool change, and a
failed teach-in shown with its error.

With ``TOOLWATCH_SCREENSHOTS=docs/img`` the screenshots of each state are written there
(the ones docs/service.md shows); otherwise into the test's temporary folder.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import httpx
import pytest
from PIL import Image
from svc_helpers import MONITOR, STATS, Server, admin_token, feature_stream, service_env
from test_dashboard import CHROMIUM_ARGS, WAIT_MS

from toolwatch.features import from_config

pytestmark = [pytest.mark.browser, pytest.mark.slow,
              pytest.mark.filterwarnings("ignore::UserWarning")]

N_TRAIN = 40
DIM = len(from_config(STATS).names)


def numbers(labels: list[str]) -> list[float]:
    return [float(t) for t in labels]


def test_operator_dashboard_from_teach_in_to_tool_change(tmp_path, servers, request):
    from playwright.sync_api import expect, sync_playwright

    chromium = service_env("TOOLWATCH_TEST_CHROMIUM")
    shots = Path(os.environ.get("TOOLWATCH_SCREENSHOTS") or tmp_path)
    shots.mkdir(parents=True, exist_ok=True)
    db = f"sqlite:///{tmp_path / 'ui.db'}"
    token = admin_token(db)
    server = Server(db, tmp_path).start()
    servers.append(server)
    client = httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {token}"},
                          timeout=60)
    request.addfinalizer(client.close)
    r = client.put("/api/v1/machines/M1/operations/face-mill",
                   json={"extractor": STATS, "monitor": MONITOR, "teach_in_segments": N_TRAIN})
    assert r.status_code == 200, r.text
    X = feature_stream(31, N_TRAIN, 200, shift_at=25, dim=DIM, drift=0.12)
    answers: list[dict] = []

    def post(n: int) -> None:
        for _ in range(n):
            i = len(answers)
            r = client.post("/api/v1/machines/M1/features",
                            json={"tool": "T7", "operation": "face-mill", "segment_id": f"s{i}",
                                  "features": X[i].tolist(), "time": 1.8e9 + 5.0 * i})
            assert r.status_code == 200, r.text
            answers.append(r.json())

    post(N_TRAIN // 2)
    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS,
                                    timeout=WAIT_MS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 820},
                                    accept_downloads=True)
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"{server.url}/", timeout=WAIT_MS)

            # (waits by selector: the page's CSP forbids the eval of wait_for_function)
            def wait(selector: str) -> None:
                page.wait_for_selector(selector, state="attached", timeout=WAIT_MS)

            def tile_state(expected: str) -> None:
                wait(f'#tool-M1-T7[data-state="{expected}"]')

            def shot(name: str) -> None:
                page.wait_for_timeout(300)  # let uPlot finish its frame
                png = Image.open(io.BytesIO(page.screenshot())).convert("RGB")
                png.quantize(colors=128, method=Image.Quantize.FASTOCTREE).save(
                    shots / f"dash-{name}.png", optimize=True)

            # the first tool is selected without a click: the chart is not empty
            tile_state("learning")
            wait(f'#chart[data-segments="{N_TRAIN // 2}"]')
            assert page.locator("#tool-M1-T7 .word").text_content() == "learning"
            assert page.locator("#features").get_attribute("data-label") == \
                "signal statistics (output channel)"
            assert "signal statistics" in page.locator("#features-caption").text_content()
            wait("#live.on")
            shot("learning")

            post(N_TRAIN // 2 + 10)  # the rest of the teach-in and 10 monitored segments
            assert not any(a["above"] for a in answers[N_TRAIN:])
            tile_state("ok")
            wait('#chart[data-points="10"]')
            chart = page.locator("#chart")
            assert chart.get_attribute("data-training") == str(N_TRAIN)
            assert float(chart.get_attribute("data-limit")) == pytest.approx(answers[-1]["limit"])
            # tick labels on both axes: segment numbers along x, T² values up y
            xt = numbers(json.loads(chart.get_attribute("data-ticksx")))
            yt = numbers(json.loads(chart.get_attribute("data-ticksy")))
            assert len(xt) >= 3 and min(xt) >= 0 and max(xt) <= len(answers) + 1
            assert len(yt) >= 3 and yt == sorted(yt)
            assert max(yt) >= 0.5 * answers[-1]["limit"]
            assert page.locator("#tool-M1-T7 .word").text_content() == "OK"
            shot("ok")
            page.check("#log-scale")
            wait('#chart[data-scale="log"]')
            log_ticks = numbers(json.loads(chart.get_attribute("data-ticksy")))
            assert all(t > 0 for t in log_ticks) and log_ticks != yt
            page.uncheck("#log-scale")

            while not answers[-1]["alarm"]:  # the drift: until the run rule fires
                post(1)
            tile_state("alarm")
            assert page.locator("#tool-M1-T7 .word").text_content() == "ALARM"
            expect(page.locator("#tool-M1-T7")).to_have_css("animation-name", "flash")
            wait("#alarms tr.open")
            assert page.locator("#alarms tr.open").count() == 1
            shot("alarm")

            # acknowledge: token, reason, who; the tile stops flashing (its animation)
            page.fill("#token", token)
            page.dispatch_event("#token", "change")
            page.click("#alarms tr.open .ack-button")
            page.select_option("#ack-reason", "worn")
            page.fill("#ack-by", "A. Operator")
            page.fill("#ack-note", "flank wear visible")
            page.click("#ack-submit")
            tile_state("acknowledged")
            wait("#alarms tr.done")
            assert page.locator("#alarms tr.open").count() == 0
            expect(page.locator("#tool-M1-T7")).to_have_css("animation-name", "none")
            row = page.locator("#alarms tr.done td.ack").text_content()
            assert row.startswith("worn, A. Operator") and "flank wear visible" in row
            wait('#record:has-text("1 acknowledged")')
            shot("acknowledged")

            # export the history: one row per segment, the answers' T²
            with page.expect_download(timeout=WAIT_MS) as info:
                page.click("#export-csv")
            download = info.value
            assert download.suggested_filename.endswith("_history.csv")
            rows = list(csv.DictReader(io.StringIO(Path(download.path()).read_text())))
            assert len(rows) == len(answers)
            assert [float(r["statistic"]) if r["statistic"] else None for r in rows] == \
                [a["statistic"] for a in answers]

            # a tool change: the new life starts in "learning", not in the old alarm
            page.click("#change-tool")
            page.click("#change-confirm")
            tile_state("learning")
            wait('#chart[data-segments="0"]')
            assert f"(life {answers[0]['life']})" not in page.locator("#title").text_content()
            shot("new-life")

            # a teach-in too short for the chart: tool T8's tile says "failed", with why
            r = client.put("/api/v1/machines/M1/operations/drill",
                           json={"extractor": STATS, "monitor": MONITOR,
                                 "teach_in_segments": 10})
            assert r.status_code == 200, r.text
            for i in range(10):
                r = client.post("/api/v1/machines/M1/features",
                                json={"tool": "T8", "operation": "drill", "segment_id": f"d{i}",
                                      "features": X[i].tolist(), "time": 1.8e9 + 5.0 * i})
                assert r.status_code == 200, r.text
            wait('#tool-M1-T8[data-state="failed"]')
            page.click("#tool-M1-T8")
            wait('#error:has-text("training has 10 samples")')
            assert page.locator("#state").text_content() == "failed"
            shot("failed")
        finally:
            browser.close()
    assert errors == []  # no script error, no refused resource (the CSP allows only 'self')
