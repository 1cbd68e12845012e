"""The demo: simulate the paper's experiment (cached), run the study, say what happened."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import ToolwatchError
from toolwatch.parallel import Executor
from toolwatch.study._run import StudyResult, run_study
from toolwatch.study._spawn import pool_errors, refuse_in_spawned_import
from toolwatch.study._table import PAPER_TABLE_II, paper_tool

logger = logging.getLogger(__name__)

#: Full scale is the paper's experiment; quick is a smaller run for tests and a first look.
DEMO_SCALES: dict[str, dict[str, int]] = {
    "full": {"tools": 3, "layers": 6, "rounds": 6, "snapshots": 30},
    "quick": {"tools": 2, "layers": 6, "rounds": 6, "snapshots": 6},
}

#: Snapshot length of the simulator's quick mode (its ``quick=True``), in seconds.
QUICK_SNAPSHOT_S = 0.25


def disk_usage(path: str | Path) -> int:
    """Bytes of all files under ``path`` (0 when it does not exist)."""
    p = Path(path)
    if p.is_file():
        return p.stat().st_size
    return sum(f.stat().st_size for f in p.rglob("*") if f.is_file()) if p.is_dir() else 0


def run_demo(
    out_dir: str | Path = "toolwatch-out",
    quick: bool = False,
    *,
    cache_dir: str | Path = "cache",
    tools: int | None = None,
    n_workers: int = 2,
    progress: Callable[[str, int, int], None] | None = None,
    constant_wear_um: float | None = None,
    freeze_wear_after: int | None = None,
    with_pool: Callable[[StudyResult, Executor], None] | None = None,
    **study_options: Any,
) -> StudyResult:
    """Simulate the paper's run-to-failure experiment and run the study on it.

    Parameters
    ----------
    out_dir : str or Path
        Where the study's results go (feature tables, charts, Table II, ``study.json``).
    quick : bool
        A smaller run (:data:`DEMO_SCALES` ``"quick"``: 2 tools, 6 snapshots of 0.25 s
        per round cut) instead of the paper's 3 tools x 36 round cuts x 30 1-s snapshots.
    cache_dir : str or Path
        The simulator's cache; a configuration simulated before is not simulated again.
    tools : int, optional
        Number of tools to simulate instead of the scale's (3 full, 2 quick).
    n_workers : int
        Worker processes for the simulation and the feature extraction.
    progress : callable, optional
        ``progress(stage, done, total)``.
    constant_wear_um : float, optional
        The null experiment: VB (µm) held for the whole life, training layers included,
        every nuisance and drift going on (the simulator's ``wear_constant_um``).
    freeze_wear_after : int, optional
        The counterfactual: the wear grows up to the end of this layer (1 … 6) and then
        stays (the simulator's ``wear_freeze_after_layer``).
        Either option simulates into a subfolder of ``cache_dir``
        (``constant-wear-<VB>um``, ``freeze-after-L<layer>``) so that the default
        experiment's cached files are kept.
    with_pool : callable, optional
        ``with_pool(result, executor)``: more work on the same warm workers after the
        study, before they stop (``toolwatch demo`` draws the report's figures there);
        its CPU time counts in the timings.
    **study_options
        Passed to :func:`run_study`.

    Returns
    -------
    StudyResult
        With ``timings["simulate"]``, the CPU seconds of the run (``timings["CPU, main
        process"]`` and ``timings["CPU, worker processes"]``, user + system) and
        ``config["disk_bytes"]`` (cache and outputs).
    """
    from toolwatch.parallel import get_executor
    from toolwatch.simulate import simulate_experiment

    refuse_in_spawned_import("run_demo")
    scale = dict(DEMO_SCALES["quick" if quick else "full"])
    if tools is not None:
        scale["tools"] = tools
    cache = Path(cache_dir) / wear_variant(constant_wear_um, freeze_wear_after,
                                           scale["layers"])
    cpu0 = _cpu_seconds()
    with get_executor("processes", n_workers=n_workers) as executor:
        t0 = time.perf_counter()
        n_rounds = scale["tools"] * scale["layers"] * scale["rounds"]
        done = [0]

        def _simulated(n: int) -> None:
            done[0] += n
            if progress is not None:
                progress("simulate", done[0], n_rounds)

        if progress is not None:
            progress("simulate", 0, n_rounds)
        with pool_errors("run_demo"):
            manifest = simulate_experiment(
                cache, tools=scale["tools"], layers=scale["layers"], rounds=scale["rounds"],
                snapshots=scale["snapshots"], quick=quick, executor=executor,
                progress=_simulated, constant_wear_um=constant_wear_um,
                freeze_wear_after=freeze_wear_after)
        simulate_s = time.perf_counter() - t0
        # the simulator writes the snapshots back to back: cut them where they join
        length = QUICK_SNAPSHOT_S if quick else 1.0
        options = {"length": length, "every": length, **study_options}
        result = run_study(manifest, out_dir, executor=executor, progress=progress,
                           **options)
        if with_pool is not None:
            with pool_errors("run_demo"):
                with_pool(result, executor)
    # the pool is closed: its workers' CPU time now counts among this process's children
    cpu1 = _cpu_seconds()
    result.timings = {"simulate": simulate_s, **result.timings,
                      "CPU, main process": cpu1[0] - cpu0[0],
                      "CPU, worker processes": cpu1[1] - cpu0[1]}
    result.config["demo"] = {"quick": quick, **scale, "cache_dir": str(cache),
                             "constant_wear_um": constant_wear_um,
                             "freeze_wear_after": freeze_wear_after}
    result.config["disk_bytes"] = {"cache": disk_usage(cache), "outputs": disk_usage(out_dir)}
    from toolwatch.study._run import save_study

    save_study(result, out_dir, tables=False)
    return result


def wear_variant(constant_wear_um: float | None, freeze_wear_after: int | None,
                 layers: int = 6) -> str:
    """Cache subfolder of a wear variant ("" for the wear path itself), inputs checked.

    Raises
    ------
    ToolwatchError
        A negative or non-finite constant wear, a freeze layer outside 1 … ``layers``, or
        both options at once.
    """
    if constant_wear_um is not None and freeze_wear_after is not None:
        raise ToolwatchError("give either a constant wear or a freeze layer, not both")
    if constant_wear_um is not None:
        vb = constant_wear_um
        if isinstance(vb, bool) or not isinstance(vb, int | float) or not math.isfinite(vb) \
                or vb < 0:
            raise ToolwatchError(f"constant wear must be a finite VB >= 0 µm, got {vb!r}; "
                                 "e.g. 100 for a new tool after break-in")
        return f"constant-wear-{float(vb):g}um"
    if freeze_wear_after is not None:
        layer = freeze_wear_after
        if isinstance(layer, bool) or not isinstance(layer, int) or not 1 <= layer <= layers:
            raise ToolwatchError(f"freeze layer must be a layer of the experiment, 1..{layers}, "
                                 f"got {layer!r}")
        return f"freeze-after-L{layer}"
    return ""


def _cpu_seconds() -> tuple[float, float]:
    """User + system CPU seconds of this process and of its finished child processes."""
    import resource

    me = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, children.ru_utime + children.ru_stime


def _ordinal(label: str, rounds_per_layer: int = 6) -> int:
    layer, round_ = label.removeprefix("L").split("-R")
    return (int(layer) - 1) * rounds_per_layer + int(round_) - 1


def _when(rounds_after: float) -> str:
    n = int(abs(rounds_after))
    if n == 0:
        return "in the round cut where VB reached the threshold"
    unit = "round cut" if n == 1 else "round cuts"
    side = "early, before" if rounds_after < 0 else "late, after"
    return f"{n} {unit} {side} VB reached the threshold"


def _rank(rounds_after: float) -> tuple[float, int]:
    """Sort key of an alarm: nearer the crossing first; at the same distance an early (or
    on-time) alarm before a late one, which let the worn tool cut on."""
    return abs(rounds_after), int(rounds_after > 0)


def summarize(result: StudyResult, *, compare_paper: bool = False) -> list[str]:
    """Sentences saying what the method did on this data, computed from the results.

    Per tool: when the NOFRF and the signal-feature charts alarmed relative to the round
    cut where the measured flank wear reached the threshold, whether an alarm came in the
    first monitored round cut, which feature set came closer, and (``compare_paper``) how
    that compares with the paper's Table II. Then the no-window chart (Fig. 7), the
    better-calibrated charts, the extractors' warnings (one line per feature set and
    category, with the number of segments) and the gaps met.
    """
    alarms = result.alarms
    threshold = float(result.config.get("wear_threshold_um", 300.0))
    lines: list[str] = []
    closer = {"nofrf": 0, "stats": 0, "tie": 0}
    for tool in result.tools:
        per = alarms[alarms["tool"].astype(str) == str(tool)].set_index("chart")
        if "nofrf" not in per.index or "stats" not in per.index:
            continue
        vb = per.loc["nofrf", "vb_round"]
        parts = [f"{tool}: VB reached {threshold:g} µm at {vb}." if vb.startswith("L")
                 else f"{tool}: VB {vb} ({threshold:g} µm)."]
        dist: dict[str, tuple[float, int] | None] = {}
        signed: dict[str, float] = {}
        for chart, name in (("nofrf", "NOFRF"), ("stats", "signal-feature")):
            a = per.loc[chart]
            if not isinstance(a["alarm_round"], str) or not a["alarm_round"]:
                parts.append(f"The {name} chart never alarmed.")
                dist[chart] = (np.inf, 1)
                continue
            wear = ("wear not measured there" if pd.isna(a["alarm_wear_um"])
                    else f"VB {a['alarm_wear_um']:.1f} µm")
            where = f"The {name} chart alarmed at {a['alarm_round']} ({wear})"
            if not pd.isna(a["rounds_after_vb"]):
                where += f", {_when(a['rounds_after_vb'])}"
                signed[chart] = float(a["rounds_after_vb"])
                dist[chart] = _rank(signed[chart])
            else:
                dist[chart] = None
            if a["alarm_round"] == a["first_monitor_round"]:
                where += ", in the very first monitored round cut"
            parts.append(where + ".")
        paper = paper_tool(tool) if compare_paper else None
        if paper is not None:
            p_vb, p_nofrf, _, p_stats, _ = PAPER_TABLE_II[paper]
            for chart, name, paper_round in (("nofrf", "NOFRF", p_nofrf),
                                             ("stats", "signal-feature", p_stats)):
                ours = per.loc[chart, "alarm_round"]
                if isinstance(ours, str) and ours:
                    shift = _ordinal(ours) - _ordinal(paper_round)
                    rel = ("the same round cut as" if shift == 0 else
                           f"{abs(shift)} round cut(s) {'later' if shift > 0 else 'earlier'} "
                           "than")
                    parts.append(f"This {name} alarm is {rel} the paper's for {paper} "
                                 f"({paper_round}).")
                else:
                    parts.append(f"The paper's {name} chart alarmed at {paper_round} for "
                                 f"{paper}.")
            ours_vb = per.loc["nofrf", "vb_round"]
            if ours_vb.startswith("L") and ours_vb != p_vb:
                parts.append(f"(The paper's {paper} reached 300 µm at {p_vb}.)")
        d_n, d_s = dist["nofrf"], dist["stats"]
        if d_n is not None and d_s is not None:
            same = d_n[0] == d_s[0] and np.isfinite(d_n[0])
            if d_n < d_s:
                closer["nofrf"] += 1
                parts.append(
                    "Both alarms came as far from the wear threshold, the NOFRF one early "
                    "and the signal-feature one late: the NOFRF alarm is the better one, as "
                    "in the paper." if same else
                    "The NOFRF alarm came closer to the wear threshold, as in the paper.")
            elif d_n > d_s:
                closer["stats"] += 1
                parts.append(
                    "Both alarms came as far from the wear threshold, the signal-feature one "
                    "early and the NOFRF one late: here the NOFRF features did worse, unlike "
                    "the paper." if same else
                    "Here the NOFRF features did worse than the signal features: their "
                    "alarm came further from the wear threshold, unlike the paper.")
            else:
                closer["tie"] += 1
                parts.append("Both alarms came equally far from the wear threshold, on the "
                             "same side of it.")
        lines.append(" ".join(parts))
    n = sum(closer.values())
    if n:
        lines.append(f"Overall the NOFRF alarm was closer to the wear threshold for "
                     f"{closer['nofrf']} of {n} tools, the signal-feature alarm for "
                     f"{closer['stats']}, tied for {closer['tie']} (paper: NOFRF closer for "
                     "all 3).")
    lines.extend(_mean_lead(alarms, compare_paper))
    lines.extend(_alternatives(alarms))
    for s in result.skipped:
        what = f"The {s.chart} chart of tool {s.tool}" if s.chart else f"Tool {s.tool}"
        lines.append(f"{what} was skipped: {s.reason}.")
    notes = result.notes
    if notes:
        n_charts = len({n.split(" chart:")[0] for n in notes})
        lines.append(f"The monitor warned about its calibration on {n_charts} of "
                     f"{len(result.charts)} charts (e.g. {notes[0].split(' chart: ', 1)[-1]}); "
                     "their limits and alarm times are less certain than alpha suggests.")
    for line in result.warnings:
        lines.append(f"Extraction warning, {line}.")
    if result.gaps:
        lines.append(f"{len(result.gaps)} data problem(s) were worked around; see the "
                     "report's gap list.")
    return lines


def paper_lead() -> dict[str, float]:
    """Mean round cuts from each of the paper's alarms to its 300 µm crossing (Table II)."""
    nofrf = [_ordinal(vb) - _ordinal(n) for vb, n, _, _, _ in PAPER_TABLE_II.values()]
    stats = [_ordinal(vb) - _ordinal(s) for vb, _, _, s, _ in PAPER_TABLE_II.values()]
    return {"nofrf": float(np.mean(nofrf)), "stats": float(np.mean(stats))}


def _mean_lead(alarms: pd.DataFrame, compare_paper: bool) -> list[str]:
    """How early or late the alarms came, early and late ones counted apart, and (demo)
    against the paper's (whose alarms all came early)."""
    lines = []
    paper = paper_lead()
    for chart, name in (("nofrf", "NOFRF"), ("stats", "signal-feature")):
        sel = alarms[alarms["chart"] == chart]
        after = sel["rounds_after_vb"].dropna().astype(float)
        missed = int(sel["alarm_round"].isin(["", None]).sum())
        if after.empty:
            continue
        early, late, on_time = -after[after < 0], after[after > 0], int((after == 0).sum())
        parts = []
        if len(early):
            parts.append(f"{len(early)} early (on average {early.mean():.1f} round cuts "
                         "before VB reached the threshold)")
        if on_time:
            parts.append(f"{on_time} in the round cut where it did")
        if len(late):
            parts.append(f"{len(late)} late (on average {late.mean():.1f} round cuts after)")
        text = f"{name[0].upper()}{name[1:]} alarms: " + ", ".join(parts)
        text += f"; {missed} tool(s) without an alarm" if missed else ""
        if compare_paper:
            mean = float(-after.mean())
            text += f"; in the paper's Table II all came early, {paper[chart]:.1f} before"
            if chart == "nofrf" and mean > paper[chart] + 1:
                text += (": on this data the NOFRF features did worse than the paper "
                         "reports, alarming far earlier than the wear warranted")
            elif chart == "nofrf" and mean < paper[chart] - 1:
                text += (": on this data the NOFRF alarms came later than the paper's"
                         + (", after the wear had passed the threshold" if len(late) else ""))
        lines.append(text + ".")
    return lines


def _alternatives(alarms: pd.DataFrame) -> list[str]:
    lines = []
    for chart in dict.fromkeys(alarms["chart"]):
        if chart in ("nofrf", "stats"):
            continue
        sel = alarms[alarms["chart"] == chart]
        label = sel["label"].iloc[0]
        fired = [f"{r.tool} at {r.alarm_round}" for r in sel.itertuples()
                 if isinstance(r.alarm_round, str) and r.alarm_round]
        arl = sel.dropna(subset=["arl0"])
        arl_txt = ""
        if len(arl):
            low = arl.loc[arl["arl0"].idxmin()]
            arl_txt = (f"; lowest bootstrap in-control ARL0 "
                       f"{'at least ' if low['arl0_censored'] else ''}{low['arl0']:.0f} points")
        lines.append(f"{label}: " + (f"alarmed for {', '.join(fired)}" if fired
                                     else "no alarm for any tool") + arl_txt + ".")
    return lines
