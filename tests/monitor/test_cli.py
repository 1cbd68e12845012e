"""`toolwatch train` and `toolwatch monitor` on real Parquet feature tables."""

import json
import re

import numpy as np
import pandas as pd
import pytest

from toolwatch.cli import main
from toolwatch.features import write_features
from toolwatch.monitor import Monitor


def tool_life(tool, rng, n_layers=6, per_layer=60, r=6, wear_layer=5):
    """Feature vectors of a tool whose features drift once it is worn (layer >= 5)."""
    A = rng.standard_normal((r, r))
    n = n_layers * per_layer
    layer = np.repeat(np.arange(1, n_layers + 1), per_layer)
    X = rng.standard_normal((n, r)) @ A + 5.0
    X[layer >= wear_layer] += 3.0 * X[:per_layer * 2].std(axis=0)
    meta = pd.DataFrame({"tool": tool, "layer": layer, "round": (np.arange(n) // 10) % 6 + 1,
                         "segment": np.arange(n) % 10, "time": 5.0 * np.arange(n),
                         "wear": np.linspace(50, 350, n)})
    return meta, X


@pytest.fixture
def table(tmp_path):
    rng = np.random.default_rng(0)
    metas, Xs = zip(*(tool_life(t, rng) for t in ("T1", "T2")), strict=True)
    path = tmp_path / "features.parquet"
    write_features(path, pd.concat(metas, ignore_index=True), np.vstack(Xs),
                   [f"G1@{167 + j}.00Hz" for j in range(6)])
    return path


@pytest.mark.slow
def test_train_then_monitor(table, tmp_path, capsys):
    out = tmp_path / "m.json"
    assert main(["train", str(table), "--train-where", "layer <= 2", "--tool", "T1",
                 "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_train"] == 120 and summary["tool"] == "T1"
    assert {"arl0_simulation", "arl0_bootstrap"} <= set(summary["arl_report"])
    png, bar, heat = (tmp_path / f"{k}.png" for k in ("chart", "bar", "heat"))
    assert main(["monitor", str(out), str(table), "--json", "--png", str(png),
                 "--contributions", str(bar), "--heatmap", str(heat)]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["n_monitored"] == 240 and res["tool"] == "T1"
    assert res["alarm_at"]["layer"] == 5  # the features jump at layer 5
    assert res["points"][0]["layer"] == 3
    assert all(p.stat().st_size > 1000 for p in (png, bar, heat))
    c = res["contributions"]
    assert c["index"] == res["alarm_index"] and c["at"]["layer"] == 5
    assert c["sum"] == pytest.approx(c["statistic"], rel=1e-9)
    assert {t["feature"] for t in c["top"]} <= {f"G1@{167 + j}.00Hz" for j in range(6)}
    # the same numbers as the Python API on the same rows
    mon = Monitor.load(out)
    from toolwatch.features import read_features

    meta, X, _ = read_features(table)
    rows = ((meta["tool"] == "T1") & (meta["layer"] > 2)).to_numpy(dtype=bool)
    np.testing.assert_array_equal([p["statistic"] for p in res["points"]],
                                  mon.score(X[rows]).statistic)
    assert main(["monitor", str(out), str(table)]) == 0
    text = capsys.readouterr().out
    assert "ALARM at sample" in text
    assert re.search(r"largest contributions to t2 \S+ at sample \d+: G1@1\d\d\.00Hz", text)


def test_several_tools_need_tool(table, tmp_path, capsys):
    assert main(["train", str(table), "--train-where", "layer <= 2",
                 "-o", str(tmp_path / "m.json")]) == 2
    assert "holds 2 tools (T1, T2)" in capsys.readouterr().err


@pytest.mark.parametrize("expr, message", [
    ("layer <<= 2", "cannot evaluate where-expression"),
    ("layer > 99", "no usable rows matching"),
    ("nosuch < 3", "cannot evaluate where-expression.*use the columns"),
])
def test_bad_train_where(table, tmp_path, capsys, expr, message):
    assert main(["train", str(table), "--train-where", expr, "--tool", "T1",
                 "-o", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    assert re.search(message, err)


@pytest.mark.slow
def test_monitor_table_with_other_features_is_refused(table, tmp_path, capsys):
    out = tmp_path / "m.json"
    assert main(["train", str(table), "--train-where", "layer <= 2", "--tool", "T2",
                 "-o", str(out)]) == 0
    other = tmp_path / "other.parquet"
    meta, X = tool_life("T2", np.random.default_rng(1), r=5)
    write_features(other, meta, X, [f"s{j}" for j in range(5)])
    capsys.readouterr()
    assert main(["monitor", str(out), str(other)]) == 2
    assert "X has 5 features, but Monitor is expecting 6 features" in capsys.readouterr().err


def _one_line_error(capsys):
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err


@pytest.mark.parametrize("args, message", [
    (["--train-where", "layer == 1 and round == 1"],
     r"training has 10 samples but components \+ window = 2\d"),
    (["--train-where", "layer <= 2", "--alpha", "0"], r"alpha must be in \(0, 1\)"),
    (["--train-where", "layer <= 2", "--alpha", "1.5"], r"alpha must be in \(0, 1\)"),
    (["--train-where", "layer <= 2", "--scale", "n"],
     r"scale must be one of \('paper', 'subgroup', 'rounds'\)"),
])
def test_train_bad_input_exits_2_with_one_line(table, tmp_path, capsys, args, message):
    assert main(["train", str(table), "--tool", "T1", "-o", str(tmp_path / "m.json"),
                 *args]) == 2
    assert re.search(message, _one_line_error(capsys))
    assert not (tmp_path / "m.json").exists()


def test_train_refuses_nan_features_and_a_singular_covariance(tmp_path, capsys):
    rng = np.random.default_rng(2)
    meta, X = tool_life("T1", rng)
    names = [f"G1@{167 + j}.00Hz" for j in range(6)]
    bad = tmp_path / "nan.parquet"
    Xn = X.copy()
    Xn[13, 4] = np.nan
    write_features(bad, meta, Xn, names)
    assert main(["train", str(bad), "--train-where", "layer <= 2", "-o",
                 str(tmp_path / "m.json")]) == 2
    err = _one_line_error(capsys)
    assert re.search(r"1 selected row\(s\) marked ok hold NaN/Inf features, the first at "
                     r"tool T1, layer 1, round 2, segment 3.*feature G1@171.00Hz", err)
    failed = meta.assign(status=np.where(np.arange(len(meta)) == 13, "error", "ok"))
    write_features(bad, failed, Xn, names)  # a failed extraction is left out, not refused
    from toolwatch.monitor._tables import select_rows

    sel = select_rows(bad, "layer <= 2", "T1")
    assert sel.n_dropped == 1 and len(sel.X) == 119

    collinear = tmp_path / "collinear.parquet"
    Xc = np.column_stack([X, X[:, 0] - 2 * X[:, 1]])
    write_features(collinear, meta, Xc, [*names, "G2@340.00Hz"])
    assert main(["train", str(collinear), "--train-where", "layer <= 2", "--no-pca", "-o",
                 str(tmp_path / "m.json")]) == 2
    err = _one_line_error(capsys)
    assert re.search(r"singular \(rank 6 of 7\): G1@167.00Hz, G1@168.00Hz, G2@340.00Hz are "
                     r"linearly dependent.*nothing was fitted", err)


def test_train_rounds_chart_names_the_break_in_and_stores_the_extractor(tmp_path, capsys):
    """Training layers 1-2 with a break-in (features settle over the first rounds):
    --scale rounds groups by layer and round, the warning names the drift, the file
    carries the table's extractor configuration and the ARL0 distribution."""
    rng = np.random.default_rng(7)
    meta, X = tool_life("T1", rng)
    rounds = (meta["layer"] - 1) * 6 + meta["round"] - 1
    X[:, 0] += 4.0 * X[:120, 0].std() * np.exp(-rounds.to_numpy() / 3.0)  # break-in
    path = tmp_path / "f.parquet"
    config = {"kind": "nofrf", "orders": 3, "band": [167.0, 177.0]}
    write_features(path, meta, X, [f"G1@{167 + j}.00Hz" for j in range(6)], config)
    out = tmp_path / "m.json"
    assert main(["train", str(path), "--train-where", "layer <= 2", "-o", str(out),
                 "--scale", "rounds", "--limit", "f", "--components", "3", "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["n_rounds"] == 12 and summary["group_by"] == "auto"
    assert summary["scale"] == "rounds" and summary["extractor"] is True
    assert summary["training_check"]["in_control"] is False
    assert "warning: the training data drift over their 12 rounds" in captured.err
    # the drift lies outside the 3 kept components; the feature itself is named
    assert "G1@167.00Hz falls" in captured.err
    assert summary["arl0"]["q10"] is None or summary["arl0"]["q10"] > 0
    mon = Monitor.load(out)
    assert mon.extractor_ == config and mon.n_rounds_ == 12
    assert len(mon.arl_report_["arl0_conditional"]["values"]) > 0
    # without groups the monitor uses consecutive blocks; a bad column is one line, exit 2
    assert main(["train", str(path), "--train-where", "layer <= 2", "-o", str(out),
                 "--group-by", "none"]) == 0
    text = capsys.readouterr().out
    assert "training rounds: 3 (consecutive blocks)" in text  # 120 samples, blocks of 40
    assert "ARL0 with estimation error (40 round-bootstrap refits): 10 % quantile" in text
    assert Monitor.load(out).extra_["group_by"] is None
    assert main(["train", str(path), "--train-where", "layer <= 2", "-o", str(out),
                 "--group-by", "cut"]) == 2
    assert "--group-by column(s) cut not in the table" in _one_line_error(capsys)
