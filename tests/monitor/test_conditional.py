"""Conditional ARL0: the exact round-chain ARL against simulation and known values, and
the round bootstrap's 10 % quantile against the true conditional ARL0 of iid normal charts."""

import json

import numpy as np
import pytest
from scipy import stats

from toolwatch.monitor import Monitor, arl_rounds, conditional_arl0, exact_round_arl
from toolwatch.monitor._charts import whitening
from toolwatch.monitor._engines import MewmaEngine, T2Engine


def _layout(seed, m=8, n=25, d=2, between=0.4):
    rng = np.random.default_rng(seed)
    ids = np.repeat(np.arange(m), n)
    X = rng.standard_normal((m, d))[ids] * between + rng.standard_normal((m * n, d))
    return X, ids


@pytest.mark.parametrize("run_length, limit", [(1, 9.0), (3, 6.0), (7, 4.0)])
def test_exact_round_arl_equals_simulated_round_streams(run_length, limit):
    """Markov chain over (round, run count) against 4000 simulated streams of rounds
    (the k-of-k rule takes the simulation path, same alarms as k successive)."""
    X, ids = _layout(3)
    mon = Monitor(pca=False, window=10, scale="subgroup", limit=limit, run_length=run_length,
                  arl=False, training_check=False).fit(X, groups=ids)
    u = mon._chart_input(X)
    exact = exact_round_arl(mon.engine_, mon.ucl_, u, ids, run_length)
    sim = arl_rounds(mon.engine_, mon.ucl_, u, ids, run_length, "k_of_m", run_length,
                     n_reps=4000, max_len=20000, random_state=1)
    assert sim.method == "rounds" and sim.n_censored == 0
    assert abs(exact - sim.arl) < 4 * sim.se


def test_exact_round_arl_is_infinite_when_no_round_can_alarm():
    X, ids = _layout(4)
    mon = Monitor(pca=False, window=10, limit=1e9, arl=False, training_check=False).fit(
        X, groups=ids)
    assert exact_round_arl(mon.engine_, mon.ucl_, mon._chart_input(X), ids, 7) == np.inf


def test_known_hotelling_chart_single_point_arl_is_one_over_alpha():
    """iid N(0, I) in 400 rounds of 100, chart with the true parameters, UCL the χ²₂
    quantile: ARL0 = 1/alpha = 50 (binomial error of the pool's 800 exceedances: 3.5 %)."""
    alpha, p = 0.02, 2
    X, ids = _layout(5, m=400, n=100, d=p, between=0.0)
    eng = T2Engine(np.zeros(p), whitening(np.eye(p))[0], 1, "subgroup")  # T² = |x|²
    arl = exact_round_arl(eng, stats.chi2.ppf(1 - alpha, p), X, ids, 1)
    assert arl == pytest.approx(1 / alpha, rel=0.12)


def test_mewma_on_round_streams_matches_lowry_1992():
    """p = 2, λ = 0.1, h = 8.66 on streams of resampled rounds of iid N(0, I): ARL0 ≈ 200
    (Lowry et al. 1992); MEWMA's memory spans rounds, so this is the simulation path."""
    X, ids = _layout(6, m=10_000, n=10, d=2, between=0.0)
    eng = MewmaEngine(np.zeros(2), whitening(np.eye(2))[0], 0.1)
    est = arl_rounds(eng, 8.66, X, ids, 1, n_reps=3000, max_len=20000, random_state=7)
    assert est.method == "rounds" and est.n_censored == 0
    # 5 %: the pool of 100 000 points is a sample too (pools 6-9 gave 193-212, se 3.5)
    assert abs(est.arl - 200.0) < 4 * est.se + 0.05 * 200


def test_round_bootstrap_q10_bounds_the_true_conditional_arl0_in_about_90_percent():
    """Individuals chart on 400 iid N(0, 1) samples (40 rounds of 10), χ² limit at 5 %,
    one point alarms. Its true conditional ARL0 on fresh N(0, 1) data is closed form,
    1 / P(|X - c| > h) for the estimated centre c and half-width h. The round bootstrap's
    10 % quantile should lie below it for about 90 % of training sets (Gandy & Kvaløy)."""
    alpha, below, ratios = 0.05, 0, []
    n_sets = 20
    for s in range(n_sets):
        rng = np.random.default_rng(s)
        X, ids = rng.standard_normal((400, 1)), np.repeat(np.arange(40), 10)
        mon = Monitor(pca=False, window=1, limit="chi2", alpha=alpha, run_length=1,
                      arl=False, training_check=False).fit(X, groups=ids)
        centre = mon.mean_[0] + mon.z_bar_[0] * mon.scale_[0]
        half = np.sqrt(mon.ucl_ * mon.C_bar_[0, 0]) * mon.scale_[0]  # T² = d² / C̄ > UCL
        true = 1.0 / (stats.norm.cdf(centre - half) + stats.norm.sf(centre + half))
        c = conditional_arl0(mon, X, ids, n_boot=40, random_state=s)
        assert c["n_failed"] == 0 and c["q10"] <= c["median"]
        below += c["q10"] <= true
        ratios.append(c["q10"] / true)
    assert below >= 14  # P(<= 13 of 20) < 1 % at a true 87-90 %
    assert np.median(ratios) > 0.6  # and the bound is not vacuous


