"""Alarm handling: states per tool, acknowledgements, the alarm record, exports, and
teach-ins that fail (the life "failed", later posts refused with a 4xx, never a 500)."""

from __future__ import annotations

import csv
import io
import re

import numpy as np
import pytest
from fastapi.testclient import TestClient
from scipy.stats import poisson
from sqlalchemy import text, update
from svc_helpers import MONITOR, STATS, feature_stream

from toolwatch.features import from_config
from toolwatch.service import ServiceConfig, Storage, create_app, issue_token
from toolwatch.service._storage import segments

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # short teach-ins

N_TRAIN = 30  # the chart needs components + window = 8 + 20
NAMES = list(from_config(STATS).names)


@pytest.fixture
def api(sqlite_url: str):
    storage = Storage(sqlite_url)
    token = issue_token(storage, "M1")
    other = issue_token(storage, "M2")
    admin = issue_token(storage, "*")
    app = create_app(ServiceConfig(database=sqlite_url))
    with TestClient(app, raise_server_exceptions=False) as client:
        client.headers["Authorization"] = f"Bearer {token}"
        client.app_state = {"other": other, "admin": admin, "storage": storage}
        yield client
    storage.dispose()


def configure(client: TestClient, monitor: dict | None = None, teach_in: int = N_TRAIN):
    return client.put("/api/v1/machines/M1/operations/op",
                      json={"extractor": STATS, "monitor": MONITOR if monitor is None else monitor,
                            "teach_in_segments": teach_in})


def post(client: TestClient, x: np.ndarray, sid: str, tool: str = "T1"):
    return client.post("/api/v1/machines/M1/features",
                       json={"tool": tool, "operation": "op", "segment_id": sid,
                             "features": np.asarray(x).tolist()})


def stream(client: TestClient, X: np.ndarray, prefix: str = "s", tool: str = "T1") -> list[dict]:
    out = []
    for i, x in enumerate(X):
        r = post(client, x, f"{prefix}{i}", tool)
        assert r.status_code == 200, r.text
        out.append(r.json())
    return out


def tile(client: TestClient, tool: str = "T1") -> dict:
    r = client.get("/api/v1/tools")
    assert r.status_code == 200, r.text
    return next(t for t in r.json() if t["machine"] == "M1" and t["tool"] == tool)


def expected_state(answers: list[dict], acked: set[int], teach_in: int = N_TRAIN) -> str:
    """The state from the answers alone: onsets are answers whose alarm starts a run; the
    post that completes the teach-in is answered "learning", the life is then monitored."""
    last = answers[-1]
    if last["phase"] != "monitoring":
        return "learning" if last["seq"] < teach_in else "ok"
    onsets = [a["seq"] for i, a in enumerate(answers)
              if a["alarm"] and not (i and answers[i - 1]["alarm"])]
    if any(seq not in acked for seq in onsets):
        return "alarm"
    if last["alarm"]:
        return "acknowledged"
    return "warning" if last["above"] else "ok"


