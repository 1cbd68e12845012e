"""Before any extraction: can each tool of a study be trained at all?

The study reads each recording's snapshot count (the same planning the batch extraction
does), applies the training condition to the snapshots each tool will have, and checks
that every chart gets enough training points and something left to monitor. A tool that
fails is skipped with the reason (or, ``strict``, the study stops) before a single
feature is extracted, instead of failing inside a worker after the whole extraction.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import DataError, ToolwatchError
from toolwatch.study._types import Skipped

logger = logging.getLogger(__name__)

#: Monitor defaults the minimum training size depends on (``toolwatch.monitor.Monitor``).
_MONITOR_DEFAULTS = {"chart": "t2", "pca": True, "window": 20}


@dataclass
class ToolPlan:
    """Snapshots a tool will have, as planned before the extraction.

    Attributes
    ----------
    tool : str
    layers : list of int
        The tool's layers that hold at least one snapshot.
    n_train, n_monitor : int
        Snapshots selected by the training condition, and the others.
    unreadable : list of str
        One-line reasons for the tool's files that could not be planned (unreadable,
        shorter than one snapshot); the extraction lists them again as gaps.
    """

    tool: str
    layers: list[int]
    n_train: int
    n_monitor: int
    unreadable: list[str]


def min_training_points(spec: Mapping[str, Any], n_features: int | None) -> int:
    """Fewest training points a chart can be fitted on.

    :meth:`toolwatch.monitor.Monitor.fit` needs components + window points for the
    moving-window T² and components + 2 for the other charts, and at least 3; with PCA
    the number of components is only known after the extraction, so at least one is
    assumed (a necessary, not a sufficient, condition).
    """
    params = {**_MONITOR_DEFAULTS, **spec}
    components = 1 if params["pca"] or n_features is None else int(n_features)
    extra = int(params["window"]) if params["chart"] == "t2" else 2
    return max(3, components + extra)


def need_note(spec: Mapping[str, Any], n_features: int | None) -> str:
    """What :func:`min_training_points` counted, in words: ``"8 features + window 5"``."""
    params = {**_MONITOR_DEFAULTS, **spec}
    if params["pca"] or n_features is None:
        parts = "1 component or more"
    else:
        parts = f"{n_features} features"
    extra = f"window {int(params['window'])}" if params["chart"] == "t2" else "2"
    return f"{parts} + {extra}"


def _n_features(extractor: Any) -> int | None:
    try:
        return len(extractor.names)
    except Exception:  # noqa: BLE001 - an extractor whose names need data: unknown here
        return None


def plan_tools(
    manifest: pd.DataFrame,
    train_where: str,
    *,
    length: float,
    every: float,
    channels: Sequence[str] | None = None,
    fs: float | None = None,
) -> dict[str, ToolPlan]:
    """Count each tool's training and monitoring snapshots from the files' lengths.

    Each file is opened once for its snapshot count; the training condition is
    evaluated on the rows the extraction will write (``tool, layer, round, segment,
    time, wear, file``; ``time`` is ``segment * every`` s).

    Raises
    ------
    ToolwatchError
        ``train_where`` is not a condition on those columns.
    """
    from toolwatch.io import read

    frames: list[pd.DataFrame] = []
    unreadable: dict[str, list[str]] = {}
    for r in manifest.itertuples():
        tool = str(r.tool)
        try:
            with read(r.file, channels=channels, fs=fs) as rec:
                n = rec.n_segments(length, every)
        except ToolwatchError as exc:
            unreadable.setdefault(tool, []).append(f"{r.file}: {exc}")
            n = 0
        frames.append(pd.DataFrame({
            "tool": tool, "layer": int(r.layer), "round": int(r.round),
            "segment": np.arange(n), "time": np.arange(n) * float(every),
            "wear": float(r.wear_um), "file": str(r.file), "warnings": None}))
    rows = pd.concat(frames, ignore_index=True)
    mask = train_mask(rows, train_where)
    plans: dict[str, ToolPlan] = {}
    for tool in dict.fromkeys(manifest["tool"].astype(str)):
        mine = (rows["tool"] == tool).to_numpy()
        plans[tool] = ToolPlan(tool, sorted({int(v) for v in rows.loc[mine, "layer"]}),
                               int((mine & mask).sum()), int((mine & ~mask).sum()),
                               unreadable.get(tool, []))
    return plans


def train_mask(rows: pd.DataFrame, train_where: str) -> np.ndarray:
    """The rows ``train_where`` selects, or a one-line error saying how to write it."""
    from toolwatch.study._extract import META_COLUMNS

    try:
        mask = rows.eval(train_where)
    except Exception as exc:  # noqa: BLE001 - pandas raises many kinds for a bad expression
        raise ToolwatchError(
            f"train_where {train_where!r} is not a condition on the columns "
            f"{', '.join(META_COLUMNS)} ({type(exc).__name__}: {exc}); write e.g. 'layer <= 2'"
        ) from exc
    mask = np.asarray(mask)
    if mask.dtype != bool or mask.shape != (len(rows),):
        raise ToolwatchError(f"train_where {train_where!r} does not give one true/false per "
                             "segment; write a comparison such as 'layer <= 2'")
    return mask


def training_problem(plan: ToolPlan, train_where: str, need: int, chart: str | None = None,
                     note: str = "components + window") -> str | None:
    """Why a tool cannot be trained (one line), or None when it can."""
    if not plan.n_train and not plan.n_monitor:
        first = f" ({plan.unreadable[0]})" if plan.unreadable else ""
        return (f"tool {plan.tool} has no snapshot to extract{first}; fix its recordings or "
                "leave it out of the manifest")
    have = ", ".join(map(str, plan.layers)) or "none"
    if not plan.n_train:
        return (f"train_where {train_where!r} selects no segment of tool {plan.tool}, whose "
                f"layers are {have}; choose layers that exist")
    if not plan.n_monitor:
        return (f"train_where {train_where!r} selects every segment of tool {plan.tool}; "
                "leave later layers for monitoring")
    if plan.n_train < need:
        which = f"the {chart} chart needs" if chart else "the charts need"
        return (f"tool {plan.tool} has {plan.n_train} training segments, {which} at least "
                f"{need} ({note}); train on more layers or rounds, or use a shorter window")
    return None


def check_tools(
    manifest: pd.DataFrame,
    train_where: str,
    charts: Mapping[str, Mapping[str, Any]],
    extractors: Mapping[str, Any],
    *,
    length: float,
    every: float,
    channels: Sequence[str] | None = None,
    fs: float | None = None,
    strict: bool = False,
) -> list[Skipped]:
    """The tools that cannot be trained, with the reason, before any extraction.

    Parameters
    ----------
    manifest : DataFrame
        As returned by :func:`read_manifest`.
    train_where : str
        The study's training condition.
    charts : mapping
        The charts to run (``{"features": set, ...Monitor parameters}``).
    extractors : mapping
        Feature set -> extractor (its ``names`` give the size of a chart without PCA).
    length, every, channels, fs
        The snapshots, as the extraction cuts them.
    strict : bool
        Raise on the first tool that cannot be trained instead of skipping it.

    Returns
    -------
    list of Skipped
        One per tool to leave out (``chart`` None: every chart of the tool).

    Raises
    ------
    DataError
        ``strict`` and a tool cannot be trained, or no tool can be trained.
    ToolwatchError
        ``train_where`` is not a condition on the metadata columns.
    """
    plans = plan_tools(manifest, train_where, length=length, every=every, channels=channels,
                       fs=fs)
    sizes = {name: _n_features(extractors.get(spec["features"])) for name, spec in charts.items()}
    needs = {name: min_training_points(spec, sizes[name]) for name, spec in charts.items()}
    skipped: list[Skipped] = []
    whole: list[Skipped] = []
    for tool, plan in plans.items():
        base = training_problem(plan, train_where, 0)
        per_chart = {name: training_problem(plan, train_where, need,
                                            str(charts[name].get("label", name)),
                                            need_note(charts[name], sizes[name]))
                     for name, need in needs.items()}
        failed = {name: why for name, why in per_chart.items() if why is not None}
        if base is None and not failed:
            continue
        if base is None and len(failed) < len(needs):
            for name, why in failed.items():
                if strict:
                    raise DataError(f"{why} (--strict: stopping; without it the chart is "
                                    "skipped for this tool)")
                logger.warning("skipping the %s chart of tool %s: %s", name, tool, why)
                skipped.append(Skipped(tool, str(why), name))
            continue
        reason = base if base is not None else per_chart[min(needs, key=lambda k: needs[k])]
        assert reason is not None
        if strict:
            raise DataError(f"{reason} (--strict: stopping; without it the tool is skipped)")
        logger.warning("skipping tool %s: %s", tool, reason)
        whole.append(Skipped(tool, reason))
    if whole and len(whole) == len(plans):
        more = f" (and a problem for {len(whole) - 1} more tool(s))" if len(whole) > 1 else ""
        raise DataError(f"no tool can be trained: {whole[0].reason}{more}")
    return whole + skipped
