"""The report: figures saved and inlined, tables and configuration present, rebuildable."""

from __future__ import annotations

import base64
import re

import numpy as np
import pandas as pd
import pytest

from toolwatch._errors import FileFormatError
from toolwatch.report import build_report, make_figures, write_report
from toolwatch.study import (
    ChartTrace,
    StudyResult,
    alarm_rows,
    load_study,
    save_study,
    software_versions,
    table_ii,
)

CHARTS = {"nofrf": {"features": "nofrf", "label": "NOFRF", "table": True},
          "stats": {"features": "stats", "label": "signal features", "table": True},
          "nofrf_window1": {"features": "nofrf", "label": "NOFRF, no moving window",
                            "table": False},
          "nofrf_mewma": {"features": "nofrf", "label": "NOFRF MEWMA", "table": True}}


def _result(tmp_path) -> StudyResult:
    rng = np.random.default_rng(1)
    tools = ("T1", "T2")
    manifest = pd.DataFrame([{"file": str(tmp_path / f"{t}{l}{r}.tdms"), "tool": t, "layer": l,
                              "round": r, "wear_um": 30.0 * (3 * (l - 1) + r)}
                             for t in tools for l in (1, 2, 3, 4) for r in (1, 2, 3)])
    meta = pd.DataFrame([{"tool": m.tool, "layer": m.layer, "round": m.round, "segment": s,
                          "time": 5.0 * s, "wear": m.wear_um, "file": m.file,
                          "warnings": "NofrfConvergenceWarning: ... = 3 >= 1" if s == 3 else None}
                         for m in manifest.itertuples() for s in range(4)])
    names = [f"G{n}_{k}" for n, size in ((1, 5), (2, 9), (3, 13)) for k in range(size)]
    nofrf = pd.concat([meta, pd.DataFrame(np.exp(rng.standard_normal((len(meta), 27))),
                                          columns=names)], axis=1)
    stats = pd.concat([meta, pd.DataFrame(rng.standard_normal((len(meta), 2)),
                                          columns=["mean", "variance"])], axis=1)
    charts = {}
    for tool in tools:
        rows = meta[meta["tool"] == tool][["layer", "round", "segment", "wear"]]
        rows = rows.reset_index(drop=True)
        rows["phase"] = np.where(rows["layer"] <= 2, "train", "monitor")
        for i, name in enumerate(CHARTS):
            r = rows.copy()
            r["statistic"] = np.exp(np.linspace(0, 3, len(r))) + rng.random(len(r))
            r["limit"] = 8.0
            alarm = None if name == "nofrf_window1" else 30 + i
            charts[(tool, name)] = ChartTrace(tool, name, CHARTS[name]["features"], r, alarm,
                                              123.0 if "mewma" in name else None)
    alarms = alarm_rows(charts, manifest, CHARTS)
    config = {"format": "toolwatch.study/1", "train_where": "layer <= 2",
              "wear_threshold_um": 300.0, "charts": CHARTS, "extractors": {},
              "extraction": {"length": 1.0, "every": 5.0}}
    return StudyResult(manifest, {"nofrf": nofrf, "stats": stats}, charts,
                       table_ii(alarms, manifest, CHARTS), alarms,
                       gaps=["T2 L3-R1: no usable segment for the nofrf features (dead)"],
                       timings={"nofrf features": 1.5, "charts": 0.2}, config=config,
                       versions=software_versions(),
                       warnings=["nofrf features: 24 of 96 segments: Volterra series not "
                                 "converging at the excitation amplitude, ratio up to 3"])


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    result = _result(tmp)
    return result, write_report(result, tmp / "out")


@pytest.mark.slow
def test_figures_are_pngs_of_every_kind(report):
    result, path = report
    paths = {p.stem: p for p in (path.parent / "figures").glob("*.png")}
    assert set(paths) == {"fig3_T1", "fig3_T2", "charts_T1", "charts_T2", "fig7",
                          "alternatives_T1", "alternatives_T2"}
    for path in paths.values():
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_report_is_self_contained(report):
    result, path = report
    page = path.read_text(encoding="utf-8")
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    pngs = sorted((path.parent / "figures").glob("*.png"))
    assert len(images) == len(pngs) == 7
    assert {base64.b64decode(i) for i in images} == {p.read_bytes() for p in pngs}
    assert "src=\"http" not in page and "<script" not in page
    for text in ("Table II", "L3-R2", "Software versions", "numpy", "Timings",
                 "no usable segment", "layer &lt;= 2", "Alternative charts", "NOFRF MEWMA",
                 "Warnings of the feature extraction", "24 of 96 segments: Volterra"):
        assert text in page, text
    assert "Compared with the paper" not in page  # not the demo


def test_make_figures_draws_only_what_the_result_has(tmp_path):
    result = _result(tmp_path)
    result.charts = {k: v for k, v in result.charts.items() if k[1] == "stats"}
    del result.features["nofrf"]
    assert set(make_figures(result, tmp_path / "fig")) == {"charts_T1", "charts_T2"}


@pytest.mark.slow
def test_save_load_and_rebuild(tmp_path):
    result = _result(tmp_path)
    save_study(result, tmp_path / "res")
    back = load_study(tmp_path / "res")
    assert back.tools == ["T1", "T2"]
    pd.testing.assert_frame_equal(back.table, result.table)
    for key, trace in result.charts.items():
        got = back.charts[key]
        assert got.alarm == trace.alarm and got.arl0 == trace.arl0
        np.testing.assert_array_equal(got.rows["statistic"], trace.rows["statistic"])
        assert list(got.rows["phase"]) == list(trace.rows["phase"])
    pd.testing.assert_frame_equal(back.features["nofrf"], result.features["nofrf"],
                                  check_dtype=False)
    assert back.warnings == result.warnings
    page = build_report(tmp_path / "res").read_text(encoding="utf-8")
    assert page.count("data:image/png;base64,") == 7


def test_report_of_an_empty_folder(tmp_path):
    with pytest.raises(FileFormatError, match=r"holds no study results .*toolwatch demo"):
        build_report(tmp_path)
