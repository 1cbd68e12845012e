"""The study end to end on small real TDMS files: mechanics and bad input, no outcome."""

from __future__ import annotations

import json

import numpy as np
import pytest

from toolwatch._errors import DataError, FileFormatError, ToolwatchError
from toolwatch.cli import main
from toolwatch.features import SignalStatsExtractor
from toolwatch.study import NOT_MEASURED, load_study, run_study

#: a fragmented wide frame (pandas PerformanceWarning) anywhere in the batch is a failure
pytestmark = pytest.mark.filterwarnings("error::pandas.errors.PerformanceWarning")

#: Small charts for a small experiment (18 training segments per tool).
CHARTS = {
    "stats": {"features": "stats", "label": "signal features", "table": True,
              "chart": "t2", "pca": False, "window": 5, "limit": "kde", "alpha": 0.01,
              "run_length": 3, "arl": False},
    "stats_mewma": {"features": "stats", "label": "signal MEWMA", "table": True,
                    "chart": "mewma", "pca": False, "limit": "kde", "alpha": 0.01,
                    "run_length": 3, "arl": True, "arl_reps": 5, "arl_max_len": 200},
}
EXTRACTORS = {"stats": SignalStatsExtractor()}


def _study(manifest, out=None, **kw):
    return run_study(manifest, out, feature_sets=("stats",), extractors=EXTRACTORS,
                     charts=CHARTS, **kw)


def test_streams_follow_the_manifest(experiment, tmp_path):
    result = _study(experiment, tmp_path / "out")
    assert result.tools == ["T1", "T2"]
    trace = result.charts[("T1", "stats")]
    rows = trace.rows
    assert len(rows) == 3 * 3 * 3  # 3 layers x 3 rounds x 3 snapshots
    assert (rows["phase"] == "train").sum() == 18
    assert list(rows["layer"]) == sorted(rows["layer"])  # time order, training first
    assert np.isfinite(rows["statistic"]).all()
    assert (rows["limit"] == rows["limit"].iloc[0]).all()
    assert set(result.table["tool"]) == {"T1", "T2"}
    assert list(result.table.columns) == ["tool", "VB ≥ 300 µm", "signal features alarm",
                                          "signal features VB"]  # the paper's table only
    alt = result.alternatives
    assert list(alt["chart"]) == ["signal MEWMA"] * 2  # the alternative, one row per tool
    assert alt["ARL0"].str.startswith("≥").all() or alt["ARL0"].str.isdigit().all()
    for name in ("features_stats.parquet", "charts.parquet", "table_ii.csv", "study.json",
                 "alternatives.csv"):
        assert (tmp_path / "out" / name).is_file()
    doc = json.loads((tmp_path / "out" / "study.json").read_text())
    assert doc["config"]["train_where"] == "layer <= 2"
    assert "features" in doc["timings"]


def test_alarm_is_the_first_run_of_points_above_the_limit(experiment):
    """The alarm position must be where run_length successive points first exceed the UCL."""
    trace = _study(experiment).charts[("T2", "stats")]
    rows = trace.rows
    above = (rows["statistic"] > rows["limit"]).to_numpy() & (rows["phase"] == "monitor")
    run, expected = 0, None
    for i, a in enumerate(above):
        run = run + 1 if a else 0
        if run == CHARTS["stats"]["run_length"]:
            expected = i
            break
    assert trace.alarm == expected


def test_train_where_selecting_no_layer(experiment):
    with pytest.raises(DataError, match=r"^no tool can be trained: train_where 'layer >= 7' "
                                        r"selects no segment of tool T1, whose layers are 1, "
                                        r"2, 3; choose layers that exist \(and a problem for "
                                        r"1 more tool"):
        _study(experiment, train_where="layer >= 7")


def test_train_where_selecting_everything(experiment):
    with pytest.raises(DataError, match=r"selects every segment of tool T1"):
        _study(experiment, train_where="layer <= 6")


def test_train_where_not_a_condition(experiment):
    with pytest.raises(ToolwatchError, match=r"train_where 'lyer <= 2' is not a condition"):
        _study(experiment, train_where="lyer <= 2")


def test_unknown_feature_set(experiment):
    with pytest.raises(ToolwatchError, match=r"unknown feature set\(s\) wavelets"):
        run_study(experiment, feature_sets=("wavelets",), extractors=EXTRACTORS)


