"""The wear estimate in the service: scored beside the chart, stored with the segment.

A monitor file may carry a wear estimate (``toolwatch wear-train ... --monitor``, the
monitor file's ``wear_estimate`` slot, :class:`toolwatch.monitor._wear.WearEstimator`).
A life monitored with such a file gets, for every scored segment, the VB estimate, its
prediction interval and the alarm rule's run on "lower bound >= limit"
(:meth:`WearEstimator.update`, the arithmetic of :meth:`WearEstimator.score` one segment
at a time). The values go into ``wear_estimates`` in the segment's own transaction, the
alarm onsets into ``wear_alarms``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy import Connection, insert, select

from toolwatch._errors import ToolwatchError
from toolwatch.service._storage import segments, wear_alarms, wear_estimates

if TYPE_CHECKING:
    from toolwatch.monitor._wear import WearEstimator, WearPoint

#: Where an operation's monitor settings keep the wear estimate of the tools taught in.
WEAR_KEY = "wear_estimate"

#: The answer's wear fields when a life has no wear estimate.
NO_WEAR: dict[str, Any] = {"wear_um": None, "wear_lower_um": None, "wear_upper_um": None,
                           "wear_run": None, "wear_alarm": None}


def wear_model(monitor: Any) -> WearEstimator | None:
    """The wear estimate in a monitor's ``wear_estimate_`` slot, or None.

    Raises
    ------
    ToolwatchError
        The slot is not a wear estimate, or it was trained on another feature count.
    """
    doc = getattr(monitor, "wear_estimate_", None)
    if doc is None:
        return None
    from toolwatch.monitor._wear import WearEstimator

    est = WearEstimator.from_dict(doc)
    if est.n_features_in_ != monitor.n_features_in_:
        raise ToolwatchError(f"the monitor file's wear estimate was trained on "
                             f"{est.n_features_in_} features but the monitor on "
                             f"{monitor.n_features_in_}; train both on the same feature table")
    return est


def check_wear_features(doc: Any, names: list[str]) -> None:
    """Refuse an operation's wear estimate that is not one, or not of its extractor's
    features (by name, in order)."""
    from toolwatch.monitor._wear import WearEstimator

    est = WearEstimator.from_dict(doc)
    if list(est.feature_names_in_) != names:
        raise ToolwatchError(f"the wear estimate was trained on {est.n_features_in_} features "
                             f"({', '.join(est.feature_names_in_[:3])}, ...) but the "
                             f"operation's extractor gives {len(names)} "
                             f"({', '.join(names[:3])}, ...); train it on a table of this "
                             "extractor's features")


def _bound(v: float) -> float | None:
    return v if math.isfinite(v) else None


def previous_run(conn: Connection, life_id: int, seq: int) -> int:
    """The wear alarm's run count left by segment ``seq - 1`` of the life (0 if none)."""
    run = conn.execute(select(wear_estimates.c.run).join(
        segments, segments.c.id == wear_estimates.c.segment_row).where(
        segments.c.life_id == life_id, segments.c.seq == seq - 1)).scalar()
    return int(run or 0)


def score_wear(conn: Connection, est: WearEstimator, life_id: int, seq: int,
               x: np.ndarray) -> tuple[WearPoint, bool]:
    """The segment's wear point and whether it is an alarm onset."""
    prev = previous_run(conn, life_id, seq)
    point = est.update(x, prev)
    return point, point.alarm and prev < int(est.run_length)


def wear_values(point: WearPoint) -> dict[str, Any]:
    """The answer's wear fields: estimate, bounds (None where unbounded), run, alarm."""
    return {"wear_um": point.estimate, "wear_lower_um": _bound(point.lower),
            "wear_upper_um": _bound(point.upper), "wear_run": point.run,
            "wear_alarm": point.alarm}


def store_wear(conn: Connection, machine_id: int, life_id: int, segment_row: int,
               seg_time: float, point: WearPoint, onset: bool, limit: float) -> None:
    """Write the segment's wear estimate and, at an onset, the wear alarm."""
    conn.execute(insert(wear_estimates).values(
        life_id=life_id, segment_row=segment_row, estimate=point.estimate,
        lower=_bound(point.lower), upper=_bound(point.upper), above=point.above,
        run=point.run, alarm=point.alarm))
    if onset:
        conn.execute(insert(wear_alarms).values(
            machine_id=machine_id, life_id=life_id, segment_row=segment_row, time=seg_time,
            estimate=point.estimate, lower=point.lower, limit=float(limit), run=point.run))


def stored_wear(row: Any) -> dict[str, Any]:
    """The wear fields of a stored segment row joined with ``wear_estimates`` (labels
    ``wear_um``, ``wear_lower_um``, ``wear_upper_um``, ``wear_run``, ``wear_alarm``)."""
    if row.wear_um is None:
        return dict(NO_WEAR)
    return {"wear_um": float(row.wear_um), "wear_lower_um": row.wear_lower_um,
            "wear_upper_um": row.wear_upper_um, "wear_run": int(row.wear_run),
            "wear_alarm": bool(row.wear_alarm)}


def wear_columns() -> list[Any]:
    """``wear_estimates`` columns under the answer's names, for a join on segments."""
    w = wear_estimates.c
    return [w.estimate.label("wear_um"), w.lower.label("wear_lower_um"),
            w.upper.label("wear_upper_um"), w.run.label("wear_run"),
            w.alarm.label("wear_alarm")]
