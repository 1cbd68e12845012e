"""Figures drawn on worker processes, and the fixed title placement of the figures."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread

from toolwatch.parallel import ProcessExecutor
from toolwatch.report import _figures, make_figures, plot_nofrf_magnitudes, plot_tool_charts
from toolwatch.study import ChartTrace, StudyResult, alarm_rows, table_ii

CHARTS = {"nofrf": {"features": "nofrf", "label": "NOFRF", "table": True},
          "stats": {"features": "stats", "label": "signal features", "table": True},
          "nofrf_window1": {"features": "nofrf", "label": "NOFRF, no moving window",
                            "table": False},
          "stats_mewma": {"features": "stats", "label": "signal MEWMA", "table": True}}


def _trace(tool: str, chart: str, rows: pd.DataFrame, statistic: np.ndarray,
           alarm: int | None) -> ChartTrace:
    r = rows.copy()
    r["statistic"] = statistic
    r["limit"] = float(np.quantile(statistic[: len(statistic) // 2], 0.99))
    return ChartTrace(tool, chart, CHARTS[chart]["features"], r, alarm, None)


def _result() -> StudyResult:
    rng = np.random.default_rng(3)
    tools = ("T1", "T2")
    manifest = pd.DataFrame([{"file": f"{t}-{l}-{r}.tdms", "tool": t, "layer": l, "round": r,
                              "wear_um": 25.0 * (3 * (l - 1) + r)}
                             for t in tools for l in (1, 2, 3, 4) for r in (1, 2, 3)])
    meta = pd.DataFrame([{"tool": m.tool, "layer": m.layer, "round": m.round, "segment": s,
                          "time": 5.0 * s, "wear": m.wear_um, "file": m.file, "warnings": None}
                         for m in manifest.itertuples() for s in range(5)])
    names = [f"G{n}@{k}Hz" for n, size in ((1, 6), (2, 10), (3, 14)) for k in range(size)]
    nofrf = pd.concat([meta, pd.DataFrame(np.exp(rng.standard_normal((len(meta), 30))),
                                          columns=names)], axis=1)
    stats = pd.concat([meta, pd.DataFrame(rng.standard_normal((len(meta), 3)),
                                          columns=["mean", "variance", "kurtosis"])], axis=1)
    charts = {}
    for tool in tools:
        rows = meta[meta["tool"] == tool][["layer", "round", "segment", "wear"]]
        rows = rows.reset_index(drop=True)
        rows["phase"] = np.where(rows["layer"] <= 2, "train", "monitor")
        k = np.arange(len(rows))
        charts[(tool, "nofrf")] = _trace(tool, "nofrf", rows, np.exp(k / 12.0), 40)
        charts[(tool, "stats")] = _trace(tool, "stats", rows, 1 + rng.random(len(rows)), None)
        charts[(tool, "nofrf_window1")] = _trace(tool, "nofrf_window1", rows,
                                                 np.exp(rng.standard_normal(len(rows))), 35)
        # no positive value: a linear axis, with large values: the y offset text is drawn
        charts[(tool, "stats_mewma")] = _trace(tool, "stats_mewma", rows,
                                               -1e6 * (k + 1.0), 45)
    alarms = alarm_rows(charts, manifest, CHARTS)
    config = {"train_where": "layer <= 2", "wear_threshold_um": 300.0, "charts": CHARTS}
    return StudyResult(manifest, {"nofrf": nofrf, "stats": stats}, charts,
                       table_ii(alarms, manifest, CHARTS), alarms, config=config)


@pytest.mark.slow
def test_figures_drawn_on_workers_are_the_files_drawn_here(tmp_path):
    result = _result()
    here = make_figures(result, tmp_path / "here")
    with ProcessExecutor(n_workers=2) as executor:
        pooled = make_figures(result, tmp_path / "pool", executor=executor)
    keys = ["fig3_T1", "charts_T1", "fig3_T2", "charts_T2", "fig7", "alternatives_T1",
            "alternatives_T2"]
    assert list(here) == keys and list(pooled) == keys  # the report's order, not the pool's
    # figsize x dpi 110: 3.8 x 10 inches (Fig. 3), 3.2 x 10 inches per chart panel
    sizes = {"fig3": (418, 1100), "charts": (704, 1100), "fig7": (704, 1100),
             "alternatives": (352, 1100)}
    for key in keys:
        path = pooled[key]
        assert path == tmp_path / "pool" / f"{key}.png"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        image = imread(path)
        assert image.shape[:2] == sizes[key.split("_")[0]]
        assert np.array_equal(image, imread(here[key])), key


def _pixels(fig) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba()).copy()


def _titles(fig) -> list[tuple[str, float]]:
    return [(ax.get_title(), ax.title.get_position()[1]) for ax in fig.axes if ax.get_title()]


def test_fixed_title_placement_is_where_matplotlib_would_place_it(monkeypatch):
    """The titles given y = 1 explicitly sit where matplotlib's automatic placement (tight
    bounding boxes of every tick label) puts them, for every kind of figure of a study,
    a y offset text included; only the measuring is saved."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    result = _result()
    nofrf = result.features["nofrf"]
    table = nofrf[nofrf["tool"] == "T1"]
    train = (table["layer"] <= 2).to_numpy()
    traces = [result.charts[("T1", c)] for c in CHARTS]
    labels = [CHARTS[c]["label"] for c in CHARTS]

    def draw() -> list:
        figs = [plot_nofrf_magnitudes(table, train, "T1"),
                plot_tool_charts(traces, labels, "T1")]
        for fig in figs:
            FigureCanvasAgg(fig)
        return figs

    fixed = draw()
    assert all(not ax._autotitlepos for fig in fixed for ax in fig.axes if ax.get_title())
    monkeypatch.setattr(_figures, "TITLE_Y", None)  # set_title(y=None): automatic placement
    auto = draw()
    assert all(ax._autotitlepos for fig in auto for ax in fig.axes if ax.get_title())
    assert fixed[1].axes[3].yaxis.get_offset_text().get_text() == ""  # not drawn yet
    for f, a in zip(fixed, auto, strict=True):
        pixels = _pixels(f), _pixels(a)
        assert _titles(f) == _titles(a)
        assert np.array_equal(*pixels)
    assert fixed[1].axes[3].yaxis.get_offset_text().get_text() == "1e7"  # it was drawn
    assert [t for t, _ in _titles(fixed[1])] == [
        "(a) T1, NOFRF", "(b) T1, signal features", "(c) T1, NOFRF, no moving window",
        "(d) T1, signal MEWMA"]
