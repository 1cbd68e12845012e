"""Process workers and scripts without a ``__main__`` guard: a clear error, not a crash.

Worker processes start by *spawn* (``toolwatch.parallel.ProcessExecutor``, Dask's local
cluster): each imports the calling script again before it takes work. A script that
calls :func:`run_study` (or :func:`run_demo`, :func:`replicate`) at its top level,
outside ``if __name__ == "__main__":``, would start the study again inside every worker;
Python then kills those workers and the pool reports only ``BrokenProcessPool``. Here
the worker stops with one line saying so, and the parent raises a
:class:`~toolwatch._errors.ToolwatchError` with the fix.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator
from concurrent.futures import BrokenExecutor
from contextlib import contextmanager

from toolwatch._errors import ToolwatchError

GUARD_ADVICE = ("put the call under `if __name__ == \"__main__\":` in your script (process "
                "workers start by spawn and import the script again), or pass no executor "
                "to run serially")


def in_spawned_import() -> bool:
    """Whether this process is a worker still importing the parent's main script."""
    return bool(getattr(multiprocessing.current_process(), "_inheriting", False))


def refuse_in_spawned_import(what: str) -> None:
    """Stop a worker process that is running ``what`` while importing the main script.

    Raises
    ------
    SystemExit
        With a one-line message (no traceback): the worker ends and its parent's pool
        breaks, which :func:`pool_errors` turns into a clear error there.
    """
    if in_spawned_import():
        raise SystemExit(f"toolwatch: {what} was called while a worker process imported the "
                         f"main script; {GUARD_ADVICE}")


@contextmanager
def pool_errors(what: str) -> Iterator[None]:
    """Turn a broken worker pool into a :class:`ToolwatchError` naming the likely cause."""
    try:
        yield
    except BrokenExecutor as exc:  # the pool's own traceback says nothing more
        raise ToolwatchError(
            f"the worker processes of {what} stopped ({type(exc).__name__}); if {what} runs "
            f"from a script, {GUARD_ADVICE}; otherwise a worker was killed (out of memory?)"
        ) from None