def test_monitor_reports_the_distribution_and_keeps_it_through_a_file(tmp_path):
    X, ids = _layout(8, m=12, n=30, d=3)
    mon = Monitor(pca=False, scale="rounds", limit="f", arl_reps=20, arl_max_len=2000,
                  arl_boot=10).fit(X, groups=ids)
    c = mon.arl_report_["arl0_conditional"]
    assert len(c["values"]) + c["n_failed"] == 10 and c["n_rounds"] == 12
    assert mon.arl0_q10_ == c["q10"] and mon.arl0_median_ == c["median"]
    assert mon.arl0_plugin_ == c["plugin"]["arl"] and mon.arl0_distribution_.size == 10
    back = Monitor.load(mon.save(tmp_path / "m.json"))
    assert back.arl0_q10_ == mon.arl0_q10_ and back.arl0_plugin_ == mon.arl0_plugin_
    assert np.array_equal(back.arl0_distribution_, mon.arl0_distribution_)
    assert np.allclose(back.between_round_covariance_, mon.between_round_covariance_)
    assert back.n_rounds_ == 12


def test_extractor_and_wear_estimate_slots_and_old_files(tmp_path):
    from toolwatch.monitor import load_monitor, save_monitor

    X, ids = _layout(9, m=12, n=30, d=3)
    mon = Monitor(pca=False, arl=False).fit(X, groups=ids)
    assert mon.extractor_ is None and mon.wear_estimate_ is None
    path = save_monitor(tmp_path / "m.json", mon,
                        extra={"extractor": {"kind": "nofrf", "orders": 3},
                               "wear_estimate": {"model": "ridge", "coef": [1.0, 2.0]}})
    back = load_monitor(path)
    assert back.extractor_ == {"kind": "nofrf", "orders": 3}
    assert back.wear_estimate_ == {"model": "ridge", "coef": [1.0, 2.0]}
    # a file written before these slots (and the training check) existed still loads
    doc = json.loads(path.read_text())
    for key in ("extractor", "wear_estimate", "training_check", "n_rounds",
                "round_covariance"):
        del doc[key]
    for key in ("training_check", "trend_alpha", "arl_boot", "arl_boot_reps"):
        del doc["config"][key]
    old = Monitor.from_dict(doc)
    assert old.extractor_ is None and old.wear_estimate_ is None
    assert np.isnan(old.arl0_q10_) and old.training_check_["in_control"] is None
    assert np.array_equal(old.score(X).statistic, mon.score(X).statistic)


def test_reported_arl0_median_within_2x_of_the_true_one_where_the_plugin_is_not():
    """Rounds with a random effect (SD 0.5 of the within-round SD); the between-round
    chart with a χ² limit at 1 % (finite run lengths). The true conditional ARL0 of each
    trained chart: 30 fresh streams of new rounds, scored. The round bootstrap's median
    (process "effects") is within 2x of it over six training sets; the plug-in figure
    (the chart taken as the truth) is the optimistic one."""
    rows = []
    for seed in range(6):
        rng = np.random.default_rng(50 + seed)
        ids = np.repeat(np.arange(12), 30)
        X = 0.5 * rng.standard_normal((12, 3))[ids] + rng.standard_normal((360, 3))
        mon = Monitor(pca=False, scale="rounds", limit="chi2", alpha=0.01, arl_reps=10,
                      arl_max_len=6000, arl_boot=20, arl_boot_reps=10, random_state=seed,
                      training_check=False).fit(X, groups=ids)
        lengths = []
        for _ in range(30):
            g = np.repeat(np.arange(200), 30)
            Y = 0.5 * rng.standard_normal((200, 3))[g] + rng.standard_normal((6000, 3))
            a = mon.score(Y).alarm_index
            lengths.append(6000 if a is None else a + 1)
        true = float(np.mean(lengths))
        rows.append((mon.arl0_median_ / true, mon.arl0_plugin_ / true, mon.arl0_q10_ <= true))
    med, plug, below = np.array(rows).T
    assert 0.5 < np.median(med) < 2.0
    assert np.median(plug) > 2.0 * np.median(med)
    assert below.sum() >= 4
