"""Database schema and connection set-up (SQLAlchemy Core).

SQLite in WAL mode is the embedded default; any SQLAlchemy URL works, PostgreSQL
(``postgresql+psycopg://...``) being the one for several replicas. Every write that changes
a tool's chart goes through :meth:`Storage.write`, a transaction holding the machine's lock
(``SELECT ... FOR UPDATE`` on PostgreSQL, ``BEGIN IMMEDIATE`` on SQLite), so the segment
result and the chart state it leaves behind are committed together or not at all.

On SQLite the writers of one process also queue on a lock of their own before
``BEGIN IMMEDIATE``: SQLite's busy handler makes a waiting writer sleep in growing steps
(up to 100 ms), which under many concurrent posts costs far more than the transactions.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    Column,
    Connection,
    Engine,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Table,
    Text,
    UniqueConstraint,
    create_engine,
    event,
    select,
)
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError, IntegrityError, ProgrammingError

from toolwatch._errors import ToolwatchError

logger = logging.getLogger(__name__)

metadata = MetaData()

machines = Table(
    "machines", metadata,
    Column("id", Integer, primary_key=True),
    Column("name", String(128), nullable=False, unique=True),
    Column("created", Float, nullable=False),
)

tokens = Table(
    "tokens", metadata,
    Column("id", Integer, primary_key=True),
    Column("token_hash", String(64), nullable=False, unique=True),
    # the machine name the token may write to, or "*" for every machine (admin)
    Column("scope", String(128), nullable=False),
    Column("created", Float, nullable=False),
)

operations = Table(
    "operations", metadata,
    Column("id", Integer, primary_key=True),
    Column("machine_id", ForeignKey("machines.id"), nullable=False),
    Column("name", String(128), nullable=False),
    Column("extractor", JSON, nullable=False),
    Column("monitor", JSON, nullable=False),
    Column("teach_in_segments", Integer),
    Column("teach_in_seconds", Float),
    Column("channels", JSON),
    UniqueConstraint("machine_id", "name"),
)

lives = Table(
    "lives", metadata,
    Column("id", Integer, primary_key=True),
    Column("machine_id", ForeignKey("machines.id"), nullable=False),
    Column("tool", String(128), nullable=False),
    Column("operation", String(128), nullable=False),
    # "learning" -> "training" -> "monitoring" (or "failed": see life_failures);
    # "retired" after a tool change
    Column("phase", String(16), nullable=False),
    Column("active", Boolean, nullable=False),
    Column("extractor", JSON, nullable=False),
    Column("monitor_config", JSON, nullable=False),
    Column("teach_in_segments", Integer),
    Column("teach_in_seconds", Float),
    Column("channels", JSON),
    Column("model", Text),  # the trained monitor file's text
    Column("model_version", Integer, nullable=False, default=0),
    Column("state", JSON),  # Monitor.state_dict() after the last scored segment
    Column("n_segments", Integer, nullable=False, default=0),
    Column("started", Float, nullable=False),
    Column("trained_at", Float),
    Column("retired_at", Float),
)
Index("ix_lives_lookup", lives.c.machine_id, lives.c.tool, lives.c.operation, lives.c.active)

segments = Table(
    "segments", metadata,
    Column("id", Integer, primary_key=True),
    Column("machine_id", ForeignKey("machines.id"), nullable=False),
    Column("life_id", ForeignKey("lives.id"), nullable=False),
    Column("segment_id", String(200), nullable=False),
    Column("digest", String(64), nullable=False),
    Column("seq", Integer, nullable=False),
    Column("time", Float, nullable=False),
    Column("phase", String(16), nullable=False),
    Column("features", JSON, nullable=False),
    Column("statistic", Float),
    Column("limit", Float),
    Column("above", Boolean),
    Column("run", Integer),
    Column("alarm", Boolean, nullable=False),
    Column("latency_ms", Float, nullable=False),
    Column("received", Float, nullable=False),
    UniqueConstraint("machine_id", "segment_id"),
)
Index("ix_segments_life", segments.c.life_id, segments.c.seq)

alarms = Table(
    "alarms", metadata,
    Column("id", Integer, primary_key=True),
    Column("machine_id", ForeignKey("machines.id"), nullable=False),
    Column("life_id", ForeignKey("lives.id"), nullable=False),
    Column("segment_row", ForeignKey("segments.id"), nullable=False),
    Column("time", Float, nullable=False),
    Column("statistic", Float, nullable=False),
    Column("limit", Float, nullable=False),
    Column("run", Integer, nullable=False),
)

# the wear estimate of a scored segment, when the life's monitor has one (a bound is NULL
# where the interval is unbounded: too few training lives for its coverage)
wear_estimates = Table(
    "wear_estimates", metadata,
    Column("id", Integer, primary_key=True),
    Column("life_id", ForeignKey("lives.id"), nullable=False),
    Column("segment_row", ForeignKey("segments.id"), nullable=False, unique=True),
    Column("estimate", Float, nullable=False),
    Column("lower", Float),
    Column("upper", Float),
    Column("above", Boolean, nullable=False),
    Column("run", Integer, nullable=False),
    Column("alarm", Boolean, nullable=False),
)

# onsets of the alarm on the wear estimate (lower bound >= limit for run_length segments)
wear_alarms = Table(
    "wear_alarms", metadata,
    Column("id", Integer, primary_key=True),
    Column("machine_id", ForeignKey("machines.id"), nullable=False),
    Column("life_id", ForeignKey("lives.id"), nullable=False),
    Column("segment_row", ForeignKey("segments.id"), nullable=False),
    Column("time", Float, nullable=False),
    Column("estimate", Float, nullable=False),
    Column("lower", Float, nullable=False),
    Column("limit", Float, nullable=False),
    Column("run", Integer, nullable=False),
)

# an operator's acknowledgement of one alarm onset: of the chart (``alarms``) or of the
# wear estimate (``wear_alarms``); "false_alarm" ones are counted in the alarm record
alarm_acks = Table(
    "alarm_acks", metadata,
    Column("id", Integer, primary_key=True),
    Column("machine_id", ForeignKey("machines.id"), nullable=False),
    Column("life_id", ForeignKey("lives.id"), nullable=False),
    Column("kind", String(8), nullable=False),  # "chart" or "wear"
    Column("alarm_id", Integer, nullable=False),  # alarms.id or wear_alarms.id
    Column("reason", String(16), nullable=False),  # worn, broken, false_alarm, other
    Column("operator", String(128), nullable=False),
    Column("note", Text),
    Column("time", Float, nullable=False),
    UniqueConstraint("kind", "alarm_id"),
)

# why the teach-in fit of a life failed (the life's phase is then "failed")
life_failures = Table(
    "life_failures", metadata,
    Column("id", Integer, primary_key=True),
    Column("life_id", ForeignKey("lives.id"), nullable=False, unique=True),
    Column("time", Float, nullable=False),
    Column("error", Text, nullable=False),
)

wear = Table(
    "wear", metadata,
    Column("id", Integer, primary_key=True),
    Column("machine_id", ForeignKey("machines.id"), nullable=False),
    Column("tool", String(128), nullable=False),
    Column("time", Float, nullable=False),
    Column("vb_um", Float, nullable=False),
)


def default_url(directory: str | Path = ".") -> str:
    """The embedded default database: ``toolwatch.db`` (SQLite) in ``directory``."""
    return f"sqlite:///{Path(directory).resolve() / 'toolwatch.db'}"


class Storage:
    """The service's database.

    Parameters
    ----------
    url : str
        SQLAlchemy URL. ``sqlite:///path.db`` is opened in WAL mode;
        ``postgresql+psycopg://user@host:port/db`` for a shared server.
    synchronous : {"NORMAL", "FULL"}
        SQLite's ``synchronous`` setting. In WAL mode ``NORMAL`` (default) keeps every
        committed transaction through a crash or SIGKILL of the service, and skips the
        fsync per commit; only a power loss or OS crash can lose the last commits.
        ``FULL`` syncs every commit (an acknowledged segment survives power loss too).
    pool_size : int
        Connections kept open (threads of the service scoring at once).
    """

    def __init__(self, url: str, synchronous: str = "NORMAL", pool_size: int = 16) -> None:
        try:
            parsed = make_url(url)
        except ArgumentError as exc:
            raise ToolwatchError(
                f"database URL {url!r} is not a SQLAlchemy URL; use sqlite:///file.db or "
                "postgresql+psycopg://user@host:port/db"
            ) from exc
        sync = str(synchronous).upper()
        if sync not in ("NORMAL", "FULL"):
            raise ToolwatchError(f"synchronous must be 'NORMAL' or 'FULL', got {synchronous!r}")
        self.url = url
        self.synchronous = sync
        self.is_sqlite = parsed.get_backend_name() == "sqlite"
        self._write_lock = threading.Lock()
        if self.is_sqlite:
            self.engine: Engine = create_engine(
                url, connect_args={"timeout": 60, "check_same_thread": False},
                pool_size=pool_size, max_overflow=2 * pool_size,
            )
            event.listen(self.engine, "connect", _sqlite_on_connect(sync))
            event.listen(self.engine, "begin", _sqlite_on_begin)
        else:
            self.engine = create_engine(url, pool_pre_ping=True, pool_size=pool_size,
                                        max_overflow=2 * pool_size)
        _create_tables(self.engine)

    @contextmanager
    def read(self) -> Iterator[Connection]:
        """A connection for queries."""
        with self.engine.connect().execution_options(toolwatch_read=True) as conn:
            yield conn

    @contextmanager
    def write(self, machine: str | None = None) -> Iterator[tuple[Connection, int | None]]:
        """A transaction holding the write lock of ``machine``; yields ``(conn, machine_id)``.

        ``machine_id`` is None when the machine is unknown. On SQLite the whole database is
        locked for the transaction (``BEGIN IMMEDIATE``, after this process's own writer
        lock); on PostgreSQL the machine's row. Not re-entrant: one write at a time per
        thread.
        """
        if self.is_sqlite:
            with self._write_lock, self._transaction(machine) as inside:
                yield inside
        else:
            with self._transaction(machine) as inside:
                yield inside

    @contextmanager
    def _transaction(self, machine: str | None) -> Iterator[tuple[Connection, int | None]]:
        with self.engine.begin() as conn:
            machine_id = None
            if machine is not None:
                query = select(machines.c.id).where(machines.c.name == machine)
                if not self.is_sqlite:
                    query = query.with_for_update()
                machine_id = conn.execute(query).scalar_one_or_none()
            yield conn, machine_id

    def dispose(self) -> None:
        """Close every pooled connection."""
        self.engine.dispose()


def _create_tables(engine: Engine, tries: int = 5) -> None:
    # replicas starting together race on CREATE TABLE; the loser retries and finds them.
    # A database of an earlier version gets the tables it lacks (alarm_acks,
    # life_failures): create_all creates only missing tables, and no column was added to
    # an existing one.
    for attempt in range(tries):
        try:
            metadata.create_all(engine)
            return
        except (IntegrityError, ProgrammingError):
            if attempt == tries - 1:
                raise
            time.sleep(0.2 * (attempt + 1))


def _sqlite_on_connect(synchronous: str) -> Any:
    def on_connect(dbapi_connection: Any, _record: Any) -> None:
        # let SQLAlchemy's "begin" event issue BEGIN IMMEDIATE instead of pysqlite's BEGIN
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA synchronous={synchronous}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA busy_timeout=60000")
        cursor.close()

    return on_connect


def _sqlite_on_begin(conn: Connection) -> None:
    read_only = conn.get_execution_options().get("toolwatch_read", False)
    conn.exec_driver_sql("BEGIN" if read_only else "BEGIN IMMEDIATE")
