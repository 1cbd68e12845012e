"""The MQTT payloads an MES subscribes to, checked against the shipped JSON Schema files.

Real messages: the engine scores teach-in segments, a monitored life with a wear
estimate into the chart's and the wear estimate's alarms, and :class:`MqttNotifier`
publishes them to the Mosquitto broker of scripts/services.sh; a subscriber validates
every message received with jsonschema.
"""

from __future__ import annotations

import json
import queue
import time

import numpy as np
import pytest
from svc_helpers import MONITOR, STATS, feature_stream, service_env

from toolwatch._errors import ToolwatchError
from toolwatch.monitor import Monitor
from toolwatch.monitor._wear import WearEstimator
from toolwatch.service import MqttNotifier, issue_token
from toolwatch.service._notify import mqtt_schema
from toolwatch.service._upload import features_digest

jsonschema = pytest.importorskip("jsonschema")
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def validator(topic: str):
    schema = mqtt_schema(topic)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def wear_monitor(seed: int = 3, lives: int = 13, n: int = 90, dim: int = 4):
    """A monitor on a tool's first 30 rows, with a wear estimate fitted on 12 other lives
    whose features follow VB (100 -> 400 µm); the new tool's remaining rows."""
    rng = np.random.default_rng(seed)
    w = rng.standard_normal(dim)
    vb = np.tile(np.linspace(100, 400, n), lives) + rng.normal(0, 3, lives * n)
    X = 0.1 * vb[:, None] * w + rng.standard_normal((lives * n, dim))
    names = np.repeat([f"L{k}" for k in range(lives)], n)
    new = names == f"L{lives - 1}"
    est = WearEstimator(n_components=dim, limit=300.0, run_length=3)
    est.fit(X[~new], vb[~new], names[~new])
    mon = Monitor(window=5, arl=False).fit(X[new][:30])
    mon.wear_estimate_ = est.to_dict()
    return mon, X[new][30:]


def test_schemas_share_the_result_fields():
    state, alarm = mqtt_schema("state"), mqtt_schema("alarm")
    assert mqtt_schema("toolwatch/M1/T1/op/wear_alarm") == alarm
    assert set(state["required"]) == set(alarm["required"])
    assert {k: v for k, v in state["properties"].items() if k != "type"} == \
        {k: v for k, v in alarm["properties"].items() if k != "type"}
    with pytest.raises(ToolwatchError, match="no MQTT topic ending in 'status'"):
        mqtt_schema("toolwatch/M1/T1/op/status")


@pytest.mark.mqtt
def test_published_messages_follow_the_schemas(engine):
    import paho.mqtt.client as mqtt

    host, port = service_env("TOOLWATCH_TEST_MQTT").split(":")
    prefix = f"twschema{time.monotonic_ns()}"
    got: queue.Queue[tuple[str, bytes]] = queue.Queue()
    sub = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    sub.on_message = lambda c, u, m: got.put((m.topic, m.payload))
    sub.connect(host, int(port))
    sub.subscribe(f"{prefix}/#", qos=1)
    sub.loop_start()
    time.sleep(0.5)
    notifier = MqttNotifier(host, int(port), prefix=prefix)
    engine.listeners.append(notifier)
    try:
        issue_token(engine.storage, "M1")
        mon, X = wear_monitor()
        engine.register_monitor("M1", "T1", "op", json.dumps(mon.to_dict()), extractor=STATS)
        results = [engine.score_features("M1", "T1", "op", f"T1-{i}", x, features_digest(x),
                                         at=float(i)) for i, x in enumerate(X)]
        engine.configure_operation("M1", "learn", STATS, MONITOR, teach_in_segments=20)
        for i, x in enumerate(feature_stream(5, 3, 0, shift_at=0)):
            results.append(engine.score_features("M1", "T2", "learn", f"T2-{i}", x,
                                                 features_digest(x)))
        expected = len(results) + len(engine.alarm_list("M1")) + \
            len(engine.alarm_list("M1", kind="wear"))  # every result, every onset
        messages = []
        deadline = time.monotonic() + 30
        while len(messages) < expected and time.monotonic() < deadline:
            try:
                messages.append(got.get(timeout=0.5))
            except queue.Empty:
                continue
    finally:
        notifier.close()
        sub.loop_stop()
        sub.disconnect()
    assert any(r.alarm for r in results) and any(r.wear_alarm for r in results)
    kinds = {topic.rsplit("/", 1)[-1] for topic, _ in messages}
    assert kinds == {"state", "alarm", "wear_alarm"}
    assert len(messages) == expected
    assert sum(topic.endswith("/state") for topic, _ in messages) == len(results)
    phases = set()
    for topic, payload in messages:
        check = validator(topic)
        doc = json.loads(payload.decode("utf-8"))
        errors = [e.message for e in check.iter_errors(doc)]
        assert not errors, (topic, errors)
        assert set(doc) <= set(check.schema["properties"]), "a field the schema does not name"
        phases.add(doc["phase"])
    assert phases == {"learning", "monitoring"}
    # the schema can fail: a wrong type, a missing field, an alarm that is not one
    topic, payload = next(m for m in messages if m[0].endswith("/alarm"))
    doc = json.loads(payload)
    check = validator(topic)
    assert not check.is_valid({**doc, "statistic": "high"})
    assert not check.is_valid({k: v for k, v in doc.items() if k != "limit"})
    assert not check.is_valid({**doc, "alarm": False})
    assert not validator("state").is_valid(doc)  # an alarm payload is not a state
