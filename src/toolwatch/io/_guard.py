"""Parse hostile files in a child process, so a crashing or hanging library cannot take
the reading process with it.

scipy's MAT v5 parser can be made to segfault by one element-type byte, and h5py can spin
for minutes inside the attribute reading of a damaged HDF5 file. Both run here in one
long-lived worker process (started on first use, restarted after it dies), with an
address-space limit and a time limit per file: a crash, a signal or a hang becomes a
one-line :class:`~toolwatch.FileFormatError` naming the file.

Operations
----------
``loadmat``  -- ``scipy.io.loadmat`` in the worker; the numeric variables come back
                through an uncompressed ``.npz`` file (no pickle), see :func:`loadmat`.
``hdf5``     -- a dry run of :func:`toolwatch.io._hdf5.open_hdf5` in the worker (open,
                walk, attributes, sampling rates, the first samples of every channel);
                the caller opens the file itself only when the dry run succeeded.
``mdf``      -- the same dry run for :func:`toolwatch.io._mdf.open_mdf`.

Limits: ``TOOLWATCH_PARSE_TIMEOUT`` (seconds, default 30 plus one second per 20 MB of
file) and ``TOOLWATCH_PARSE_MEMORY`` (bytes, default the larger of 4 GiB and 16 times the
file size). The caller kills the worker at the time limit; the worker also ends itself
(``SIGALRM``) 2 s after it, so a hanging parse cannot outlive a caller that was killed.
An idle worker ends when its caller closes the pipe or exits.
"""

from __future__ import annotations

import atexit
import json
import os
import select
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._errors import FileFormatError

_LOCK = threading.Lock()
_STATE: dict[str, Any] = {"worker": None}

_WHAT = {"loadmat": "MATLAB file (scipy.io.loadmat)", "hdf5": "HDF5 file (h5py)",
         "mdf": "MDF file (asammdf)"}


def _timeout(path: Path) -> float:
    env = os.environ.get("TOOLWATCH_PARSE_TIMEOUT")
    if env:
        return float(env)
    return 30.0 + path.stat().st_size / 20e6


def _memory(path: Path) -> int:
    env = os.environ.get("TOOLWATCH_PARSE_MEMORY")
    if env:
        return int(env)
    return max(4 << 30, 16 * path.stat().st_size)


class _Worker:
    def __init__(self, memory: int) -> None:
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                   MKL_NUM_THREADS="1", TOOLWATCH_GUARD_MEMORY=str(memory))
        self.memory = memory
        self.owner = os.getpid()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "toolwatch.io._guard"], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)

    def ask(self, request: dict[str, Any], timeout: float) -> dict[str, Any] | str:
        """The worker's answer, or why there is none (``"signal 11"``, ``"timeout"``)."""
        proc = self.proc
        assert proc.stdin is not None and proc.stdout is not None
        try:
            proc.stdin.write(json.dumps(request) + "\n")
            proc.stdin.flush()
        except (BrokenPipeError, OSError):
            return self._died()
        ready, _, _ = select.select([proc.stdout], [], [], timeout)
        if not ready:
            self.kill()
            return "timeout"
        line = proc.stdout.readline()
        if not line:
            return self._died()
        answer: dict[str, Any] = json.loads(line)
        return answer

    def _died(self) -> str:
        code = self.proc.wait()
        return f"signal {-code}" if code < 0 else f"exit code {code}"

    def alive(self) -> bool:
        return self.proc.poll() is None and self.owner == os.getpid()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def close(self) -> None:
        if self.proc.poll() is None and self.owner == os.getpid():
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.kill()


def _shutdown() -> None:
    worker = _STATE["worker"]
    if worker is not None:
        worker.close()


atexit.register(_shutdown)


def run(op: str, path: Path, **options: Any) -> dict[str, Any]:
    """Run ``op`` on ``path`` in the worker; its answer, or :class:`FileFormatError`.

    A :class:`FileFormatError` raised in the worker is raised here with the same message.
    """
    timeout, memory = _timeout(path), _memory(path)
    # absolute: the long-lived worker keeps the working directory it was started in
    request = {"op": op, "path": os.path.abspath(path), "timeout": timeout, **options}
    with _LOCK:
        worker: _Worker | None = _STATE["worker"]
        if worker is None or not worker.alive() or worker.memory < memory:
            if worker is not None and worker.owner == os.getpid():
                worker.close()
            worker = _STATE["worker"] = _Worker(memory)
        answer = worker.ask(request, timeout)
        if isinstance(answer, str):
            _STATE["worker"] = None
    if isinstance(answer, str):
        if answer == "timeout":
            raise FileFormatError(
                f"{path.name} could not be parsed within {timeout:g} s (the {_WHAT[op]} "
                "parser hangs on it); the file is damaged: copy it again from its source")
        raise FileFormatError(
            f"{path.name} is a damaged {_WHAT[op]}: its parser crashed on it ({answer}); "
            "copy it again from its source")
    if "error" in answer:
        raise FileFormatError(str(answer["error"]))
    return answer


