"""The monitor as a scikit-learn outlier detector: its own checks and a direct computation."""

import warnings

import numpy as np
import pandas as pd
import pytest
from scipy import sparse
from sklearn.exceptions import NotFittedError as SklearnNotFittedError
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.utils.estimator_checks import check_estimator

from toolwatch._errors import DataError, NotFittedError
from toolwatch.monitor import SKLEARN_CHECK_DECISIONS, SKLEARN_STREAM_CHECKS, Monitor


def literal_t2(train, monitor, w):
    """Eq. 13-15 loop by loop, training then monitoring as one stream (as test_t2.py)."""

    def eq13(t):
        z, C = [], []
        for k in range(1, len(t) + 1):
            rows = t[:k] if k <= w else t[k - w:k]
            zk = rows.mean(axis=0)
            z.append(zk)
            C.append(sum(np.outer(r - zk, r - zk) for r in rows) / len(rows))
        return np.array(z), np.array(C)

    z_tr, C_tr = eq13(train)
    z_bar, C_inv = z_tr.mean(axis=0), np.linalg.inv(C_tr.mean(axis=0))
    z_all, _ = eq13(np.vstack([train, monitor]))
    r = train.shape[1]
    return np.array([r * (z - z_bar) @ C_inv @ (z - z_bar) for z in z_all])[len(train):]


def _results(estimator, expected):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return check_estimator(estimator, expected_failed_checks=expected, on_fail=None,
                               on_skip=None)


def test_check_estimator_default_monitor_fails_only_the_documented_checks():
    """Monitor() (ARL estimates off: they add figures, not API) against scikit-learn."""
    results = _results(Monitor(arl=False), SKLEARN_CHECK_DECISIONS)
    status = {}
    for r in results:
        status.setdefault(r["check_name"], set()).add(r["status"])
        if r["check_name"] in SKLEARN_CHECK_DECISIONS and "components + window" in (
            SKLEARN_CHECK_DECISIONS[r["check_name"]]
        ):
            # each small-data decision fails for the documented reason, nothing else
            assert isinstance(r["exception"], DataError), r["check_name"]
            assert "components + window" in str(r["exception"]), r["check_name"]
    failed = {n for n, s in status.items() if "failed" in s}
    assert not failed, failed
    # every decision is still needed: the check really fails (expected failure, not a pass)
    assert {n for n, s in status.items() if s == {"xfail"}} == set(SKLEARN_CHECK_DECISIONS)
    assert len(status) > 40


def test_check_estimator_with_enough_data_fails_only_the_stream_checks():
    results = _results(Monitor(window=5, alpha=0.05, arl=False), SKLEARN_STREAM_CHECKS)
    status = {r["check_name"]: r["status"] for r in results}
    assert {n for n, s in status.items() if s == "failed"} == set()
    assert {n for n, s in status.items() if s == "xfail"} == set(SKLEARN_STREAM_CHECKS)
    assert status["check_outliers_train"] == "passed"
    assert status["check_n_features_in_after_fitting"] == "passed"


@pytest.fixture
def stream():
    rng = np.random.default_rng(11)
    A = rng.standard_normal((4, 4))
    train = rng.standard_normal((120, 4)) @ A * [1.0, 5.0, 0.2, 30.0] + 7.0
    mon = rng.standard_normal((80, 4)) @ A * [1.0, 5.0, 0.2, 30.0] + 7.0
    mon[40:] += 3.0 * A[0] * [1.0, 5.0, 0.2, 30.0]  # a shift: points above the limit
    return train, mon


def test_pipeline_predict_equals_a_direct_computation(stream):
    train, mon = stream
    limit = 25.0
    pipe = make_pipeline(StandardScaler(), Monitor(pca=False, window=10, limit=limit,
                                                   arl=False))
    pipe.fit(train)
    # direct: the monitor standardises with the training mean and SD (ddof=1), which
    # undoes any prior scaling; then Eq. 13-15 literally
    mean, sd = train.mean(axis=0), train.std(axis=0, ddof=1)
    t2 = literal_t2((train - mean) / sd, (mon - mean) / sd, 10)
    np.testing.assert_allclose(pipe.score_samples(mon), -t2, rtol=1e-9)
    np.testing.assert_allclose(pipe.decision_function(mon), limit - t2, rtol=1e-9)
    expected = np.where(t2 <= limit, 1, -1)
    assert set(expected) == {-1, 1}
    np.testing.assert_array_equal(pipe.predict(mon), expected)
    assert pipe.predict(mon).dtype.kind == "i"
    mon_ = pipe[-1]
    assert mon_.offset_ == -limit
    np.testing.assert_allclose(mon_.score_samples(pipe[0].transform(mon)) - mon_.offset_,
                               pipe.decision_function(mon), rtol=1e-12)