def test_states_follow_the_chart_and_the_acknowledgements(api):
    assert configure(api).status_code == 200
    X = feature_stream(7, N_TRAIN, 70, shift_at=15, dim=len(NAMES), drift=0.2)
    answers = []
    seen = set()
    for i, x in enumerate(X):
        r = post(api, x, f"s{i}")
        assert r.status_code == 200, r.text
        answers.append(r.json())
        state = tile(api)["state"]
        assert state == expected_state(answers, set()), i
        seen.add(state)
        if state == "alarm":
            break
    assert seen >= {"learning", "ok", "warning", "alarm"}  # the run counts 1..7 first
    assert tile(api)["feature_set"] == "signal statistics (output channel)"
    # the alarm is latched: it stays after a point under the limit, until acknowledged
    alarms = api.get("/api/v1/alarms", params={"machine": "M1"}).json()
    assert len(alarms) == 1 and alarms[0]["ack_reason"] is None
    r = api.post(f"/api/v1/machines/M1/alarms/{alarms[0]['id']}/ack",
                 json={"reason": "worn", "by": "A. Operator", "note": "flank wear 0.3 mm"})
    assert r.status_code == 200, r.text
    assert r.json()["reason"] == "worn" and r.json()["by"] == "A. Operator"
    acked = {alarms[0]["seq"]}
    assert tile(api)["state"] == expected_state(answers, acked) == "acknowledged"
    listed = api.get("/api/v1/alarms", params={"machine": "M1"}).json()[0]
    assert (listed["ack_reason"], listed["ack_by"], listed["ack_note"]) == \
        ("worn", "A. Operator", "flank wear 0.3 mm")
    assert listed["ack_time"] > 0
    # more drift: the same run goes on (acknowledged), until the tool is changed
    more = stream(api, X[len(answers):len(answers) + 5] + 3.0, prefix="more")
    answers += more
    assert tile(api)["state"] == expected_state(answers, acked)
    r = api.post("/api/v1/machines/M1/tools/T1/change", params={"operation": "op"})
    assert r.status_code == 200, r.text
    after = tile(api)
    assert after["state"] == "learning" and after["life"] != answers[0]["life"]
    assert after["n_segments"] == 0
    history = api.get("/api/v1/machines/M1/tools/T1/history").json()
    assert history["status"] == "learning" and history["life"] == after["life"]


def test_acknowledging_bad_input_is_a_4xx(api):
    assert configure(api).status_code == 200
    X = feature_stream(8, N_TRAIN, 25, shift_at=2, dim=len(NAMES), drift=0.8)
    stream(api, X)
    alarm = api.get("/api/v1/alarms").json()[0]
    url = f"/api/v1/machines/M1/alarms/{alarm['id']}/ack"
    cases = [
        ("/api/v1/machines/M1/alarms/9999/ack", {"reason": "worn", "by": "A"}, 404,
         "has no chart alarm 9999"),
        ("/api/v1/machines/NOPE/alarms/1/ack", {"reason": "worn", "by": "A"}, 404,
         "unknown machine"),
        (url, {"reason": "", "by": "A"}, 400, "reason must be one of worn, broken"),
        (url, {"reason": "tired", "by": "A"}, 400, "reason must be one of"),
        (url, {"reason": "worn", "by": "  "}, 400, "by .who acknowledges. is required"),
        (url, {"reason": "worn", "by": "A", "note": "x" * 501}, 400, "note must be"),
        (url, {"reason": "worn", "by": "A", "kind": "spindle"}, 400, "kind must be"),
        (f"/api/v1/machines/M1/alarms/{alarm['id']}/ack",
         {"reason": "worn", "by": "A", "kind": "wear"}, 404, "has no wear alarm"),
        ("/api/v1/machines/M1/alarms/abc/ack", {"reason": "worn", "by": "A"}, 422, "alarm_id"),
        (f"/api/v1/machines/M1/alarms/{2**70}/ack", {"reason": "worn", "by": "A"}, 404,
         "there is no chart alarm"),
        ("/api/v1/machines/M1/alarms/-1/ack", {"reason": "worn", "by": "A"}, 404,
         "there is no chart alarm"),
    ]
    admin = {"Authorization": f"Bearer {api.app_state['admin']}"}
    for path, body, status, detail in cases:
        r = api.post(path, json=body, headers=admin if "NOPE" in path else None)
        assert r.status_code == status, (path, body, r.text)
        assert re.search(detail, r.json()["detail"]), r.text
    r = api.post(url, json={"reason": "worn", "by": "A"},
                 headers={"Authorization": f"Bearer {api.app_state['other']}"})
    assert r.status_code == 403
    r = api.post(url, json={"reason": "worn", "by": "A"}, headers={"Authorization": ""})
    assert r.status_code == 401
    relayed: list[dict] = []
    hub = api.app.state.hub
    api.app.state.hub = relayed.append  # what this replica's event stream would relay
    assert api.post(url, json={"reason": "false_alarm", "by": "B"}).status_code == 200
    api.app.state.hub = hub
    assert [(e["type"], e["alarm"], e["reason"], e["by"]) for e in relayed] == \
        [("ack", alarm["id"], "false_alarm", "B")]
    r = api.post(url, json={"reason": "worn", "by": "C"})
    assert r.status_code == 409 and "acknowledged already by 'B'" in r.json()["detail"]
    # a tool change for an unknown machine; export of an unknown tool or format
    r = api.post("/api/v1/machines/NOPE/tools/T1/change", headers=admin)
    assert r.status_code == 404 and "unknown machine 'NOPE'" in r.json()["detail"]
    assert api.get("/api/v1/machines/M1/tools/T9/export").status_code == 404
    assert api.get("/api/v1/machines/M1/tools/T1/export",
                   params={"format": "xlsx"}).status_code == 422
    assert api.get("/api/v1/machines/NOPE/alarm-record").status_code == 404
    for life in (2**70, 0):
        for path in ("export", "alarm-log", "history"):
            r = api.get(f"/api/v1/machines/M1/tools/T1/{path}", params={"life": life})
            assert r.status_code == 404 and "there is no life" in r.json()["detail"], r.text


