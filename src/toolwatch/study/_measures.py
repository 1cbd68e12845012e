"""The replication's pre-registered outcome measures, from one row per life and chart.

Every function here works on plain tables (docs/study.md, "pre-registered outcome
measures", defines each measure); :func:`toolwatch.study.replicate` builds the tables.

Outcome table columns (one row per life × feature set × chart): ``life, seed, tool,
kind`` (``"wear"`` or ``"null"``), ``null_vb_um`` (NaN for wear lives), ``features,
chart, n_monitor`` (monitored points), ``alarm`` (monitored index of the first alarm,
NaN without one), ``alarm_vb_um, alarm_layer, alarm_ordinal`` (round cut of the alarm,
0 = L1-R1), ``vb300_ordinal`` (first round cut whose end VB reaches 300 µm, NaN if
never), ``n_alarms`` (alarms with the run count restarting after each), ``arl0_plugin,
arl0_plugin_censored, arl0_conditional``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "VB_LIMIT_UM", "VB_WINDOW_UM", "arl_verdict", "count_alarms", "null_summary",
    "quantile_summary", "round_scatter", "wear_summary",
]

#: End-of-life criterion (the paper's 300 µm) and the window an alarm should fall in.
VB_LIMIT_UM = 300.0
VB_WINDOW_UM = (250.0, 320.0)


def count_alarms(above: Sequence[bool] | np.ndarray, run_length: int) -> tuple[int, int | None]:
    """Alarms of the "k successive points above the limit" rule, restarting after each.

    The run count goes up by one at each point above the limit and back to zero at a
    point below; when it reaches ``run_length`` the rule fires, and the count restarts
    from zero at the next point (a chart reset after an alarm).

    Returns
    -------
    n_alarms : int
    first : int or None
        Index of the point that completed the first alarm.
    """
    k = int(run_length)
    if k < 1:
        raise ValueError(f"run_length must be >= 1, got {run_length!r}")
    flags = np.asarray(above, dtype=bool).reshape(-1)
    n, run, first = 0, 0, None
    for i, flag in enumerate(flags):
        run = run + 1 if flag else 0
        if run >= k:
            if first is None:
                first = i
            n += 1
            run = 0
    return n, first


def quantile_summary(values: Iterable[float]) -> dict[str, Any]:
    """``n``, ``median``, ``q10``, ``q90`` of the finite values (numpy's linear quantiles).

    None for the statistics when there is no finite value.
    """
    v = np.asarray([x for x in values if x is not None and math.isfinite(float(x))],
                   dtype=float)
    if v.size == 0:
        return {"n": 0, "median": None, "q10": None, "q90": None}
    q10, med, q90 = np.quantile(v, [0.1, 0.5, 0.9])
    return {"n": int(v.size), "median": float(med), "q10": float(q10), "q90": float(q90)}


def wear_summary(outcomes: pd.DataFrame) -> list[dict[str, Any]]:
    """Measures on the wear lives, one entry per feature set × chart.

    VB at the first alarm and round cuts from the 300 µm crossing (median, 10 %, 90 %
    over the lives that alarmed), and the shares of all wear lives alarmed with VB in
    [250, 320] µm, below 250 µm, above 320 µm, never.
    """
    wear = outcomes[outcomes["kind"] == "wear"]
    lo, hi = VB_WINDOW_UM
    out = []
    for (features, chart), sel in wear.groupby(["features", "chart"], sort=False):
        alarmed = sel[sel["alarm"].notna()]
        vb = alarmed["alarm_vb_um"].to_numpy(dtype=float)
        rounds = (alarmed["alarm_ordinal"] - alarmed["vb300_ordinal"]).to_numpy(dtype=float)
        n = len(sel)
        out.append({
            "features": features, "chart": chart, "lives": n,
            "lives_alarmed": int(len(alarmed)),
            "vb_at_alarm_um": quantile_summary(vb),
            "rounds_after_vb300": quantile_summary(rounds),
            "share_in_window": float(np.sum((vb >= lo) & (vb <= hi)) / n),
            "share_before_250": float(np.sum(vb < lo) / n),
            "share_after_320": float(np.sum(vb > hi) / n),
            "share_never": float((n - len(alarmed)) / n),
            "share_alarmed_in_layer3": float(np.sum(alarmed["alarm_layer"] == 3) / n),
        })
    return out


def arl_verdict(reported: float | None, observed: float | None, lower_bound: bool) -> str:
    """Whether a chart's reported ARL0 is within 2× of the observed one, in words.

    ``observed`` is a lower bound (no false alarm seen) when ``lower_bound``: then the
    reported figure contradicts it only when below half of it.
    """
    if reported is None or observed is None or not math.isfinite(reported):
        return "not reported"
    ratio = reported / observed
    if lower_bound:
        if ratio < 0.5:
            return (f"not within 2x: reported {reported:.0f} is below half the observed lower "
                    f"bound {observed:.0f}")
        return f"observed is a lower bound ({observed:.0f}, no false alarm); not contradicted"
    if 0.5 <= ratio <= 2.0:
        return f"within 2x (reported {reported:.0f}, observed {observed:.0f})"
    return f"not within 2x: reported {reported:.0f}, observed {observed:.0f} ({ratio:.2g}x)"


def null_summary(outcomes: pd.DataFrame) -> list[dict[str, Any]]:
    """Measures on the null lives, one entry per feature set × chart × null VB.

    Share of null lives with a false alarm, false alarms per null life, the observed run
    length to the first false alarm per life (None where censored), the observed ARL0
    (all monitored points / all false alarms; a lower bound without any) and the ARL0s
    the chart reported for itself with the within-2× verdict.
    """
    null = outcomes[outcomes["kind"] == "null"]
    out = []
    for (features, chart, vb), sel in null.groupby(["features", "chart", "null_vb_um"],
                                                   sort=False):
        n = len(sel)
        points = int(sel["n_monitor"].sum())
        alarms = int(sel["n_alarms"].sum())
        lower = alarms == 0
        observed = float(points) if lower else points / alarms
        plugin = _median(sel["arl0_plugin"])
        conditional = _median(sel["arl0_conditional"])
        rl = [None if pd.isna(a) else int(a) + 1 for a in sel["alarm"]]
        out.append({
            "features": features, "chart": chart, "null_vb_um": float(vb), "lives": n,
            "share_false_alarm": float(sel["alarm"].notna().sum() / n),
            "false_alarms_per_life": float(sel["n_alarms"].mean()),
            "monitored_points": points, "false_alarms": alarms,
            "run_length_first": rl,
            "run_length_first_censored_at": [int(m) for m in sel["n_monitor"]],
            "arl0_observed": observed, "arl0_observed_is_lower_bound": lower,
            "arl0_plugin": plugin,
            "arl0_plugin_censored": bool(sel["arl0_plugin_censored"].fillna(False).any()),
            "arl0_conditional": conditional,
            "plugin_verdict": arl_verdict(plugin, observed, lower),
            "conditional_verdict": arl_verdict(conditional, observed, lower),
        })
    return out


def _median(values: pd.Series) -> float | None:
    v = values.to_numpy(dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def round_scatter(table: pd.DataFrame, names: Sequence[str]) -> pd.DataFrame:
    """Within-round SD of log10 mean |G_n| per order, one row per life, round and order.

    Parameters
    ----------
    table : DataFrame
        A NOFRF feature table with ``life, layer, round`` and the feature columns.
    names : sequence of str
        The feature columns, ``"G<n>@<f>Hz"``.

    Returns
    -------
    DataFrame
        ``life, layer, round, order, sd_log10, n`` (snapshots with a positive mean
        |G_n|; a round with fewer than 2 has NaN) and ``n_zero`` (snapshots whose mean
        |G_n| is 0 or not finite, left out).
    """
    orders: dict[int, list[str]] = {}
    for name in names:
        orders.setdefault(int(name.split("@")[0].removeprefix("G")), []).append(name)
    rows = []
    for (life, layer, rnd), sel in table.groupby(["life", "layer", "round"], sort=False):
        for order, cols in orders.items():
            mean = sel[cols].to_numpy(dtype=float).mean(axis=1)
            ok = np.isfinite(mean) & (mean > 0)
            logs = np.log10(mean[ok])
            rows.append({"life": life, "layer": int(layer), "round": int(rnd), "order": order,
                         "sd_log10": float(np.std(logs, ddof=1)) if logs.size >= 2 else np.nan,
                         "n": int(ok.sum()), "n_zero": int((~ok).sum())})
    return pd.DataFrame(rows, columns=["life", "layer", "round", "order", "sd_log10", "n",
                                       "n_zero"])
