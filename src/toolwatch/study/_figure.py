"""The replication's figure: VB at the first alarm and false alarms on null lives.

Drawn with matplotlib's object API (no pyplot state). It lives in the study package, not
in :mod:`toolwatch.report`, because :func:`toolwatch.study.replicate` writes it and the
study stage may not import the report stage.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from toolwatch.study._measures import VB_LIMIT_UM, VB_WINDOW_UM

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def plot_replication(outcomes: pd.DataFrame) -> Figure:
    """Left: VB at the first alarm on every wear life, one column per feature set × chart
    (a dot per life, the median as a bar, the lives that never alarmed counted in the
    column's label). Right: false alarms per null life, per feature set × chart and null VB.

    Parameters
    ----------
    outcomes : DataFrame
        The replication's outcome table (one row per life × feature set × chart).
    """
    from matplotlib.figure import Figure  # here: importing the study needs no matplotlib

    pairs = list(dict.fromkeys(zip(outcomes["features"], outcomes["chart"], strict=True)))
    labels = [f"{f} {c}" for f, c in pairs]
    fig = Figure(figsize=(max(10.0, 1.0 * len(pairs)), 5.5), layout="constrained")
    ax_wear, ax_null = fig.subplots(1, 2)
    wear = outcomes[outcomes["kind"] == "wear"]
    rng = np.random.default_rng(0)
    wear_labels = []
    for i, (features, chart) in enumerate(pairs):
        sel = wear[(wear["features"] == features) & (wear["chart"] == chart)]
        vb = sel["alarm_vb_um"].to_numpy(dtype=float)
        vb = vb[np.isfinite(vb)]
        ax_wear.scatter(i + rng.uniform(-0.15, 0.15, vb.size), vb, s=14, alpha=0.7,
                        color="tab:blue")
        if vb.size:
            ax_wear.hlines(np.median(vb), i - 0.3, i + 0.3, color="black", lw=2)
        wear_labels.append(f"{labels[i]} (never: {int(len(sel) - vb.size)})")
    ax_wear.axhspan(*VB_WINDOW_UM, color="tab:green", alpha=0.15, label="250-320 µm")
    ax_wear.axhline(VB_LIMIT_UM, color="tab:red", lw=1, ls="--", label="300 µm")
    ax_wear.set_xticks(range(len(pairs)), wear_labels, fontsize=7, rotation=90)
    ax_wear.set_ylabel("VB at first alarm (µm)")
    ax_wear.set_title(f"Wear lives ({wear['life'].nunique()}): VB at the first alarm")
    ax_wear.legend(fontsize=7, loc="best")
    null = outcomes[outcomes["kind"] == "null"]
    levels = sorted(null["null_vb_um"].dropna().unique())
    width = 0.8 / max(len(levels), 1)
    for j, level in enumerate(levels):
        per = null[null["null_vb_um"] == level]
        means = [per[(per["features"] == f) & (per["chart"] == c)]["n_alarms"].mean()
                 for f, c in pairs]
        ax_null.bar(np.arange(len(pairs)) + (j - (len(levels) - 1) / 2) * width, means,
                    width, label=f"VB held at {level:g} µm")
    ax_null.set_xticks(range(len(pairs)), labels, fontsize=7, rotation=90)
    ax_null.set_ylabel("false alarms per null life (layers 3-6)")
    ax_null.set_title(f"Null lives ({null['life'].nunique()}): false alarms")
    if levels:
        ax_null.legend(fontsize=7)
    return fig
