"""watch with a self-contained monitor file: the training snapshots, no --extractor,
overrides of the segmentation, an extractor override that does not fit refused."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from toolwatch.cli import main


def _csv(path: Path, seconds: float, seed: int, fs: float = 250.0) -> Path:
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(int(seconds * fs))
    y = 0.5 * u + 0.1 * rng.standard_normal(u.size)
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(("time", "spindle", "base"))
        out.writerows(zip(np.arange(u.size) / fs, u, y, strict=True))
    return path


@pytest.mark.slow
def test_watch_cuts_the_training_snapshots_from_the_monitor_file(tmp_path, capsys):
    train_file = _csv(tmp_path / "life.csv", 60.0, 1)
    table, monitor = tmp_path / "f.parquet", tmp_path / "m.json"
    assert main(["extract", str(train_file), "--features", "stats", "--length", "2",
                 "--every", "3", "--workers", "1", "-o", str(table)]) == 0
    assert main(["train", str(table), "--train-where", "time < 40", "--window", "3",
                 "--no-arl", "-o", str(monitor)]) == 0
    doc = json.loads(monitor.read_text())
    assert doc["extraction"]["length"] == 2.0 and doc["extraction"]["every"] == 3.0
    assert doc["extractor"] == {"kind": "signal_stats", "channel": "output"}
    incoming = tmp_path / "incoming"
    incoming.mkdir()
    _csv(incoming / "next.csv", 10.0, 2)  # 10 s: snapshots at 0, 3, 6 s (2 s long)
    capsys.readouterr()
    argv = ["watch", str(incoming), "--monitor", str(monitor), "--once", "--json"]
    assert main(argv) == 0
    first = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["segment_id"] for line in first] == ["next.csv#0", "next.csv#1",
                                                      "next.csv#2"]
    # independent route: the same snapshots scored by the monitor from the feature table
    assert main(["extract", str(incoming / "next.csv"), "--features", "stats", "--length",
                 "2", "--every", "3", "--workers", "1", "-o", str(tmp_path / "n.parquet")]) == 0
    from toolwatch.features import read_features
    from toolwatch.monitor import Monitor

    _, X, _ = read_features(tmp_path / "n.parquet")
    offline = Monitor.load(monitor).score(X)
    capsys.readouterr()
    np.testing.assert_allclose([line["statistic"] for line in first], offline.statistic,
                               rtol=1e-9)
    # a restart scores nothing twice: the stored results come back
    assert main(argv) == 0
    again = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["seq"] for line in again] == [line["seq"] for line in first]
    # the segmentation can be overridden (another database: another chart)
    assert main([*argv, "--length", "5", "--every", "5", "--db",
                 f"sqlite:///{tmp_path / 'other.db'}"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 2  # 0-5 s and 5-10 s
    # an extractor override giving other features than the monitor's is refused
    code = main([*argv, "--extractor", '{"band": [20, 22], "orders": 2}', "--fs", "250",
                 "--db", f"sqlite:///{tmp_path / 'third.db'}"])
    err = capsys.readouterr().err
    n = (22 - 20) * 4 + 1 + (44 - 40) * 4 + 1  # 0.25 Hz bins on [20, 22] and [40, 44]
    assert code == 2 and f"the extractor override gives {n} features, the monitor was " \
                         "trained on 8" in err