# ------------------------------------------------------------------ loadmat


def loadmat(path: Path) -> tuple[dict[str, Any], str]:
    """``scipy.io.loadmat(path, simplify_cells=True)`` in the worker.

    Returns
    -------
    variables : dict
        The numeric variables (arrays and scalars; structs as nested dicts); text,
        cells and objects are left out.
    header : str
        The file's text header.
    """
    fd, tmp = tempfile.mkstemp(prefix="toolwatch-mat-", suffix=".npz")
    os.close(fd)
    try:
        answer = run("loadmat", path, out=tmp)
        variables: dict[str, Any] = {}
        with np.load(tmp, allow_pickle=False) as npz:
            for j, keys in enumerate(answer["keys"]):
                node = variables
                for key in keys[:-1]:
                    node = node.setdefault(key, {})
                node[keys[-1]] = npz[f"arr_{j}"]
        return variables, str(answer["header"])
    finally:
        os.unlink(tmp)


def _numeric_leaves(value: Any, keys: list[str], out: list[tuple[list[str], np.ndarray]]
                    ) -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            if isinstance(key, str) and not key.startswith("__"):
                _numeric_leaves(item, [*keys, key], out)
        return
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError):
        return
    if arr.dtype.kind in "iufb":
        out.append((keys, arr))


def _do_loadmat(request: dict[str, Any]) -> dict[str, Any]:
    from scipy.io import loadmat as scipy_loadmat

    path = Path(request["path"])
    try:
        contents = scipy_loadmat(str(path), simplify_cells=True)
    except MemoryError:
        return {"error": f"{path.name} declares more data than it can hold (the MATLAB "
                         "parser ran out of memory); the file is damaged: save it again"}
    except Exception as exc:  # noqa: BLE001 - scipy raises many types on corrupt files
        from toolwatch.io._recording import one_line

        message = one_line(exc)
        return {"error": f"{path.name} is a damaged MATLAB file ({type(exc).__name__}: "
                         f"{message}); save it again from MATLAB"}
    leaves: list[tuple[list[str], np.ndarray]] = []
    _numeric_leaves(contents, [], leaves)
    np.savez(request["out"], *[arr for _, arr in leaves])
    header = contents.get("__header__", b"")
    return {"keys": [keys for keys, _ in leaves],
            "header": header.decode("latin-1").strip() if isinstance(header, bytes) else ""}


# ------------------------------------------------------------------ dry runs


def _do_dry_run(request: dict[str, Any]) -> dict[str, Any]:
    from toolwatch._errors import ToolwatchError

    path = Path(request["path"])
    try:
        if request["op"] == "hdf5":
            from toolwatch.io._hdf5 import open_hdf5_unguarded

            source = open_hdf5_unguarded(path, **request.get("options", {}))
        else:
            from toolwatch.io._mdf import open_mdf_unguarded

            source = open_mdf_unguarded(path)
        try:
            for ch in source.channels.values():
                ch.read(0, min(ch.n_samples, 16))
                ch.read(max(0, ch.n_samples - 16), ch.n_samples)
        finally:
            source.close()
    except ToolwatchError as exc:
        return {"error": str(exc)}
    except MemoryError:
        return {"error": f"{path.name} declares more data than it can hold; the file is "
                         "damaged: copy it again from its source"}
    except Exception as exc:  # noqa: BLE001 - any library failure is a damaged file
        from toolwatch.io._recording import one_line

        message = one_line(exc)
        return {"error": f"{path.name} is a damaged {_WHAT[request['op']]} "
                         f"({type(exc).__name__}: {message}); copy it again from its source"}
    return {"ok": True}


def _serve() -> None:
    import logging
    import math
    import resource
    import signal
    import warnings

    memory = int(os.environ.get("TOOLWATCH_GUARD_MEMORY", 4 << 30))
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        memory = min(memory, hard)  # a limit inherited from the parent stays in force
    resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    logging.disable(logging.CRITICAL)
    warnings.simplefilter("ignore")
    answers = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # anything a library prints goes to stderr, not into the answers
    for line in sys.stdin:
        request = json.loads(line)
        # Backstop if the caller is gone (killed while this parse hangs): SIGALRM's
        # default action ends this process even inside a C call that holds the GIL.
        signal.alarm(math.ceil(float(request.get("timeout", 60.0))) + 2)
        if request["op"] == "loadmat":
            answer = _do_loadmat(request)
        else:
            answer = _do_dry_run(request)
        signal.alarm(0)
        answers.write(json.dumps(answer) + "\n")
        answers.flush()


if __name__ == "__main__":
    _serve()
