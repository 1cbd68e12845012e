"""Folder watcher: the service for a DAQ that writes one file per segment into a folder.

For shops without network integration: each new ``.npy`` (``(2, n)`` array) or ``.tdms``
file is one segment, scored by the same :class:`MonitoringEngine` and kept in the same
database as posted segments. The segment id is the file name, so restarting the watcher
(which first scores the files already there) changes nothing for files scored before.

With a segmentation (``length``, ``every``: a trained monitor file's ``extraction``, see
:func:`monitor_extraction`) each file is a recording in any format
:func:`toolwatch.io.read` reads, cut into the same snapshots as the training table; each
snapshot is one segment, id ``"<file name>#<k>"``.
A file is read when the writer closes it (inotify) or when its size and modification
time have not changed for ``settle`` seconds; files are scored in name order (a DAQ
numbers its segments), so a complete file waits for an earlier one still being written.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sqlalchemy import select
from watchdog.events import FileSystemEvent, FileSystemEventHandler

from toolwatch._errors import ToolwatchError
from toolwatch.service._auth import ensure_machine
from toolwatch.service._engine import MonitoringEngine
from toolwatch.service._results import SegmentResult
from toolwatch.service._storage import Storage, lives, machines
from toolwatch.service._upload import UploadLimits, parse_segment, segment_digest

logger = logging.getLogger(__name__)

SUFFIXES = (".npy", ".tdms")


class FolderWatcher:
    """Score every segment file that appears in ``directory``.

    Parameters
    ----------
    engine : MonitoringEngine
        Where segments are scored and stored.
    directory : str or Path
        The folder the DAQ writes into (not recursive).
    machine, tool, operation : str
        Whose segments these are.
    fs : float, optional
        Sampling rate of ``.npy`` files (TDMS files carry theirs).
    settle : float
        Seconds a file must stay unchanged before it is read when no close event comes.
    on_result : callable, optional
        Called with each :class:`SegmentResult`, or with ``(path, error)`` for a file that
        cannot be scored.
    limits : UploadLimits
        The same limits as for posted segments.
    length, every : float, optional
        Snapshot length and spacing in s: each file is a recording cut into snapshots
        (:meth:`toolwatch.io.Recording.segments`), as the training table's were. None
        (default): each file is one segment.
    channels : (str, str), optional
        Input and output channel of the recordings (with ``length``; default the file's
        roles or the life's TDMS channels).
    """

    def __init__(
        self,
        engine: MonitoringEngine,
        directory: str | os.PathLike[str],
        machine: str,
        tool: str,
        operation: str = "default",
        fs: float | None = None,
        settle: float = 0.5,
        on_result: Callable[[Any], None] | None = None,
        limits: UploadLimits | None = None,
        length: float | None = None,
        every: float | None = None,
        channels: tuple[str, str] | None = None,
    ) -> None:
        self.engine = engine
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise ToolwatchError(f"{self.directory} is not a folder; give the folder the DAQ "
                                 "writes its segment files into")
        self.machine, self.tool, self.operation = machine, tool, operation
        self.fs = fs
        self.settle = settle
        self.on_result = on_result
        self.limits = limits or UploadLimits()
        if (length is None) != (every is None):
            raise ToolwatchError("give the snapshot length and every together, or neither")
        self.length, self.every, self.channels = length, every, channels
        self.suffixes = SUFFIXES if length is None else _recording_suffixes()
        self._pending: dict[Path, tuple[float, int, float]] = {}
        self._ready: set[Path] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._observer: Any = None
        self._thread: threading.Thread | None = None
        self.n_scored = 0
        self.n_failed = 0

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> FolderWatcher:
        """Queue the files already there, then watch for new ones in the background."""
        from watchdog.observers import Observer

        now = time.time()
        for path in sorted(self.directory.iterdir()):
            try:
                settled = now - path.stat().st_mtime > self.settle
            except FileNotFoundError:
                continue
            if settled and path.suffix.lower() in self.suffixes \
                    and not path.name.startswith("."):
                self._score(path)
            else:
                self._saw(path)
        self._observer = Observer()
        self._observer.schedule(_Handler(self), str(self.directory), recursive=False)
        self._observer.start()
        self._thread = threading.Thread(target=self._run, name="toolwatch-watch", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop watching (files already queued and settled are scored first)."""
        self._stop.set()
        if self._observer is not None:
            self._observer.stop()
            self._observer.join(5)
        if self._thread is not None:
            self._thread.join(30)

    def __enter__(self) -> FolderWatcher:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def score_existing(self) -> int:
        """Score the segment files already in the folder, in name order; return the count."""
        paths = [p for p in sorted(self.directory.iterdir())
                 if p.suffix.lower() in self.suffixes and not p.name.startswith(".")]
        for path in paths:
            self._score(path)
        return len(paths)

    # ---------------------------------------------------------------- events
    def _saw(self, path: Path, closed: bool = False) -> None:
        if path.suffix.lower() not in self.suffixes or path.name.startswith("."):
            return
        with self._lock:
            if closed:
                self._ready.add(path)
            self._pending.setdefault(path, (0.0, -1, time.monotonic()))

    def _run(self) -> None:
        while not self._stop.is_set():
            self.poll()
            self._stop.wait(0.1)
        self.poll()

    def poll(self) -> int:
        """Score the queued files that are complete; return how many were handled."""
        now = time.monotonic()
        due: list[Path] = []
        with self._lock:
            for path, (mtime, size, since) in list(self._pending.items()):
                try:
                    st = path.stat()
                except FileNotFoundError:
                    del self._pending[path]
                    continue
                if path in self._ready or (
                        (st.st_mtime, st.st_size) == (mtime, size) and now - since >= self.settle):
                    due.append(path)
                    del self._pending[path]
                    self._ready.discard(path)
                elif (st.st_mtime, st.st_size) != (mtime, size):
                    self._pending[path] = (st.st_mtime, st.st_size, now)
            # segments are scored in file-name order: a complete file waits for earlier ones
            first_open = min((p.name for p in self._pending), default=None)
            if first_open is not None:
                for path in [p for p in due if p.name > first_open]:
                    due.remove(path)
                    self._pending[path] = (0.0, -1, now)
                    self._ready.add(path)
        for path in sorted(due):
            self._score(path)
        return len(due)

    def _score(self, path: Path) -> None:
        if self.length is not None:
            self._score_snapshots(path)
            return
        try:
            config = self.engine.life_config(self.machine, self.tool, self.operation)
            data = parse_segment(path.read_bytes(), self.fs, self.limits, config.channels)
            result = self.engine.score_segment(
                self.machine, self.tool, self.operation, path.name, data.u, data.y, data.fs,
                data.digest, at=path.stat().st_mtime, config=config)
        except (ToolwatchError, OSError) as exc:
            self.n_failed += 1
            logger.error("%s: %s", path.name, exc)
            if self.on_result is not None:
                self.on_result((path, exc))
            return
        self.n_scored += 1
        if self.on_result is not None:
            self.on_result(result)


    def _score_snapshots(self, path: Path) -> None:
        """Cut a recording into the training snapshots and score each as one segment."""
        from toolwatch.io import read

        assert self.length is not None and self.every is not None
        try:
            config = self.engine.life_config(self.machine, self.tool, self.operation)
            channels = self.channels or config.channels
            at = path.stat().st_mtime
            with read(path, channels=channels, fs=self.fs) as rec:
                segments = list(rec.segments(self.length, self.every, on_invalid="keep"))
        except (ToolwatchError, OSError) as exc:
            self._failed(path, exc)
            return
        if not segments:
            self._failed(path, ToolwatchError(
                f"{path.name} is shorter than one snapshot of {self.length:g} s"))
            return
        for seg in segments:
            name = Path(f"{path.name}#{seg.index}")
            try:
                if seg.problems:
                    raise ToolwatchError("; ".join(seg.problems))
                result = self.engine.score_segment(
                    self.machine, self.tool, self.operation, name.name, seg.u, seg.y,
                    seg.fs, segment_digest(seg.u, seg.y, seg.fs), at=at + seg.start,
                    config=config)
            except ToolwatchError as exc:
                self._failed(name, exc)
                continue
            self.n_scored += 1
            if self.on_result is not None:
                self.on_result(result)

    def _failed(self, path: Path, exc: Exception) -> None:
        self.n_failed += 1
        logger.error("%s: %s", path.name, exc)
        if self.on_result is not None:
            self.on_result((path, exc))


def _recording_suffixes() -> tuple[str, ...]:
    from toolwatch.io import supported_formats

    return tuple(supported_formats())


def monitor_extraction(monitor_text: str) -> dict[str, Any] | None:
    """The ``extraction`` a monitor file stores (channels, fs, length, every), or None."""
    import json

    try:
        doc = json.loads(monitor_text)
    except json.JSONDecodeError:
        return None
    extraction = doc.get("extraction") if isinstance(doc, dict) else None
    return extraction if isinstance(extraction, dict) else None


class _Handler(FileSystemEventHandler):
    """watchdog event handler feeding :meth:`FolderWatcher._saw`."""

    def __init__(self, watcher: FolderWatcher) -> None:
        super().__init__()
        self.watcher = watcher

    def dispatch(self, event: FileSystemEvent) -> None:
        if event.is_directory:
            return
        kind = event.event_type
        if kind == "moved":
            self.watcher._saw(Path(os.fsdecode(event.dest_path)), closed=True)
        elif kind in ("created", "modified"):
            self.watcher._saw(Path(os.fsdecode(event.src_path)))
        elif kind == "closed":
            self.watcher._saw(Path(os.fsdecode(event.src_path)), closed=True)


def watch_setup(
    storage: Storage,
    machine: str,
    tool: str,
    operation: str,
    monitor_text: str,
    extractor: dict[str, Any] | None = None,
) -> tuple[MonitoringEngine, int]:
    """An engine on ``storage`` whose tool is monitored by ``monitor_text``.

    A new life is registered only when the tool has no active life under this monitor
    file, so restarting the watcher continues the same chart.
    """
    ensure_machine(storage, machine)
    engine = MonitoringEngine(storage)
    with storage.read() as conn:
        row = conn.execute(select(lives.c.id, lives.c.model).join(
            machines, machines.c.id == lives.c.machine_id).where(
            machines.c.name == machine, lives.c.tool == tool, lives.c.operation == operation,
            lives.c.active.is_(True))).first()
    if row is not None and row.model == monitor_text:
        return engine, int(row.id)
    return engine, engine.register_monitor(machine, tool, operation, monitor_text, extractor)


def result_line(item: SegmentResult | tuple[Path, Exception]) -> dict[str, Any]:
    """A JSON-ready line for one watcher result."""
    if isinstance(item, SegmentResult):
        return item.to_dict()
    path, exc = item
    return {"segment_id": path.name, "error": " ".join(str(exc).split())}
