"""The study's charts compute only the block-bootstrap ARL0 they report, and report the
same figure, alarm and points as with every ARL estimate computed."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from toolwatch.study import DEFAULT_CHARTS
from toolwatch.study._run import ChartTask, run_chart

ARL_CHARTS = [name for name, spec in DEFAULT_CHARTS.items() if spec.get("arl")]


def _task(spec: dict) -> ChartTask:
    rng = np.random.default_rng(11)
    n_train, n_mon = 240, 160
    x = rng.standard_normal((n_train + n_mon, 5)) @ rng.standard_normal((5, 5))
    x[n_train + 80:] += 2.0  # a shift the chart alarms on
    rows = pd.DataFrame({"layer": np.repeat(np.arange(1, 11), 40),
                         "round": np.tile(np.repeat(np.arange(1, 5), 10), 10),
                         "segment": np.tile(np.arange(10), 40), "wear": np.linspace(0, 400, 400)})
    rows["phase"] = ["train"] * n_train + ["monitor"] * n_mon
    return ChartTask("T1", "chart", dict(spec), x[:n_train], x[n_train:], rows)


def test_the_study_asks_for_the_bootstrap_arl0_only():
    assert ARL_CHARTS
    assert all(DEFAULT_CHARTS[name]["arl_estimates"] == "arl0_bootstrap" for name in ARL_CHARTS)


@pytest.mark.parametrize("name", ARL_CHARTS)
def test_a_study_chart_reports_what_it_reports_with_all_estimates(name):
    # a looser limit and rule than the paper's, so that the ARL0s are finite numbers
    spec = {**DEFAULT_CHARTS[name], "alpha": 0.05, "run_length": 2, "arl_max_len": 2000}
    lean, full = run_chart(_task(spec)), run_chart(_task({**spec, "arl_estimates": "all"}))
    assert lean.arl0 == full.arl0 and lean.arl0 is not None and not lean.arl0_censored
    assert (lean.alarm, lean.arl0_censored, lean.notes) == (
        full.alarm, full.arl0_censored, full.notes)
    pd.testing.assert_frame_equal(lean.rows, full.rows)
