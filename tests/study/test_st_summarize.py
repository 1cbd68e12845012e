"""summarize signs early and late alarms; Table II and the alternatives table apart.

Issue 14: "summarize ranks alarms by absolute distance to the 300 µm run, so '4 runs
early' ties with '4 runs late', and it printed '-4.0 round cuts before'. Table II has 28
columns." The alarm positions here are placed by construction, so the expected distances
are counted by hand.
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from toolwatch.study import (
    DEFAULT_CHARTS,
    ChartTrace,
    StudyResult,
    alarm_rows,
    alternatives_table,
    summarize,
    table_ii,
    when_text,
)

CHARTS = {name: DEFAULT_CHARTS[name] for name in ("nofrf", "stats", "nofrf_mewma")}


def _manifest() -> pd.DataFrame:
    # 6 layers x 6 round cuts, 10 µm per round cut from 10 µm: 300 µm first at L5-R6
    # (the 30th round cut, ordinal 29)
    return pd.DataFrame([{"file": f"L{l}R{r}", "tool": "T1", "layer": l, "round": r,
                          "wear_um": 10.0 * (6 * (l - 1) + r)}
                         for l in range(1, 7) for r in range(1, 7)])


def _trace(manifest: pd.DataFrame, chart: str, alarm_at: tuple[int, int] | None) -> ChartTrace:
    rows = pd.DataFrame([{"layer": r.layer, "round": r.round, "segment": 0,
                          "wear": r.wear_um, "phase": "train" if r.layer <= 2 else "monitor",
                          "statistic": 1.0, "limit": 2.0} for r in manifest.itertuples()])
    alarm = None
    if alarm_at is not None:
        alarm = int(np.flatnonzero((rows["layer"] == alarm_at[0])
                                   & (rows["round"] == alarm_at[1]))[0])
    return ChartTrace("T1", chart, CHARTS[chart]["features"], rows, alarm)


def _result(nofrf: tuple[int, int], stats: tuple[int, int]) -> StudyResult:
    manifest = _manifest()
    traces = {("T1", "nofrf"): _trace(manifest, "nofrf", nofrf),
              ("T1", "stats"): _trace(manifest, "stats", stats),
              ("T1", "nofrf_mewma"): _trace(manifest, "nofrf_mewma", (6, 2))}
    alarms = alarm_rows(traces, manifest, CHARTS)
    return StudyResult(manifest, {}, traces, table_ii(alarms, manifest, CHARTS), alarms,
                       config={"wear_threshold_um": 300.0, "charts": CHARTS},
                       alternatives=alternatives_table(alarms, manifest, CHARTS))


def test_four_early_is_not_four_late():
    # NOFRF at L5-R2 (ordinal 25): 4 early; signals at L6-R4 (ordinal 33): 4 late
    lines = summarize(_result((5, 2), (6, 4)))
    text = " ".join(lines)
    assert "The NOFRF chart alarmed at L5-R2 (VB 260.0 µm), 4 round cuts early" in text
    assert "The signal-feature chart alarmed at L6-R4 (VB 340.0 µm), 4 round cuts late" in text
    assert ("the NOFRF one early and the signal-feature one late: the NOFRF alarm is the "
            "better one") in text
    assert "NOFRF alarm was closer to the wear threshold for 1 of 1 tools" in text
    assert "equally far" not in text
    assert "NOFRF alarms: 1 early (on average 4.0 round cuts before" in text
    assert "Signal-feature alarms: 1 late (on average 4.0 round cuts after)" in text
    assert not re.search(r"-\d+(\.\d+)? round cuts", text)


def test_the_late_one_loses_whichever_chart_it_is():
    text = " ".join(summarize(_result((6, 4), (5, 2))))
    assert "the signal-feature one early and the NOFRF one late" in text
    assert "signal-feature alarm for 1, tied for 0" in text


def test_same_side_same_distance_is_a_tie():
    # both 4 early: L5-R2, by two different charts at the same round cut
    text = " ".join(summarize(_result((5, 2), (5, 2))))
    assert "equally far from the wear threshold, on the same side" in text
    assert "tied for 1" in text


def test_table_ii_holds_the_papers_charts_and_the_alternatives_their_own():
    result = _result((5, 2), (6, 4))
    assert list(result.table.columns) == ["tool", "VB ≥ 300 µm", "NOFRF alarm", "NOFRF VB",
                                          "signal features alarm", "signal features VB"]
    assert result.table.iloc[0]["VB ≥ 300 µm"] == "L5-R6"
    alt = result.alternatives
    assert list(alt.columns) == ["tool", "chart", "alarm", "VB there", "vs VB ≥ 300 µm",
                                 "ARL0", "note"]
    # MEWMA at L6-R2 (ordinal 31): 2 round cuts after L5-R6
    assert alt.iloc[0][["chart", "alarm", "VB there", "vs VB ≥ 300 µm"]].tolist() == \
        ["NOFRF MEWMA", "L6-R2", "320.00 µm", "2 round cuts late"]
    # the default charts: 2 in Table II, the other 6 tabulated apart (w = 1 in neither)
    kinds = [spec["table"] for spec in DEFAULT_CHARTS.values()]
    assert kinds.count("paper") == 2 and kinds.count("alternatives") == 6


def test_when_text():
    assert [when_text(v) for v in (-4, -1, 0, 1, 3)] == [
        "4 round cuts early", "1 round cut early", "in the crossing round cut",
        "1 round cut late", "3 round cuts late"]
    assert when_text(float("nan")) == ""


def test_default_charts_table_ii_is_the_papers_size():
    """All nine default charts: Table II keeps the paper's two, the rest go apart."""
    manifest = _manifest()
    traces = {("T1", name): ChartTrace("T1", name, spec["features"],
                                       _trace(manifest, "nofrf", (5, 2)).rows, 30, 400.0)
              for name, spec in DEFAULT_CHARTS.items()}
    alarms = alarm_rows(traces, manifest, DEFAULT_CHARTS)
    table = table_ii(alarms, manifest, DEFAULT_CHARTS)
    assert list(table.columns) == ["tool", "VB ≥ 300 µm", "NOFRF alarm", "NOFRF VB",
                                   "NOFRF ARL0", "signal features alarm",
                                   "signal features VB", "signal features ARL0"]
    alt = alternatives_table(alarms, manifest, DEFAULT_CHARTS)
    assert len(alt) == 6 and "NOFRF, no moving window" not in set(alt["chart"])