def test_false_alarms_count_in_the_alarm_record(api):
    """Two shifts that go back (acknowledged false alarms), then a real one (worn): the
    record counts the false alarms over the monitored segments before the worn alarm."""
    assert configure(api).status_code == 200
    rng = np.random.default_rng(9)
    base = feature_stream(9, N_TRAIN, 0, shift_at=0, dim=len(NAMES))
    mon = rng.standard_normal((125, len(NAMES))) @ np.diag(base.std(0)) + base.mean(0)
    for start in (10, 50):  # two short excursions: 12 points far off, then back
        mon[start:start + 12] += 8 * base.std(0)
    mon[95:] += 8 * base.std(0)
    answers = stream(api, np.vstack([base, mon]))
    onsets = [a for i, a in enumerate(answers) if a["alarm"] and not answers[i - 1]["alarm"]]
    assert len(onsets) == 3, [a["seq"] for a in onsets]
    alarms = sorted(api.get("/api/v1/alarms").json(), key=lambda a: a["seq"])
    assert [a["seq"] for a in alarms] == [a["seq"] for a in onsets]
    for alarm, reason in zip(alarms, ("false_alarm", "false_alarm", "worn"), strict=True):
        r = api.post(f"/api/v1/machines/M1/alarms/{alarm['id']}/ack",
                     json={"reason": reason, "by": "QA"})
        assert r.status_code == 200, r.text
    record = api.get("/api/v1/machines/M1/alarm-record").json()
    life = record["lives"][0]
    exposure = sum(a["phase"] == "monitoring" and a["seq"] < onsets[2]["seq"] for a in answers)
    assert (life["alarms"], life["acknowledged"], life["true_alarms"], life["false_alarms"]) \
        == (3, 3, 1, 2)
    assert life["in_control_segments"] == exposure
    assert life["observed_arl0"] == pytest.approx(exposure / 2)
    # the exact (Garwood) 95 % interval: at its ends the Poisson tail of 2 is 2.5 %
    assert poisson.cdf(2, exposure / life["observed_arl0_lower"]) == pytest.approx(0.025)
    assert poisson.sf(1, exposure / life["observed_arl0_upper"]) == pytest.approx(0.025)
    assert record["pooled"]["false_alarms"] == 2
    assert set(life["reported_arl0"]) == {"plugin", "q10"}
    history = api.get("/api/v1/machines/M1/tools/T1/history").json()
    assert history["alarm_record"]["false_alarms"] == 2
    assert len(history["training_statistic"]) == N_TRAIN


