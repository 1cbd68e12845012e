"""The batch: plan the snapshots of every recording, run them in an executor, merge."""

from __future__ import annotations

import functools
import logging
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, overload

from toolwatch._errors import DataError
from toolwatch.extract._summary import ExtractionSummary, _reason, warning_summary
from toolwatch.extract._table import _Table
from toolwatch.extract._worker import (
    _close_recording,
    _extract_segment,
    _file_meta,
    _Outcome,
    _ReadSpec,
    _SharedExtractors,
    _Task,
)
from toolwatch.features._base import FeatureExtractor
from toolwatch.features._table import META_COLUMNS
from toolwatch.parallel import Executor, SerialExecutor

__all__ = ["extract_features", "make_executor", "make_extractor"]

logger = logging.getLogger(__name__)


def _plan(files: list[str], tables: Mapping[str, _Table], spec: _ReadSpec,
          file_meta: Mapping[str, Mapping[str, Any]]
          ) -> tuple[list[_Task], dict[str, dict[str, Any]], list[tuple[str, str]]]:
    """Open every file once: its snapshots still to do per feature set, and its metadata.

    Returns the tasks (file order, then snapshot order), the metadata per file and the
    files that could not be opened, with the reason.
    """
    from toolwatch.io import read

    tasks: list[_Task] = []
    meta_of: dict[str, dict[str, Any]] = {}
    unreadable: list[tuple[str, str]] = []
    for path in files:
        try:
            with read(path, channels=spec.channels, fs=spec.fs) as rec:
                n = rec.n_segments(spec.length, spec.every)
                meta_of[path] = {**_file_meta(rec.metadata), **file_meta.get(path, {})}
        except Exception as exc:  # noqa: BLE001 - an unreadable file is a row, not the end
            logger.warning("skipping %s: %s", path, exc)
            unreadable.append((path, _reason(exc)))
            continue
        mine = []
        for k in range(n):
            sets = tuple(name for name, table in tables.items()
                         if (path, k) not in table.done)
            for name in set(tables) - set(sets):
                tables[name].n_skipped += 1
            if sets:
                mine.append(_Task(path, k, sets, last=False))
        if mine:
            mine[-1] = _Task(mine[-1].file, mine[-1].segment, mine[-1].sets, last=True)
        tasks += mine
    return tasks, meta_of, unreadable


@overload
def extract_features(
    files: Sequence[str | os.PathLike[str]],
    output: str | os.PathLike[str],
    extractor: FeatureExtractor,
    *,
    channels: Sequence[str | int] | None = ...,
    fs: float | None = ...,
    length: float = ...,
    every: float = ...,
    executor: Executor | None = ...,
    chunksize: int | None = ...,
    progress: Callable[[int, int], None] | None = ...,
    file_meta: Mapping[str, Mapping[str, Any]] | None = ...,
    overwrite: bool = ...,
    flush_every: int = ...,
) -> ExtractionSummary: ...


@overload
def extract_features(
    files: Sequence[str | os.PathLike[str]],
    output: Mapping[str, str | os.PathLike[str]],
    extractor: Mapping[str, FeatureExtractor],
    *,
    channels: Sequence[str | int] | None = ...,
    fs: float | None = ...,
    length: float = ...,
    every: float = ...,
    executor: Executor | None = ...,
    chunksize: int | None = ...,
    progress: Callable[[int, int], None] | None = ...,
    file_meta: Mapping[str, Mapping[str, Any]] | None = ...,
    overwrite: bool = ...,
    flush_every: int = ...,
) -> dict[str, ExtractionSummary]: ...


