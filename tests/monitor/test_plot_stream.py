"""`monitor --png` readable on several files, contributions grouped by order and band.

Issue 14: "the x-axis is each file's own snapshot time, restarting at 0 per file, so lines
zig-zag; the title reads 'tool -'; the alarm prints as `segment 11, time
22.00000000000002` without the file. The contributions chart shows 20 identical bars."
"""

from __future__ import annotations

import re

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from toolwatch.features import write_features
from toolwatch.monitor import plot_chart, plot_contributions
from toolwatch.monitor._contrib import feature_groups, group_contributions
from toolwatch.monitor._plot import point_label, training_rows
from toolwatch.monitor._tables import monitor_table, train_on_table

#: Two NOFRF orders, 8 bins each at 1 Hz: order 1 at 100-107 Hz, order 2 at 200-207 Hz.
NAMES = [f"G{n}@{100 * n + k}Hz" for n in (1, 2) for k in range(8)]
PER_FILE = 6


def _table(tmp_path, n_files=12, n_train_files=5):
    """One tool's life over files whose time restarts at 0; order 2 drifts late in life."""
    rng = np.random.default_rng(5)
    rows, X = [], []
    for f in range(n_files):
        layer, rnd = f // 3 + 1, f % 3 + 1
        drift = 0.0 if f < 8 else 1.5 * (f - 7)
        for s in range(PER_FILE):
            latent = rng.standard_normal(2)
            x = np.r_[np.full(8, latent[0]), np.full(8, latent[1] + drift)]
            X.append(1.0 + 0.05 * (x + 0.1 * rng.standard_normal(16)))
            rows.append({"tool": "T1", "layer": layer, "round": rnd, "segment": s,
                         "time": 0.1 * (55 * s),  # 22.000000000000004 at s = 4
                         "wear": 50.0 + 20.0 * f, "file": f"/data/run{f:02d}.tdms"})
    path = tmp_path / "features.parquet"
    write_features(path, pd.DataFrame(rows), np.array(X), NAMES)
    return path, f"layer <= {(n_train_files - 1) // 3 + 1} and not (layer == 2 and round == 3)"


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    path, where = _table(tmp_path_factory.mktemp("plot"))
    mon, _ = train_on_table(path, where, window=3, limit="kde", alpha=0.01, run_length=3,
                            arl=False)
    res, sel = monitor_table(mon, path)
    return mon, res, sel, training_rows(mon, path, sel.tool)


def test_point_label_names_the_file_and_a_clean_time():
    row = {"file": "/d/T1_L3_R5.tdms", "time": 22.00000000000002, "layer": 3, "round": 5,
           "segment": 11, "wear": float("nan")}
    assert point_label(row) == "T1_L3_R5.tdms, t = 22 s (L3-R5, segment 11)"
    assert point_label({"segment": 2}) == "segment 2"


def test_chart_runs_along_the_stream_across_files(scored):
    mon, res, sel, train_meta = scored
    assert train_meta is not None and len(train_meta) == len(mon.train_statistic_)
    ax = plot_chart(res, train_statistic=mon.train_statistic_, meta=sel.meta,
                    train_meta=train_meta, tool=sel.tool)
    (line,) = [ln for ln in ax.lines if ln.get_label() == "t2 statistic"]
    x = np.asarray(line.get_xdata(), dtype=float)
    n_train = len(mon.train_statistic_)
    assert x[0] == n_train and np.all(np.diff(x) == 1)  # no zig-zag: one stream
    assert ax.get_title() == "tool T1: t2 chart"
    # one dotted boundary between consecutive files, each file named along the top
    n_files = 12
    boundaries = [ln for ln in ax.lines if ln.get_linestyle() == ":"]
    assert len(boundaries) == n_files - 1
    named = {t.get_text() for t in ax.texts}
    assert {f"run{f:02d}" for f in range(n_files)} <= named
    # the training part shaded over exactly the training points
    (span,) = [p for p in ax.patches if p.get_label().startswith("training")]
    x0 = span.get_x()  # a Rectangle in data x, axes y
    assert (x0, x0 + span.get_width()) == (-0.5, n_train - 0.5)
    # the wear on a second axis, over every point
    (wear_ax,) = [a for a in ax.figure.axes if a is not ax]
    assert wear_ax.get_ylabel() == "flank wear VB (µm)"
    assert len(wear_ax.lines[0].get_xdata()) == n_train + len(res.statistic)
    plt.close(ax.figure)


