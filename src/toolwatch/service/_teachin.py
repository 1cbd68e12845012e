"""The teach-in's end: the monitor fitted on a life's features, or the life "failed".

:class:`TeachIn` is a base of :class:`~toolwatch.service.MonitoringEngine`. A fit that
fails (monitor settings that the :class:`~toolwatch.monitor.Monitor` refuses, teach-in
features it cannot use) leaves the life in the stated phase ``"failed"`` with the error
(table ``life_failures``), shown by the API and the dashboard; later segments of the life
are refused with that error (:class:`~toolwatch.service._results.LifeFailed`, HTTP 409)
until a tool change starts a new life.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
from sqlalchemy import Connection, insert, select, update

from toolwatch._errors import DataError, ToolwatchError
from toolwatch.service._acks import AlarmHandling
from toolwatch.service._results import LifeFailed, monitor_to_text
from toolwatch.service._storage import life_failures, lives, segments
from toolwatch.service._wear import WEAR_KEY

logger = logging.getLogger(__name__)


class TeachIn(AlarmHandling):
    """Fitting a life's monitor at the end of its teach-in, and its failure."""

    def _finish_teach_in(self, machine: str, life_id: int) -> list[dict[str, Any]]:
        """Fit the monitor of a life in ``"training"`` outside the lock, then store it.

        A fit that fails leaves the life ``"failed"`` with the error
        (:meth:`_store_failure`); the segment that completed the teach-in was committed
        and keeps its answer.
        """
        with self.storage.read() as conn:
            life = conn.execute(select(lives).where(lives.c.id == life_id)).first()
            if life is None or life.phase != "training":
                return []
            X = self._training_set(conn, life.id)
        trained, error = self._fit(life, X)
        if trained is None:
            self._store_failure(machine, life_id, error, life.model_version)
            return []
        with self.storage.write(machine) as (conn, _):
            now = conn.execute(select(lives.c.phase, lives.c.model_version).where(
                lives.c.id == life_id)).first()
            if now is None or now.phase != "training" or \
                    now.model_version != life.model_version:
                return []  # fitted meanwhile by a segment, or the tool was changed
            conn.execute(update(lives).where(lives.c.id == life_id).values(**trained))
        return [{"type": "life", "machine": machine, "tool": life.tool,
                 "operation": life.operation, "life": life_id, "phase": "monitoring"}]

    def _store_failure(self, machine: str, life_id: int, error: str,
                       model_version: int | None = None) -> LifeFailed:
        """Set a life in ``"training"`` to ``"failed"`` with ``error``; the refusal to give.

        Nothing changes when the life left ``"training"`` meanwhile (fitted by another
        segment, or retired); the refusal then describes its stored failure, if any.
        """
        event = None
        with self.storage.write(machine) as (conn, _):
            life = conn.execute(select(lives).where(lives.c.id == life_id)).first()
            if life is not None and life.phase == "training" and \
                    (model_version is None or life.model_version == model_version):
                conn.execute(update(lives).where(lives.c.id == life_id).values(phase="failed"))
                conn.execute(insert(life_failures).values(life_id=life_id, time=time.time(),
                                                          error=error))
                event = {"type": "life", "machine": machine, "tool": life.tool,
                         "operation": life.operation, "life": life_id, "phase": "failed",
                         "error": error}
            life = conn.execute(select(lives).where(lives.c.id == life_id)).first()
            refusal = LifeFailed(f"the teach-in of life {life_id} failed: {error}")
            if life is not None and life.phase == "failed":
                refusal = self._failed(conn, machine, life)
        if event is not None:
            logger.warning("teach-in of life %d (machine %s, tool %s) failed: %s",
                           life_id, machine, event["tool"], error)
            self._emit(event)
        return refusal

    def _failed(self, conn: Connection, machine: str, life: Any) -> LifeFailed:
        """The refusal of a segment for a life whose teach-in failed."""
        error = conn.execute(select(life_failures.c.error).where(
            life_failures.c.life_id == life.id)).scalar() or "unknown error"
        return LifeFailed(
            f"the teach-in of tool {life.tool!r} (operation {life.operation!r}, life "
            f"{life.id}) failed: {error}; correct the settings (PUT /api/v1/machines/"
            f"{machine}/operations/{life.operation}) and change the tool (POST "
            f"/api/v1/machines/{machine}/tools/{life.tool}/change) to teach in a new life")

    @staticmethod
    def _check_teach_in_length(conn: Connection, life: Any, x: np.ndarray) -> None:
        """Refuse a teach-in feature vector whose length differs from the life's first."""
        first = conn.execute(select(segments.c.features).where(
            segments.c.life_id == life.id, segments.c.seq == 1)).scalar()
        if first is not None and len(first) != len(x):
            raise DataError(f"the feature vector has {len(x)} values but the teach-in of this "
                            f"life has {len(first)}; post features of the same extractor")

    @staticmethod
    def _fit(life: Any, rows: list[Any]) -> tuple[dict[str, Any] | None, str]:
        """The monitor fitted on a life's teach-in features (``rows``, as stored), as
        ``lives`` column values, or None and the reason (one line) when the fit fails."""
        from toolwatch.monitor import Monitor

        settings = dict(life.monitor_config)
        wear_doc = settings.pop(WEAR_KEY, None)
        try:
            monitor = Monitor(**settings).fit(np.asarray(rows, dtype=float))
        except Exception as exc:  # any failure leaves the life "failed", with the reason
            what = "" if isinstance(exc, ToolwatchError) else f"{type(exc).__name__}: "
            return None, (what + " ".join(str(exc).split()))[:500] or type(exc).__name__
        monitor.wear_estimate_ = wear_doc
        return {"phase": "monitoring", "model": monitor_to_text(monitor),
                "model_version": life.model_version + 1, "state": monitor.state_dict(),
                "trained_at": time.time()}, ""


class _FitFailed(Exception):
    """The teach-in fit under the lock failed (the transaction is rolled back first)."""

    def __init__(self, life: int, error: str) -> None:
        super().__init__(error)
        self.life = life
        self.error = error


def check_monitor_keywords(settings: dict[str, Any]) -> None:
    """Refuse monitor settings naming a keyword :class:`~toolwatch.monitor.Monitor` lacks."""
    from toolwatch.monitor import Monitor

    known = set(Monitor().get_params()) | {WEAR_KEY}
    unknown = sorted(str(k) for k in settings if k not in known)
    if unknown:
        raise ToolwatchError(f"unknown monitor setting(s) {', '.join(unknown)}; known: "
                             f"{', '.join(sorted(known - {WEAR_KEY}))}")