def extract_features(
    files: Sequence[str | os.PathLike[str]],
    output: Any,
    extractor: Any,
    *,
    channels: Sequence[str | int] | None = None,
    fs: float | None = None,
    length: float = 1.0,
    every: float = 5.0,
    executor: Executor | None = None,
    chunksize: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    file_meta: Mapping[str, Mapping[str, Any]] | None = None,
    overwrite: bool = False,
    flush_every: int = 64,
) -> ExtractionSummary | dict[str, ExtractionSummary]:
    """Extract the features of every snapshot of every recording into Parquet tables.

    Parameters
    ----------
    files : sequence of path
        Recordings in any format :func:`toolwatch.io.read` reads.
    output : path or mapping of str to path
        The feature table (``.parquet``); with several feature sets, one table per set
        (same keys as ``extractor``). If a table exists (or part files of an interrupted
        run do), the run resumes: segments present with status ``"ok"`` are skipped.
    extractor : FeatureExtractor or mapping of str to FeatureExtractor
        E.g. ``NofrfExtractor()``, or ``{"nofrf": NofrfExtractor(), "stats":
        SignalStatsExtractor()}`` to compute several feature sets from one read of each
        snapshot; picklable.
    channels : (input, output), optional
        Channel names or indices, passed to :func:`toolwatch.io.read`.
    fs : float, optional
        Sampling rate in Hz where the files do not store it.
    length, every : float
        Snapshot length and spacing in seconds (paper: 1 s every 5 s).
    executor : Executor, optional
        Where the reading and extraction run (default
        :class:`~toolwatch.parallel.SerialExecutor`). The caller owns it (and closes it).
    chunksize : int, optional
        Snapshots per task sent to a worker.
    progress : callable, optional
        ``progress(done, total)``: snapshots finished and to do in this run, called once
        with ``done=0`` after planning and after every finished chunk.
    file_meta : mapping, optional
        Per file path, ``tool``/``layer``/``round``/``wear`` to write in its rows;
        overrides the same keys found in the recording's metadata. ``wear`` may be a
        callable of the snapshot's time in the file (a wear log joined by time,
        :class:`toolwatch.extract.WearTimeline`); other keys become further columns (a
        manifest's extra columns, :func:`toolwatch.extract.file_metadata`).
    overwrite : bool
        Discard existing outputs and part files instead of resuming.
    flush_every : int
        Rows per part file: at most this many finished rows per table are lost to a crash.

    Returns
    -------
    ExtractionSummary or dict of str to ExtractionSummary
        One summary, or one per feature set when ``extractor`` is a mapping.

    Raises
    ------
    DataError
        Nothing to extract, bad parameters, or an existing output made with a different
        configuration (resume would mix tables).

    Notes
    -----
    The planning step opens every recording once in this process (snapshot count,
    metadata); the snapshots are read in the workers, each worker keeping its current
    recording open between its snapshots, so only file names and feature vectors cross
    between processes, and each snapshot is read once whatever the number of feature
    sets. At most a few snapshots per worker are in flight, so memory stays bounded
    whatever the length of a recording.

    Warnings an extractor raises (e.g. ``NofrfConvergenceWarning``) are recorded per
    segment in the table's ``warnings`` column instead of being shown, and summarised
    per category in :attr:`ExtractionSummary.warnings` (:func:`warning_summary`).

    The ``extraction`` entry of the table's metadata (channels, fs, length, every) must
    match for a resume.
    """
    single = not isinstance(extractor, Mapping)
    extractors: dict[str, FeatureExtractor] = ({"features": extractor} if single
                                               else dict(extractor))
    outputs = {"features": output} if single else output
    if not single and (not isinstance(outputs, Mapping) or set(outputs) != set(extractors)):
        raise DataError("with several feature sets, give one output table per set: a "
                        f"mapping with the keys {', '.join(extractors)}")
    if single and isinstance(output, Mapping):
        raise DataError("several output tables need several extractors: pass a mapping of "
                        "feature-set name to extractor with the same keys")
    summaries = _extract_sets(files, dict(outputs), extractors, channels=channels, fs=fs,
                              length=length, every=every, executor=executor,
                              chunksize=chunksize, progress=progress, file_meta=file_meta,
                              overwrite=overwrite, flush_every=flush_every)
    return summaries["features"] if single else summaries


