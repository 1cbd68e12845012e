"""Read many (damaged) files in a long-lived child process, catching crashes, signals, hangs.

One child process reads file after file (``read``, ``data()``, ``segments()`` and
``describe``) and answers one JSON line per file; it is restarted after it dies by a
signal, exits, or takes longer than the time limit on one file, and that file is
recorded with the outcome. The child runs with an address-space limit, so a reader that
allocates what a forged header declares shows up as a crash (MemoryError), not as a
machine out of memory.

Outcomes: ``ok`` (read), ``refused`` (a :class:`~toolwatch.ToolwatchError`, the one line
kept), ``crash`` (any other exception, or a refusal whose message is not one line),
``signal`` (the child died by a signal), ``hang`` (over the time limit). The child's
parser guard (:mod:`toolwatch.io._guard`) gets half the time limit, so a parser that
hangs is refused by the guard before the harness would call it a hang.

Used by ``tests/io/test_io_fuzz.py`` and ``benchmarks/fuzz_readers.py``.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

#: Address-space limit of the child (bytes).
MEMORY_LIMIT = 2 << 30
#: Time limit per file (seconds).
TIMEOUT = 10.0


@dataclass(frozen=True)
class Outcome:
    """What happened to one file."""

    path: str
    outcome: str
    detail: str
    seconds: float


def _exercise(path: Path) -> None:
    from toolwatch.io import describe, read
    from toolwatch.io._fuzz import FS

    fs = FS if path.suffix.casefold() == ".npy" else None
    with read(path, fs=fs) as rec:
        rec.data()
        length = rec.duration / 4 if rec.n_samples >= 8 else rec.duration
        for _ in rec.segments(length=length, every=length, on_invalid="keep"):
            pass
    describe(path, fs=fs)


def _classify(path: Path) -> tuple[str, str]:
    from toolwatch._errors import ToolwatchError

    try:
        _exercise(path)
    except ToolwatchError as exc:
        message = str(exc)
        if "\n" in message or not message.strip():
            return "crash", f"not a one-line message: {message!r}"
        return "refused", message
    except Exception as exc:  # noqa: BLE001 - what the fuzz suite is looking for
        return "crash", f"{type(exc).__name__}: {exc}"[:500]
    return "ok", ""


def _die_with_parent() -> None:
    """Linux: be killed when the harness dies (prctl PR_SET_PDEATHSIG), no orphans."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    parent = os.getppid()
    ctypes.CDLL(None).prctl(1, int(signal.SIGKILL))  # 1 = PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the harness died before prctl took effect
        os._exit(1)


def _worker() -> None:
    import logging
    import resource
    import warnings

    limit = int(os.environ.get("TOOLWATCH_FUZZ_MEMORY", MEMORY_LIMIT))
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    _die_with_parent()
    logging.disable(logging.CRITICAL)
    warnings.simplefilter("ignore")
    import toolwatch.io  # noqa: F401 - import before answering, so the first file is timed fairly

    out = sys.stdout
    out.write("ready\n")
    out.flush()
    for line in sys.stdin:
        path = Path(line.rstrip("\n"))
        outcome, detail = _classify(path)
        out.write(json.dumps({"outcome": outcome, "detail": detail}) + "\n")
        out.flush()


class _Child:
    def __init__(self, timeout: float = TIMEOUT) -> None:
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                   MKL_NUM_THREADS="1", PYTHONFAULTHANDLER="0")
        # the parser guard must give up before this harness calls the file a hang
        env.setdefault("TOOLWATCH_PARSE_TIMEOUT", f"{timeout / 2:g}")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "toolwatch.io._fuzzrun"], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
        assert self.proc.stdout is not None
        ready = self.proc.stdout.readline()
        if ready.strip() != "ready":
            self.proc.kill()
            raise RuntimeError("the fuzz worker did not start")

    def ask(self, path: str, timeout: float) -> tuple[str, str]:
        proc = self.proc
        assert proc.stdin is not None and proc.stdout is not None
        try:
            proc.stdin.write(path + "\n")
            proc.stdin.flush()
        except BrokenPipeError:
            return self._died()
        ready, _, _ = select.select([proc.stdout], [], [], timeout)
        if not ready:
            proc.kill()
            proc.wait()
            return "hang", f"no answer in {timeout:g} s"
        line = proc.stdout.readline()
        if not line:
            return self._died()
        answer = json.loads(line)
        return str(answer["outcome"]), str(answer["detail"])

    def _died(self) -> tuple[str, str]:
        code = self.proc.wait()
        if code < 0:
            return "signal", f"killed by signal {-code}"
        return "crash", f"the worker exited with code {code}"

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def read_all(paths: Iterable[str | os.PathLike[str]], timeout: float = TIMEOUT
             ) -> Iterator[Outcome]:
    """Read every file in a child process; yield one :class:`Outcome` per file, in order."""
    child: _Child | None = None
    try:
        for path in paths:
            if child is None or not child.alive:
                if child is not None:
                    child.close()
                child = _Child(timeout)
            t0 = time.perf_counter()
            outcome, detail = child.ask(str(path), timeout)
            yield Outcome(str(path), outcome, detail, time.perf_counter() - t0)
    finally:
        if child is not None:
            child.close()


if __name__ == "__main__":
    _worker()
