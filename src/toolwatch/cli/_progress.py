"""Progress of long commands on stderr: bars on a terminal, log lines without one.

One :class:`StageProgress` serves every long command (``study``, ``demo``, ``replicate``,
``simulate``, ``extract``). Work reports ``progress(stage, done, total)``; a stage that
reports ``done = 0`` when it starts shows at once with its total.

- On a terminal each stage gets a Rich bar with done/total, elapsed time and ETA; the
  bars stay on screen when the command ends (the final summary).
- Without a terminal (a log file, CI, a pipe) a plain line per running stage one second
  after it starts, then every ``interval`` seconds, from a timer (so a stage whose first
  item takes a minute still says it is running), and one line when a stage completes:
  ``features (nofrf, stats): 1200/3240 (37 %), 20 s elapsed, ETA 34 s``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.console import Console

    from toolwatch.cli._common import LazyConsole

#: Seconds between two log lines of a stage when stderr is not a terminal.
LOG_INTERVAL_S = 5.0
#: Seconds after its start that a stage still running logs its first line.
FIRST_LINE_S = 1.0


@dataclass
class _Stage:
    name: str
    total: int | None
    start: float
    done: int = 0
    finished: bool = False
    task: Any = None


def _duration(seconds: float) -> str:
    """``"34 s"``, ``"2 min 5 s"``, ``"1 h 3 min"``."""
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60} s"
    return f"{s // 3600} h {(s % 3600) // 60} min"


class StageProgress:
    """``progress(stage, done, total)`` for any number of stages, shown on stderr.

    Parameters
    ----------
    console : rich.console.Console
        Where to draw (the CLI's stderr console).
    enabled : bool
        False: nothing is shown (the calls still count).
    interval : float
        Seconds between log lines without a terminal.
    terminal : bool, optional
        Force the terminal (bars) or the log-line mode; default ``console.is_terminal``.
    clock : callable
        Seconds, monotonic (tests pass a fake one).
    timer : bool
        Without a terminal, log from a background timer every ``interval`` s (tests turn
        it off and call :meth:`tick`).

    Examples
    --------
    >>> import io
    >>> from rich.console import Console
    >>> out = io.StringIO()
    >>> now = [0.0]
    >>> with StageProgress(Console(file=out), terminal=False, clock=lambda: now[0],
    ...                    timer=False) as progress:
    ...     progress("features", 0, 4)
    ...     now[0] = 6.0
    ...     progress("features", 1, 4)
    ...     now[0] = 8.0
    ...     progress("features", 4, 4)
    >>> print(out.getvalue(), end="")
    features: 1/4 (25 %), 6 s elapsed, ETA 18 s
    features: 4/4 done in 8 s
    """

    def __init__(
        self,
        console: Console | LazyConsole,
        *,
        enabled: bool = True,
        interval: float = LOG_INTERVAL_S,
        terminal: bool | None = None,
        clock: Callable[[], float] = time.monotonic,
        timer: bool = True,
    ) -> None:
        # the CLI's consoles are made on first use (toolwatch.cli._common.LazyConsole)
        self.console: Console = (console.resolve() if hasattr(console, "resolve")
                                 else console)
        self.enabled = enabled
        self.interval = float(interval)
        self.terminal = self.console.is_terminal if terminal is None else terminal
        self.clock = clock
        self.stages: dict[str, _Stage] = {}
        self._lock = threading.Lock()
        self._last_log: dict[str, float] = {}
        self._bar: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._use_timer = timer

    # context management ----------------------------------------------------------------
    def __enter__(self) -> StageProgress:
        if not self.enabled:
            return self
        if self.terminal:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                console=self.console, transient=False)
            self._bar.start()
        elif self._use_timer:
            self._thread = threading.Thread(target=self._run_timer, daemon=True,
                                            name="toolwatch-progress")
            self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Stop the bars (they stay on screen) or the log timer."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.interval + 1.0)
            self._thread = None
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    # reporting -------------------------------------------------------------------------
    def __call__(self, stage: str, done: int, total: int | None) -> None:
        """``done`` of ``total`` units of ``stage`` are finished (``done = 0``: it starts)."""
        now = self.clock()
        total = int(total) if total else None
        with self._lock:
            st = self.stages.get(stage)
            if st is None or (st.finished and done < st.done):
                st = self.stages[stage] = _Stage(stage, total, now)
                new = True
            else:
                new = False
            st.done, st.total = int(done), total if total is not None else st.total
            complete = st.total is not None and st.done >= st.total
            if not self.enabled:
                st.finished = complete
                return
            if self.terminal:
                self._draw(st, new)
                st.finished = complete
                return
            if complete and not st.finished:
                st.finished = True
                self._print(f"{stage}: {st.done}/{st.total} done in "
                            f"{_duration(now - st.start)}")
            elif new:  # the first line after FIRST_LINE_S: bad input fails before it
                self._last_log[stage] = now - self.interval + min(FIRST_LINE_S, self.interval)
            elif now - self._last_log.get(stage, st.start) >= self.interval:
                self._log(st, now)

    def advance(self, stage: str, n: int, total: int | None = None) -> None:
        """``n`` more units of ``stage`` are finished."""
        st = self.stages.get(stage)
        done = (st.done if st is not None else 0) + int(n)
        self(stage, done, total if total is not None else (st.total if st else None))

    def tick(self) -> None:
        """Log a line for every running stage whose last line is ``interval`` s old."""
        if not self.enabled or self.terminal:
            return
        now = self.clock()
        with self._lock:
            for st in self.stages.values():
                if not st.finished and now - self._last_log.get(st.name, st.start) \
                        >= self.interval:
                    self._log(st, now)

    # internals -------------------------------------------------------------------------
    def _draw(self, st: _Stage, new: bool) -> None:
        if new or st.task is None:
            st.task = self._bar.add_task(st.name, total=st.total)
        self._bar.update(st.task, completed=st.done, total=st.total)

    def _log(self, st: _Stage, now: float) -> None:
        elapsed = now - st.start
        if st.total:
            share = f" ({100 * st.done / st.total:.0f} %)"
            eta = (f", ETA {_duration(elapsed * (st.total - st.done) / st.done)}"
                   if st.done else "")
        else:
            share, eta = "", ""
        self._print(f"{st.name}: {st.done}/{st.total or '?'}{share}, "
                    f"{_duration(elapsed)} elapsed{eta}")
        self._last_log[st.name] = now

    def _print(self, line: str) -> None:
        self.console.print(line, highlight=False, markup=False, soft_wrap=True)

    def _run_timer(self) -> None:
        while not self._stop.wait(min(self.interval, FIRST_LINE_S) / 2):
            self.tick()


def stage_progress(console: Console | LazyConsole, *, enabled: bool = True
                   ) -> StageProgress:
    """The CLI's progress display on ``console`` (stderr): use as a context manager and
    pass it as the ``progress`` callback."""
    return StageProgress(console, enabled=enabled)