def test_alarm_is_annotated_with_file_and_time(scored):
    mon, res, sel, train_meta = scored
    assert res.alarm_index is not None  # order 2 drifts from the 9th file on
    ax = plot_chart(res, train_statistic=mon.train_statistic_, meta=sel.meta,
                    train_meta=train_meta)
    row = sel.meta.iloc[res.alarm_index]
    (note,) = [t for t in ax.texts if t.get_text().startswith("alarm")]
    text = note.get_text()
    assert row["file"].rsplit("/", 1)[1] in text
    assert re.search(r"t = \d+(\.\d{1,6})? s \(L\d-R\d, segment \d\)$", text), text
    assert "0000000" not in text
    plt.close(ax.figure)


def test_without_meta_times_restarting_per_file_give_way_to_the_stream(scored):
    mon, res, _, _ = scored
    assert np.any(np.diff(res.times) < 0)  # each file's time starts at 0 again
    ax = plot_chart(res, train_statistic=mon.train_statistic_)
    (line,) = [ln for ln in ax.lines if ln.get_label() == "t2 statistic"]
    assert np.all(np.diff(np.asarray(line.get_xdata(), dtype=float)) > 0)
    plt.close(ax.figure)


def test_title_without_a_tool_does_not_say_tool_dash(scored):
    _, res, sel, _ = scored
    ax = plot_chart(res, meta=sel.meta.drop(columns=["tool"]))
    assert ax.get_title() == "t2 chart"
    ax2 = plot_chart(res, tool=None)
    assert "tool -" not in ax2.get_title()
    plt.close("all")


def test_groups_by_order_and_band():
    groups = feature_groups(NAMES, bands_per_order=4)
    # order 1: 100-107 Hz in 4 bands of 1.75 Hz -> pairs of bins
    assert list(groups) == ["G1 100-101.8 Hz", "G1 101.8-103.5 Hz", "G1 103.5-105.2 Hz",
                            "G1 105.2-107 Hz", "G2 200-201.8 Hz", "G2 201.8-203.5 Hz",
                            "G2 203.5-205.2 Hz", "G2 205.2-207 Hz"]
    assert list(groups.values()) == [[0, 1], [2, 3], [4, 5], [6, 7], [8, 9], [10, 11],
                                     [12, 13], [14, 15]]
    stats = feature_groups(["mean", "variance", "G1@5Hz"])
    assert list(stats) == ["mean", "variance", "G1 5-5 Hz"]


def test_grouped_contributions_sum_the_members_and_the_statistic(scored):
    mon, res, sel, _ = scored
    contrib = mon.contributions(sel.X, index=res.alarm_index)
    grouped = group_contributions(contrib, bands_per_order=4)
    for g, idx in enumerate([[0, 1], [2, 3], [4, 5], [6, 7], [8, 9], [10, 11], [12, 13],
                             [14, 15]]):
        np.testing.assert_allclose(grouped.values[:, g], contrib.values[:, idx].sum(axis=1))
    np.testing.assert_allclose(grouped.values.sum(axis=1), res.statistic, rtol=1e-8)
    assert grouped.extra["groups"]["G2 205.2-207 Hz"] == ["G2@206Hz", "G2@207Hz"]
    # the drifting order carries the alarm
    at = grouped.at(res.alarm_index)
    assert at[4:].sum() > at[:4].sum()


def test_bar_chart_shows_every_group_with_its_share(scored):
    mon, res, sel, _ = scored
    contrib = mon.contributions(sel.X, index=res.alarm_index)
    label = point_label(sel.meta.iloc[res.alarm_index].to_dict())
    ax = plot_contributions(contrib, res.alarm_index, label=label)
    bars = ax.patches
    assert len(bars) == 8
    assert [t.get_text() for t in ax.get_yticklabels()][::-1][0] == "G1 100-101.8 Hz"
    total = sum(b.get_width() for b in bars)
    assert total == pytest.approx(float(res.statistic[res.alarm_index]), rel=1e-8)
    assert label in ax.get_xlabel() and "summed by order and band" in ax.get_xlabel()
    heat = plot_contributions(contrib, res.alarm_index, kind="heatmap")
    assert heat.get_ylabel() == "order and band"
    plain = plot_contributions(contrib, res.alarm_index, grouped=False, top=5)
    assert len(plain.patches) == 5
    plt.close("all")
