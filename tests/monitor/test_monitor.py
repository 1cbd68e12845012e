"""The Monitor estimator: streaming = batch, persistence, contributions, detection, errors."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.base import clone

from toolwatch._errors import DataError, FileFormatError, NotFittedError
from toolwatch.monitor import Monitor, plot_chart, plot_contributions

CONFIGS = [
    {},
    {"scale": "subgroup", "limit": "chi2"},
    {"pca": False},
    {"window": 1},
    {"chart": "mewma", "lam": 0.2},
    {"chart": "mewma", "mewma_covariance": "exact", "limit": "chi2"},
    {"chart": "spe", "limit": "jm", "n_components": 3},
    {"rule": "k_of_m", "run_length": 3, "rule_window": 5, "limit": "bootstrap"},
    {"scale": "rounds", "limit": "f", "n_components": 4},
]


def _groups(cfg, n=200):
    """Rounds of 20 for the between-round chart (it needs them), else none."""
    return np.repeat(np.arange(n // 20), 20) if cfg.get("scale") == "rounds" else None


def make_data(seed=0, n_train=200, n_mon=150, r=8, shift_at=80, shift=2.0):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((r, r))
    X = rng.standard_normal((n_train + n_mon, r)) @ A + 10.0
    X[n_train + shift_at :, 0] += shift * np.std(X[:n_train, 0])
    return X[:n_train], X[n_train:]


@pytest.mark.parametrize("cfg", CONFIGS)
def test_streaming_update_equals_batch_score_exactly(cfg):
    train, mon = make_data()
    m = Monitor(arl=False, **cfg).fit(train, groups=_groups(cfg))
    batch = m.score(mon)
    stream = [m.update(x) for x in mon]
    np.testing.assert_array_equal([p.statistic for p in stream], batch.statistic)
    np.testing.assert_array_equal([p.run for p in stream], batch.run_length_at)
    first = next((i for i, p in enumerate(stream) if p.alarm), None)
    assert first == batch.alarm_index


@given(cut=st.lists(st.integers(1, 40), min_size=1, max_size=6))
@settings(max_examples=25, deadline=None)
def test_state_dict_resumes_exactly_through_json(cut):
    train, mon = make_data(1)
    m = Monitor(arl=False).fit(train)
    ref = m.score(mon).statistic
    m2 = Monitor.from_dict(json.loads(json.dumps(m.to_dict())))
    got, pos = [], 0
    for c in cut:
        for x in mon[pos : pos + c]:
            got.append(m2.update(x).statistic)
        pos += c
        state = json.loads(json.dumps(m2.state_dict()))
        m2 = Monitor.from_dict(json.loads(json.dumps(m.to_dict()))).load_state_dict(state)
    np.testing.assert_array_equal(got, ref[: len(got)])


@pytest.mark.parametrize("cfg", CONFIGS)
def test_save_load_scores_identically_without_training_data(tmp_path, cfg):
    train, mon = make_data(2)
    m = Monitor(arl=False, **cfg).fit(train, feature_names=[f"f{j}" for j in range(8)],
                                      groups=_groups(cfg))
    path = m.save(tmp_path / "monitor.json")
    loaded = Monitor.load(path)
    a, b = m.score(mon), loaded.score(mon)
    np.testing.assert_array_equal(a.statistic, b.statistic)
    assert a.alarm_index == b.alarm_index and loaded.ucl_ == m.ucl_
    assert loaded.get_params() == m.get_params()
    doc = json.loads(path.read_text())
    assert doc["format"] == "toolwatch.monitor/1" and "numpy" in doc["versions"]


def test_monitoring_windows_continue_from_training():
    train, mon = make_data(3)
    m = Monitor(arl=False, pca=False).fit(train)
    whole = Monitor(arl=False, pca=False).fit(train)
    # scoring training + monitoring as one stream from scratch gives the same numbers
    z = whole.engine_.exact(whole._chart_input(np.vstack([train, mon])),
                            whole.engine_.initial_state())[0]
    np.testing.assert_allclose(m.score(mon).statistic, z[len(train) :], rtol=1e-12)


def test_run_count_carries_over_from_training():
    """One stream: a run of points above the limit at the end of training goes on."""
    train, mon = make_data(7, n_train=200, n_mon=40, shift_at=0, shift=3.0)
    train[-4:, 0] += 3.0 * train[:, 0].std()
    probe = Monitor(pca=False, arl=False).fit(train)
    limit = 0.999 * float(probe.train_statistic_[-3:].min())  # the last 3 points exceed it
    m = Monitor(pca=False, arl=False, limit=limit, run_length=50).fit(train)
    run = 0
    for above in m.train_statistic_ > limit:  # literal run count over training
        run = run + 1 if above else 0
    assert run >= 3
    res = m.score(mon)
    literal = []
    for above in res.above:
        run = run + 1 if above else 0
        literal.append(run)
    assert res.above[0]
    np.testing.assert_array_equal(res.run_length_at, literal)


def test_detects_a_mean_shift_and_reports_time_and_index():
    train, mon = make_data(4, n_train=400, n_mon=300, shift_at=100, shift=3.0)
    m = Monitor(arl=False).fit(train)
    times = 1000.0 + 5.0 * np.arange(len(mon))
    res = m.score(mon, times)
    assert res.alarm_index is not None and 100 <= res.alarm_index < 130
    assert res.alarm_time == times[res.alarm_index]
    assert res.run_length_at[res.alarm_index] == 7
    assert not res.above[:90].any()  # in control before the shift


def test_contributions_sum_to_statistic_and_point_at_the_shifted_feature():
    for cfg in ({}, {"pca": False}, {"chart": "mewma"}, {"chart": "spe", "n_components": 3}):
        train, mon = make_data(5, n_train=400, n_mon=200, shift_at=50, shift=4.0)
        names = [f"G1 {167 + j} Hz" for j in range(8)]
        m = Monitor(arl=False, **cfg).fit(train, feature_names=names)
        c = m.contributions(mon)
        np.testing.assert_allclose(c.values.sum(axis=1), m.score(mon).statistic, rtol=1e-8)
        assert c.top(1, index=199)[0][0] == names[0], cfg


def test_plots_write_png(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train, mon = make_data(6, shift=4.0)
    m = Monitor(arl=False).fit(train)
    res = m.score(mon)
    ax = plot_chart(res, train_statistic=m.train_statistic_, title="T1")
    ax.figure.savefig(tmp_path / "chart.png")
    for kind in ("bar", "heatmap"):
        ax = plot_contributions(m.contributions(mon), kind=kind)
        ax.figure.savefig(tmp_path / f"{kind}.png")
    plt.close("all")
    assert all((tmp_path / f).stat().st_size > 1000 for f in ("chart.png", "bar.png",
                                                               "heatmap.png"))


def test_sklearn_conventions():
    m = Monitor(window=10, alpha=0.01)
    assert clone(m).get_params() == m.get_params()
    assert "window=10" in repr(m)
    with pytest.raises(NotFittedError, match="not trained yet; call fit"):
        m.score(np.zeros((3, 4)))
    assert not hasattr(m, "ucl_")


# ------------------------------------------------------------------ bad input
def test_too_few_training_samples():
    X = np.random.default_rng(0).standard_normal((25, 10))
    with pytest.raises(DataError, match=r"training has 25 samples but components \+ window"):
        Monitor(pca=False, arl=False).fit(X)


def test_nan_features():
    X = np.random.default_rng(0).standard_normal((100, 4))
    X[17, 2] = np.nan
    with pytest.raises(DataError, match="1 NaN/Inf value.*row 17, feature 2"):
        Monitor(arl=False).fit(X)
    m = Monitor(arl=False).fit(np.nan_to_num(X))
    with pytest.raises(DataError, match="NaN"):
        m.score(X)


def test_feature_dimension_differs():
    X = np.random.default_rng(0).standard_normal((100, 4))
    m = Monitor(arl=False).fit(X)
    with pytest.raises(DataError, match="X has 5 features, but Monitor is expecting 4"):
        m.score(np.zeros((3, 5)))
    with pytest.raises(DataError, match="has 3 features, but Monitor is expecting 4"):
        m.update(np.zeros(3))


def test_singular_covariance_names_the_components():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((200, 3))
    X = np.column_stack([X, X[:, 0] + X[:, 1]])  # collinear: rank 3 of 4
    with pytest.raises(DataError, match=r"singular \(rank 3 of 4\): x0, x1, x3 are linearly "
                       r"dependent \(0\.\d+ x0 \+ 0\.\d+ x1 - 1 x3 is constant\); "
                       r"nothing was fitted"):
        Monitor(pca=False, arl=False).fit(X)
    m = Monitor(pca=False, arl=False, singular="drop").fit(X)
    assert m.dropped_components_ == (0, 1, 3) and np.isfinite(m.score(X[:50]).statistic).all()


def test_singular_covariance_drop_keeps_the_rank_for_parametric_limits():
    """Two null directions among five variables: the χ² limit has 3 degrees of freedom."""
    rng = np.random.default_rng(1)
    X = rng.standard_normal((400, 3))
    X = np.column_stack([X, X[:, 0] + X[:, 1], X[:, 0] - X[:, 2]])
    m = Monitor(pca=False, arl=False, singular="drop", limit="chi2", scale="subgroup").fit(X)
    assert m.engine_.W.shape[1] == 3
    full = Monitor(pca=False, arl=False, limit="chi2", scale="subgroup").fit(X[:, :3])
    assert m.ucl_ == pytest.approx(full.ucl_, rel=1e-12)
    # the statistic ignores the dependent copies: it is the chart of the 3 free variables
    np.testing.assert_allclose(m.score(X[:60]).statistic, full.score(X[:60, :3]).statistic,
                               rtol=1e-8)


def test_singular_covariance_of_a_component_without_variance():
    rng = np.random.default_rng(2)
    X = rng.standard_normal((200, 3))
    X = np.column_stack([X, X[:, 0] + X[:, 1]])
    with pytest.raises(DataError, match=r"rank 3 of 4\): component 4 does not vary in training"):
        Monitor(n_components=4, arl=False).fit(X)


def test_bad_parameters():
    X = np.random.default_rng(0).standard_normal((100, 4))
    with pytest.raises(DataError, match="chart must be one of"):
        Monitor(chart="cusum").fit(X)
    with pytest.raises(DataError, match="window must be a positive integer"):
        Monitor(window=0).fit(X)
    with pytest.raises(DataError, match="chart='spe' needs pca=True"):
        Monitor(chart="spe", pca=False).fit(X)
    with pytest.raises(DataError, match="rule_window >= run_length"):
        Monitor(rule="k_of_m", run_length=3, rule_window=2).fit(X)


def test_bad_monitor_files(tmp_path):
    with pytest.raises(FileFormatError, match="no monitor file at"):
        Monitor.load(tmp_path / "none.json")
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(FileFormatError, match="is not a JSON monitor file"):
        Monitor.load(tmp_path / "x.json")
    (tmp_path / "y.json").write_text('{"format": "toolwatch.narx/1"}')
    with pytest.raises(FileFormatError, match="not a toolwatch monitor"):
        Monitor.load(tmp_path / "y.json")


def test_bad_state_dict():
    m = Monitor(arl=False).fit(np.random.default_rng(0).standard_normal((100, 4)))
    with pytest.raises(DataError, match="a monitor state needs the keys"):
        m.load_state_dict({"run": 0})
