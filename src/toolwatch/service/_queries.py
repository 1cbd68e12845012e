"""The engine's reads: machine overview, a life's chart, features, alarm lists, lookups.

:class:`EngineQueries` is the base of :class:`~toolwatch.service.MonitoringEngine`: the
queries the API serves and the row lookups the scoring transaction uses, all on
``self.storage``.
"""

from __future__ import annotations

import json
import threading
from typing import Any

from sqlalchemy import Connection, and_, func, select, update

from toolwatch._errors import ToolwatchError
from toolwatch.service._results import (
    Conflict,
    NotFound,
    SegmentResult,
    extractor_from,
    monitor_from_text,
    optional_float,
)
from toolwatch.service._storage import (
    Storage,
    alarm_acks,
    alarms,
    lives,
    machines,
    operations,
    segments,
    wear,
    wear_alarms,
    wear_estimates,
)
from toolwatch.service._wear import stored_wear, wear_columns, wear_model

_OVERVIEW_KEYS = ("id", "tool", "operation", "phase", "active", "n_segments", "started",
                  "retired_at")


#: The largest row id (the columns are 32-bit integers on PostgreSQL).
MAX_ID = 2**31 - 1


def row_id(value: int, what: str) -> int:
    """A row id from a request, refused (404) when no row can have it."""
    if not 1 <= value <= MAX_ID:
        raise NotFound(f"there is no {what} {value}; ids are 1 to {MAX_ID}")
    return value


def _ack_columns() -> list[Any]:
    return [alarm_acks.c.reason.label("ack_reason"), alarm_acks.c.operator.label("ack_by"),
            alarm_acks.c.time.label("ack_time"), alarm_acks.c.note.label("ack_note")]


def feature_names(extractor: Any) -> list[str] | None:
    """The feature names of an extractor configuration (None if it cannot be built)."""
    try:
        return list(extractor_from(json.dumps(extractor, sort_keys=True)).names)
    except (ToolwatchError, TypeError, ValueError):
        return None


def feature_set(extractor: Any) -> str:
    """What the dashboard calls a life's features, from its extractor configuration."""
    if not isinstance(extractor, dict):
        return "features"
    kind = extractor.get("kind")
    if kind == "nofrf":
        try:
            ext = extractor_from(json.dumps(extractor, sort_keys=True))
            f1, f2 = (float(v) for v in ext.band)
            what = "log10 |G_n|" if ext.log else "|G_n|"
            return f"NOFRF {what}, orders 1-{int(ext.orders)} on n·[{f1:g}, {f2:g}] Hz"
        except (ToolwatchError, TypeError, ValueError, AttributeError):
            return "NOFRF |G_n|"
    if kind == "signal_stats":
        return f"signal statistics ({extractor.get('channel', 'output')} channel)"
    return str(kind)


