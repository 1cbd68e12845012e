"""Figures and the HTML report of a study.

Report
------
write_report          -- figures + one self-contained HTML file (PNGs inlined)
build_report          -- rebuild the report from a study's saved results folder
feature_sensitivity   -- per feature and order: Spearman with wear per life, within-round
                         spread, between-layer shift in units of it
write_feature_report  -- that report as .html or .csv

Figures (matplotlib Figure objects, no pyplot state)
----------------------------------------------------
make_figures          -- every figure of a study, saved as PNG
plot_nofrf_magnitudes -- Fig. 3: NOFRF feature vectors, training vs monitoring
plot_tool_charts      -- Figs 4-6: a tool's charts stacked, wear on a second axis
plot_charts_by_tool   -- Fig. 7: one chart kind, one panel per tool
draw_chart            -- one control chart on given axes
"""

from toolwatch.report._features_report import (
    FeatureReport,
    feature_order,
    feature_sensitivity,
    write_feature_report,
)
from toolwatch.report._figures import (
    draw_chart,
    make_figures,
    plot_charts_by_tool,
    plot_nofrf_magnitudes,
    plot_tool_charts,
)
from toolwatch.report._html import build_report, write_report

__all__ = ["FeatureReport", "feature_order", "feature_sensitivity", "write_feature_report"]
__all__ += ["build_report", "draw_chart", "make_figures", "plot_charts_by_tool",
           "plot_nofrf_magnitudes", "plot_tool_charts", "write_report"]
