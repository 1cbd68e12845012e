"""Feature sensitivity report against direct computations on a hand-built table."""

import json

import numpy as np
import pandas as pd
import pytest
from scipy.stats import spearmanr

from toolwatch._errors import DataError
from toolwatch.cli import main
from toolwatch.features import write_features
from toolwatch.report import feature_order, feature_sensitivity, write_feature_report


def _table(seed=0):
    """2 tools x 3 layers x 2 rounds x 4 segments; G1 tracks wear, G2 is noise."""
    rng = np.random.default_rng(seed)
    rows, X = [], []
    for tool, slope in (("T1", 1.0), ("T2", 0.5)):
        for layer in (1, 2, 3):
            for rnd in (1, 2):
                wear = 100.0 * layer + 30.0 * rnd + (0 if tool == "T1" else 7)
                for seg in range(4):
                    rows.append({"tool": tool, "layer": layer, "round": rnd, "segment": seg,
                                 "wear": wear + seg, "wear_um": 2 * wear + seg})
                    X.append([slope * wear / 100 + 0.1 * rng.standard_normal(),
                              rng.standard_normal(), 3.0 + rng.standard_normal()])
    return pd.DataFrame(rows), np.array(X), ["G1@172Hz", "log10G2@344Hz", "mean"]


def test_spearman_spread_and_shift_equal_direct_computations():
    meta, X, names = _table()
    rep = feature_sensitivity(meta, X, names)
    f = rep.features.set_index("feature")
    for tool in ("T1", "T2"):
        mine = (meta["tool"] == tool).to_numpy()
        for j, name in enumerate(names):
            rho = spearmanr(X[mine, j], meta.loc[mine, "wear"]).statistic
            assert f.loc[name, f"spearman_{tool}"] == pytest.approx(rho, abs=1e-12)
    # pooled within-round SD, by an explicit loop over the round cuts
    for j, name in enumerate(names):
        ss, dof = 0.0, 0
        for _, g in meta.groupby(["tool", "layer", "round"]):
            v = X[g.index, j]
            ss += ((v - v.mean()) ** 2).sum()
            dof += len(v) - 1
        sd = np.sqrt(ss / dof)
        assert f.loc[name, "within_round_sd"] == pytest.approx(sd, rel=1e-12)
        shifts, steps = [], []
        for tool in ("T1", "T2"):
            means = [X[(meta["tool"] == tool) & (meta["layer"] == lay), j].mean()
                     for lay in (1, 2, 3)]
            shifts.append((means[2] - means[0]) / sd)
            steps.append(max(abs(means[1] - means[0]), abs(means[2] - means[1])) / sd)
        assert f.loc[name, "shift_first_last"] == pytest.approx(np.median(shifts), rel=1e-10)
        assert f.loc[name, "shift_max_step"] == pytest.approx(np.median(steps), rel=1e-10)
    # the wear-tracking feature is found as such, the noise not
    assert f.loc["G1@172Hz", "spearman_median"] > 0.9
    assert abs(f.loc["log10G2@344Hz", "spearman_median"]) < 0.4
    orders = rep.orders.set_index("order")
    assert orders.loc["G1", "n_features"] == 1 and orders.loc["all", "n_features"] == 1
    assert rep.lives == ["T1", "T2"]


def test_feature_order_reads_linear_and_log_names():
    assert feature_order("G3@501.25Hz") == 3 and feature_order("log10G2@344Hz") == 2
    assert feature_order("kurtosis") is None


def test_constant_wear_life_has_no_correlation_and_bad_input_is_one_line():
    meta, X, names = _table()
    meta.loc[meta["tool"] == "T2", "wear"] = 190.0  # a null life
    rep = feature_sensitivity(meta, X, names)
    assert rep.lives == ["T1"] and rep.features["spearman_T2"].isna().all()
    with pytest.raises(DataError, match="no 'vb' column; choose the wear column"):
        feature_sensitivity(meta, X, names, wear_column="vb")
    single = meta.drop_duplicates(["tool", "layer", "round"])
    with pytest.raises(DataError, match="no round cut has two or more segments"):
        feature_sensitivity(single, X[single.index], names)


def test_cli_features_report_json_csv_html(tmp_path, capsys):
    meta, X, names = _table()
    path = write_features(tmp_path / "f.parquet", meta, X, names)
    assert main(["features-report", str(path), "--wear-column", "wear_um", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rep = feature_sensitivity(meta, X, names, wear_column="wear_um")
    assert doc["wear_column"] == "wear_um"
    assert doc["features"][0]["spearman_median"] == pytest.approx(
        rep.features["spearman_median"][0])
    assert main(["features-report", str(path), "-o", str(tmp_path / "r.csv")]) == 0
    back = pd.read_csv(tmp_path / "r.csv")
    assert list(back["feature"]) == names
    assert main(["features-report", str(path), "-o", str(tmp_path / "r.html")]) == 0
    assert "<h2>Per order</h2>" in (tmp_path / "r.html").read_text()
    assert main(["features-report", str(path), "--wear-column", "vb"]) == 2
    assert "no 'vb' column" in capsys.readouterr().err
    with pytest.raises(DataError, match="use a .html or .csv"):
        write_feature_report(rep, tmp_path / "r.txt")
