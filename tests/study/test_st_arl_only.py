"""The study's charts compute only the block-bootstrap ARL0 they report, and report the
same figure, alarm and points as with every ARL estimate computed."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from _study_data import chart_task

from toolwatch.study import DEFAULT_CHARTS
from toolwatch.study._run import run_chart

ARL_CHARTS = [name for name, spec in DEFAULT_CHARTS.items() if spec.get("arl")]


def _task(spec: dict):
    rng = np.random.default_rng(11)
    x = rng.standard_normal((400, 5)) @ rng.standard_normal((5, 5))
    x[240 + 80:] += 2.0  # a shift the chart alarms on
    return chart_task(spec, x, 240)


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
