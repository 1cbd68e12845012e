"""Table II: per tool, when the wear reached the threshold and when each chart alarmed."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from toolwatch.study._manifest import round_label
from toolwatch.study._types import ChartTrace, Skipped

NOT_MEASURED = "not measured"
NO_ALARM = "no alarm"
NOT_REACHED = "not reached"

#: The paper's Table II (Gui et al., Sec. III.B): tool -> (VB >= 300 µm round,
#: NOFRF alarm round, VB there in µm, signal-feature alarm round, VB there in µm).
PAPER_TABLE_II: dict[str, tuple[str, str, float, str, float]] = {
    "T1": ("L5-R4", "L4-R3", 268.95, "L3-R3", 208.95),
    "T2": ("L5-R1", "L4-R6", 285.52, "L3-R1", 237.42),
    "T3": ("L5-R2", "L4-R4", 271.01, "L3-R1", 242.93),
}


def wear_crossing(manifest: pd.DataFrame, tool: str, threshold: float) -> tuple[str, int | None]:
    """First round cut of ``tool`` whose measured wear reaches ``threshold``.

    Returns
    -------
    label : str
        ``"L5-R4"``, ``"not reached"`` (measured, always below) or ``"not measured"``.
    ordinal : int or None
        Position of that round cut in the tool's life (0 = first round cut).
    """
    rounds = _rounds(manifest, tool)
    wear = rounds["wear_um"].to_numpy(dtype=float)
    if np.isnan(wear).all():
        return NOT_MEASURED, None
    hit = np.flatnonzero(wear >= threshold)
    if hit.size == 0:
        return NOT_REACHED, None
    i = int(hit[0])
    return round_label(rounds["layer"].iloc[i], rounds["round"].iloc[i]), i


def _rounds(manifest: pd.DataFrame, tool: str) -> pd.DataFrame:
    sel = manifest[manifest["tool"].astype(str) == str(tool)]
    return sel.sort_values(["layer", "round"], kind="stable").reset_index(drop=True)


def alarm_rows(
    traces: Mapping[tuple[str, str], ChartTrace],
    manifest: pd.DataFrame,
    charts: Mapping[str, Mapping[str, Any]],
    threshold: float = 300.0,
) -> pd.DataFrame:
    """One row per tool and chart: where the alarm came and how it relates to the wear.

    Columns: ``tool, chart, label, features, alarm_round`` (label or empty),
    ``alarm_layer, alarm_round_no, alarm_wear_um`` (NaN where not measured),
    ``vb_round`` (first round cut with VB >= threshold), ``rounds_after_vb`` (alarm
    round cut minus that round cut, in round cuts; negative = alarm before the wear
    reached the threshold), ``first_monitor_round``, ``arl0`` and ``arl0_censored``.
    """
    records = []
    for (tool, name), trace in traces.items():
        rounds = _rounds(manifest, tool)
        ordinal = {(int(r.layer), int(r["round"])): i for i, r in rounds.iterrows()}
        vb_label, vb_ordinal = wear_crossing(manifest, tool, threshold)
        monitor = trace.rows[trace.rows["phase"] == "monitor"]
        first = (round_label(monitor["layer"].iloc[0], monitor["round"].iloc[0])
                 if len(monitor) else "")
        rec: dict[str, Any] = {"tool": tool, "chart": name, "label": charts[name]["label"],
                               "features": trace.features, "alarm_round": "",
                               "alarm_layer": np.nan, "alarm_round_no": np.nan,
                               "alarm_wear_um": np.nan, "vb_round": vb_label,
                               "rounds_after_vb": np.nan, "first_monitor_round": first,
                               "arl0": np.nan if trace.arl0 is None else trace.arl0,
                               "arl0_censored": trace.arl0_censored}
        if trace.alarm is not None:
            point = trace.rows.iloc[trace.alarm]
            layer, round_ = int(point["layer"]), int(point["round"])
            rec.update(alarm_round=round_label(layer, round_), alarm_layer=layer,
                       alarm_round_no=round_, alarm_wear_um=float(point["wear"]))
            if vb_ordinal is not None:
                rec["rounds_after_vb"] = ordinal[(layer, round_)] - vb_ordinal
        records.append(rec)
    return pd.DataFrame.from_records(records, columns=[
        "tool", "chart", "label", "features", "alarm_round", "alarm_layer", "alarm_round_no",
        "alarm_wear_um", "vb_round", "rounds_after_vb", "first_monitor_round", "arl0",
        "arl0_censored"])


#: Charts whose alarms make the paper's Table II when a spec says ``"table": True``.
PAPER_CHARTS = ("nofrf", "stats")
SKIPPED = "skipped"


def table_kind(name: str, spec: Mapping[str, Any]) -> str | None:
    """Where a chart's alarms are tabulated: ``"paper"``, ``"alternatives"`` or None.

    A spec's ``"table"`` is ``"paper"`` (Table II), ``"alternatives"``, False (neither)
    or True (``"paper"`` for the charts named in :data:`PAPER_CHARTS`, else
    ``"alternatives"``).
    """
    kind = spec.get("table", True)
    if kind is True:
        return "paper" if name in PAPER_CHARTS else "alternatives"
    if kind in ("paper", "alternatives"):
        return str(kind)
    return None


def when_text(rounds_after: float) -> str:
    """A signed round-cut distance in words: ``4`` -> ``"4 round cuts late"``."""
    if rounds_after != rounds_after:  # NaN: no crossing to compare with
        return ""
    n = int(abs(rounds_after))
    if n == 0:
        return "in the crossing round cut"
    unit = "round cut" if n == 1 else "round cuts"
    return f"{n} {unit} {'early' if rounds_after < 0 else 'late'}"


def _skip_reason(skipped: Sequence[Skipped], tool: str, chart: str | None = None) -> str | None:
    for s in skipped:
        if s.tool == tool and (s.chart is None or s.chart == chart):
            return s.reason
    return None


def _arl_text(a: pd.Series) -> str:
    if pd.isna(a["arl0"]):
        return ""
    return f"≥ {a['arl0']:.0f}" if a["arl0_censored"] else f"{a['arl0']:.0f}"


def table_ii(
    alarms: pd.DataFrame,
    manifest: pd.DataFrame,
    charts: Mapping[str, Mapping[str, Any]],
    threshold: float = 300.0,
    *,
    skipped: Sequence[Skipped] = (),
) -> pd.DataFrame:
    """The paper's Table II: the paper's two charts (see :func:`alternatives_table`).

    Parameters
    ----------
    alarms : DataFrame
        From :func:`alarm_rows`.
    manifest : DataFrame
        The round cuts with their measured wear.
    charts : mapping
        Chart specifications; those whose :func:`table_kind` is ``"paper"`` get columns,
        in order.
    threshold : float
        Wear threshold in µm (paper: 300).
    skipped : sequence of Skipped
        Tools and charts the study could not train: their cells read ``"skipped"`` and
        the reason goes into a ``note`` column.

    Returns
    -------
    DataFrame
        One row per tool, all cells text: ``tool``, ``VB ≥ 300 µm`` (the first round cut
        reaching it, ``"not reached"`` or ``"not measured"``), and per chart
        ``<label> alarm`` (round cut or ``"no alarm"``), ``<label> VB`` (wear at the
        alarm in µm, ``"not measured"``, or ``"—"`` without an alarm) and, where the
        monitor estimated it, ``<label> ARL0`` (in-control average run length in points,
        ``"≥ n"`` where some bootstrap streams never alarmed); ``note`` when something
        was skipped.
    """
    shown = [name for name, spec in charts.items() if table_kind(name, spec) == "paper"]
    vb_col = f"VB ≥ {threshold:g} µm"
    tools = list(dict.fromkeys(manifest["tool"].astype(str)))
    out = []
    for tool in tools:
        row: dict[str, str] = {"tool": tool, vb_col: wear_crossing(manifest, tool, threshold)[0]}
        notes = []
        for name in shown:
            label = str(charts[name].get("label", name))
            sel = alarms[(alarms["tool"].astype(str) == tool) & (alarms["chart"] == name)]
            if sel.empty:
                reason = _skip_reason(skipped, tool, name)
                if reason is not None:
                    row[f"{label} alarm"], row[f"{label} VB"] = SKIPPED, "—"
                    notes.append(reason)
                continue
            a = sel.iloc[0]
            if not a["alarm_round"] or pd.isna(a["alarm_round"]):
                row[f"{label} alarm"], row[f"{label} VB"] = NO_ALARM, "—"
            else:
                row[f"{label} alarm"] = str(a["alarm_round"])
                row[f"{label} VB"] = (NOT_MEASURED if pd.isna(a["alarm_wear_um"])
                                      else f"{a['alarm_wear_um']:.2f} µm")
            if not pd.isna(a["arl0"]):
                row[f"{label} ARL0"] = _arl_text(a)
        if notes:
            row["note"] = "; ".join(dict.fromkeys(notes))
        out.append(row)
    return pd.DataFrame(out).fillna("")


def alternatives_table(
    alarms: pd.DataFrame,
    manifest: pd.DataFrame,
    charts: Mapping[str, Mapping[str, Any]],
    threshold: float = 300.0,
    *,
    skipped: Sequence[Skipped] = (),
) -> pd.DataFrame:
    """The alternative charts' alarms, one row per tool and chart (beside Table II).

    Returns
    -------
    DataFrame
        Text cells: ``tool``, ``chart`` (its label), ``alarm`` (round cut, ``"no alarm"``
        or ``"skipped"``), ``VB there`` (µm), ``vs VB ≥ 300 µm`` (``"4 round cuts
        early"``, ``"2 round cuts late"``; empty where the wear never reached it or was
        not measured), ``ARL0`` and ``note`` (why a chart was skipped).
    """
    names = [name for name, spec in charts.items() if table_kind(name, spec) == "alternatives"]
    rel = f"vs VB ≥ {threshold:g} µm"
    cols = ["tool", "chart", "alarm", "VB there", rel, "ARL0", "note"]
    rows = []
    for tool in dict.fromkeys(manifest["tool"].astype(str)):
        for name in names:
            label = str(charts[name].get("label", name))
            sel = alarms[(alarms["tool"].astype(str) == tool) & (alarms["chart"] == name)]
            if sel.empty:
                reason = _skip_reason(skipped, tool, name)
                if reason is not None:
                    rows.append(dict(zip(cols, [tool, label, SKIPPED, "", "", "", reason],
                                         strict=True)))
                continue
            a = sel.iloc[0]
            fired = bool(a["alarm_round"]) and not pd.isna(a["alarm_round"])
            vb = ("" if not fired else NOT_MEASURED if pd.isna(a["alarm_wear_um"])
                  else f"{a['alarm_wear_um']:.2f} µm")
            rows.append(dict(zip(cols, [
                tool, label, str(a["alarm_round"]) if fired else NO_ALARM, vb,
                when_text(float(a["rounds_after_vb"])) if fired else "", _arl_text(a), ""],
                strict=True)))
    return pd.DataFrame(rows, columns=cols)


def paper_tool(tool: str) -> str | None:
    """The paper's name of a tool (``"1"`` or ``"T1"`` -> ``"T1"``), None if it has none."""
    name = str(tool) if str(tool).startswith("T") else f"T{tool}"
    return name if name in PAPER_TABLE_II else None


def paper_table_ii() -> pd.DataFrame:
    """The paper's Table II as text cells, in the layout of :func:`table_ii`."""
    return pd.DataFrame([
        {"tool": tool, "VB ≥ 300 µm": vb, "NOFRF alarm": n_round, "NOFRF VB": f"{n_vb:.2f} µm",
         "signal features alarm": s_round, "signal features VB": f"{s_vb:.2f} µm"}
        for tool, (vb, n_round, n_vb, s_round, s_vb) in PAPER_TABLE_II.items()])
