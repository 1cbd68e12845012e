"""Worker side of a batch: read one snapshot and run the feature sets it still needs."""

from __future__ import annotations

import hashlib
import logging
import math
import os
import pickle
import threading
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolwatch._errors import ToolwatchError
from toolwatch.extract._summary import _one_line, _reason
from toolwatch.features._base import FeatureExtractor
from toolwatch.io import Segment

logger = logging.getLogger(__name__)

#: Recording metadata keys (case-insensitive) that fill the table's tool/layer/round/wear.
_META_KEYS = {"tool": ("tool",), "layer": ("layer",), "round": ("round", "round_cut"),
              "wear": ("wear", "wear_um", "flank_wear", "vb")}


@dataclass(frozen=True)
class _ReadSpec:
    """How a worker opens a recording and cuts its snapshots."""

    channels: tuple[str | int, ...] | None
    fs: float | None
    length: float
    every: float


@dataclass(frozen=True)
class _Task:
    """One snapshot to read and featurise in a worker, for the feature sets not done yet."""

    file: str
    segment: int
    sets: tuple[str, ...]
    last: bool  # the last task of this file: the worker closes the recording after it


@dataclass(frozen=True)
class _Outcome:
    """One feature set's result for one snapshot."""

    features: np.ndarray | None
    error: str | None
    warnings: str | None = None
    info: dict[str, float] | None = None  # per-segment values of extract_info


@dataclass(frozen=True)
class _Result:
    file: str
    segment: int | None
    time: float
    outcomes: dict[str, _Outcome]


#: Extractors unpickled in this (worker) process, by the digest of their pickle.
_WORKER_EXTRACTORS: dict[str, dict[str, FeatureExtractor]] = {}

#: The recording this thread read its last snapshot from, kept open for the next one
#: (per thread: a Dask worker may run tasks in threads).
_OPEN = threading.local()


def _restore_shared(key: str, blob: bytes) -> _SharedExtractors:
    extractors = _WORKER_EXTRACTORS.get(key)
    if extractors is None:
        extractors = pickle.loads(blob)
        if len(_WORKER_EXTRACTORS) >= 4:
            _WORKER_EXTRACTORS.clear()
        _WORKER_EXTRACTORS[key] = extractors
    return _SharedExtractors(extractors)


class _SharedExtractors:
    """Extractors (by feature-set name) unpickled once per worker process, then reused.

    Tasks carry their pickle, but a worker that has seen it keeps using its first copy, so
    what an extractor caches between segments (the NOFRF excitation plan, compiled
    kernels) is built once per worker, not once per task. In this process (the serial
    executor) the extractors themselves are used.
    """

    def __init__(self, extractors: dict[str, FeatureExtractor]) -> None:
        self.extractors = extractors
        self._blob: bytes | None = None

    def __reduce__(self) -> tuple[Any, tuple[str, bytes]]:
        if self._blob is None:
            self._blob = pickle.dumps(self.extractors)
        return _restore_shared, (hashlib.sha256(self._blob).hexdigest(), self._blob)


def _open_recording(path: str, spec: _ReadSpec) -> Any:
    """The recording at ``path``, reusing this process's open one if it is the same file.

    The key includes the file's size and modification time, so a file replaced since it
    was opened (a re-simulated round cut) is opened again, not read stale.
    """
    from toolwatch.io import read

    st = os.stat(path)
    key = (path, st.st_mtime_ns, st.st_size, spec.channels, spec.fs)
    if getattr(_OPEN, "key", None) != key:
        _close_recording()
        _OPEN.recording = read(path, channels=spec.channels, fs=spec.fs)
        _OPEN.key = key
    return _OPEN.recording


def _close_recording() -> None:
    rec = getattr(_OPEN, "recording", None)
    _OPEN.recording = _OPEN.key = None
    if rec is not None:
        rec.close()


def _warning_text(caught: Sequence[warnings.WarningMessage]) -> str | None:
    """The distinct warnings of one extraction, ``"<Category>: <message>"`` one per line."""
    lines = dict.fromkeys(f"{w.category.__name__}: {_one_line(str(w.message))}"
                          for w in caught)
    return "\n".join(lines) if lines else None


def channel_properties(rec: Any) -> dict[str, dict[str, Any]]:
    """``{"u": {...}, "y": {...}}``: the two channels' file properties and ``"unit"``."""
    props = rec.metadata.get("channel_properties", {})
    return {key: {**dict(props.get(name, {})), "unit": rec.units.get(name, "")}
            for key, name in zip(("u", "y"), rec.channels, strict=True)}


def _extract_one(extractor: FeatureExtractor, seg: Segment,
                 props: Mapping[str, Mapping[str, Any]] | None = None) -> _Outcome:
    """One feature set of one valid snapshot, its warnings recorded rather than shown.

    An extractor with ``extract_info`` (the NOFRF extractor) gets the channels'
    properties (for a metadata scaling) and reports per-segment values for the table.
    """
    info: dict[str, float] | None = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if hasattr(extractor, "extract_info"):
                raw, info = extractor.extract_info(seg.u, seg.y, seg.fs, props)
            else:
                raw = extractor.extract(seg.u, seg.y, seg.fs)
            x = np.asarray(raw, dtype=float).reshape(-1)
        except ToolwatchError as exc:
            return _Outcome(None, _one_line(str(exc)), _warning_text(caught))
        except Exception as exc:  # noqa: BLE001 - recorded per segment; the batch goes on
            logger.debug("segment %d failed", seg.index, exc_info=True)
            return _Outcome(None, _one_line(f"{type(exc).__name__}: {exc}"),
                            _warning_text(caught))
    return _Outcome(x, None, _warning_text(caught), info)


def _extract_segment(shared: _SharedExtractors, spec: _ReadSpec, task: _Task) -> _Result:
    """Worker side: read one snapshot and run every feature set it still needs."""
    try:
        rec = _open_recording(task.file, spec)
        seg = rec.segment(task.segment, spec.length, spec.every)  # reads only this one
    except Exception as exc:  # noqa: BLE001 - a read failure is this segment's row
        _close_recording()
        reason = _reason(exc)
        return _Result(task.file, task.segment, math.nan,
                       dict.fromkeys(task.sets, _Outcome(None, reason)))
    try:
        if seg.problems:
            problem = _one_line("; ".join(seg.problems))
            outcomes = dict.fromkeys(task.sets, _Outcome(None, problem))
        else:
            props = channel_properties(rec)
            outcomes = {name: _extract_one(shared.extractors[name], seg, props)
                        for name in task.sets}
    finally:
        if task.last:
            _close_recording()
    return _Result(task.file, task.segment, seg.start, outcomes)


def _file_meta(metadata: Mapping[str, Any]) -> dict[str, Any]:
    """tool/layer/round/wear from a recording's metadata or its file-level properties."""
    flat = dict(metadata)
    for nested in ("properties", "attributes", "attrs"):
        if isinstance(metadata.get(nested), Mapping):
            flat = {**metadata[nested], **flat}
    folded = {str(k).casefold(): v for k, v in flat.items()}
    out: dict[str, Any] = {}
    for col, keys in _META_KEYS.items():
        for key in keys:
            if key in folded and folded[key] is not None:
                out[col] = folded[key]
                break
    return out


