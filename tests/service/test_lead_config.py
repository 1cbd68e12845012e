"""The service takes the same extractor configuration as the CLI and extract.toml."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from toolwatch.features import from_config
from toolwatch.service import ServiceConfig, Storage, create_app, issue_token


@pytest.fixture
def client(tmp_path):
    url = f"sqlite:///{tmp_path / 'toolwatch.db'}"
    storage = Storage(url)
    token = issue_token(storage, "M1")
    with TestClient(create_app(ServiceConfig(database=url))) as c:
        c.headers["Authorization"] = f"Bearer {token}"
        yield c
    storage.dispose()


def test_an_extract_toml_mapping_configures_an_operation(client):
    r = client.put("/api/v1/machines/M1/operations/op1",
                   json={"extractor": {"features": "nofrf", "band": [160, 180],
                                       "model_rate": 2560, "orders": 3}})
    assert r.status_code == 200, r.text
    stored = r.json()["extractor"]
    ext = from_config(stored)  # the stored form rebuilds the same extractor
    assert ext.preprocess.target_fs == 2560
    assert stored["kind"] == "nofrf"
    assert ext.names[0] == "G1@160Hz" and any(n.startswith("G3@") for n in ext.names)


def test_an_unknown_extractor_key_names_the_nearest(client):
    r = client.put("/api/v1/machines/M1/operations/op1",
                   json={"extractor": {"features": "nofrf", "model_fs": 2560}})
    assert 400 <= r.status_code < 500
    detail = r.json()["detail"]
    assert "model_fs" in detail and "model_rate" in detail


def test_favicon_ico_points_at_the_dashboard_icon(client):
    r = client.get("/favicon.ico", follow_redirects=False)
    assert r.status_code == 308 and r.headers["location"] == "/dashboard/favicon.svg"
    assert client.get("/favicon.ico").status_code == 200