def test_non_numeric_wear_is_not_measured_in_table_ii(experiment):
    lines = experiment.read_text().splitlines()
    for i, line in enumerate(lines[1:], 1):  # no wear value of T1 is a number
        if line.split(",")[1] == "T1":
            lines[i] = line.rsplit(",", 1)[0] + ",broken"
    experiment.write_text("\n".join(lines) + "\n")
    result = _study(experiment)
    table = result.table.set_index("tool")
    assert table.loc["T1", "VB ≥ 300 µm"] == NOT_MEASURED
    assert table.loc["T2", "VB ≥ 300 µm"] == "L3-R1"  # 320 µm, the first at or above 300
    alarmed = table.loc["T1", "signal features alarm"] != "no alarm"
    assert table.loc["T1", "signal features VB"] == (NOT_MEASURED if alarmed else "—")
    alt = result.alternatives.set_index("tool").loc["T1"]
    assert alt["VB there"] == (NOT_MEASURED if alt["alarm"] != "no alarm" else "")
    assert alt["vs VB ≥ 300 µm"] == ""  # no crossing to compare with
    assert sum("wear 'broken' is not a number" in g for g in result.gaps) == 9


def test_round_without_usable_segment_is_reported_and_skipped(experiment, tmp_path):
    from _study_data import FS, write_round

    n = int(12 * FS)
    write_round(tmp_path / "data" / "T2_L3_R2.tdms", np.zeros(n), np.zeros(n))
    result = _study(experiment)
    rows = result.charts[("T2", "stats")].rows
    assert not ((rows["layer"] == 3) & (rows["round"] == 2)).any()
    assert any(g.startswith("T2 L3-R2: no usable segment") for g in result.gaps)


def test_saved_results_load_back(experiment, tmp_path):
    result = _study(experiment, tmp_path / "out")
    back = load_study(tmp_path / "out")
    assert back.table.equals(result.table)
    assert back.charts[("T2", "stats")].alarm == result.charts[("T2", "stats")].alarm
    assert back.charts[("T1", "stats_mewma")].arl0 == result.charts[("T1", "stats_mewma")].arl0


def test_cli_study_missing_files_exit_2(experiment, tmp_path, capsys):
    experiment.write_text(experiment.read_text().replace("T1_L1_R1.tdms", "missing.tdms"))
    assert main(["study", str(experiment), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: manifest manifest.csv lists 1 file(s) that do not exist")
    assert "Traceback" not in err


def test_cli_study_bad_train_layers_exit_2(experiment, tmp_path, capsys):
    code = main(["study", str(experiment), "--out", str(tmp_path / "o"), "--features", "stats",
                 "--train-where", "layer == 9", "--workers", "1", "--no-report"])
    assert code == 2
    assert "selects no segment of tool T1" in capsys.readouterr().err


def test_cli_report_of_nothing_exit_2(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "holds no study results" in capsys.readouterr().err


def test_missing_manifest_error_type(tmp_path):
    with pytest.raises(FileFormatError):
        _study(tmp_path / "none.csv")


def test_tool_without_any_usable_segment(experiment, tmp_path):
    from _study_data import FS, write_round

    n = int(12 * FS)
    for path in (tmp_path / "data").glob("T2_*.tdms"):
        write_round(path, np.ones(n), np.ones(n))
    result = _study(experiment)  # T2 is skipped with the reason, T1 goes on
    assert [(s.tool, s.chart) for s in result.skipped] == [("T2", None)]
    assert result.skipped[0].reason.startswith("tool T2 has no usable segment for the stats "
                                               "features")
    assert ("T1", "stats") in result.charts and ("T2", "stats") not in result.charts
    row = result.table.set_index("tool").loc["T2"]
    assert row["signal features alarm"] == "skipped"
    assert row["note"].startswith("tool T2 has no usable segment")
    with pytest.raises(DataError, match=r"tool T2 has no usable segment for the stats features"):
        _study(experiment, strict=True)


class _WarnsOnSomeSegments(SignalStatsExtractor):
    """The statistics, warning twice on the segments whose first input sample is positive."""

    def extract(self, u, y, fs):
        import warnings

        if u[0] > 0:
            for _ in range(2):
                warnings.warn("this segment is odd: level 7", UserWarning, stacklevel=2)
        return super().extract(u, y, fs)


def test_extractor_warnings_are_one_line_per_set_not_one_per_segment(experiment, tmp_path):
    import warnings

    from toolwatch.study import summarize

    with warnings.catch_warnings(record=True) as shown:
        warnings.simplefilter("always")
        result = run_study(experiment, tmp_path / "out", feature_sets=("stats",),
                           extractors={"stats": _WarnsOnSomeSegments()}, charts=CHARTS)
    assert not [w for w in shown if "this segment is odd" in str(w.message)]
    table = result.features["stats"]
    n_warned = int(table["warnings"].notna().sum())
    assert 0 < n_warned < len(table)
    assert len(result.warnings) == 1  # the summary may go on to name the first file
    assert result.warnings[0].startswith(f"stats features: {n_warned} of {len(table)} "
                                         "segments: UserWarning (e.g. this segment is odd: "
                                         "level 7)")
    assert any(line.startswith("Extraction warning, stats features: ")
               for line in summarize(result))
    assert load_study(tmp_path / "out").warnings == result.warnings
