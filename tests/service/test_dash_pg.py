"""Alarm handling on PostgreSQL: acknowledge, state, alarm record and exports, and a
database of the previous version (without the new tables) opening."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text
from svc_helpers import MONITOR, STATS, feature_stream

from toolwatch.features import from_config
from toolwatch.service import ServiceConfig, Storage, create_app, issue_token

pytestmark = [pytest.mark.postgres, pytest.mark.filterwarnings("ignore::UserWarning")]

N_TRAIN = 30
DIM = len(from_config(STATS).names)


def test_acknowledge_and_export_on_postgres(pg_url):
    import pyarrow.parquet as pq

    storage = Storage(pg_url)
    token = issue_token(storage, "M1")
    storage.dispose()
    with TestClient(create_app(ServiceConfig(database=pg_url)),
                    raise_server_exceptions=False) as api:
        api.headers["Authorization"] = f"Bearer {token}"
        r = api.put("/api/v1/machines/M1/operations/op",
                    json={"extractor": STATS, "monitor": MONITOR, "teach_in_segments": N_TRAIN})
        assert r.status_code == 200, r.text
        X = feature_stream(15, N_TRAIN, 20, shift_at=2, dim=DIM, drift=0.8)
        answers = []
        for i, x in enumerate(X):
            r = api.post("/api/v1/machines/M1/features",
                         json={"tool": "T1", "operation": "op", "segment_id": f"s{i}",
                               "features": x.tolist()})
            assert r.status_code == 200, r.text
            answers.append(r.json())
        assert answers[-1]["alarm"]
        alarm = api.get("/api/v1/alarms").json()[0]
        assert api.get("/api/v1/tools").json()[0]["state"] == "alarm"
        r = api.post(f"/api/v1/machines/M1/alarms/{alarm['id']}/ack",
                     json={"reason": "false_alarm", "by": "QA", "note": "probe"})
        assert r.status_code == 200, r.text
        assert api.get("/api/v1/tools").json()[0]["state"] == "acknowledged"
        assert api.post(f"/api/v1/machines/M1/alarms/{alarm['id']}/ack",
                        json={"reason": "worn", "by": "QA"}).status_code == 409
        record = api.get("/api/v1/machines/M1/alarm-record").json()["lives"][0]
        monitored = sum(a["phase"] == "monitoring" for a in answers)
        assert (record["false_alarms"], record["in_control_segments"]) == (1, monitored)
        url = "/api/v1/machines/M1/tools/T1/export"
        table = pq.read_table(io.BytesIO(api.get(url, params={"format": "parquet"}).content))
        assert table.column("statistic").to_pylist() == [a["statistic"] for a in answers]
        log = list(csv.DictReader(io.StringIO(
            api.get(url, params={"what": "alarms"}).text)))
        assert [(row["reason"], row["operator"], row["note"]) for row in log] == \
            [("false_alarm", "QA", "probe")]
        np.testing.assert_array_equal(
            np.column_stack([table.column(f"feature:{n}").to_pylist()
                             for n in from_config(STATS).names]), X)
    # the previous version's database: no alarm_acks, no life_failures
    storage = Storage(pg_url)
    with storage.write() as (conn, _):
        conn.execute(text("DROP TABLE alarm_acks"))
        conn.execute(text("DROP TABLE life_failures"))
    storage.dispose()
    again = Storage(pg_url)
    try:
        with again.read() as conn:
            names = set(conn.execute(text(
                "SELECT tablename FROM pg_tables WHERE schemaname = 'public'")).scalars())
        assert {"alarm_acks", "life_failures"} <= names
    finally:
        again.dispose()
