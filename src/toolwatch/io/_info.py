"""Per-channel summary of a recording: what ``toolwatch info`` shows."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._errors import DataError
from toolwatch.io._rails import LevelCounter, RailScan, quantised_note, rail_problem
from toolwatch.io._read import open_source
from toolwatch.io._recording import ChannelKey, ChannelSource, Recording
from toolwatch.io._util import strict_json

#: Samples per chunk when scanning a channel (bounded memory on long files).
CHUNK = 1 << 20


@dataclass
class ChannelSummary:
    """Statistics of one channel over the whole file.

    ``min``, ``max`` and ``rms`` are over the finite samples (None when there are none;
    ``rms`` is accumulated scaled, so a 1e200 spike gives a finite value).
    ``clipped_fraction`` is the fraction of finite samples sitting at the rails beyond
    what the channel's distribution predicts (:mod:`toolwatch.io._rails`; 1.0 for a
    constant channel), ``at_rails`` the raw count of samples within ``1e-9 * (max - min)``
    of ``min`` or ``max`` and ``levels`` the number of distinct finite values (None when
    over 128). ``problems`` (NaN/Inf, dead, clipped) fail the input and output channels;
    ``notes`` (a quantised channel) are reported only.
    """

    name: str
    n_samples: int
    fs: float | None
    duration: float | None
    unit: str
    min: float | None
    max: float | None
    rms: float | None
    nan_count: int
    inf_count: int
    clipped_fraction: float
    at_rails: int = 0
    levels: int | None = None
    role: str = ""
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class FileSummary:
    """Every channel of one file, and which two are the input and output (if chosen)."""

    path: str
    format: str
    channels: list[ChannelSummary]
    input: str | None
    output: str | None
    fs: float | None
    n_segments: int | None
    metadata: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """Strict-JSON form (what ``toolwatch info --json`` prints).

        NaN and infinite numbers (a channel's statistics, a metadata attribute) become
        None; their paths are then listed under ``"nonfinite_as_null"``.
        """
        clean, paths = strict_json(asdict(self))
        if paths:
            clean["nonfinite_as_null"] = paths
        out: dict[str, Any] = clean
        return out

    @property
    def problems(self) -> list[str]:
        """Problems of the input and output channels (all channels when none chosen)."""
        chosen = [c for c in self.channels if c.role] or self.channels
        return [p for c in chosen for p in c.problems]

    def raise_for_problems(self) -> None:
        """Raise :class:`DataError` if the input or output channel has a problem.

        With no input/output chosen (a file of more than two channels and no
        ``channels``), problems are only listed, never raised.
        """
        if self.input is None:
            return
        problems = self.problems
        if problems:
            more = f" (and {len(problems) - 1} more problem(s))" if len(problems) > 1 else ""
            raise DataError(problems[0] + more)


class _Rms:
    """Root mean square by scaled accumulation (as LAPACK's dnrm2): no overflow at 1e200."""

    def __init__(self) -> None:
        self.scale, self.ssq, self.n = 0.0, 0.0, 0

    def update(self, x: np.ndarray) -> None:
        if not x.size:
            return
        peak = float(np.max(np.abs(x)))
        if peak > self.scale:
            self.ssq *= (self.scale / peak) ** 2
            self.scale = peak
        if self.scale > 0:
            z = x / self.scale
            self.ssq += float(np.dot(z, z))
        self.n += x.size

    @property
    def value(self) -> float | None:
        return self.scale * math.sqrt(self.ssq / self.n) if self.n else None


def _scan(ch: ChannelSource, fs: float | None, role: str) -> ChannelSummary:
    n = ch.n_samples
    lo, hi, n_finite, n_nan, n_inf = math.inf, -math.inf, 0, 0, 0
    first_bad: int | None = None
    rms, levels = _Rms(), LevelCounter()
    for a in range(0, n, CHUNK):
        x = ch.read(a, min(n, a + CHUNK))
        finite = np.isfinite(x)
        nan = np.isnan(x)
        n_nan += int(nan.sum())
        n_inf += int((~finite & ~nan).sum())
        if first_bad is None and not finite.all():
            first_bad = a + int(np.flatnonzero(~finite)[0])
        xf = x[finite]
        if xf.size:
            lo, hi = min(lo, float(xf.min())), max(hi, float(xf.max()))
            rms.update(xf)
            levels.update(xf)
            n_finite += xf.size
    span = hi - lo
    scan = RailScan(lo, hi) if n_finite and span > 0 else None
    if scan is not None:
        for a in range(0, n, CHUNK):
            scan.update(ch.read(a, min(n, a + CHUNK)))
    if scan is None:
        clipped, at_rails = (1.0, n_finite) if n_finite else (0.0, 0)
    else:
        clipped, at_rails = scan.excess / n_finite, sum(scan.at_rail)
    label = f"{role} '{ch.name}'" if role else f"channel '{ch.name}'"
    problems, notes = [], []
    if n_nan or n_inf:
        kinds = "/".join(k for k, c in (("NaN", n_nan), ("Inf", n_inf)) if c)
        problems.append(
            f"{label} has {n_nan + n_inf} {kinds} value(s), the first at sample {first_bad}; "
            "interpolate or drop that part of the recording")
    if n_finite and span == 0:
        problems.append(
            f"{label} is constant ({lo:g} over {n_finite} samples): a dead channel or an "
            "unplugged sensor; check the wiring or choose another channel")
    elif scan is not None:
        clip = rail_problem(label, scan.excess, n_finite, lo, hi)
        if clip is not None:
            problems.append(clip)
        note = quantised_note(label, levels.levels, levels.step, n_finite)
        if note is not None:
            notes.append(note)
    return ChannelSummary(
        name=ch.name, n_samples=n, fs=fs, duration=None if fs is None else n / fs,
        unit=ch.unit, min=lo if n_finite else None, max=hi if n_finite else None,
        rms=rms.value, nan_count=n_nan, inf_count=n_inf, clipped_fraction=clipped,
        at_rails=at_rails, levels=levels.levels if n_finite else 0, role=role,
        problems=problems, notes=notes,
    )


def describe(
    path: str | os.PathLike[str],
    channels: Sequence[ChannelKey] | None = None,
    fs: float | None = None,
    length: float | None = None,
    every: float = 5.0,
) -> FileSummary:
    """Summarise every channel of a recording: length, rate, range, RMS, NaN, clipping.

    Each channel is scanned in chunks of :data:`CHUNK` samples, so long files are
    summarised in bounded memory. The input and output channels are the given
    ``channels``, or the two channels of a two-channel file; their problems (NaN/Inf, a
    dead or a clipped channel) are raised by :meth:`FileSummary.raise_for_problems`.

    Parameters
    ----------
    path : str or path-like
        The recording.
    channels : (input, output), optional
        As in :func:`read`.
    fs : float, optional
        Sampling rate in Hz for every channel, overriding the file's.
    length, every : float, optional
        With ``length`` given, also count the snapshots of ``length`` seconds every
        ``every`` seconds that :meth:`Recording.segments` would yield.

    Returns
    -------
    FileSummary

    Raises
    ------
    FileFormatError, DataError
        As :func:`read` for the file and the chosen channels; a snapshot longer than
        the recording.
    """
    source = open_source(path)
    try:
        pair: tuple[str, str] | None = None
        pair_rate: float | None = None
        n_segments: int | None = None
        if channels is not None or len(source.names) == 2:
            rec = Recording(source, channels=channels, fs=fs)
            pair, pair_rate = rec.channels, rec.fs
            if length is not None:
                n_segments = rec.n_segments(length, every)
        roles = dict(zip(pair or (), ("input", "output"), strict=False))
        summaries = [
            _scan(ch, float(fs) if fs is not None else ch.fs, roles.get(name, ""))
            for name, ch in source.channels.items()
        ]
        return FileSummary(
            path=str(Path(path)), format=source.format, channels=summaries,
            input=pair[0] if pair else None, output=pair[1] if pair else None,
            fs=pair_rate, n_segments=n_segments, metadata=source.metadata,
        )
    finally:
        source.close()
