"""The study's charts skip the monitor's conditional ARL0, which the study never reports."""

from __future__ import annotations

import numpy as np
import pandas as pd
from _study_data import chart_task

from toolwatch.study import DEFAULT_CHARTS
from toolwatch.study._run import run_chart


def _task(spec: dict):
    rng = np.random.default_rng(7)
    x = rng.standard_normal((400, 6)) + 0.3 * rng.standard_normal((1, 6))
    x[240 + 60:] += 1.5  # a shift the chart alarms on
    return chart_task(spec, x, 240, chart="stats")


def test_study_charts_without_the_conditional_arl0_report_the_same():
    spec = DEFAULT_CHARTS["stats"]
    assert spec["arl"] is True and spec["arl_boot"] == 0
    with_conditional = {k: v for k, v in spec.items() if k != "arl_boot"}  # monitor's 40
    lean, full = run_chart(_task(spec)), run_chart(_task(with_conditional))
    pd.testing.assert_frame_equal(lean.rows, full.rows)
    assert lean.alarm == full.alarm and lean.alarm is not None
    assert lean.arl0 == full.arl0 and lean.arl0 is not None
    assert (lean.arl0_censored, lean.notes) == (full.arl0_censored, full.notes)
    assert all(s["arl_boot"] == 0 for s in DEFAULT_CHARTS.values() if s.get("arl"))