def test_exports_of_the_history_and_the_alarm_log(api):
    import pyarrow.parquet as pq

    assert configure(api).status_code == 200
    X = feature_stream(10, N_TRAIN, 20, shift_at=2, dim=len(NAMES), drift=0.8)
    answers = stream(api, X)
    alarm = api.get("/api/v1/alarms").json()[0]
    api.post(f"/api/v1/machines/M1/alarms/{alarm['id']}/ack",
             json={"reason": "broken", "by": "B", "note": "chipped, edge 2"})
    url = "/api/v1/machines/M1/tools/T1/export"
    r = api.get(url, params={"format": "csv"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    life = answers[0]["life"]
    assert f'filename="M1_T1_life{life}_history.csv"' in r.headers["content-disposition"]
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert len(rows) == len(X)
    assert [float(row["statistic"]) if row["statistic"] else None for row in rows] == \
        [a["statistic"] for a in answers]
    assert [row["alarm"] == "True" for row in rows] == [a["alarm"] for a in answers]
    got = np.array([[float(row[f"feature:{n}"]) for n in NAMES] for row in rows])
    np.testing.assert_array_equal(got, X)
    r = api.get(url, params={"format": "parquet"})
    assert r.status_code == 200
    table = pq.read_table(io.BytesIO(r.content)).to_pydict()
    assert table["statistic"] == [a["statistic"] for a in answers]
    assert table["seq"] == list(range(1, len(X) + 1))
    np.testing.assert_array_equal(np.column_stack([table[f"feature:{n}"] for n in NAMES]), X)
    r = api.get(url, params={"what": "alarms", "format": "csv"})
    log = list(csv.DictReader(io.StringIO(r.text)))
    assert len(log) == len(api.get("/api/v1/alarms").json())
    assert (log[0]["reason"], log[0]["operator"], log[0]["note"]) == \
        ("broken", "B", "chipped, edge 2")
    assert float(log[0]["value"]) == alarm["statistic"]
    table = pq.read_table(io.BytesIO(api.get(url, params={"what": "alarms",
                                                          "format": "parquet"}).content))
    assert table.column("reason").to_pylist()[0] == "broken"


def test_a_failing_teach_in_leaves_the_life_failed_and_later_posts_get_409(api):
    r = configure(api, {"arl": False, "windw": 5})
    assert r.status_code in (400, 422) and "windw" in r.json()["detail"]
    # a teach-in too short for the chart's window: the fit refuses it
    assert configure(api, teach_in=10).status_code == 200
    X = feature_stream(11, 10, 5, shift_at=3, dim=len(NAMES))
    answers = stream(api, X[:10])
    assert answers[-1]["phase"] == "learning"  # committed before the fit, answered
    state = tile(api)
    assert state["state"] == "failed"
    assert "training has 10 samples but components + window" in state["error"]
    r = post(api, X[10], "later")
    assert r.status_code == 409
    detail = r.json()["detail"]
    assert "teach-in of tool 'T1'" in detail and "failed: training has 10 samples" in detail
    assert "change the tool" in detail
    history = api.get("/api/v1/machines/M1/tools/T1/history").json()
    assert history["status"] == "failed" and history["error"] == state["error"]
    overview = api.get("/api/v1/machines").json()[0]["lives"][0]
    assert overview["state"] == "failed" and overview["error"] == state["error"]
    # corrected settings and a tool change: a new life is taught in
    assert configure(api, teach_in=N_TRAIN).status_code == 200
    assert api.post("/api/v1/machines/M1/tools/T1/change").status_code == 200
    assert tile(api)["state"] == "learning"
    new = stream(api, feature_stream(12, N_TRAIN, 3, shift_at=9, dim=len(NAMES)), "n")
    assert new[-1]["phase"] == "monitoring" and new[0]["life"] != answers[0]["life"]


def test_the_engine_refuses_unknown_monitor_keywords(engine):
    from toolwatch._errors import ToolwatchError

    issue_token(engine.storage, "M1")
    with pytest.raises(ToolwatchError, match="unknown monitor setting.s. windw; known: "):
        engine.configure_operation("M1", "op", STATS, {"windw": 5})


def test_features_of_another_length_in_a_teach_in(api, monkeypatch):
    assert configure(api, teach_in=30).status_code == 200
    X = feature_stream(13, 30, 3, shift_at=9, dim=len(NAMES))
    stream(api, X[:4])
    r = post(api, X[4][:5], "short")
    assert r.status_code == 422
    assert "has 5 values but the teach-in of this life has 8" in r.json()["detail"]
    assert tile(api)["state"] == "learning" and tile(api)["n_segments"] == 4
    # a database that holds teach-in vectors of different lengths anyway (an earlier
    # version): the fit fails with the reason, under the lock here (the fit after the
    # commit is lost), and the post that found the life training gets the 409
    with api.app_state["storage"].write() as (conn, _):
        conn.execute(update(segments).where(segments.c.seq == 2).values(features=[1.0, 2.0]))
    monkeypatch.setattr(api.app.state.engine, "_finish_teach_in", lambda *args: [])
    stream(api, X[4:30], prefix="t")
    assert api.get("/api/v1/machines/M1/tools/T1/history").json()["phase"] == "training"
    r = post(api, X[30], "after")
    assert r.status_code == 409 and "ValueError" in r.json()["detail"]
    assert tile(api)["state"] == "failed"
    assert post(api, X[31], "after2").status_code == 409


def test_a_database_of_the_previous_version_opens(sqlite_url, api):
    """The tables this version added are created in a database that lacks them."""
    assert configure(api, teach_in=30).status_code == 200
    answers = stream(api, feature_stream(14, 30, 2, shift_at=1, dim=len(NAMES)))
    storage = api.app_state["storage"]
    with storage.write() as (conn, _):
        conn.execute(text("DROP TABLE alarm_acks"))
        conn.execute(text("DROP TABLE life_failures"))
    again = Storage(sqlite_url)
    try:
        with again.read() as conn:
            names = {r[0] for r in conn.execute(text(
                "SELECT name FROM sqlite_master WHERE type = 'table'"))}
        assert {"alarm_acks", "life_failures", "segments", "lives"} <= names
    finally:
        again.dispose()
    assert tile(api)["state"] == expected_state(answers, set(), teach_in=30)


def test_the_feature_panel_is_named_by_the_extractor():
    from toolwatch.features import NofrfExtractor
    from toolwatch.service._queries import feature_set

    nofrf = NofrfExtractor(band=(160.0, 180.0), orders=2).to_config()
    assert feature_set(nofrf) == "NOFRF |G_n|, orders 1-2 on n·[160, 180] Hz"
    assert feature_set({**nofrf, "log": True}).startswith("NOFRF log10 |G_n|")
    assert feature_set(STATS) == "signal statistics (output channel)"


def test_an_unknown_monitor_keyword_stored_earlier_fails_the_teach_in_with_a_409(engine):
    """Issue 15's defect: settings with an unknown keyword (accepted by an earlier version,
    so stored) made the post completing the teach-in and every later one a 500, the life
    staying "training". Now the life is "failed" with the TypeError, posts get 409."""
    from toolwatch.service._results import LifeFailed
    from toolwatch.service._storage import operations
    from toolwatch.service._upload import features_digest

    issue_token(engine.storage, "M1")
    engine.configure_operation("M1", "op", STATS, MONITOR, teach_in_segments=N_TRAIN)
    with engine.storage.write() as (conn, _):
        conn.execute(update(operations).values(monitor={**MONITOR, "windw": 5}))
    X = feature_stream(16, N_TRAIN, 2, shift_at=1, dim=len(NAMES))
    for i, x in enumerate(X[:N_TRAIN]):
        r = engine.score_features("M1", "T1", "op", f"s{i}", x, features_digest(x))
    assert r.phase == "learning"
    state = engine.tool_states()[0]
    assert state["state"] == "failed"
    assert state["error"].startswith("TypeError: ") and "windw" in state["error"]
    for i in (N_TRAIN, N_TRAIN + 1):
        with pytest.raises(LifeFailed, match="failed: TypeError: .*windw"):
            engine.score_features("M1", "T1", "op", f"s{i}", X[i], features_digest(X[i]))
    assert engine.history("M1", "T1")["n_segments"] == N_TRAIN  # nothing stored after