def _extract_sets(
    files: Sequence[str | os.PathLike[str]],
    outputs: dict[str, Any],
    extractors: dict[str, FeatureExtractor],
    *,
    channels: Sequence[str | int] | None,
    fs: float | None,
    length: float,
    every: float,
    executor: Executor | None,
    chunksize: int | None,
    progress: Callable[[int, int], None] | None,
    file_meta: Mapping[str, Mapping[str, Any]] | None,
    overwrite: bool,
    flush_every: int,
) -> dict[str, ExtractionSummary]:
    started = time.perf_counter()
    if not files:
        raise DataError("no recordings given; pass one or more files to extract")
    if not extractors:
        raise DataError("no feature set given; pass an extractor")
    if isinstance(flush_every, bool) or not isinstance(flush_every, int) or flush_every < 1:
        raise DataError(f"flush_every must be a positive integer, got {flush_every!r}")
    paths: dict[str, Path] = {}
    for name, output in outputs.items():
        out = Path(output).expanduser()
        if out.suffix.lower() != ".parquet":
            raise DataError(f"the feature table must be a .parquet file, got {out.name}; "
                            "use e.g. -o features.parquet")
        if not out.parent.is_dir():
            raise DataError(f"folder {out.parent} of the output does not exist; create it "
                            "first")
        paths[name] = out
    if len({p.resolve() for p in paths.values()}) < len(paths):
        raise DataError("two feature sets were given the same output table; give each its "
                        "own .parquet file")
    extraction = {"channels": None if channels is None else [str(c) for c in channels],
                  "fs": None if fs is None else float(fs),
                  "length": float(length), "every": float(every)}
    resolved = [str(Path(f).expanduser().resolve()) for f in files]
    run_id = f"{time.time_ns():x}-{os.getpid()}"
    tables = {name: _Table(paths[name], ex, extraction, resolved, overwrite, flush_every,
                           run_id) for name, ex in extractors.items()}
    spec = _ReadSpec(None if channels is None else tuple(channels),
                     None if fs is None else float(fs), float(length), float(every))
    given_meta = {str(Path(k).expanduser().resolve()): dict(v)
                  for k, v in (file_meta or {}).items()}
    tasks, meta_of, unreadable = _plan(resolved, tables, spec, given_meta)
    fixed = {*META_COLUMNS, "warnings"}
    extra = sorted({k for m in given_meta.values() for k in m} - fixed)
    for table in tables.values():
        table.meta_of = meta_of
        table.extra_columns = [c for c in extra if c not in table.info_columns
                               and c not in table.names]
    executor = executor if executor is not None else SerialExecutor()
    state = {"done": 0, "total": len(tasks)}
    if progress is not None:
        progress(0, len(tasks))

    def on_chunk(n: int) -> None:
        state["done"] += n
        if progress is not None:
            progress(state["done"], state["total"])

    fn = functools.partial(_extract_segment, _SharedExtractors(extractors), spec)
    try:
        for result in executor.map(fn, tasks, chunksize=chunksize, progress=on_chunk):
            for name, outcome in result.outcomes.items():
                tables[name].add(result.file, result.segment, result.time, outcome)
    finally:
        _close_recording()
        for table in tables.values():
            table.flush()
    summaries = {}
    for name, table in tables.items():
        for path, reason in unreadable:
            table.add(path, None, math.nan, _Outcome(None, reason))
        table.flush()
        rows = table.merge()
        errors, texts = rows.column("error"), rows.column("warnings")
        failed = [i for i, status in enumerate(rows.status) if status != "ok"]
        segments = [i for i, k in enumerate(rows.segment) if k is not None]
        summaries[name] = ExtractionSummary(
            output=table.output, n_files=len(resolved), n_segments=len(rows.file),
            n_skipped=table.n_skipped, n_extracted=table.n_extracted,
            n_failed=table.n_failed,
            failures=[{"file": str(rows.file[i]), "segment": rows.segment[i],
                       "error": "<NA>" if errors[i] is None else str(errors[i])}
                      for i in failed],
            warnings=warning_summary([texts[i] for i in segments],
                                     [f"{Path(str(rows.file[i])).name} segment "
                                      f"{rows.segment[i]}" for i in segments]),
            elapsed=time.perf_counter() - started,
        )
    return summaries


def make_extractor(kind: str) -> FeatureExtractor:
    """The CLI's ``--features`` choice: ``"nofrf"`` (paper defaults) or ``"stats"``."""
    if kind == "stats":
        from toolwatch.features import SignalStatsExtractor

        return SignalStatsExtractor()
    if kind == "nofrf":
        from toolwatch.features import NofrfExtractor

        return NofrfExtractor()
    raise DataError(f"unknown feature set {kind!r}; use 'nofrf' or 'stats'")


def make_executor(
    workers: int | None = None, scheduler: str | None = None, dask_local: bool = False
) -> Executor:
    """The CLI's executor: local processes (default), a Dask scheduler or a local cluster.

    ``workers=None`` uses every core this process may run on; one worker (or one core)
    runs serially in this process.
    """
    from toolwatch.parallel import available_cores, get_executor

    chosen = [name for name, on in (("--workers", workers is not None),
                                    ("--scheduler", scheduler is not None),
                                    ("--dask-local", dask_local)) if on]
    if len(chosen) > 1 and chosen != ["--workers", "--dask-local"]:
        raise DataError(f"choose one of --workers, --scheduler and --dask-local, got "
                        f"{' and '.join(chosen)}")
    if scheduler is not None:
        return get_executor("dask", address=scheduler)
    if dask_local:
        return get_executor("dask", n_workers=workers)
    n = available_cores() if workers is None else workers
    if n == 1:
        return get_executor("serial")
    return get_executor("processes", n_workers=n)

