"""Training check: Mann-Kendall on round medians, against a direct permutation count."""

import itertools
import math
import warnings

import numpy as np
import pytest

from toolwatch.monitor import Monitor, TrainingDriftWarning, mann_kendall, training_check
from toolwatch.monitor._trend import round_ids, round_medians


def _s_statistic(x):
    return sum(np.sign(x[j] - x[i]) for i in range(len(x)) for j in range(i + 1, len(x)))


def test_mann_kendall_equals_the_permutation_distribution_of_s():
    """Exact two-sided p = share of the 7! orderings with |S| >= |S_obs| (no ties)."""
    rng = np.random.default_rng(0)
    x = rng.standard_normal(7) + 0.3 * np.arange(7)
    s_obs = _s_statistic(x)
    all_s = np.array([_s_statistic(p) for p in itertools.permutations(range(7))])
    p_direct = np.mean(np.abs(all_s) >= abs(s_obs))
    tau, p = mann_kendall(x)
    assert tau == pytest.approx(s_obs / (7 * 6 / 2))
    assert p == pytest.approx(p_direct, rel=1e-9)


def test_round_medians_and_ids_equal_a_direct_groupby():
    labels = ["L1-R2", "L1-R2", "L1-R1", "L1-R1", "L1-R1", "L2-R1"]
    ids = round_ids(labels, 6)
    assert ids.tolist() == [0, 0, 1, 1, 1, 2]  # numbered in stream order, not sorted
    v = np.array([1.0, 3.0, 5.0, 4.0, 9.0, 2.0])
    assert round_medians(v, ids)[:, 0].tolist() == [2.0, 5.0, 2.0]


def test_stationary_series_flagged_at_about_alpha():
    """iid rounds: the single-series test rejects in about 5 % of 2000 series."""
    rng = np.random.default_rng(1)
    rate = np.mean([mann_kendall(rng.standard_normal(12))[1] < 0.05 for _ in range(2000)])
    assert 0.03 < rate < 0.065  # binomial sd 0.005 around 0.05 (exact test: a bit under)


def test_stationary_training_sets_warn_in_at_most_alpha_of_them():
    """Three components and the statistic at a 5 % family level: at most ~5 % flagged."""
    rng = np.random.default_rng(2)
    ids = np.repeat(np.arange(12), 20)
    flagged = 0
    n_sets = 400
    for _ in range(n_sets):
        u = rng.standard_normal((240, 3))
        stat = (u**2).sum(axis=1)
        flagged += training_check(u, stat, ids, ["c1", "c2", "c3"], 0.05)["warning"] is not None
    rate = flagged / n_sets
    assert 0.005 < rate < 0.05 + 3 * math.sqrt(0.05 * 0.95 / n_sets)


def _break_in(seed, drift):
    """12 rounds of 20 samples, 6 features; during the first rounds f2 falls, f3 rises."""
    rng = np.random.default_rng(seed)
    ids = np.repeat(np.arange(12), 20)
    X = rng.standard_normal((240, 6))
    settle = drift * np.exp(-ids / 4.0)  # break-in: settles towards its later level
    X[:, 2] += settle
    X[:, 3] -= settle
    return X, ids


def test_fit_warns_on_a_break_in_and_names_the_feature_and_direction():
    X, ids = _break_in(3, 3.0)
    names = [f"f{j}" for j in range(6)]
    with pytest.warns(TrainingDriftWarning, match="drift over their 12 rounds") as rec:
        mon = Monitor(pca=False, arl=False).fit(X, groups=ids, feature_names=names)
    check = mon.training_check_
    assert {"f2", "f3"} <= set(check["drifting"]) and check["in_control"] is False
    item = next(s for s in check["series"] if s["name"] == "f2")
    assert item["direction"] == "falls" and item["p_value"] < check["level"]
    assert next(s for s in check["series"] if s["name"] == "f3")["direction"] == "rises"
    assert "f2 falls" in str(rec[0].message) and "f3 rises" in str(rec[0].message)
    # with PCA the drifting component is explained by its features, with their direction
    with pytest.warns(TrainingDriftWarning):
        mon = Monitor(n_components=3, arl=False).fit(X, groups=ids, feature_names=names)
    drifting = [s for s in mon.training_check_["series"] if s["drifting"]]
    comp = next(s for s in drifting if s["name"].startswith("component"))
    top2 = sorted((f["feature"], f["direction"]) for f in comp["features"][:2])
    assert top2 == [("f2", "falls"), ("f3", "rises")]


def test_fit_is_quiet_on_a_stationary_training_set_and_saves_the_check(tmp_path):
    X, ids = _break_in(4, 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TrainingDriftWarning)
        mon = Monitor(pca=False, arl=False).fit(X, groups=ids)
    assert mon.training_check_["in_control"] is True
    assert mon.training_check_["n_rounds"] == 12
    back = Monitor.load(mon.save(tmp_path / "m.json"))
    assert back.training_check_ == mon.training_check_


def test_too_few_rounds_skip_the_check_with_a_note():
    X, _ = _break_in(5, 3.0)
    mon = Monitor(pca=False, arl=False).fit(X, groups=np.repeat(np.arange(4), 60))
    assert mon.training_check_["in_control"] is None
    assert "needs at least 5" in mon.training_check_["note"]


def test_bad_groups_are_refused():
    X, _ = _break_in(6, 0.0)
    with pytest.raises(Exception, match="groups has 10 labels but X has 240 samples"):
        Monitor(arl=False).fit(X, groups=np.arange(10))
    g = np.repeat(np.arange(12), 20).astype(object)
    g[7] = None
    with pytest.raises(Exception, match="missing label at row 7"):
        Monitor(arl=False).fit(X, groups=g)
