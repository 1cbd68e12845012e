"""The study's charts skip the monitor's conditional ARL0, which the study never reports."""

from __future__ import annotations

import numpy as np
import pandas as pd

from toolwatch.study import DEFAULT_CHARTS
from toolwatch.study._run import ChartTask, run_chart


def _task(spec: dict) -> ChartTask:
    rng = np.random.default_rng(7)
    n_train, n_mon = 240, 160
    x = rng.standard_normal((n_train + n_mon, 6)) + 0.3 * rng.standard_normal((1, 6))
    x[n_train + 60:] += 1.5  # a shift the chart alarms on
    rows = pd.DataFrame({"layer": np.repeat(np.arange(1, 11), 40),
                         "round": np.tile(np.repeat(np.arange(1, 5), 10), 10),
                         "segment": np.tile(np.arange(10), 40), "wear": np.linspace(0, 400, 400)})
    rows["phase"] = ["train"] * n_train + ["monitor"] * n_mon
    return ChartTask("T1", "stats", dict(spec), x[:n_train], x[n_train:], rows)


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
