"""Alarm handling: acknowledgements, each tool's state, the alarm record and the alarm log.

An operator acknowledges an alarm onset (of the chart or of the wear estimate) with who,
when and a reason (:data:`REASONS`). An acknowledged alarm stops flashing on the
dashboard, and a ``"false_alarm"`` acknowledgement is counted in the life's *alarm
record*: the false alarms observed over the in-control segments it monitored, beside the
in-control ARL the monitor reported when it was fitted.

Each life has a state (:data:`STATES`), shown per tool (its newest life) on the dashboard:

``learning``
    Teach-in: the life's features are collected (phase ``learning``) or its monitor is
    being fitted (``training``).
``ok``
    Monitored; the last point is under the limit and no alarm is unacknowledged.
``warning``
    Monitored; the last point is above the limit (the run rule has started counting:
    ``1 <= run < run_length``) or the wear estimate's lower bound is at or above the wear
    limit, but no alarm has been raised for it yet.
``alarm``
    An alarm onset of this life is not acknowledged. It is latched: it stays after T²
    went back under the limit, until an operator acknowledges it.
``acknowledged``
    Every onset is acknowledged and the chart (or the wear estimate) is still in alarm.
    When the run ends the state goes back to ``warning`` / ``ok``; a new onset is an
    ``alarm`` again.
``failed``
    The teach-in fit failed (the error is shown); posts are refused until a tool change
    starts a new life.
``retired``
    The life ended at a tool change and no new life was started (no teach-in configured
    and no trained monitor to reuse).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import Any

from scipy.stats import chi2
from sqlalchemy import Connection, and_, func, insert, select

from toolwatch._errors import ToolwatchError
from toolwatch.service._queries import EngineQueries, feature_set, row_id
from toolwatch.service._results import Conflict, NotFound
from toolwatch.service._storage import (
    alarm_acks,
    alarms,
    life_failures,
    lives,
    machines,
    segments,
    wear_alarms,
    wear_estimates,
)

#: Reasons an operator gives when acknowledging an alarm.
REASONS = ("worn", "broken", "false_alarm", "other")
#: Reasons that say the tool really was out of control (end the in-control exposure).
TRUE_REASONS = ("worn", "broken")
#: The states of a life, see the module docstring.
STATES = ("learning", "ok", "warning", "alarm", "acknowledged", "failed", "retired")
#: Alarm kinds: the chart's onsets (``alarms``) and the wear estimate's (``wear_alarms``).
KINDS = ("chart", "wear")

_NOTE_MAX = 500

logger = logging.getLogger(__name__)


def life_state(phase: str, last: Any, unacknowledged: int) -> str:
    """The state of a life from its phase, its last segment and its open alarms.

    Parameters
    ----------
    phase : str
        The life's phase (``learning``, ``training``, ``monitoring``, ``failed``,
        ``retired``).
    last : row or None
        The life's last segment with ``above``, ``alarm``, ``wear_run`` and
        ``wear_alarm`` (None before the first one).
    unacknowledged : int
        Alarm onsets of the life (chart and wear) without an acknowledgement.
    """
    if phase in ("failed", "retired"):
        return phase
    if phase in ("learning", "training"):
        return "learning"
    if unacknowledged:
        return "alarm"
    if last is None:
        return "ok"
    if last.alarm or last.wear_alarm:
        return "acknowledged"
    if last.above or (last.wear_run or 0) > 0:
        return "warning"
    return "ok"


def _check_text(value: Any, what: str, limit: int, required: bool) -> str | None:
    """A free-text field: stripped, 1-``limit`` printable characters; None if optional
    and empty."""
    if value is None or (isinstance(value, str) and not value.strip()):
        if not required:
            return None
        raise ToolwatchError(f"{what} is required: give 1-{limit} printable characters")
    if not isinstance(value, str) or len(value) > limit or not value.isprintable():
        raise ToolwatchError(f"{what} must be 1-{limit} printable characters, got "
                             f"{value!r:.60}")
    return value.strip()


class AlarmHandling(EngineQueries):
    """Acknowledgements, states, the alarm record and the alarm log (mixed into the
    :class:`~toolwatch.service.MonitoringEngine`)."""

    listeners: list[Callable[[dict[str, Any]], None]]

    def _emit(self, event: dict[str, Any]) -> None:
        """Give ``event`` to every listener (webhook, MQTT, OPC UA, ...)."""
        for listener in list(self.listeners):
            try:
                listener(event)
            except Exception:  # a failing output must not fail the segment it reports
                logger.exception("event listener %r failed", listener)

    def acknowledge(
        self,
        machine: str,
        alarm_id: int,
        reason: str,
        by: str,
        note: str | None = None,
        kind: str = "chart",
        at: float | None = None,
    ) -> dict[str, Any]:
        """Acknowledge alarm onset ``alarm_id`` of ``machine``; return the acknowledgement.

        Parameters
        ----------
        alarm_id : int
            The ``id`` of the onset in ``GET /api/v1/alarms`` (of ``kind``).
        reason : {"worn", "broken", "false_alarm", "other"}
            What the operator found. ``"false_alarm"`` counts in the alarm record.
        by : str
            Who acknowledges (1-128 printable characters).
        note : str, optional
            Free text (up to 500 characters).
        kind : {"chart", "wear"}
            Whose onset: the chart's or the wear estimate's.
        at : float, optional
            When (s since the epoch; default now).

        Raises
        ------
        NotFound
            Unknown machine, or no such alarm of the machine.
        Conflict
            The alarm was acknowledged before.
        ToolwatchError
            An unknown reason or kind, an empty ``by``.
        """
        if reason not in REASONS:
            raise ToolwatchError(f"reason must be one of {', '.join(REASONS)}, got {reason!r:.40}")
        if kind not in KINDS:
            raise ToolwatchError(f"kind must be 'chart' or 'wear', got {kind!r:.40}")
        who = _check_text(by, "by (who acknowledges)", 128, required=True)
        text = _check_text(note, "note", _NOTE_MAX, required=False)
        when = time.time() if at is None else float(at)
        if not math.isfinite(when):
            raise ToolwatchError(f"time must be a finite number of seconds, got {at}")
        table = alarms if kind == "chart" else wear_alarms
        row_id(alarm_id, f"{kind} alarm")
        with self.storage.write(machine) as (conn, machine_id):
            mid = self._known(machine, machine_id)
            row = conn.execute(select(table.c.id, table.c.life_id, lives.c.tool,
                                      lives.c.operation)
                               .join(lives, lives.c.id == table.c.life_id)
                               .where(table.c.id == alarm_id, table.c.machine_id == mid)).first()
            if row is None:
                raise NotFound(f"machine {machine!r} has no {kind} alarm {alarm_id}; the "
                               f"alarm ids are in GET /api/v1/alarms?machine={machine}")
            before = conn.execute(select(alarm_acks).where(
                alarm_acks.c.kind == kind, alarm_acks.c.alarm_id == alarm_id)).first()
            if before is not None:
                raise Conflict(f"{kind} alarm {alarm_id} was acknowledged already by "
                               f"{before.operator!r} ({before.reason}) at "
                               f"{time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(before.time))}"
                               " UTC")
            conn.execute(insert(alarm_acks).values(
                machine_id=mid, life_id=row.life_id, kind=kind, alarm_id=alarm_id,
                reason=reason, operator=who, note=text, time=when))
        ack = {"machine": machine, "tool": row.tool, "operation": row.operation,
               "life": int(row.life_id), "kind": kind, "alarm": int(alarm_id),
               "reason": reason, "by": who, "note": text, "time": when}
        self._emit({"type": "ack", **ack})
        return ack

    # ------------------------------------------------------------------ states
    def _life_status(self, conn: Connection, life: Any) -> dict[str, Any]:
        """State, error, last point and open alarms of one life (a ``lives`` row)."""
        last = conn.execute(select(
            segments.c.seq, segments.c.time, segments.c.statistic, segments.c.limit,
            segments.c.above, segments.c.run, segments.c.alarm,
            wear_estimates.c.estimate.label("wear_um"), wear_estimates.c.run.label("wear_run"),
            wear_estimates.c.alarm.label("wear_alarm"),
        ).outerjoin(wear_estimates, wear_estimates.c.segment_row == segments.c.id).where(
            segments.c.life_id == life.id).order_by(segments.c.seq.desc()).limit(1)).first()
        open_alarms = sum(self._open_count(conn, life.id, kind) for kind in KINDS)
        error = None
        if life.phase == "failed":
            error = conn.execute(select(life_failures.c.error).where(
                life_failures.c.life_id == life.id)).scalar()
        run_length = None
        if life.model is not None:
            run_length = int(self._monitor(life).run_length)
        return {
            "state": life_state(life.phase, last, open_alarms),
            "error": error, "open_alarms": open_alarms, "run_length": run_length,
            "feature_set": feature_set(life.extractor),
            "last": None if last is None else dict(last._mapping),
        }

    @staticmethod
    def _open_count(conn: Connection, life_id: int, kind: str) -> int:
        table = alarms if kind == "chart" else wear_alarms
        return int(conn.execute(select(func.count()).select_from(table).outerjoin(
            alarm_acks, and_(alarm_acks.c.kind == kind, alarm_acks.c.alarm_id == table.c.id),
        ).where(table.c.life_id == life_id, alarm_acks.c.id.is_(None))).scalar_one())

    def tool_states(self, machine: str | None = None) -> list[dict[str, Any]]:
        """One entry per machine and tool: its newest life's state (see :data:`STATES`)."""
        query = select(lives, machines.c.name.label("machine")).join(
            machines, machines.c.id == lives.c.machine_id)
        if machine is not None:
            query = query.where(machines.c.name == machine)
        out = []
        with self.storage.read() as conn:
            seen: set[tuple[str, str]] = set()
            for life in conn.execute(query.order_by(machines.c.name, lives.c.id.desc())):
                if (life.machine, life.tool) in seen:
                    continue
                seen.add((life.machine, life.tool))
                out.append({"machine": life.machine, "tool": life.tool,
                            "operation": life.operation, "life": int(life.id),
                            "phase": life.phase, "n_segments": life.n_segments,
                            **self._life_status(conn, life)})
        return sorted(out, key=lambda t: (t["machine"], t["tool"]))

    # ------------------------------------------------------------------ alarm record
    def _life_record(self, conn: Connection, life: Any) -> dict[str, Any]:
        """False alarms over the life's in-control monitored segments, and the reported ARL0.

        The in-control exposure is the monitored segments before the first onset
        acknowledged as ``worn`` or ``broken`` (all of them without one); the false alarms
        are the onsets acknowledged ``false_alarm`` in it. ``observed_arl0`` = exposure /
        false alarms, with the exact 95 % interval of a Poisson count inverted
        (null without a false alarm: then only ``exposure`` segments passed without one).
        """
        seqs = conn.execute(select(segments.c.seq, alarm_acks.c.reason).select_from(alarms)
                            .join(segments, segments.c.id == alarms.c.segment_row)
                            .outerjoin(alarm_acks, and_(alarm_acks.c.kind == "chart",
                                                        alarm_acks.c.alarm_id == alarms.c.id))
                            .where(alarms.c.life_id == life.id)).all()
        true_at = [s for s, reason in seqs if reason in TRUE_REASONS]
        cutoff = min(true_at) if true_at else None
        query = select(func.count()).select_from(segments).where(
            segments.c.life_id == life.id, segments.c.phase == "monitoring")
        if cutoff is not None:
            query = query.where(segments.c.seq < cutoff)
        exposure = int(conn.execute(query).scalar_one())
        false = sum(1 for s, reason in seqs if reason == "false_alarm"
                    and (cutoff is None or s < cutoff))
        reported = None
        if life.model is not None:
            mon = self._monitor(life)
            reported = {"plugin": _finite(mon.arl0_plugin_), "q10": _finite(mon.arl0_q10_)}
        return {"life": int(life.id), "tool": life.tool, "operation": life.operation,
                "alarms": len(seqs), "acknowledged": sum(r is not None for _, r in seqs),
                "true_alarms": len(true_at), "false_alarms": false,
                "in_control_segments": exposure, **observed_arl0(exposure, false),
                "reported_arl0": reported}

    def alarm_record(self, machine: str, operation: str | None = None) -> dict[str, Any]:
        """The alarm record of every life of ``machine`` (or of one operation), pooled.

        See :meth:`_life_record`; the pooled figures add the exposures and false alarms of the
        lives, each with its own monitor.
        """
        with self.storage.read() as conn:
            mid = self._known(machine, self._machine_id(conn, machine))
            query = select(lives).where(lives.c.machine_id == mid)
            if operation is not None:
                query = query.where(lives.c.operation == operation)
            records = [self._life_record(conn, life)
                       for life in conn.execute(query.order_by(lives.c.id))]
        exposure = sum(r["in_control_segments"] for r in records)
        false = sum(r["false_alarms"] for r in records)
        return {"machine": machine, "operation": operation, "lives": records,
                "pooled": {"in_control_segments": exposure, "false_alarms": false,
                           **observed_arl0(exposure, false)}}

    # ------------------------------------------------------------------ alarm log
    def alarm_log(self, machine: str, tool: str, life: int | None = None) -> dict[str, Any]:
        """Every alarm onset (chart and wear) of one life of ``tool`` (default: its newest)
        with its acknowledgement, oldest first."""
        with self.storage.read() as conn:
            row = self._life_row(conn, machine, tool, None, life)
            out = []
            for kind, table in (("chart", alarms), ("wear", wear_alarms)):
                value = table.c.statistic if kind == "chart" else table.c.estimate
                for r in conn.execute(select(
                        table.c.id, segments.c.segment_id, segments.c.seq, table.c.time,
                        value.label("value"), table.c.limit, table.c.run,
                        alarm_acks.c.reason, alarm_acks.c.operator, alarm_acks.c.note,
                        alarm_acks.c.time.label("ack_time"))
                        .join(segments, segments.c.id == table.c.segment_row)
                        .outerjoin(alarm_acks, and_(alarm_acks.c.kind == kind,
                                                    alarm_acks.c.alarm_id == table.c.id))
                        .where(table.c.life_id == row.id)):
                    out.append({"kind": kind, **r._mapping})
        out.sort(key=lambda a: (a["seq"], a["kind"]))
        return {"machine": machine, "tool": tool, "operation": row.operation,
                "life": int(row.id), "alarms": out}


def observed_arl0(exposure: int, false_alarms: int) -> dict[str, float | None]:
    """ARL0 observed: ``exposure / false_alarms`` with its exact 95 % Poisson interval.

    The interval inverts the exact (Garwood) interval of the false-alarm count ``k`` over
    ``n`` segments: the rate lies in ``[chi2(0.025; 2k) / 2n, chi2(0.975; 2k + 2) / 2n]``,
    the ARL0 in the reciprocals. Null without a false alarm (the upper end is unbounded,
    the lower ``n / 3.69``, reported as ``observed_arl0_lower``).
    """
    if exposure <= 0:
        return {"observed_arl0": None, "observed_arl0_lower": None,
                "observed_arl0_upper": None}
    lower = 2.0 * exposure / float(chi2.ppf(0.975, 2 * false_alarms + 2))
    if false_alarms == 0:
        return {"observed_arl0": None, "observed_arl0_lower": lower,
                "observed_arl0_upper": None}
    upper = 2.0 * exposure / float(chi2.ppf(0.025, 2 * false_alarms))
    return {"observed_arl0": exposure / false_alarms, "observed_arl0_lower": lower,
            "observed_arl0_upper": upper}


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None
