"""The replication's measures against direct computation on hand-built tables."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import pytest

from toolwatch.monitor import alarm_index
from toolwatch.study import (
    ChannelRmsExtractor,
    HarmonicAmplitudeExtractor,
    arl_verdict,
    count_alarms,
    harmonic_amplitudes,
    null_summary,
    quantile_summary,
    round_scatter,
    wear_summary,
)
from toolwatch.study._replicate import grid_summary, scatter_summary


def _runs_formula(flags: np.ndarray, k: int) -> int:
    """Alarms with restart = sum over maximal runs of floor(run length / k)."""
    text = "".join("1" if f else "0" for f in flags)
    return sum(len(run) // k for run in text.split("0"))


def test_count_alarms_hand_built():
    flags = np.array([1, 1, 1, 0, 1, 1, 1, 1, 1, 1, 0, 1], dtype=bool)
    assert count_alarms(flags, 3) == (3, 2)  # fires at 2, 6, 9 (restart after each)
    assert count_alarms(flags, 7) == (0, None)
    assert count_alarms(flags, 1) == (10, 0)  # every point above is an alarm
    assert count_alarms([], 7) == (0, None)


@pytest.mark.parametrize("k", [1, 2, 3, 7])
def test_count_alarms_against_run_formula_and_monitor(k):
    rng = np.random.default_rng(k)
    for _ in range(50):
        flags = rng.random(200) < rng.uniform(0.3, 0.9)
        n, first = count_alarms(flags, k)
        assert n == _runs_formula(flags, k)
        assert first == alarm_index(flags, k)  # the monitor's own run rule


def test_quantile_summary_linear_interpolation():
    got = quantile_summary([*range(1, 12), math.nan, None])
    # 11 values 1..11: linear quantiles at 0.1 / 0.5 / 0.9 are 2, 6, 10
    assert got == {"n": 11, "median": 6.0, "q10": 2.0, "q90": 10.0}
    assert quantile_summary([]) == {"n": 0, "median": None, "q10": None, "q90": None}
    # 4 values: position 0.1 * 3 = 0.3 between 10 and 20
    assert quantile_summary([10, 20, 30, 40])["q10"] == pytest.approx(13.0)


def _outcome(life, kind, *, alarm=None, vb=np.nan, layer=np.nan, ordinal=np.nan,
             vb300=np.nan, n_alarms=0, n_monitor=100, null_vb=np.nan, plugin=np.nan,
             conditional=np.nan, features="nofrf", chart="paper"):
    return {"life": life, "kind": kind, "features": features, "chart": chart,
            "null_vb_um": null_vb, "n_monitor": n_monitor,
            "alarm": np.nan if alarm is None else float(alarm), "alarm_vb_um": vb,
            "alarm_layer": layer, "alarm_ordinal": ordinal, "vb300_ordinal": vb300,
            "n_alarms": n_alarms, "arl0_plugin": plugin, "arl0_plugin_censored": False,
            "arl0_conditional": conditional}


def test_wear_summary_hand_built():
    rows = [_outcome("a", "wear", alarm=5, vb=200.0, layer=3, ordinal=13, vb300=27),
            _outcome("b", "wear", alarm=50, vb=260.0, layer=4, ordinal=22, vb300=26),
            _outcome("c", "wear", alarm=90, vb=310.0, layer=5, ordinal=27, vb300=25),
            _outcome("d", "wear", alarm=99, vb=340.0, layer=6, ordinal=30, vb300=25),
            _outcome("e", "wear"),
            _outcome("n", "null", null_vb=100.0)]  # null lives do not count here
    (got,) = wear_summary(pd.DataFrame(rows))
    vb = np.array([200.0, 260.0, 310.0, 340.0])
    assert got["lives"] == 5 and got["lives_alarmed"] == 4
    assert got["vb_at_alarm_um"]["median"] == pytest.approx(np.median(vb))
    assert got["vb_at_alarm_um"]["q10"] == pytest.approx(np.quantile(vb, 0.1))
    assert got["vb_at_alarm_um"]["q90"] == pytest.approx(np.quantile(vb, 0.9))
    rounds = np.array([13 - 27, 22 - 26, 27 - 25, 30 - 25])
    assert got["rounds_after_vb300"]["median"] == pytest.approx(np.median(rounds))
    assert got["share_in_window"] == pytest.approx(2 / 5)  # 260 and 310
    assert got["share_before_250"] == pytest.approx(1 / 5)
    assert got["share_after_320"] == pytest.approx(1 / 5)
    assert got["share_never"] == pytest.approx(1 / 5)
    assert got["share_alarmed_in_layer3"] == pytest.approx(1 / 5)


def test_null_summary_observed_arl_and_verdicts():
    rows = [_outcome("n1", "null", alarm=9, n_alarms=3, n_monitor=120, null_vb=100.0,
                     plugin=50.0, conditional=20.0),
            _outcome("n2", "null", n_alarms=0, n_monitor=80, null_vb=100.0, plugin=70.0,
                     conditional=30.0),
            _outcome("m1", "null", n_alarms=0, n_monitor=100, null_vb=150.0, plugin=10.0),
            _outcome("w", "wear", alarm=3, vb=200.0, layer=3, ordinal=12)]
    got = {e["null_vb_um"]: e for e in null_summary(pd.DataFrame(rows))}
    low = got[100.0]
    assert low["lives"] == 2 and low["share_false_alarm"] == 0.5
    assert low["false_alarms_per_life"] == 1.5
    assert low["run_length_first"] == [10, None]  # index 9 -> the 10th monitored point
    assert low["arl0_observed"] == pytest.approx(200 / 3)  # all points / all alarms
    assert not low["arl0_observed_is_lower_bound"]
    assert low["arl0_plugin"] == 60.0 and low["arl0_conditional"] == 25.0
    assert low["plugin_verdict"].startswith("within 2x")  # 60 / 66.7
    assert low["conditional_verdict"].startswith("not within 2x")  # 25 / 66.7 < 0.5
    high = got[150.0]
    assert high["arl0_observed"] == 100.0 and high["arl0_observed_is_lower_bound"]
    assert high["plugin_verdict"].startswith("not within 2x")  # 10 < 100 / 2
    assert high["conditional_verdict"] == "not reported"


def test_arl_verdict_boundaries():
    assert arl_verdict(200.0, 100.0, False).startswith("within")
    assert arl_verdict(50.0, 100.0, False).startswith("within")
    assert arl_verdict(201.0, 100.0, False).startswith("not within")
    assert arl_verdict(49.0, 100.0, False).startswith("not within")
    assert arl_verdict(60.0, 100.0, True).startswith("observed is a lower bound")
    assert arl_verdict(None, 100.0, False) == "not reported"


def test_round_scatter_against_direct_computation():
    rng = np.random.default_rng(3)
    names = ["G1@170.00Hz", "G1@170.25Hz", "G2@340.00Hz"]
    rows = []
    for rnd, seg in itertools.product((1, 2), range(4)):
        rows.append({"life": "x", "layer": 1, "round": rnd, "segment": seg,
                     **{n: rng.uniform(0.5, 5.0) for n in names}})
    rows[0]["G2@340.00Hz"] = 0.0  # identically zero: left out and counted
    table = pd.DataFrame(rows)
    got = round_scatter(table, names).set_index(["round", "order"])
    for rnd in (1, 2):
        sel = table[table["round"] == rnd]
        g1 = np.log10(sel[names[:2]].mean(axis=1))
        assert got.loc[(rnd, 1), "sd_log10"] == pytest.approx(np.std(g1, ddof=1))
        g2 = sel["G2@340.00Hz"]
        g2 = np.log10(g2[g2 > 0])
        assert got.loc[(rnd, 2), "sd_log10"] == pytest.approx(np.std(g2, ddof=1))
    assert got.loc[(1, 2), "n_zero"] == 1 and got.loc[(1, 2), "n"] == 3
    summary = scatter_summary(round_scatter(table, names).assign(features="nofrf",
                                                                  kind="wear"))
    assert [e["order"] for e in summary] == [1, 2]
    assert summary[1]["snapshots_zero"] == 1


def test_harmonic_amplitudes_analytic():
    fs, n = 2048.0, 2048
    t = np.arange(n) / fs
    x = 0.7 * np.cos(2 * np.pi * 100.0 * t + 0.3) + 0.2 * np.sin(2 * np.pi * 300.0 * t) + 5.0
    got = harmonic_amplitudes(x, fs, [100.0, 300.0, 500.0])
    # on a bin the Hann-windowed amplitude is exact up to the window's own leakage
    assert got == pytest.approx([0.7, 0.2, 0.0], abs=2e-3)
    between = harmonic_amplitudes(np.cos(2 * np.pi * 100.5 * t), fs, [100.5])
    assert between[0] == pytest.approx(1.0, abs=2e-3)  # evaluated at the exact frequency
    with pytest.raises(Exception, match="fs/2"):
        harmonic_amplitudes(x, fs, [1500.0])


def test_baseline_extractors():
    fs = 51200.0
    t = np.arange(12800) / fs
    tpf = 172.0  # 43 whole periods in 0.25 s: the analytic RMS is exact
    y = sum(a * np.cos(2 * np.pi * k * tpf * t) for k, a in ((1, 1.0), (2, 0.5), (3, 0.25)))
    u = 0.3 * np.sin(2 * np.pi * 50 * t) + 2.0
    ex = HarmonicAmplitudeExtractor(tpf, harmonics=3)
    assert ex.names == ["A1@172.00Hz", "A2@344.00Hz", "A3@516.00Hz"]
    assert ex.extract(u, y, fs) == pytest.approx([1.0, 0.5, 0.25], rel=0.02)
    rms = ChannelRmsExtractor().extract(u, y, fs)
    assert rms[0] == pytest.approx(0.3 / np.sqrt(2), rel=1e-3)  # about the mean
    assert rms[1] == pytest.approx(np.sqrt((1 + 0.25 + 0.0625) / 2), rel=1e-3)
    with pytest.raises(Exception, match="harmonics must be a positive integer"):
        HarmonicAmplitudeExtractor(tpf, harmonics=0)


def test_grid_summary_hand_built():
    base = {"features": "stats", "window": 20, "alpha": 0.001, "run_length": 7,
            "scale": "paper", "pca": np.nan, "train": "layer <= 2", "error": ""}
    rows = [{**base, "life": "a", "kind": "wear", "null_vb_um": np.nan, "alarm": True,
             "alarm_vb_um": 210.0, "alarm_layer": 3.0},
            {**base, "life": "b", "kind": "wear", "null_vb_um": np.nan, "alarm": True,
             "alarm_vb_um": 300.0, "alarm_layer": 5.0},
            {**base, "life": "c", "kind": "wear", "null_vb_um": np.nan, "alarm": False,
             "alarm_vb_um": np.nan, "alarm_layer": np.nan},
            {**base, "life": "n", "kind": "null", "null_vb_um": 100.0, "alarm": True,
             "alarm_vb_um": 100.0, "alarm_layer": 4.0}]
    (got,) = grid_summary(pd.DataFrame(rows))
    assert got["pca"] is None and got["median_vb_at_alarm_um"] == 255.0
    assert got["share_alarmed_layer3"] == pytest.approx(1 / 3)
    assert got["share_in_window"] == pytest.approx(1 / 3)
    assert got["share_never"] == pytest.approx(1 / 3)
    assert got["share_null_false_alarm"] == 1.0 and got["refused"] == 0


def test_reported_arl0_reads_what_the_monitor_reported():
    from types import SimpleNamespace

    from toolwatch.study._lifecharts import reported_arl0

    report = {"arl0_bootstrap": {"arl": 900.0, "n_censored": 0},
              "arl0_conditional": {"q10": 120.0, "plugin": {"arl": 800.0, "n_censored": 3}}}
    got = reported_arl0(SimpleNamespace(arl_report_=report, arl0_plugin_=800.0,
                                        arl0_q10_=120.0))
    assert got == {"arl0_plugin": 800.0, "arl0_plugin_censored": True,
                   "arl0_conditional": 120.0}
    # a monitor without the conditional ARL0: the block bootstrap, conditional NaN
    old = reported_arl0(SimpleNamespace(arl_report_={"arl0_bootstrap": {"arl": 900.0,
                                                                        "n_censored": 0}}))
    assert old["arl0_plugin"] == 900.0 and not old["arl0_plugin_censored"]
    assert math.isnan(old["arl0_conditional"])


def test_a_life_without_a_structure_rejects_every_snapshot_with_the_reason():
    from toolwatch.features import NofrfExtractor
    from toolwatch.study._lives import Life, _fit_life_structure

    fitted, info = _fit_life_structure(NofrfExtractor(structure="life"), [], Life(0, 1))
    assert "no training segments" in info["error"]
    assert len(fitted.names) == 243
    with pytest.raises(Exception, match="no model structure for this life"):
        fitted.extract(np.zeros(10), np.zeros(10), 2560.0)
