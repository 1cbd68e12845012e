"""The monitoring engine behind the HTTP service and the folder watcher.

One tool's *life* (from its first segment, or a registered trained monitor, to the next
tool change) is kept per machine, tool and operation. A life in teach-in starts in
``"learning"``: its segments' features are stored; when the teach-in count (or duration)
is reached a :class:`toolwatch.monitor.Monitor` is fitted on them and the life switches to
``"monitoring"``, where every segment is one :meth:`Monitor.update` of the moving-window
T² chart (Eq. 13-15) against the KDE limit (Eq. 16), with the run rule raising the alarm
("the system will trigger alarms when several successive samples are identified as
out-of-control processes" [1]_).

Each scored segment and the chart state it leaves (``Monitor.state_dict()``) are written
in one transaction under the machine's lock, so a crash loses either both or neither and
replicas sharing one database never score a segment twice. The lock is held only for the
chart update and the writes: features are extracted before it is taken, and the monitor
of a finished teach-in is fitted after the segment that completed it was committed (the
life is ``"training"`` in between; a segment arriving then, or after a crash, fits the
same monitor itself under the lock, so the result does not depend on who fits it).
Trained monitors are kept in memory per life and model version, not re-read per segment.

Segment ids are idempotent: a repeated post with the same data returns the stored result
and changes nothing; the same id with other data is refused.

A teach-in whose fit fails leaves the life ``"failed"`` with the error
(:mod:`toolwatch.service._teachin`); its later segments are refused (409). A tool change
retires the tool's lives and starts the new one at once. Alarm handling (acknowledgements,
states, the alarm record) is :class:`~toolwatch.service._acks.AlarmHandling`, a base.

References
----------
.. [1] H. Gui, Z.-Q. Lang, J. Liu, H. Laalej, "Tool Condition Monitoring Based on
       Nonlinear Output Frequency Response Functions and Multivariate Control Chart".
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import numpy as np
from sqlalchemy import Connection, insert, select, update

from toolwatch._errors import ToolwatchError
from toolwatch.parallel import Executor, SerialExecutor
from toolwatch.service._results import (
    Conflict,
    LifeConfig,
    NotFound,
    SegmentResult,
    channel_pair,
    extract_features,
    extractor_from,
    file_extractor,
    monitor_from_text,
)
from toolwatch.service._storage import (
    Storage,
    alarms,
    lives,
    operations,
    segments,
    wear,
)
from toolwatch.service._teachin import TeachIn, _FitFailed, check_monitor_keywords
from toolwatch.service._wear import (
    NO_WEAR,
    WEAR_KEY,
    check_wear_features,
    score_wear,
    store_wear,
    wear_model,
    wear_values,
)

logger = logging.getLogger(__name__)

#: Default teach-in: the paper's first two layers, 2 layers x 6 round cuts x 30 segments.
TEACH_IN_SEGMENTS = 2 * 6 * 30

class MonitoringEngine(TeachIn):
    """Score segments for many machines and tools, keeping every chart in ``storage``.

    Parameters
    ----------
    storage : Storage
        The database.
    executor : toolwatch.parallel.Executor, optional
        Where feature extraction runs (default: in this process). A
        :class:`~toolwatch.parallel.DaskExecutor` moves it to a Dask cluster.
    """

    def __init__(self, storage: Storage, executor: Executor | None = None) -> None:
        self.storage = storage
        self.executor = executor if executor is not None else SerialExecutor()
        self.listeners: list[Callable[[dict[str, Any]], None]] = []
        self._monitors: dict[int, tuple[int, Any]] = {}
        self._wear_models: dict[int, tuple[int, Any]] = {}
        self._cache_lock = threading.Lock()

    def warm_up(self) -> None:
        """Import and compile the monitor and feature code before the first segment.

        The first fit in a process loads the monitor's compiled kernels (about a second,
        more on a busy machine) and the first extraction its SciPy code; done at
        start-up, the first segments and a tool's teach-in do not pay it.
        """
        import warnings

        from toolwatch.features import SignalStatsExtractor
        from toolwatch.monitor import Monitor

        rng = np.random.default_rng(0)
        SignalStatsExtractor().extract(rng.standard_normal(256), rng.standard_normal(256), 1e3)
        X = rng.standard_normal((12, 2))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            monitor = Monitor(window=2, arl=False).fit(X)
            monitor.load_state_dict(monitor.state_dict())
            monitor.update(X[0])

    # ------------------------------------------------------------------ configuration
    def configure_operation(
        self,
        machine: str,
        operation: str,
        extractor: dict[str, Any],
        monitor: dict[str, Any] | None = None,
        teach_in_segments: int | None = None,
        teach_in_seconds: float | None = None,
        channels: tuple[str, str] | list[str] | None = None,
        wear: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Set how new tools on ``machine`` doing ``operation`` are taught in.

        Parameters
        ----------
        extractor : dict
            Feature extractor configuration (``toolwatch.features.from_config``).
        monitor : dict, optional
            Keyword arguments of :class:`toolwatch.monitor.Monitor` (defaults: the paper's).
        teach_in_segments, teach_in_seconds : optional
            Teach-in length: a segment count or a duration (segment time, s). One of the
            two; default :data:`TEACH_IN_SEGMENTS` segments.
        channels : (str, str), optional
            TDMS channel names of the input and output signals.
        wear : dict, optional
            A wear estimate (``toolwatch.wear/1``, trained on other lives of the same
            features) put into the monitor of every tool taught in, so that its segments
            are scored with it (:mod:`toolwatch.service._wear`). Kept in the operation's
            monitor settings under ``"wear_estimate"``.
        """
        if teach_in_segments is not None and teach_in_seconds is not None:
            raise ToolwatchError("give teach_in_segments or teach_in_seconds, not both")
        if teach_in_segments is None and teach_in_seconds is None:
            teach_in_segments = TEACH_IN_SEGMENTS
        if teach_in_segments is not None and teach_in_segments < 2:
            raise ToolwatchError(f"teach_in_segments must be at least 2, got {teach_in_segments}")
        if teach_in_seconds is not None and not teach_in_seconds > 0:
            raise ToolwatchError(f"teach_in_seconds must be positive, got {teach_in_seconds}")
        ext = extractor_from(json.dumps(extractor, sort_keys=True))  # fail now on a bad config
        chans = None if channels is None else [str(c) for c in channels]
        if chans is not None and len(chans) != 2:
            raise ToolwatchError(f"channels must name the input and output channel, got {chans}")
        settings = dict(monitor or {})
        check_monitor_keywords(settings)
        if wear is not None:
            settings[WEAR_KEY] = wear
        if settings.get(WEAR_KEY) is not None:
            check_wear_features(settings[WEAR_KEY], list(ext.names))
        values = dict(extractor=extractor, monitor=settings,
                      teach_in_segments=teach_in_segments, teach_in_seconds=teach_in_seconds,
                      channels=chans)
        with self.storage.write(machine) as (conn, machine_id):
            mid = self._known(machine, machine_id)
            existing = conn.execute(select(operations.c.id).where(
                operations.c.machine_id == mid, operations.c.name == operation)).scalar()
            if existing is None:
                conn.execute(insert(operations).values(machine_id=mid, name=operation, **values))
            else:
                conn.execute(update(operations).where(operations.c.id == existing).values(**values))
        return {"machine": machine, "operation": operation, **values}

    def register_monitor(
        self,
        machine: str,
        tool: str,
        operation: str,
        model_text: str,
        extractor: dict[str, Any] | None = None,
        channels: tuple[str, str] | list[str] | None = None,
    ) -> int:
        """Start a new life of ``tool`` monitored by a trained monitor file; return its id.

        The extractor comes from ``extractor`` or, when None, from the file's
        ``"extractor"`` entry. Any current life of the tool for ``operation`` is retired.
        """
        try:
            doc = json.loads(model_text)
        except json.JSONDecodeError as exc:
            raise ToolwatchError(f"the monitor file is not JSON ({exc}); send the file written "
                                 "by Monitor.save or 'toolwatch train'") from exc
        if extractor is None:
            extractor = file_extractor(doc)
            if extractor is None:
                raise ToolwatchError("the monitor file names no feature extractor; pass the "
                                     "extractor configuration with the registration "
                                     "('toolwatch watch': --extractor JSON)")
        extractor_from(json.dumps(extractor, sort_keys=True))
        try:
            monitor = monitor_from_text(model_text)
        except ToolwatchError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise ToolwatchError(f"the monitor file cannot be loaded ({exc}); send the file "
                                 "written by Monitor.save") from exc
        wear_model(monitor)  # a wear estimate in the file must load and match the monitor
        state = monitor.state_dict()
        now = time.time()
        with self.storage.write(machine) as (conn, machine_id):
            mid = self._known(machine, machine_id)
            self._retire(conn, mid, tool, operation, now)
            life_id = conn.execute(insert(lives).values(
                machine_id=mid, tool=tool, operation=operation, phase="monitoring", active=True,
                extractor=extractor, monitor_config={},
                channels=None if channels is None else list(channels), model=model_text,
                model_version=1, state=state, n_segments=0, started=now, trained_at=now,
            ).returning(lives.c.id)).scalar_one()
        self._emit({"type": "life", "machine": machine, "tool": tool, "operation": operation,
                    "life": life_id, "phase": "monitoring"})
        return int(life_id)

    def tool_change(self, machine: str, tool: str, operation: str | None = None) -> list[int]:
        """Retire the current lives of ``tool`` (one operation, or all); return their ids.

        A new life of the tool starts at once for each operation retired (or for
        ``operation``): teach-in (``"learning"``) when the operation is configured, else
        the retired life's trained monitor from the end of its training. Without either
        the tool has no active life until a monitor is registered.
        """
        now = time.time()
        started = []
        with self.storage.write(machine) as (conn, machine_id):
            mid = self._known(machine, machine_id)
            ops = [operation] if operation is not None else list(conn.execute(
                select(lives.c.operation).where(lives.c.machine_id == mid,
                                                lives.c.tool == tool,
                                                lives.c.active.is_(True))).scalars())
            retired = self._retire(conn, mid, tool, operation, now)
            for op in dict.fromkeys(ops):
                life = self._new_life(conn, mid, tool, op, now)
                if life is not None:
                    started.append(life)
        for life_id in retired:
            self._emit({"type": "life", "machine": machine, "tool": tool, "life": life_id,
                        "phase": "retired"})
        for life in started:
            self._emit({"type": "life", "machine": machine, "tool": tool,
                        "operation": life.operation, "life": life.id, "phase": life.phase})
        return retired

    def add_wear(self, machine: str, tool: str, vb_um: float, at: float | None = None) -> None:
        """Record a flank-wear measurement VB (µm) of ``tool``."""
        if not math.isfinite(vb_um) or vb_um < 0:
            raise ToolwatchError(f"vb_um must be a non-negative number of µm, got {vb_um}")
        with self.storage.write(machine) as (conn, machine_id):
            mid = self._known(machine, machine_id)
            conn.execute(insert(wear).values(machine_id=mid, tool=tool, vb_um=float(vb_um),
                                             time=time.time() if at is None else float(at)))
        self._emit({"type": "wear", "machine": machine, "tool": tool, "vb_um": vb_um})

    # ------------------------------------------------------------------ scoring
    def life_config(self, machine: str, tool: str, operation: str) -> LifeConfig:
        """The extractor and channels the next segment of the tool will be scored with."""
        with self.storage.read() as conn:
            mid = self._known(machine, self._machine_id(conn, machine))
            life = self._active_life(conn, mid, tool, operation)
            if life is not None:
                if life.phase == "failed":
                    raise self._failed(conn, machine, life)
                return LifeConfig(life.extractor, channel_pair(life.channels))
            op = self._operation(conn, mid, operation)
            if op is not None:
                return LifeConfig(op.extractor, channel_pair(op.channels))
            last = self._last_life(conn, mid, tool, operation)
            if last is not None and last.model is not None:
                return LifeConfig(last.extractor, channel_pair(last.channels))
        raise NotFound(f"no monitor for tool {tool!r} and operation {operation!r} on machine "
                       f"{machine!r}; configure the operation or register a trained monitor")

    def stored_result(self, machine: str, segment_id: str, digest: str) -> SegmentResult | None:
        """The stored result of ``segment_id`` if it was scored with the same data."""
        with self.storage.read() as conn:
            mid = self._known(machine, self._machine_id(conn, machine))
            return self._stored(conn, mid, machine, segment_id, digest)

    def score_segment(
        self,
        machine: str,
        tool: str,
        operation: str,
        segment_id: str,
        u: np.ndarray,
        y: np.ndarray,
        fs: float,
        digest: str,
        at: float | None = None,
        started: float | None = None,
        config: LifeConfig | None = None,
    ) -> SegmentResult:
        """Extract the features of one segment and score them (see :meth:`score_features`).

        ``config`` is the :meth:`life_config` the caller already read (to parse the
        upload); it is checked again under the lock, so a stale one costs a retry only.
        """
        t0 = time.perf_counter() if started is None else started
        done = self.stored_result(machine, segment_id, digest)
        if done is not None:
            return done
        for _ in range(3):
            if config is None:
                config = self.life_config(machine, tool, operation)
            key = json.dumps(config.extractor, sort_keys=True)
            x = next(iter(self.executor.map(extract_features, [(key, u, y, fs)])))
            result = self._apply(machine, tool, operation, segment_id, digest,
                                 np.asarray(x), at, t0, config.extractor)
            if result is not None:
                return result
            config = None
        raise Conflict(f"the extractor of tool {tool!r} kept changing while segment "
                       f"{segment_id!r} was scored; post it again")

    def score_features(
        self,
        machine: str,
        tool: str,
        operation: str,
        segment_id: str,
        x: np.ndarray,
        digest: str,
        at: float | None = None,
        started: float | None = None,
    ) -> SegmentResult:
        """Score one feature vector: teach-in or one chart update, stored atomically."""
        t0 = time.perf_counter() if started is None else started
        result = self._apply(machine, tool, operation, segment_id, digest, x, at, t0, None)
        assert result is not None
        return result

    def _apply(
        self,
        machine: str,
        tool: str,
        operation: str,
        segment_id: str,
        digest: str,
        x: np.ndarray,
        at: float | None,
        t0: float,
        extractor: dict[str, Any] | None,
    ) -> SegmentResult | None:
        received = time.time()
        seg_time = received if at is None else float(at)
        events: list[dict[str, Any]] = []
        fit_after = False
        try:
            with self.storage.write(machine) as (conn, machine_id):
                found = self._score_locked(conn, machine_id, machine, tool, operation,
                                           segment_id, digest, x, seg_time, received, t0,
                                           extractor, events)
        except _FitFailed as failed:
            raise self._store_failure(machine, failed.life, failed.error) from None
        if found is None or isinstance(found, SegmentResult):
            return found
        result, onset, wear_onset, fit_after = found
        if fit_after:
            events.extend(self._finish_teach_in(machine, result.life))
        self._emit({"type": "segment", **result.to_dict()})
        if onset:
            self._emit({"type": "alarm", **result.to_dict()})
        if wear_onset:
            self._emit({"type": "wear_alarm", **result.to_dict()})
        for event in events:
            self._emit(event)
        return result

    def _score_locked(
        self,
        conn: Connection,
        machine_id: int | None,
        machine: str,
        tool: str,
        operation: str,
        segment_id: str,
        digest: str,
        x: np.ndarray,
        seg_time: float,
        received: float,
        t0: float,
        extractor: dict[str, Any] | None,
        events: list[dict[str, Any]],
    ) -> SegmentResult | tuple[SegmentResult, bool, bool, bool] | None:
        """The part of :meth:`_apply` under the machine's lock: the stored result of a
        repeated segment, None if the life's extractor changed, else the new result with
        whether it is an alarm onset, a wear-alarm onset and the end of the teach-in."""
        fit_after = False
        mid = self._known(machine, machine_id)
        done = self._stored(conn, mid, machine, segment_id, digest)
        if done is not None:
            return done
        life = self._active_life(conn, mid, tool, operation)
        if life is None:
            life = self._new_life(conn, mid, tool, operation, received)
            if life is None:
                raise NotFound(f"no monitor for tool {tool!r} and operation {operation!r} "
                               f"on machine {machine!r}; configure the operation or "
                               "register a trained monitor")
            events.append({"type": "life", "machine": machine, "tool": tool,
                           "operation": operation, "life": life.id, "phase": life.phase})
        if extractor is not None and life.extractor != extractor:
            return None
        seq = life.n_segments + 1
        values: dict[str, Any] = dict(statistic=None, limit=None, above=None, run=None,
                                      alarm=False)
        life_update: dict[str, Any] = {"n_segments": seq}
        if life.phase == "failed":
            raise self._failed(conn, machine, life)
        if life.phase == "training":
            # the fit after the teach-in has not been stored (another thread or replica
            # is at it, or the process died): fit the same monitor here
            trained, error = self._fit(life, self._training_set(conn, life.id))
            if trained is None:
                raise _FitFailed(life.id, error)
            life = SimpleNamespace(**{**life._mapping, **trained})
            life_update.update(trained)
            events.append({"type": "life", "machine": machine, "tool": tool,
                           "operation": operation, "life": life.id, "phase": "monitoring"})
        elif life.phase == "learning" and seq > 1:
            self._check_teach_in_length(conn, life, x)
        phase = life.phase
        wear_values_: dict[str, Any] = dict(NO_WEAR)
        wear_est = wear_point = None
        wear_onset = False
        if phase == "monitoring":
            monitor = self._monitor(life)
            monitor.load_state_dict(life.state)
            point = monitor.update(x, time=seg_time)
            values = dict(statistic=float(point.statistic), limit=float(point.limit),
                          above=bool(point.above), run=int(point.run),
                          alarm=bool(point.alarm))
            life_update["state"] = monitor.state_dict()
            wear_est = self._wear_model(life)
            if wear_est is not None:
                wear_point, wear_onset = score_wear(conn, wear_est, life.id, seq, x)
                wear_values_ = wear_values(wear_point)
        row_id = conn.execute(insert(segments).values(
            machine_id=mid, life_id=life.id, segment_id=segment_id, digest=digest, seq=seq,
            time=seg_time, phase=phase, features=[float(v) for v in x],
            latency_ms=0.0, received=received, **values,
        ).returning(segments.c.id)).scalar_one()
        if wear_est is not None and wear_point is not None:
            store_wear(conn, mid, life.id, row_id, seg_time, wear_point, wear_onset,
                       float(wear_est.limit))
        if phase == "learning" and self._teach_in_done(conn, life, seq, seg_time):
            life_update["phase"] = "training"
            fit_after = True
        onset = values["alarm"] and not self._previous_alarm(conn, life.id, seq)
        if onset:
            conn.execute(insert(alarms).values(
                machine_id=mid, life_id=life.id, segment_row=row_id, time=seg_time,
                statistic=values["statistic"], limit=values["limit"], run=values["run"]))
        conn.execute(update(lives).where(lives.c.id == life.id).values(**life_update))
        latency_ms = 1000.0 * (time.perf_counter() - t0)
        conn.execute(update(segments).where(segments.c.id == row_id)
                     .values(latency_ms=latency_ms))
        result = SegmentResult(machine=machine, tool=tool, operation=operation, life=life.id,
                               segment_id=segment_id, seq=seq, time=seg_time, phase=phase,
                               latency_ms=latency_ms, **values, **wear_values_)
        return result, bool(onset), bool(wear_onset), fit_after

    def _new_life(self, conn: Connection, mid: int, tool: str, operation: str,
                  now: float) -> Any:
        op = self._operation(conn, mid, operation)
        if op is not None:
            values = dict(phase="learning", extractor=op.extractor, monitor_config=op.monitor,
                          teach_in_segments=op.teach_in_segments,
                          teach_in_seconds=op.teach_in_seconds, channels=op.channels,
                          model=None, model_version=0, state=None)
        else:
            last = self._last_life(conn, mid, tool, operation)
            if last is None or last.model is None:
                return None
            # a tool change under a registered monitor: the same baseline, a fresh chart
            initial = monitor_from_text(last.model).state_dict()
            values = dict(phase="monitoring", extractor=last.extractor, monitor_config={},
                          channels=last.channels, model=last.model, model_version=1,
                          state=initial)
        life_id = conn.execute(insert(lives).values(
            machine_id=mid, tool=tool, operation=operation, active=True, n_segments=0,
            started=now, trained_at=now if values["phase"] == "monitoring" else None, **values,
        ).returning(lives.c.id)).scalar_one()
        return conn.execute(select(lives).where(lives.c.id == life_id)).first()
