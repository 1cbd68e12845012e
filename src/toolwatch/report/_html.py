"""One self-contained HTML report of a study: figures inlined, tables, configuration."""

from __future__ import annotations

import base64
import html
import json
import logging
import time
from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from toolwatch.parallel import Executor
from toolwatch.study import (
    PAPER_TABLE_II,
    Skipped,
    StudyResult,
    alternatives_table,
    disk_usage,
    load_study,
    paper_table_ii,
    paper_tool,
    save_study,
    summarize,
    when_text,
)

logger = logging.getLogger(__name__)

_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; color: #222;
       line-height: 1.45; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { margin-top: 2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; }
th { background: #f0f0f0; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
pre { background: #f6f6f6; padding: 1em; overflow-x: auto; font-size: 0.85em; }
.caption { font-size: 0.9em; color: #555; margin-bottom: 1.5em; }
"""

_CAPTIONS = {
    "fig3": ("NOFRF feature vectors (|G1|, |G2|, |G3| on their bands, one line per segment) "
             "of the training segments (left) and the monitored ones (right); cf. the "
             "paper's Fig. 3."),
    "charts": ("Control charts of the tool with the NOFRF features (a) and the signal "
               "features (b); dashed: control limit; orange: alarm; blue, right axis: "
               "measured flank wear. Cf. the paper's Figs 4-6."),
    "fig7": ("NOFRF charts without the moving window (individual samples, w = 1); cf. the "
             "paper's Fig. 7."),
    "alternatives": "The better-calibrated alternative charts of the same data.",
}


def _caption(key: str) -> str:
    return _CAPTIONS.get(key.split("_")[0], "")


def _table_html(frame: pd.DataFrame) -> str:
    return frame.to_html(index=False, escape=True, border=0, na_rep="")


def _paper_comparison(result: StudyResult) -> pd.DataFrame:
    """Our Table II rows next to the paper's for the tools the paper has."""
    rows = []
    for _, r in result.table.iterrows():
        tool = paper_tool(r["tool"])
        if tool is None:
            continue
        vb, n_round, n_vb, s_round, s_vb = PAPER_TABLE_II[tool]
        rows.append({
            "tool (here / paper)": f"{r['tool']} / {tool}",
            "VB ≥ 300 µm (here / paper)": f"{r.get('VB ≥ 300 µm', '')} / {vb}",
            "NOFRF alarm (here / paper)":
                f"{r.get('NOFRF alarm', '')} {r.get('NOFRF VB', '')} / {n_round} {n_vb:.2f} µm",
            "signal alarm (here / paper)":
                f"{r.get('signal features alarm', '')} {r.get('signal features VB', '')} / "
                f"{s_round} {s_vb:.2f} µm",
        })
    return pd.DataFrame(rows)


def _drop_empty(frame: pd.DataFrame, column: str) -> pd.DataFrame:
    """``frame`` without ``column`` when no row has anything in it."""
    if column in frame.columns and not frame[column].astype(str).str.len().any():
        return frame.drop(columns=[column])
    return frame


def _skip_line(s: Skipped) -> str:
    what = f"tool {s.tool}, {s.chart} chart" if s.chart else f"tool {s.tool}"
    return f"{what}: {s.reason}"


def write_report(result: StudyResult, out_dir: str | Path | None = None,
                 *, compare_paper: bool | None = None, executor: Executor | None = None,
                 figures: Mapping[str, Path] | None = None) -> Path:
    """Draw the figures and write ``report.html`` (figures inlined as base64 PNG).

    Parameters
    ----------
    result : StudyResult
        From :func:`toolwatch.study.run_study` or :func:`toolwatch.study.load_study`.
    out_dir : str or Path, optional
        Where ``report.html`` and ``figures/*.png`` go; default the study's folder.
    compare_paper : bool, optional
        Put the paper's Table II beside ours; default: when the study is the demo on the
        simulated paper experiment.
    executor : toolwatch.parallel.Executor, optional
        Draws the figures (:func:`make_figures`); in this process by default.
    figures : mapping of str to Path, optional
        Figures already drawn by :func:`make_figures` into ``<out_dir>/figures`` (e.g. on
        the study's workers before its pool closed, as ``toolwatch demo`` does); they are
        inlined as they are instead of being drawn again.

    Returns
    -------
    Path
        The HTML file.
    """
    from toolwatch._errors import ToolwatchError
    from toolwatch.report._figures import make_figures

    target = Path(out_dir) if out_dir is not None else result.out_dir
    if target is None:
        raise ToolwatchError("write_report needs out_dir for a study that was not saved; "
                             "pass out_dir=")
    if compare_paper is None:
        compare_paper = "demo" in result.config
    if figures is None:
        t0 = time.perf_counter()
        figures = make_figures(result, target / "figures", executor=executor)
        result.timings["figures"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    parts = [f"<h1>toolwatch study: {html.escape(_title(result))}</h1>"]
    parts.append("<h2>What happened</h2><ul>" + "".join(
        f"<li>{html.escape(s)}</li>" for s in summarize(result, compare_paper=compare_paper))
        + "</ul>")
    parts.append("<h2>Table II</h2><p>Per tool: the first round cut where the measured flank "
                 "wear VB reaches the threshold, and for the paper's two charts the round "
                 "cut of the alarm with the wear measured there. ARL0: in-control average "
                 "run length estimated by the monitor (points).</p>" + _table_html(result.table))
    if result.alternatives.columns.empty:  # a result built by hand: derive the table
        result.alternatives = alternatives_table(
            result.alarms, result.manifest, result.config.get("charts", {}),
            float(result.config.get("wear_threshold_um", 300.0)), skipped=result.skipped)
    if len(result.alternatives):
        parts.append("<h2>Alternative charts</h2><p>The same data on the better-calibrated "
                     "charts, one row per tool and chart; the last but one column says how "
                     "many round cuts before (early) or after (late) the wear reached the "
                     "threshold each alarm came.</p>" + _table_html(
                         _drop_empty(result.alternatives, "note")))
    if result.skipped:
        parts.append("<h2>Tools skipped</h2><p>What the study could not train, and why; "
                     "the rest of the study ran without it (<code>--strict</code> stops "
                     "instead).</p><ul>" + "".join(
                         f"<li>{html.escape(_skip_line(s))}</li>" for s in result.skipped)
                     + "</ul>")
    if compare_paper:
        parts.append("<h2>Compared with the paper</h2><p>The paper's Table II (real TC4 "
                     "milling data) next to this run. The demo runs on simulated data, so "
                     "agreement is not expected round for round; the question is whether "
                     "the NOFRF chart alarms near the 300 µm crossing and the signal-feature "
                     "chart early.</p>"
                     + _table_html(_paper_comparison(result))
                     + "<p>The paper's table:</p>" + _table_html(paper_table_ii()))
    parts.append("<h2>Figures</h2>")
    for key, path in figures.items():
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        parts.append(f'<img alt="{html.escape(key)}" src="data:image/png;base64,{data}">'
                     f'<div class="caption">{html.escape(key)}: '
                     f"{html.escape(_caption(key))}</div>")
    if result.gaps:
        parts.append("<h2>Data problems worked around</h2><ul>" + "".join(
            f"<li>{html.escape(g)}</li>" for g in result.gaps) + "</ul>")
    if result.warnings:
        parts.append("<h2>Warnings of the feature extraction</h2><p>Segments on which an "
                     "extractor warned, per feature set and kind of warning (each segment's "
                     "own warnings are in the <code>warnings</code> column of the feature "
                     "tables).</p><ul>" + "".join(
                         f"<li>{html.escape(w)}</li>" for w in result.warnings) + "</ul>")
    if result.notes:
        parts.append("<h2>Calibration warnings of the monitor</h2><ul>" + "".join(
            f"<li>{html.escape(n)}</li>" for n in result.notes) + "</ul>")
    alarms = result.alarms.copy()
    if "rounds_after_vb" in alarms.columns:  # the signed distance in words beside it
        alarms.insert(alarms.columns.get_loc("rounds_after_vb") + 1, "early or late",
                      [when_text(float(v)) for v in alarms["rounds_after_vb"]])
    parts.append("<h2>Alarms (all charts)</h2><p><code>rounds_after_vb</code>: round cuts "
                 "from the first round cut with VB at the threshold to the alarm's "
                 "(negative: early, before it).</p>" + _table_html(alarms))
    result.timings["report"] = time.perf_counter() - t0
    timings = pd.DataFrame({"stage": list(result.timings),
                            "seconds": [f"{v:.2f}" for v in result.timings.values()]})
    parts.append("<h2>Timings</h2><p>Wall-clock seconds per stage; the rows starting with "
                 "'CPU' (demo) are processor seconds (user + system) of the main process and "
                 "of the worker processes over the simulation and the study.</p>"
                 + _table_html(timings))
    disk = result.config.get("disk_bytes")
    if disk:
        # the outputs as they are now, figures included (this page adds about its own size)
        disk["outputs"] = disk_usage(target)
        parts.append("<h2>Disk use</h2><p>The simulation cache and the results folder "
                     "(feature tables, chart points, figures; this report adds about its "
                     "own size, mostly the inlined figures).</p>" + _table_html(pd.DataFrame(
                         {"what": list(disk), "MiB": [f"{v / 2**20:.1f}" for v in disk.values()]})))
    parts.append("<h2>Configuration</h2><pre>"
                 + html.escape(json.dumps(result.config, indent=2, default=str)) + "</pre>")
    parts.append("<h2>Software versions</h2>" + _table_html(pd.DataFrame(
        {"package": list(result.versions), "version": list(result.versions.values())})))
    page = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<title>toolwatch study</title><style>{_CSS}</style></head><body>"
            + "\n".join(parts) + "</body></html>")
    path = target / "report.html"
    path.write_text(page, encoding="utf-8")
    logger.info("report written to %s", path)
    return path


def _title(result: StudyResult) -> str:
    demo = result.config.get("demo")
    if demo:
        scale = "quick" if demo.get("quick") else "full scale"
        return f"simulated milling experiment ({scale})"
    return str(result.config.get("manifest") or "manifest")


def build_report(results_dir: str | Path) -> Path:
    """Rebuild the report from a study's saved results (``toolwatch report RESULTS_DIR``)."""
    result = load_study(results_dir)
    path = write_report(result, results_dir)
    save_study(result, results_dir, tables=False)
    return path