def test_predict_scores_the_stream_after_training_like_score(stream):
    train, mon = stream
    m = Monitor(arl=False).fit(train)
    res = m.score(mon)
    np.testing.assert_array_equal(m.predict(mon) == -1, res.above)
    np.testing.assert_allclose(m.decision_function(mon), m.ucl_ - res.statistic)
    np.testing.assert_array_equal(m.fit_predict(train), m.fit(train).predict(train))
    before = m.state_dict()
    m.predict(mon)
    assert m.state_dict() == before  # the live stream does not move


def test_dir_and_hasattr_work_unfitted_and_methods_raise_not_fitted():
    m = Monitor()
    names = dir(m)
    assert "predict" in names and "threshold_" not in names
    for attr in ("threshold_", "offset_", "arl0_plugin_", "arl0_q10_", "arl0_median_",
                 "arl0_distribution_", "ucl_"):
        assert not hasattr(m, attr)
        with pytest.raises(AttributeError, match=attr):
            getattr(m, attr)
    for method in ("predict", "decision_function", "score_samples", "score"):
        with pytest.raises(NotFittedError, match="not trained yet") as info:
            getattr(m, method)(np.zeros((3, 2)))
        assert isinstance(info.value, SklearnNotFittedError)


def test_fitted_attributes_appear_in_dir(stream):
    train, _ = stream
    m = Monitor(arl=False).fit(train)
    assert {"threshold_", "offset_", "arl0_plugin_", "ucl_"} <= set(dir(m))
    assert m.threshold_ == m.ucl_ == -m.offset_


@pytest.mark.parametrize(
    ("X", "error", "match"),
    [
        (sparse.csr_matrix(np.eye(30)), DataError, "sparse input is not supported"),
        (np.ones((30, 2)) + 1j, DataError, "Complex data not supported"),
        (np.array([[{"a": 1}, 2.0]] * 30, dtype=object), TypeError,
         "numeric feature matrix .*argument must be a string or a real number"),
        (np.empty((12, 0)), DataError, r"0 feature\(s\) \(shape=\(12, 0\)\)"),
        (np.empty((0, 3)), DataError, r"0 sample\(s\)"),
    ],
)
def test_bad_feature_matrices_are_one_line_errors(X, error, match):
    with pytest.raises(error, match=match) as info:
        Monitor(arl=False).fit(X)
    assert isinstance(info.value, DataError)  # the CLI's exit 2, the service's 4xx
    assert "\n" not in str(info.value)


def test_predict_refuses_a_1d_sample_with_the_reshape(stream):
    train, mon = stream
    m = Monitor(arl=False).fit(train)
    with pytest.raises(DataError, match=r"Reshape your data using x.reshape\(1, -1\)"):
        m.predict(mon[0])
    assert m.score(mon[0]).statistic.shape == (1,)  # score keeps one sample as a row


def test_chart_result_to_frame(stream):
    train, mon = stream
    m = Monitor(arl=False).fit(train)
    times = 100.0 + 5.0 * np.arange(len(mon))
    res = m.score(mon, times)
    assert res.alarm_index is not None
    frame = res.to_frame()
    assert isinstance(frame, pd.DataFrame)
    assert list(frame.columns) == ["time", "statistic", "limit", "above", "run_length_at",
                                   "alarm"]
    assert frame.index.name == "index"
    d = res.to_dict()
    np.testing.assert_array_equal(frame.index, d["index"])
    np.testing.assert_array_equal(frame["statistic"], d["statistic"])
    np.testing.assert_array_equal(frame["time"], times)
    np.testing.assert_array_equal(frame["above"], frame["statistic"] > m.ucl_)
    assert (frame["limit"] == m.ucl_).all()
    assert not frame["alarm"].iloc[: res.alarm_index].any()
    assert frame["alarm"].iloc[res.alarm_index:].all()
    assert frame["run_length_at"].iloc[res.alarm_index] == m.run_length
    assert frame.attrs["alarm_time"] == times[res.alarm_index]
    assert m.score(mon).to_frame()["time"].isna().all()
