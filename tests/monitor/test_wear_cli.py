"""`toolwatch wear-train` and `toolwatch wear-estimate` on real Parquet feature tables."""

import json

import numpy as np
import pandas as pd
import pytest

from toolwatch.cli import main
from toolwatch.features import write_features
from toolwatch.monitor import Monitor
from toolwatch.monitor._wear import WearEstimator

NAMES = [f"G1@{167 + j}.00Hz" for j in range(5)]


def wear_table(path, n_tools=4, n=60, seed=0, names=NAMES):
    """Tools whose 5 features follow VB (100 -> 400 µm) plus noise; VB in column wear_um."""
    rng = np.random.default_rng(seed)
    w = rng.standard_normal(len(names))
    metas, Xs = [], []
    for k in range(n_tools):
        vb = np.linspace(100, 400, n) + rng.normal(0, 3, n)
        Xs.append(0.1 * vb[:, None] * w + rng.standard_normal((n, len(names))))
        metas.append(pd.DataFrame({"tool": f"T{k + 1}", "layer": np.arange(n) // 10 + 1,
                                   "round": np.arange(n) % 10 // 2 + 1,
                                   "segment": np.arange(n) % 2, "time": 5.0 * np.arange(n),
                                   "wear_um": vb}))
    meta = pd.concat(metas, ignore_index=True)
    X = np.vstack(Xs)
    write_features(path, meta, X, names)
    return meta, X


def test_train_then_estimate_matches_the_python_api(tmp_path, capsys):
    table = tmp_path / "f.parquet"
    meta, X = wear_table(table)
    out = tmp_path / "wear.json"
    assert main(["wear-train", str(table), "--wear-column", "wear_um", "--lives", "tool",
                 "-o", str(out), "--weighting", "point", "--components", "5",
                 "--run-length", "3", "--cv", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["lives"] == ["T1", "T2", "T3", "T4"] and summary["n_rows"] == 240
    loo = summary["leave_one_life_out"]
    assert [life["life"] for life in loo["lives"]] == ["T1", "T2", "T3", "T4"]
    assert 0 <= loo["coverage"] <= 1 and loo["median_abs_error"] > 0
    ref = WearEstimator(n_components=5, weighting="point", run_length=3).fit(
        X, meta["wear_um"], meta["tool"], feature_names=NAMES)
    assert WearEstimator.load(out).to_dict() == ref.to_dict()

    assert main(["wear-estimate", str(out), str(table), "--wear-column", "wear_um",
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    t1 = meta["tool"] == "T1"
    want = ref.score(X[t1.to_numpy()])
    assert res["streams"][0]["stream"] == "T1"
    assert res["streams"][0]["alarm_index"] == want.alarm_index is not None
    got = [p["estimate"] for p in res["points"] if p["tool"] == "T1"]
    np.testing.assert_allclose(got, want.estimate, rtol=1e-12)
    png = tmp_path / "wear.png"
    assert main(["wear-estimate", str(out), str(table), "--where", "tool == 'T2'",
                 "--png", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert text.startswith("tool T2: WEAR ALARM at ") and "coverage" not in text


@pytest.mark.slow
def test_embedded_in_the_monitor_file_it_loads_from_there(tmp_path, capsys):
    table = tmp_path / "f.parquet"
    wear_table(table)
    mon_file = tmp_path / "m.json"
    assert main(["train", str(table), "--train-where", "layer <= 2", "--tool", "T1",
                 "--window", "5", "-o", str(mon_file)]) == 0
    assert main(["wear-train", str(table), "--wear-column", "wear_um", "--weighting", "point",
                 "-o", str(tmp_path / "w.json"), "--monitor", str(mon_file)]) == 0
    capsys.readouterr()
    mon = Monitor.load(mon_file)
    assert mon.wear_estimate_ == WearEstimator.load(tmp_path / "w.json").to_dict()
    assert WearEstimator.load(mon_file).to_dict() == mon.wear_estimate_
    assert main(["wear-estimate", str(mon_file), str(table), "--json"]) == 0


def _error(capsys):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    table = tmp_path / "f.parquet"
    meta, X = wear_table(table, n_tools=2)
    one = tmp_path / "one.parquet"
    write_features(one, meta[meta.tool == "T1"], X[(meta.tool == "T1").to_numpy()], NAMES)
    args = ["--wear-column", "wear_um", "-o", str(tmp_path / "w.json")]
    assert main(["wear-train", str(one), *args]) == 2
    assert "covers 1 tool life" in _error(capsys)
    holes = meta.copy()
    holes.loc[3, "wear_um"] = np.nan
    nan_table = tmp_path / "nan.parquet"
    write_features(nan_table, holes, X, NAMES)
    assert main(["wear-train", str(nan_table), *args]) == 2
    assert "missing (NaN) in 1 of 120 rows" in _error(capsys)
    assert main(["wear-train", str(table), "--wear-column", "vb"]) == 2
    assert "--wear-column 'vb' is not a column" in _error(capsys)
    assert main(["wear-train", str(table), *args, "--weighting", "point"]) == 0
    capsys.readouterr()
    other = tmp_path / "other.parquet"
    wear_table(other, n_tools=2, names=[f"G2@{j}Hz" for j in range(4)])
    assert main(["wear-estimate", str(tmp_path / "w.json"), str(other)]) == 2
    assert "feature columns do not match the wear estimate's (4 against 5" in _error(capsys)
    assert main(["wear-estimate", str(table), str(table)]) == 2
    assert "is not a JSON wear file" in _error(capsys)
    assert main(["wear-estimate", str(tmp_path / "w.json"), str(table), "--png", "x.xyz"]) == 2
    assert "--png x.xyz: cannot write '.xyz' figures" in _error(capsys)
