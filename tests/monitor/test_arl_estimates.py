"""``Monitor(arl_estimates=...)``: fit computes only the ARL estimates asked for, each the
same number it is with ``"all"``, and the option is validated, cloned and saved."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.base import clone

from toolwatch._errors import DataError
from toolwatch.monitor import Monitor
from toolwatch.monitor._params import ARL_ESTIMATES

#: Charts whose ARLs are finite (short windows and runs, a loose alpha), so that equal
#: estimates are equal numbers, not the same censoring cap.
CHARTS = {
    "t2_pca_kde": {"chart": "t2", "pca": True, "n_components": 0.9, "window": 3},
    "mewma": {"chart": "mewma", "pca": True, "n_components": 0.9, "lam": 0.3},
    "t2_bootstrap_limit": {"chart": "t2", "pca": False, "window": 4, "limit": "bootstrap"},
}
COMMON = {"alpha": 0.02, "run_length": 2, "arl_reps": 25, "arl_max_len": 3000,
          "arl_boot": 0, "training_check": False, "random_state": 5}


def _train(seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    mix = rng.standard_normal((6, 6))
    x = rng.standard_normal((240, 6)) @ mix + np.repeat(0.3 * rng.standard_normal((12, 6)),
                                                        20, axis=0)
    return x, np.repeat(np.arange(12), 20)


def _fit(spec: dict, **kw: object) -> Monitor:
    x, groups = _train()
    return Monitor(**{**spec, **COMMON, **kw}).fit(x, groups=groups)


@pytest.mark.parametrize("name", list(CHARTS))
def test_arl0_bootstrap_alone_is_bit_for_bit_that_of_all(name):
    full, lean = _fit(CHARTS[name]), _fit(CHARTS[name], arl_estimates="arl0_bootstrap")
    assert set(full.arl_report_) - set(lean.arl_report_) == {
        "arl0_simulation", "arl1_simulation", "arl1_bootstrap"}
    est = lean.arl_report_["arl0_bootstrap"]
    assert est == full.arl_report_["arl0_bootstrap"]  # float ==: the same bits
    assert est["n_censored"] <= est["n_reps"] // 4 and np.isfinite(est["arl"])
    assert lean.arl0_plugin_ == full.arl0_plugin_
    tail = {k: v for k, v in full.arl_report_.items() if k not in ARL_ESTIMATES}
    assert {k: v for k, v in lean.arl_report_.items() if k not in ARL_ESTIMATES} == tail
    assert lean.ucl_ == full.ucl_
    np.testing.assert_array_equal(lean.train_statistic_, full.train_statistic_)


@pytest.mark.parametrize("chosen", [("arl1_simulation",), ("arl0_simulation",),
                                    ("arl1_bootstrap", "arl0_simulation"), ["arl1_bootstrap"]])
def test_any_subset_gives_the_numbers_of_all(chosen):
    full = _fit(CHARTS["t2_pca_kde"]).arl_report_
    lean = _fit(CHARTS["t2_pca_kde"], arl_estimates=chosen).arl_report_
    assert set(lean) & set(ARL_ESTIMATES) == set(chosen)
    for key in chosen:
        assert lean[key] == full[key]
    assert full["arl1_simulation"]["arl"] < full["arl0_simulation"]["arl"]  # not all alike


def test_the_default_computes_all_four_and_arl_false_none():
    x, groups = _train()
    assert Monitor().get_params()["arl_estimates"] == "all"
    full = _fit(CHARTS["mewma"]).arl_report_
    assert set(ARL_ESTIMATES) <= set(full)
    off = Monitor(**{**CHARTS["mewma"], **COMMON, "arl": False,
                     "arl_estimates": "arl0_bootstrap"}).fit(x, groups=groups).arl_report_
    assert not set(ARL_ESTIMATES) & set(off)


@pytest.mark.parametrize("value, match", [
    ("arl0_boostrap", r"got 'arl0_boostrap'; did you mean 'arl0_bootstrap'\?"),
    ("al", r"did you mean 'all'\?"),
    (("arl0_bootstrap", "arl1_sim"), r"did you mean 'arl1_simulation'\?"),
    ((), r"arl_estimates is empty; name at least one of"),
    (3, r"arl_estimates must be 'all', one of .* got 3; e\.g\. 'all'"),
    (None, r"got None; e\.g\. 'all'"),
])
def test_a_bad_value_is_one_line_naming_the_nearest_valid_one(value, match):
    x, _ = _train()
    with pytest.raises(DataError, match=match) as info:
        Monitor(arl_estimates=value).fit(x)
    assert "\n" not in str(info.value)


def test_the_option_clones_and_the_monitor_file_round_trips(tmp_path):
    mon = _fit(CHARTS["t2_bootstrap_limit"], arl_estimates=("arl0_bootstrap", "arl1_bootstrap"))
    assert clone(mon).get_params() == mon.get_params()
    back = Monitor.load(mon.save(tmp_path / "m.json"))
    assert back.get_params() == mon.get_params()
    assert back.arl_estimates == ("arl0_bootstrap", "arl1_bootstrap")
    assert back.arl_report_ == json.loads(json.dumps(mon.arl_report_))
    assert "arl0_simulation" not in back.arl_report_
    assert back.arl0_plugin_ == mon.arl0_plugin_
    x, _ = _train(9)
    np.testing.assert_array_equal(back.score(x).statistic, mon.score(x).statistic)
    single = _fit(CHARTS["mewma"], arl_estimates="arl0_bootstrap")
    assert Monitor.load(single.save(tmp_path / "s.json")).arl_estimates == "arl0_bootstrap"


def test_a_file_saved_before_the_option_loads_with_all(tmp_path):
    mon = _fit(CHARTS["mewma"])
    doc = json.loads(mon.save(tmp_path / "m.json").read_text())
    del doc["config"]["arl_estimates"]  # as written before the option existed
    (tmp_path / "old.json").write_text(json.dumps(doc))
    old = Monitor.load(tmp_path / "old.json")
    assert old.arl_estimates == "all"
    assert old.arl_report_ == json.loads(json.dumps(mon.arl_report_))
    x, groups = _train()
    refit = clone(old).fit(x, groups=groups)  # its config refits to the same four numbers
    assert {k: refit.arl_report_[k] for k in ARL_ESTIMATES} == {
        k: mon.arl_report_[k] for k in ARL_ESTIMATES}
