"""A study that survives one bad tool: checked before extraction, skipped with the reason.

Issue 14: "one tool with too few training segments aborts the whole study, and only after
the whole extraction (the per-tool check raises inside a worker)".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _study_data import FS, round_signals, write_manifest, write_round

from toolwatch._errors import DataError
from toolwatch.features import SignalStatsExtractor, read_features
from toolwatch.study import check_tools, load_study, run_study, summarize

#: 8 statistics without PCA: the T² chart needs 8 + window 5 = 13 training points, the
#: MEWMA chart 8 + 2 = 10 (toolwatch.monitor.Monitor.fit).
CHARTS = {
    "stats": {"features": "stats", "label": "signal features", "table": "paper",
              "chart": "t2", "pca": False, "window": 5, "limit": "kde", "alpha": 0.01,
              "run_length": 3, "arl": False},
    "stats_mewma": {"features": "stats", "label": "signal MEWMA", "table": "alternatives",
                    "chart": "mewma", "pca": False, "limit": "kde", "alpha": 0.01,
                    "run_length": 3, "arl": False},
}


class _CountingStats(SignalStatsExtractor):
    """The statistics, recording the input's first sample of every segment it sees."""

    seen: list[float] = []

    def extract(self, u, y, fs):
        type(self).seen.append(float(u[0]))
        return super().extract(u, y, fs)


def _experiment(tmp_path: Path, t2_rounds: list[tuple[int, int]]) -> Path:
    """T1: 3 layers x 3 rounds; T2: the given round cuts (3 snapshots of 1 s each)."""
    rng = np.random.default_rng(3)
    data = tmp_path / "data"
    data.mkdir()
    rows: list[dict[str, object]] = []
    t1 = [(layer, rnd) for layer in (1, 2, 3) for rnd in (1, 2, 3)]
    for tool, cuts in (("T1", t1), ("T2", t2_rounds)):
        for layer, rnd in cuts:
            wear = 100.0 * layer + 20 * rnd
            name = f"{tool}_L{layer}_R{rnd}.tdms"
            write_round(data / name, *round_signals(rng, wear))
            rows.append({"file": f"data/{name}", "tool": tool, "layer": layer, "round": rnd,
                         "wear_um": wear})
    return write_manifest(tmp_path / "manifest.csv", rows)


def _study(manifest: Path, out: Path | None = None, **kw):
    _CountingStats.seen = []
    return run_study(manifest, out, feature_sets=("stats",),
                     extractors={"stats": _CountingStats()}, charts=CHARTS, **kw)


def test_tool_with_too_few_training_segments_is_skipped_before_extraction(tmp_path):
    # T2 has one training round cut: 3 segments, fewer than either chart needs
    manifest = _experiment(tmp_path, [(1, 1), (3, 1), (3, 2)])
    result = _study(manifest, tmp_path / "out")
    assert [(s.tool, s.chart) for s in result.skipped] == [("T2", None)]
    reason = result.skipped[0].reason
    assert reason == ("tool T2 has 3 training segments, the signal MEWMA chart needs at "
                      "least 10 (8 features + 2); train on more layers or rounds, or use a "
                      "shorter window")
    # never extracted: only T1's 27 snapshots went through the extractor
    assert len(_CountingStats.seen) == 27
    meta, _, _ = read_features(tmp_path / "out" / "features_stats.parquet")
    assert not meta["file"].astype(str).str.contains("T2_").any()
    # T1 went on; T2 is in Table II and the report with the reason
    assert ("T1", "stats") in result.charts and ("T2", "stats") not in result.charts
    row = result.table.set_index("tool").loc["T2"]
    assert (row["signal features alarm"], row["note"]) == ("skipped", reason)
    alt = result.alternatives.set_index("tool").loc["T2"]
    assert (alt["alarm"], alt["note"]) == ("skipped", reason)
    assert f"Tool T2 was skipped: {reason}." in summarize(result)
    back = load_study(tmp_path / "out")
    assert back.skipped == result.skipped
    from toolwatch.report import write_report

    page = write_report(result, tmp_path / "out").read_text()
    assert "Tools skipped" in page and "tool T2 has 3 training segments" in page


def test_strict_stops_before_extraction(tmp_path):
    manifest = _experiment(tmp_path, [(1, 1), (3, 1)])
    with pytest.raises(DataError, match=r"^tool T2 has 3 training segments, .*--strict: "
                                        r"stopping; without it the tool is skipped\)$"):
        _study(manifest, tmp_path / "out", strict=True)
    assert _CountingStats.seen == []
    assert not (tmp_path / "out").exists()


def test_one_chart_skipped_when_only_it_needs_more(tmp_path):
    # 4 training round cuts = 12 segments: enough for MEWMA (10), not for the T² (13)
    manifest = _experiment(tmp_path, [(1, 1), (1, 2), (1, 3), (2, 1), (3, 1), (3, 2)])
    result = _study(manifest)
    assert [(s.tool, s.chart) for s in result.skipped] == [("T2", "stats")]
    assert ("the signal features chart needs at least 13 (8 features + window 5)"
            in result.skipped[0].reason)
    assert ("T2", "stats_mewma") in result.charts
    assert result.table.set_index("tool").loc["T2", "signal features alarm"] == "skipped"
    assert result.alternatives.set_index("tool").loc["T2", "alarm"] != "skipped"


def test_tool_whose_training_files_are_dead_is_skipped_after_extraction(tmp_path):
    # planned snapshots exist (the check before extraction passes), but every training
    # segment of T2 fails the readers' validation: the chart cannot be trained
    manifest = _experiment(tmp_path, [(1, 1), (1, 2), (1, 3), (2, 1), (2, 2), (3, 1)])
    n = int(12 * FS)
    for path in (tmp_path / "data").glob("T2_L[12]_*.tdms"):
        write_round(path, np.zeros(n), np.zeros(n))
    result = _study(manifest)
    assert [(s.tool, s.chart) for s in result.skipped] == [("T2", None)]
    assert result.skipped[0].reason.startswith("train_where 'layer <= 2' selects no segment "
                                               "of tool T2")
    assert ("T1", "stats") in result.charts


def test_check_tools_counts_from_the_files(tmp_path):
    manifest = _experiment(tmp_path, [(1, 1), (3, 1)])
    from toolwatch.study import read_manifest

    table, _ = read_manifest(manifest)
    skipped = check_tools(table, "layer <= 2", CHARTS, {"stats": SignalStatsExtractor()},
                          length=1.0, every=5.0)
    assert [s.tool for s in skipped] == ["T2"]
    # 12-s files cut every 2 s: 6 snapshots a round cut, T2 then has 6 training points
    skipped = check_tools(table, "layer <= 2", CHARTS, {"stats": SignalStatsExtractor()},
                          length=1.0, every=2.0)
    assert skipped[0].reason.startswith("tool T2 has 6 training segments")
    with pytest.raises(DataError, match=r"^no tool can be trained: train_where 'layer > 5'"):
        check_tools(table, "layer > 5", CHARTS, {}, length=1.0, every=5.0)
