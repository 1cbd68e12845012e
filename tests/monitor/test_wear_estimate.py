"""The wear estimate: regression against numpy, CV+ against brute force, coverage, alarm."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from toolwatch._errors import DataError, FileFormatError, NotFittedError
from toolwatch.monitor._wear import UnboundedIntervalWarning, WearEstimator
from toolwatch.monitor._wear_core import conformal_upper
from toolwatch.monitor._wear_cv import leave_one_life_out

# most fixtures here have fewer lives than a finite life-weighted 90 % interval needs
pytestmark = pytest.mark.filterwarnings(
    "ignore::toolwatch.monitor._wear_core.UnboundedIntervalWarning")


def _lives(rng, K=5, m=40, p=6, life_sd=0.0, noise=5.0, gain=0.01):
    """K lives of m rows: VB rising 100 -> 400 µm, features linear in VB plus noise."""
    w = rng.standard_normal(p)
    vb, X, g = [], [], []
    for k in range(K):
        v = np.linspace(100, 400, m) + rng.normal(0, noise, m)
        offset = rng.normal(0, life_sd) if life_sd else 0.0
        Xk = gain * np.outer(v + offset, w) + rng.standard_normal((m, p))
        vb.append(v)
        X.append(Xk)
        g += [f"T{k}"] * m
    return np.vstack(X), np.concatenate(vb), np.array(g)


def _pcr_ridge(X, y, n_comp, alpha):
    """Independent route: SVD of the standardised data, ridge on the scores by lstsq."""
    mean = X.mean(axis=0)
    scale = X.std(axis=0, ddof=1)
    Xs = (X - mean) / scale
    _, s, Vt = np.linalg.svd(Xs, full_matrices=False)
    V = Vt[:n_comp].T
    Z = Xs @ V
    A = np.vstack([Z, np.sqrt(alpha) * np.eye(n_comp)])
    b = np.concatenate([y - y.mean(), np.zeros(n_comp)])
    c = np.linalg.lstsq(A, b, rcond=None)[0]
    return lambda Xn: y.mean() + ((Xn - mean) / scale) @ V @ c


@pytest.mark.parametrize("n_comp,alpha", [(3, 0.0), (6, 2.5), (2, 40.0)])
def test_predictions_equal_numpy_pcr_ridge(n_comp, alpha):
    rng = np.random.default_rng(1)
    X, vb, g = _lives(rng)
    est = WearEstimator(n_components=n_comp, alpha=alpha).fit(X, vb, g)
    Xn = rng.standard_normal((7, X.shape[1])) * 2
    np.testing.assert_allclose(est.predict(Xn), _pcr_ridge(X, vb, n_comp, alpha)(Xn),
                               rtol=1e-9, atol=1e-8)


def test_full_rank_ridge_free_fit_is_ordinary_least_squares():
    rng = np.random.default_rng(2)
    X, vb, g = _lives(rng, p=4)
    est = WearEstimator(n_components=4, alpha=0.0).fit(X, vb, g)
    A = np.column_stack([X, np.ones(len(X))])
    sol = np.linalg.lstsq(A, vb, rcond=None)[0]
    np.testing.assert_allclose(est.coef_, sol[:-1], rtol=1e-9)
    np.testing.assert_allclose(est.intercept_, sol[-1], rtol=1e-9)


def test_log_features_regress_on_log10():
    rng = np.random.default_rng(3)
    X, vb, g = _lives(rng)
    X = np.exp(X / 3)
    est = WearEstimator(n_components=3, alpha=1.0, log=True).fit(X, vb, g)
    ref = _pcr_ridge(np.log10(X), vb, 3, 1.0)
    np.testing.assert_allclose(est.predict(X[:5]), ref(np.log10(X[:5])), rtol=1e-9)


def test_fold_models_and_residuals_are_fits_without_each_life():
    rng = np.random.default_rng(4)
    X, vb, g = _lives(rng, K=4)
    est = WearEstimator(n_components=3, alpha=1.0).fit(X, vb, g)
    for k, life in enumerate(est.lives_):
        out = g == life
        ref = _pcr_ridge(X[~out], vb[~out], 3, 1.0)
        np.testing.assert_allclose(est.residuals_[k], np.sort(np.abs(vb[out] - ref(X[out]))),
                                   rtol=1e-8, atol=1e-8)


def _brute_upper(mu, residuals, weights, level):
    vals = np.concatenate([mu[k] + r for k, r in enumerate(residuals)])
    w = np.concatenate([np.full(r.size, weights[k]) for k, r in enumerate(residuals)])
    order = np.argsort(vals)
    cum = np.cumsum(w[order])
    i = np.searchsorted(cum, level - 1e-12)
    return np.inf if i >= vals.size else vals[order][i]


@pytest.mark.parametrize("weighting", ["point", "life"])
def test_cv_plus_bounds_equal_sorting_every_candidate(weighting):
    rng = np.random.default_rng(5)
    K = 12
    residuals = [np.sort(np.abs(rng.standard_normal(rng.integers(3, 30)))) for _ in range(K)]
    counts = np.array([r.size for r in residuals], float)
    if weighting == "life":
        weights = 1 / ((K + 1) * counts)
    else:
        weights = np.full(K, 1 / (counts.sum() + 1))
    mu = rng.standard_normal((20, K))
    got = conformal_upper(mu, residuals, weights, 0.87)
    want = [_brute_upper(mu[i], residuals, weights, 0.87) for i in range(20)]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    if weighting == "point":  # Barber et al.: the ceil((1-a)(n+1))-th smallest value
        n = int(counts.sum())
        k = int(np.ceil(0.87 * (n + 1)))
        vals = np.sort(np.concatenate([mu[0, j] + r for j, r in enumerate(residuals)]))
        assert got[0] == pytest.approx(vals[k - 1], rel=1e-12)


def test_too_few_lives_for_the_coverage_give_an_infinite_interval():
    rng = np.random.default_rng(6)
    X, vb, g = _lives(rng, K=3)
    with pytest.warns(UnboundedIntervalWarning, match="3 training lives give no finite"):
        est = WearEstimator(n_components=2, weighting="life").fit(X, vb, g)
    lo, hi = est.predict_interval(X[:3])
    assert np.isneginf(lo).all() and np.isposinf(hi).all()
    with pytest.warns(UnboundedIntervalWarning, match="give no finite life-weighted"):
        res = leave_one_life_out(X, vb, g, n_components=2)
    assert res.unbounded == 1.0 and res.coverage == 1.0
    lo, hi = WearEstimator(n_components=2, weighting="point").fit(X, vb, g).predict_interval(X[:3])
    assert np.isfinite(lo).all() and np.isfinite(hi).all() and (lo < hi).all()


def _coverage_run(weighting, life_sd, seeds=300):
    """One new-life test point per seed: independent Bernoulli draws of 'covered'."""
    hits = 0
    for seed in range(seeds):
        rng = np.random.default_rng(1000 + seed)
        X, vb, g = _lives(rng, K=20, m=6, p=3, life_sd=life_sd, noise=20.0)
        train = g != "T19"
        est = WearEstimator(n_components=3, alpha=0.0, weighting=weighting, coverage=0.9)
        est.fit(X[train], vb[train], g[train])
        j = np.flatnonzero(~train)[rng.integers(6)]
        lo, hi = est.predict_interval(X[j : j + 1])
        hits += bool(lo[0] <= vb[j] <= hi[0])
    return hits, seeds


@pytest.mark.parametrize("weighting,life_sd", [("point", 0.0), ("life", 0.0), ("life", 40.0)])
def test_interval_coverage_on_new_lives_is_nominal(weighting, life_sd):
    # 19 training lives of 6 rows, one test row per seed (independent draws). Point
    # weighting on exchangeable rows: coverage 1 - a up to (1 - a)(n + 1)/n. Life
    # weighting puts 1/(K + 1) at infinity, so it covers between 1 - a and
    # (1 - a)(K + 1)/K = 0.947 (conservative with few lives), with or without life effects.
    hits, n = _coverage_run(weighting, life_sd)
    top = 0.9 * 20 / 19 if weighting == "life" else 0.9 * 115 / 114
    lo = stats.binom.ppf(0.001, n, 0.9)
    hi = stats.binom.ppf(0.999, n, top)
    assert lo <= hits <= hi, (hits, n, lo, hi)


def test_leave_one_life_out_equals_fits_on_the_other_lives():
    rng = np.random.default_rng(7)
    X, vb, g = _lives(rng, K=4, m=25)
    res = leave_one_life_out(X, vb, g, n_components=3, alpha=2.0, weighting="point",
                             limit=250.0, run_length=3)
    pred = res.predictions
    for life in np.unique(g):
        out = g == life
        est = WearEstimator(n_components=3, alpha=2.0, weighting="point", limit=250.0,
                            run_length=3).fit(X[~out], vb[~out], g[~out])
        lo, hi = est.predict_interval(X[out])
        rows = pred[pred.life == life]
        np.testing.assert_allclose(rows.estimate, est.predict(X[out]), rtol=1e-9)
        np.testing.assert_allclose(rows.lower, lo, rtol=1e-9)
        np.testing.assert_allclose(rows.upper, hi, rtol=1e-9)
        summary = res.lives.set_index("life").loc[life]
        assert summary.alarm_index == est.score(X[out]).alarm_index
        assert summary.median_abs_error == pytest.approx(
            np.median(np.abs(est.predict(X[out]) - vb[out])))
    assert res.coverage == pytest.approx(float(pred.covered.mean()))
    assert res.median_abs_error == pytest.approx(np.median(np.abs(pred.estimate - pred.vb)))
    json.dumps(res.to_dict())


def test_alarm_fires_on_the_run_of_lower_bounds_at_the_limit():
    rng = np.random.default_rng(8)
    X, vb, g = _lives(rng, K=13, m=60, noise=3.0, gain=0.1)
    new = g == "T12"
    est = WearEstimator(n_components=3, limit=300.0, run_length=4).fit(X[~new], vb[~new], g[~new])
    Xn, vbn = X[new], vb[new]
    res = est.score(Xn)
    lo, _ = est.predict_interval(Xn)
    run, first = 0, None
    for i, v in enumerate(lo):
        run = run + 1 if v >= 300.0 else 0
        if run >= 4 and first is None:
            first = i
    assert res.alarm_index == first is not None
    assert vbn[res.alarm_index] > 250  # near the end of life, not at its start
    runs, prev = [], 0
    for x in Xn:  # streaming, one segment at a time, is the same arithmetic
        point = est.update(x, prev)
        prev = point.run
        runs.append(point.run)
    np.testing.assert_array_equal(runs, res.run_length_at)


def test_to_dict_round_trips_exactly_through_json(tmp_path):
    rng = np.random.default_rng(10)
    X, vb, g = _lives(rng, K=4)
    est = WearEstimator(n_components=0.9, alpha=0.3, weighting="point", limit=280.0).fit(X, vb, g)
    d = est.to_dict()
    back = WearEstimator.from_dict(json.loads(json.dumps(d)))
    assert back.to_dict() == d
    np.testing.assert_array_equal(back.predict(X), est.predict(X))
    np.testing.assert_array_equal(back.predict_interval(X)[0], est.predict_interval(X)[0])
    assert WearEstimator.load(est.save(tmp_path / "w.json")).to_dict() == d


def test_bad_input_is_one_line():
    rng = np.random.default_rng(11)
    X, vb, g = _lives(rng, K=3, m=10)
    with pytest.raises(DataError, match=r"1 tool life\(s\).*at least 2"):
        WearEstimator().fit(X, vb, np.zeros(len(X)))
    bad = vb.copy()
    bad[4] = np.nan
    with pytest.raises(DataError, match="missing .NaN. or infinite in 1 of 30 rows"):
        WearEstimator().fit(X, bad, g)
    with pytest.raises(DataError, match="X has 5 features but the wear estimate was trained on 6"):
        WearEstimator(n_components=2).fit(X, vb, g).predict(X[:, :5])
    with pytest.raises(DataError, match="log features need positive values"):
        WearEstimator(log=True).fit(X, vb, g)
    with pytest.raises(DataError, match="coverage must be in"):
        WearEstimator(coverage=1.5).fit(X, vb, g)
    with pytest.raises(DataError, match="at least 3 are needed"):
        leave_one_life_out(X[g != "T2"], vb[g != "T2"], g[g != "T2"])
    with pytest.raises(NotFittedError, match="not fitted"):
        WearEstimator().predict(X)
    with pytest.raises(FileFormatError, match="not a toolwatch wear estimate"):
        WearEstimator.from_dict({"format": "toolwatch.monitor/1"})