class EngineQueries:
    """Queries and row lookups over one database (``storage``), and the trained models
    of each life, parsed once per life and model version."""

    storage: Storage
    _monitors: dict[int, tuple[int, Any]]
    _wear_models: dict[int, tuple[int, Any]]
    _cache_lock: threading.Lock

    def overview(self) -> list[dict[str, Any]]:
        """Every machine with the lives of its tools, newest first, each with its state
        (:data:`toolwatch.service._acks.STATES`; a retired life's is ``"retired"``)."""
        with self.storage.read() as conn:
            rows = conn.execute(select(machines.c.id, machines.c.name)
                                .order_by(machines.c.name)).all()
            out = []
            for mid, name in rows:
                life_rows = conn.execute(select(lives).where(
                    lives.c.machine_id == mid).order_by(lives.c.id.desc())).all()
                entries = []
                for r in life_rows:
                    status = self._life_status(conn, r) if r.active else {}
                    entries.append({
                        **{k: getattr(r, k) for k in _OVERVIEW_KEYS},
                        "state": status.get("state", r.phase), "error": status.get("error"),
                        "feature_set": status.get("feature_set")})
                out.append({"machine": name, "lives": entries})
        return out

    def _life_status(self, conn: Connection, life: Any) -> dict[str, Any]:
        """State, error and open alarms of an active life (filled in by the engine)."""
        return {}

    def _life_record(self, conn: Connection, life: Any) -> dict[str, Any] | None:
        """The life's alarm record (filled in by the engine)."""
        return None

    def history(
        self,
        machine: str,
        tool: str,
        operation: str | None = None,
        life: int | None = None,
        after_seq: int = 0,
        limit: int = 1000,
        with_features: bool = False,
    ) -> dict[str, Any]:
        """The chart of one life of ``tool`` (default: its newest) as column lists."""
        with self.storage.read() as conn:
            row = self._life_row(conn, machine, tool, operation, life)
            mid = row.machine_id
            cols = [segments.c.segment_id, segments.c.seq, segments.c.time, segments.c.phase,
                    segments.c.statistic, segments.c.limit, segments.c.above, segments.c.run,
                    segments.c.alarm, segments.c.latency_ms]
            if with_features:
                cols.append(segments.c.features)
            seg_rows = conn.execute(select(*cols, *wear_columns()).outerjoin(
                wear_estimates, wear_estimates.c.segment_row == segments.c.id).where(
                segments.c.life_id == row.id, segments.c.seq > min(after_seq, MAX_ID),
            ).order_by(segments.c.seq).limit(limit)).all()
            wear_rows = conn.execute(select(wear.c.time, wear.c.vb_um).where(
                wear.c.machine_id == mid, wear.c.tool == tool).order_by(wear.c.time)).all()
            status = self._life_status(conn, row) if row.active else {}
            record = self._life_record(conn, row)
        monitor = None if row.model is None else self._monitor(row)
        training = None
        taught_here = row.teach_in_segments is not None or row.teach_in_seconds is not None
        if monitor is not None and taught_here:
            # the T² of the life's own teach-in (the training part of the chart): the value
            # of segment seq = k is training_statistic[k - 1]
            training = [float(v) for v in monitor.train_statistic_]
        history: dict[str, Any] = {
            "machine": machine, "tool": tool, "operation": row.operation, "life": row.id,
            "phase": row.phase, "active": row.active, "n_segments": row.n_segments,
            "state": row.state,
            "status": status.get("state", row.phase), "error": status.get("error"),
            "feature_set": status.get("feature_set", feature_set(row.extractor)),
            "extractor": row.extractor,
            "limit": None if monitor is None else float(monitor.ucl_),
            "run_length": None if monitor is None else int(monitor.run_length),
            "training_statistic": training,
            "alarm_record": record,
            "wear_estimate": self._wear_settings(row),
            "segments": [dict(r._mapping) for r in seg_rows],
            "wear": [dict(r._mapping) for r in wear_rows],
        }
        return history

    def _life_row(self, conn: Connection, machine: str, tool: str, operation: str | None,
                  life: int | None) -> Any:
        """The ``lives`` row of ``tool``'s newest life (of ``operation``), or of ``life``."""
        mid = self._known(machine, self._machine_id(conn, machine))
        query = select(lives).where(lives.c.machine_id == mid, lives.c.tool == tool)
        if operation is not None:
            query = query.where(lives.c.operation == operation)
        if life is not None:
            query = query.where(lives.c.id == row_id(life, "life"))
        row = conn.execute(query.order_by(lives.c.id.desc()).limit(1)).first()
        if row is None:
            what = f"life {life} of tool {tool!r}" if life is not None else f"tool {tool!r}"
            raise NotFound(f"{what} of machine {machine!r} has no segments yet")
        return row

    def last_features(self, machine: str, tool: str, n: int = 5) -> dict[str, Any]:
        """Feature vectors of the last ``n`` segments of the tool's newest life."""
        with self.storage.read() as conn:
            mid = self._known(machine, self._machine_id(conn, machine))
            life_id = conn.execute(select(func.max(lives.c.id)).where(
                lives.c.machine_id == mid, lives.c.tool == tool)).scalar()
            rows = conn.execute(select(segments.c.segment_id, segments.c.seq,
                                       segments.c.features).where(
                segments.c.life_id == life_id).order_by(segments.c.seq.desc()).limit(n)).all()
            extractor = conn.execute(select(lives.c.extractor).where(
                lives.c.id == life_id)).scalar()
        return {"machine": machine, "tool": tool, "life": life_id, "extractor": extractor,
                "names": feature_names(extractor), "feature_set": feature_set(extractor),
                "segments": [dict(r._mapping) for r in reversed(rows)]}

    def alarm_list(self, machine: str | None = None, limit: int = 100,
                   kind: str = "chart") -> list[dict[str, Any]]:
        """Alarm onsets, newest first: of the chart (``kind="chart"``) or of the wear
        estimate (``kind="wear"``: estimate and lower bound in µm, the wear limit).

        Each has its ``id`` (to acknowledge it) and its acknowledgement: ``ack_reason``,
        ``ack_by``, ``ack_time``, ``ack_note`` (null while unacknowledged)."""
        if kind == "wear":
            return self._wear_alarm_list(machine, limit)
        if kind != "chart":
            raise ToolwatchError(f"kind must be 'chart' or 'wear', got {kind!r}")
        query = select(alarms.c.id, machines.c.name.label("machine"), lives.c.tool,
                       lives.c.operation, alarms.c.life_id.label("life"),
                       segments.c.segment_id, segments.c.seq, alarms.c.time,
                       alarms.c.statistic, alarms.c.limit, alarms.c.run, *_ack_columns()) \
            .join(machines, machines.c.id == alarms.c.machine_id) \
            .join(lives, lives.c.id == alarms.c.life_id) \
            .join(segments, segments.c.id == alarms.c.segment_row) \
            .outerjoin(alarm_acks, and_(alarm_acks.c.kind == "chart",
                                        alarm_acks.c.alarm_id == alarms.c.id))
        if machine is not None:
            query = query.where(machines.c.name == machine)
        with self.storage.read() as conn:
            rows = conn.execute(query.order_by(alarms.c.id.desc()).limit(limit)).all()
        return [{**r._mapping, "kind": "chart"} for r in rows]

    def _wear_alarm_list(self, machine: str | None, limit: int) -> list[dict[str, Any]]:
        w = wear_alarms.c
        query = select(w.id, machines.c.name.label("machine"), lives.c.tool,
                       lives.c.operation, w.life_id.label("life"), segments.c.segment_id,
                       segments.c.seq, w.time, w.estimate.label("wear_um"),
                       w.lower.label("wear_lower_um"), w.limit, w.run, *_ack_columns()) \
            .join(machines, machines.c.id == w.machine_id) \
            .join(lives, lives.c.id == w.life_id) \
            .join(segments, segments.c.id == w.segment_row) \
            .outerjoin(alarm_acks, and_(alarm_acks.c.kind == "wear",
                                        alarm_acks.c.alarm_id == w.id))
        if machine is not None:
            query = query.where(machines.c.name == machine)
        with self.storage.read() as conn:
            rows = conn.execute(query.order_by(w.id.desc()).limit(limit)).all()
        return [{**r._mapping, "kind": "wear"} for r in rows]

    # ------------------------------------------------------------------ trained models
    def _monitor(self, life: Any) -> Any:
        """The life's trained monitor, parsed once per life and model version."""
        with self._cache_lock:
            cached = self._monitors.get(life.id)
            if cached is not None and cached[0] == life.model_version:
                return cached[1]
        monitor = monitor_from_text(life.model)
        with self._cache_lock:
            self._monitors[life.id] = (life.model_version, monitor)
        return monitor

    def _wear_model(self, life: Any) -> Any:
        """The wear estimate of the life's monitor (cached like it), or None."""
        with self._cache_lock:
            cached = self._wear_models.get(life.id)
            if cached is not None and cached[0] == life.model_version:
                return cached[1]
        est = None if life.model is None else wear_model(self._monitor(life))
        with self._cache_lock:
            self._wear_models[life.id] = (life.model_version, est)
        return est

    def _wear_settings(self, life: Any) -> dict[str, Any] | None:
        """What the dashboard draws beside the estimate: limit, coverage, run length."""
        est = self._wear_model(life)
        if est is None:
            return None
        return {"limit_um": float(est.limit), "coverage": float(est.coverage),
                "run_length": int(est.run_length), "lives": len(est.lives_),
                "weighting": est.weighting}

    def machine_known(self, machine: str) -> bool:
        with self.storage.read() as conn:
            return self._machine_id(conn, machine) is not None

    @staticmethod
    def _machine_id(conn: Connection, machine: str) -> int | None:
        return conn.execute(select(machines.c.id).where(machines.c.name == machine)).scalar()

    @staticmethod
    def _known(machine: str, machine_id: int | None) -> int:
        if machine_id is None:
            raise NotFound(f"unknown machine {machine!r}; issue a token for it first "
                           "('toolwatch serve --issue-token MACHINE')")
        return machine_id

    @staticmethod
    def _stored(conn: Connection, mid: int, machine: str, segment_id: str,
                digest: str) -> SegmentResult | None:
        row = conn.execute(select(segments, lives.c.tool, lives.c.operation, *wear_columns())
                           .join(lives, lives.c.id == segments.c.life_id)
                           .outerjoin(wear_estimates,
                                      wear_estimates.c.segment_row == segments.c.id)
                           .where(segments.c.machine_id == mid,
                                  segments.c.segment_id == segment_id)).first()
        if row is None:
            return None
        if row.digest != digest:
            raise Conflict(f"segment id {segment_id!r} was already posted with different data; "
                           "use a new segment id for a new segment")
        return SegmentResult(machine=machine, tool=row.tool, operation=row.operation,
                             life=row.life_id, segment_id=segment_id, seq=row.seq,
                             time=row.time, phase=row.phase,
                             statistic=optional_float(row.statistic),
                             limit=optional_float(row.limit), above=row.above, run=row.run,
                             alarm=bool(row.alarm), latency_ms=row.latency_ms, duplicate=True,
                             **stored_wear(row))

    @staticmethod
    def _active_life(conn: Connection, mid: int, tool: str, operation: str) -> Any:
        return conn.execute(select(lives).where(
            lives.c.machine_id == mid, lives.c.tool == tool, lives.c.operation == operation,
            lives.c.active.is_(True))).first()

    @staticmethod
    def _last_life(conn: Connection, mid: int, tool: str, operation: str) -> Any:
        return conn.execute(select(lives).where(
            lives.c.machine_id == mid, lives.c.tool == tool, lives.c.operation == operation,
        ).order_by(lives.c.id.desc()).limit(1)).first()

    @staticmethod
    def _operation(conn: Connection, mid: int, operation: str) -> Any:
        return conn.execute(select(operations).where(
            operations.c.machine_id == mid, operations.c.name == operation)).first()

    @staticmethod
    def _retire(conn: Connection, mid: int, tool: str, operation: str | None,
                now: float) -> list[int]:
        query = select(lives.c.id).where(lives.c.machine_id == mid, lives.c.tool == tool,
                                         lives.c.active.is_(True))
        if operation is not None:
            query = query.where(lives.c.operation == operation)
        ids = [int(i) for i in conn.execute(query).scalars()]
        if ids:
            conn.execute(update(lives).where(lives.c.id.in_(ids)).values(
                active=False, phase="retired", retired_at=now))
        return ids

    @staticmethod
    def _teach_in_done(conn: Connection, life: Any, seq: int, seg_time: float) -> bool:
        if life.teach_in_segments is not None:
            return bool(seq >= life.teach_in_segments)
        first = conn.execute(select(func.min(segments.c.time)).where(
            segments.c.life_id == life.id)).scalar_one()
        return bool(seg_time - float(first) >= life.teach_in_seconds)

    @staticmethod
    def _training_set(conn: Connection, life_id: int) -> list[Any]:
        """The teach-in feature vectors of a life, in order (as stored: lists)."""
        return list(conn.execute(select(segments.c.features).where(
            segments.c.life_id == life_id).order_by(segments.c.seq)).scalars().all())

    @staticmethod
    def _previous_alarm(conn: Connection, life_id: int, seq: int) -> bool:
        prev = conn.execute(select(segments.c.alarm).where(
            segments.c.life_id == life_id, segments.c.seq == seq - 1)).scalar()
        return bool(prev)
