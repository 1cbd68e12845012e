"""scale="rounds": the between-round covariance against a direct computation on round means."""

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from toolwatch.monitor import Monitor, round_covariance


def _rounds(seed, m=12, n=30, d=3, between=0.6):
    rng = np.random.default_rng(seed)
    sizes = rng.integers(n - 8, n + 8, m)  # unequal rounds
    ids = np.repeat(np.arange(m), sizes)
    effects = rng.standard_normal((m, d)) * between
    X = effects[ids] + rng.standard_normal((ids.size, d)) @ np.diag([1.0, 0.7, 0.4][:d])
    return X, ids


def test_round_covariance_equals_numpy_on_round_means():
    X, ids = _rounds(0)
    rc = round_covariance(X, ids)
    frame = pd.DataFrame(X).assign(r=ids)
    means = frame.groupby("r").mean().to_numpy()
    assert np.allclose(rc.means, means, rtol=0, atol=1e-13)
    assert np.allclose(rc.between, np.cov(means, rowvar=False), rtol=1e-12)
    # pooled within: each round's covariance (ddof 1) weighted by its degrees of freedom
    sizes = frame.groupby("r").size().to_numpy()
    within = sum((k - 1) * np.cov(g.drop(columns="r").to_numpy(), rowvar=False)
                 for (_, g), k in zip(frame.groupby("r"), sizes, strict=True))
    within /= sizes.sum() - sizes.size
    assert np.allclose(rc.within, within, rtol=1e-12)
    # here the between part is well above the within share: no truncation
    direct = np.cov(means, rowvar=False) - within * np.mean(1.0 / sizes)
    assert np.linalg.eigvalsh(direct).min() > 0
    assert np.allclose(rc.between_component, direct, rtol=1e-10, atol=1e-13)
    assert np.allclose(rc.window_mean_covariance(20), direct + within / 20, rtol=1e-10)


def test_between_component_is_truncated_to_psd_without_round_effects():
    X, ids = _rounds(1, between=0.0)
    rc = round_covariance(X, ids)
    assert np.linalg.eigvalsh(rc.between_component).min() >= -1e-12


def test_between_component_estimates_the_true_one():
    """Mean over 200 layouts of the truncated estimate is close to Σ_B = 0.36 I (truncation
    biases it up a little)."""
    est = np.mean([np.diag(round_covariance(*_rounds(s, m=30)).between_component)
                   for s in range(200)], axis=0)
    assert np.allclose(est, 0.36, atol=0.06)


def test_rounds_chart_uses_that_covariance_and_a_direct_t2():
    X, ids = _rounds(2)
    mon = Monitor(pca=False, scale="rounds", limit="f", arl=False,
                  training_check=False).fit(X, groups=ids)
    u = (X - X.mean(axis=0)) / X.std(axis=0, ddof=1)  # the chart input: standardised
    rc = round_covariance(u, ids)
    M = rc.between_component + rc.within / 20
    assert np.allclose(mon.C_bar_, M, rtol=1e-10)
    assert np.allclose(mon.z_bar_, rc.means.mean(axis=0), atol=1e-12)
    assert np.allclose(mon.between_round_covariance_, rc.between_component, rtol=1e-10)
    Y = np.random.default_rng(3).standard_normal((50, 3))
    stat = mon.score(Y).statistic
    uy = np.vstack([u[-19:], (Y - X.mean(axis=0)) / X.std(axis=0, ddof=1)])
    z = np.array([uy[i : i + 20].mean(axis=0) for i in range(50)])
    d = z - mon.z_bar_
    assert np.allclose(stat, np.einsum("ij,jk,ik->i", d, np.linalg.inv(M), d), rtol=1e-9)
    # F limit: one new observation against m = 12 round means, p = 3
    m, p, q = 12, 3, 0.999
    assert mon.ucl_ == pytest.approx(p * (m + 1) * (m - 1) / (m * (m - p))
                                     * stats.f.ppf(q, p, m - p), rel=1e-12)


def test_rounds_chart_holds_its_false_alarm_rate_on_new_rounds():
    """Random round effects: with the F limit, a new round's window-mean T² exceeds it in
    about alpha of training sets x new rounds (the F limit is built for that)."""
    alpha, hits, total = 0.05, 0, 0
    for s in range(60):
        X, ids = _rounds(100 + s, m=12, n=20, d=2, between=1.0)
        mon = Monitor(pca=False, scale="rounds", limit="f", alpha=alpha, window=20,
                      arl=False, training_check=False).fit(X, groups=ids)
        rng = np.random.default_rng(1000 + s)  # 10 new rounds of 20, the same law
        effects = np.repeat(rng.standard_normal((10, 2)), 20, axis=0)
        Y = effects + rng.standard_normal((200, 2)) @ np.diag([1.0, 0.7])
        rows = np.arange(19, 200, 20)  # last point of each new round: its window is
        stat = mon.score(Y).statistic[rows]  # that round alone

        hits += int((stat > mon.ucl_).sum())
        total += rows.size
    assert abs(hits / total - alpha) < 3 * np.sqrt(alpha * (1 - alpha) / total) + 0.02


def test_rounds_scale_needs_groups_and_enough_rounds():
    X, ids = _rounds(4)
    with pytest.raises(Exception, match=r"scale='rounds' needs the round of every training row"):
        Monitor(scale="rounds", arl=False).fit(X)
    with pytest.raises(Exception, match=r"needs more training rounds \(3\) than components"):
        Monitor(pca=False, scale="rounds", limit="f", arl=False).fit(
            X[:90], groups=np.repeat(np.arange(3), 30))
    with pytest.raises(Exception, match="scale='rounds' is for chart='t2'"):
        Monitor(chart="mewma", scale="rounds", arl=False).fit(X, groups=ids)
