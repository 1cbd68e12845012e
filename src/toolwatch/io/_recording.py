"""Recording and Segment: two named channels of one file, read lazily by sample range.

Every reader turns its file into a :class:`Source` (the channels it holds, each with its
length, sampling rate, unit and a function reading a sample range); :class:`Recording`
picks the input and output channels from it and cuts the paper's snapshots.
"""

from __future__ import annotations

import difflib
import logging
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np

from toolwatch._checks import check_finite, check_not_constant
from toolwatch._errors import DataError, FileFormatError, ToolwatchError
from toolwatch.io._rails import rail_check

logger = logging.getLogger(__name__)

ChannelKey = str | int


def one_line(exc: BaseException, limit: int = 200) -> str:
    """A library exception's message on one line, at most ``limit`` characters."""
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


@dataclass
class ChannelSource:
    """One channel of a file: what is known about it and how to read a range of it.

    Parameters
    ----------
    name : str
        The channel's name in the file (``group/channel`` for TDMS, the dataset path for
        HDF5, the column header for CSV, the index as a string where the file has none).
    n_samples : int
        Number of samples.
    fs : float or None
        Sampling rate in Hz, None where the file does not say.
    unit : str
        Physical unit, ``""`` where the file does not say.
    reader : callable
        ``reader(start, stop)`` returns samples ``start:stop`` as a 1-D array.
    properties : dict
        Per-channel metadata found in the file (JSON-friendly values).
    file : str
        Name of the file, for messages (set by :class:`Source`).
    """

    name: str
    n_samples: int
    fs: float | None
    unit: str
    reader: Callable[[int, int], np.ndarray]
    properties: dict[str, Any] = field(default_factory=dict)
    file: str = ""

    @property
    def _where(self) -> str:
        return f"{self.file}: " if self.file else ""

    def read(self, start: int, stop: int) -> np.ndarray:
        """Samples ``start:stop`` as a float64 1-D array."""
        try:
            data = self.reader(start, stop)
        except ToolwatchError:
            raise
        except MemoryError as exc:
            raise FileFormatError(
                f"{self._where}cannot read samples {start}:{stop} of channel '{self.name}': "
                "not enough memory; read a shorter range (Recording.segments reads snapshot "
                "by snapshot)"
            ) from exc
        except Exception as exc:  # noqa: BLE001 - every library failure is a bad file
            raise FileFormatError(
                f"{self._where}cannot read samples {start}:{stop} of channel '{self.name}' "
                f"({type(exc).__name__}: {one_line(exc)}); the file is truncated or corrupt"
            ) from exc
        arr = np.asarray(data, dtype=np.float64).reshape(-1)
        if arr.size != stop - start:
            raise FileFormatError(
                f"{self._where}channel '{self.name}' gave {arr.size} samples for the range "
                f"{start}:{stop}; the file is truncated or corrupt"
            )
        return arr


class Source:
    """All channels of one open file, as a reader found them.

    Parameters
    ----------
    path : Path
        The file.
    format : str
        Short format name (``"tdms"``, ``"mat"``, ``"hdf5"``, ``"sound"``, ``"csv"``,
        ``"npy"``, ``"npz"``).
    channels : list of ChannelSource
        The channels, in file order.
    metadata : dict
        File-level metadata (JSON-friendly values).
    closer : callable, optional
        Called once by :meth:`close` to release file handles.
    """

    def __init__(
        self,
        path: Path,
        format: str,
        channels: list[ChannelSource],
        metadata: dict[str, Any] | None = None,
        closer: Callable[[], None] | None = None,
    ) -> None:
        if not channels:
            if closer is not None:
                closer()
            raise FileFormatError(
                f"{path} holds no numeric signal channels; check that it is a DAQ recording"
            )
        self.path = path
        self.format = format
        for ch in channels:
            ch.file = path.name
        self.channels = {ch.name: ch for ch in channels}
        self.metadata = dict(metadata or {})
        self._closer = closer

    @property
    def names(self) -> tuple[str, ...]:
        """Channel names in file order."""
        return tuple(self.channels)

    def close(self) -> None:
        """Release the file (idempotent)."""
        if self._closer is not None:
            closer, self._closer = self._closer, None
            closer()

    def resolve(self, key: ChannelKey) -> str:
        """The name of the channel given by name, index or unique suffix.

        Names match exactly, then case-insensitively, then as the unique last part of a
        ``group/channel`` path; an integer (or a string of digits that is not a name)
        is an index in file order.
        """
        names = self.names
        if isinstance(key, bool) or not isinstance(key, int | str | np.integer):
            raise DataError(
                f"a channel is a name or an integer index, got {key!r}; "
                f"channels in {self.path.name}: {', '.join(names)}"
            )
        if isinstance(key, str):
            if key in self.channels:
                return key
            folded = [n for n in names if n.casefold() == key.casefold()]
            if len(folded) == 1:
                return folded[0]
            tails = [n for n in names if n.rsplit("/", 1)[-1].casefold() == key.casefold()]
            if len(tails) == 1:
                return tails[0]
            if len(tails) > 1:
                raise DataError(
                    f"channel '{key}' is ambiguous in {self.path.name}: it matches "
                    f"{', '.join(tails)}; give the full name"
                )
            if not key.lstrip("-").isdigit():
                close = difflib.get_close_matches(key, names, n=1)
                hint = f"did you mean '{close[0]}'? " if close else ""
                raise DataError(
                    f"no channel '{key}' in {self.path.name}; {hint}"
                    f"channels: {', '.join(names)}"
                )
            key = int(key)
        index = int(key)
        if not -len(names) <= index < len(names):
            raise DataError(
                f"channel index {index} is out of range: {self.path.name} has {len(names)} "
                f"channel(s): {', '.join(names)}"
            )
        return names[index]


def _segment_problems(x: np.ndarray, label: str) -> list[str]:
    for check in (check_finite, check_not_constant):
        try:
            check(x, label)
        except DataError as exc:
            return [str(exc)]
    problems, _ = rail_check(x, label, levels=False)  # clipped beyond prediction
    return problems


@dataclass(frozen=True)
class Segment:
    """One snapshot of a recording: input and output samples over the same interval.

    Attributes
    ----------
    u : ndarray, shape (n,)
        Input (spindle) samples.
    y : ndarray, shape (n,)
        Output (workpiece base) samples.
    fs : float
        Sampling rate in Hz.
    index : int
        Position of the snapshot in the recording, counting from 0.
    start : float
        Start time in seconds from the start of the recording.
    metadata : dict
        ``path``, ``format``, ``channels`` (input, output names), ``units``,
        ``start_sample`` and ``stop_sample``.
    problems : tuple of str
        Why the snapshot fails validation (NaN/Inf, dead or clipped channel); empty when
        it passes. Only non-empty when ``segments(on_invalid="keep")`` is used.
    """

    u: np.ndarray
    y: np.ndarray
    fs: float
    index: int
    start: float
    metadata: dict[str, Any]
    problems: tuple[str, ...] = ()

    @property
    def duration(self) -> float:
        """Length of the snapshot in seconds."""
        return self.u.size / self.fs


class Recording:
    """Input and output channels of one DAQ file, read lazily.

    Made by :func:`toolwatch.io.read`. Samples are read from the file only when
    :meth:`data` or :meth:`segments` asks for them, so hour-long recordings are cut into
    snapshots in bounded memory. Use it as a context manager (or call :meth:`close`) to
    release the file.

    Attributes
    ----------
    path : Path
        The file.
    format : str
        Short format name of the reader used.
    fs : float
        Sampling rate in Hz.
    channels : tuple of str
        Names of the input (spindle, ``u``) and output (base, ``y``) channels.
    all_channels : tuple of str
        Every channel of the file, in file order.
    n_samples : int
        Samples per channel.
    duration : float
        ``n_samples / fs`` in seconds.
    units : dict
        Unit of the input and output channels (``""`` where the file has none).
    metadata : dict
        File-level metadata, plus ``channel_properties`` of the two channels.
    """

    def __init__(
        self,
        source: Source,
        channels: Sequence[ChannelKey] | None = None,
        fs: float | None = None,
    ) -> None:
        self._source = source
        try:
            self.channels = select_pair(source, channels)
            self.fs = pair_fs(source, self.channels, fs)
        except ToolwatchError:
            source.close()
            raise
        u_ch, y_ch = (source.channels[n] for n in self.channels)
        if u_ch.n_samples != y_ch.n_samples:
            source.close()
            raise DataError(
                f"input '{u_ch.name}' has {u_ch.n_samples} samples but output '{y_ch.name}' "
                f"has {y_ch.n_samples}; choose two channels recorded together"
            )
        self.path = source.path
        self.format = source.format
        self.all_channels = source.names
        self.n_samples = u_ch.n_samples
        self.units = {u_ch.name: u_ch.unit, y_ch.name: y_ch.unit}
        self.metadata = dict(source.metadata)
        self.metadata["channel_properties"] = {
            u_ch.name: dict(u_ch.properties), y_ch.name: dict(y_ch.properties)
        }

    @property
    def duration(self) -> float:
        """Duration in seconds."""
        return self.n_samples / self.fs

    def __repr__(self) -> str:
        return (
            f"Recording({self.path.name!r}, format={self.format!r}, channels={self.channels}, "
            f"fs={self.fs:g}, n_samples={self.n_samples})"
        )

    def __enter__(self) -> Recording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Release the file; later reads fail."""
        self._source.close()

    def read_channel(self, channel: ChannelKey, start: int = 0, stop: int | None = None
                     ) -> np.ndarray:
        """Samples ``start:stop`` of any channel of the file (by name or index)."""
        ch = self._source.channels[self._source.resolve(channel)]
        start, stop = _check_range(start, stop, ch.n_samples)
        return ch.read(start, stop)

    def data(self, start: int = 0, stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Input and output samples ``start:stop``, reading only that range from the file.

        Parameters
        ----------
        start, stop : int
            Sample range, ``0 <= start <= stop <= n_samples``; ``stop=None`` is the end.

        Returns
        -------
        u, y : ndarray, shape (stop - start,)
            Input and output samples (float64), not validated.
        """
        start, stop = _check_range(start, stop, self.n_samples)
        u_ch, y_ch = (self._source.channels[n] for n in self.channels)
        return u_ch.read(start, stop), y_ch.read(start, stop)

    def n_segments(self, length: float = 1.0, every: float = 5.0) -> int:
        """Number of snapshots :meth:`segments` yields for these arguments."""
        n_len, n_every = self._segment_samples(length, every)
        return (self.n_samples - n_len) // n_every + 1

    def _segment_samples(self, length: float, every: float) -> tuple[int, int]:
        for value, name in ((length, "length"), (every, "every")):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise DataError(f"segment {name} must be a positive number of seconds, "
                                f"got {value!r}")
        n_len = int(round(length * self.fs))
        n_every = int(round(every * self.fs))
        if n_len < 2 or n_every < 1:
            raise DataError(
                f"a snapshot of {length:g} s every {every:g} s is under two samples at "
                f"fs = {self.fs:g} Hz; use a longer length"
            )
        if n_len > self.n_samples:
            raise DataError(
                f"a snapshot of {length:g} s ({n_len} samples) is longer than the recording "
                f"({self.duration:g} s, {self.n_samples} samples); use length <= "
                f"{self.duration:g}"
            )
        return n_len, n_every

    def segments(
        self,
        length: float = 1.0,
        every: float = 5.0,
        on_invalid: Literal["raise", "skip", "keep"] = "raise",
    ) -> Iterator[Segment]:
        """Snapshots of ``length`` seconds taken every ``every`` seconds.

        Snapshot ``k`` covers samples ``[k E, k E + L)`` with ``L = round(length fs)`` and
        ``E = round(every fs)``, for every ``k`` whose snapshot ends inside the recording:
        ``floor((n_samples - L) / E) + 1`` snapshots. The paper takes a 1-s snapshot every
        5 s of each round cut [1]_. Consecutive snapshots overlap only when ``every <
        length`` (by ``L - E`` samples). Each snapshot is read from the file on its own.

        Parameters
        ----------
        length : float
            Snapshot length in seconds.
        every : float
            Time between snapshot starts in seconds.
        on_invalid : {"raise", "skip", "keep"}
            What to do with a snapshot holding NaN/Inf, a constant (dead) channel or a
            clipped channel (samples at the rails beyond what its distribution predicts,
            :mod:`toolwatch.io._rails`): raise :class:`~toolwatch.DataError` when it is reached,
            skip it with a logged warning, or yield it with its ``problems`` filled in.
            Each snapshot is checked on its own, so one bad snapshot does not hide the
            others.

        Yields
        ------
        Segment

        Raises
        ------
        DataError
            If a snapshot is longer than the recording, or a snapshot fails validation
            with ``on_invalid="raise"``.

        References
        ----------
        .. [1] H. Gui, Z. Lang, J. Liu, H. Laalej, "Tool Condition Monitoring Based on
               Nonlinear Output Frequency Response Functions and Multivariate Control
               Chart", Sec. III.A.
        """
        if on_invalid not in ("raise", "skip", "keep"):
            raise DataError(f"on_invalid must be 'raise', 'skip' or 'keep', got {on_invalid!r}")
        n_len, n_every = self._segment_samples(length, every)
        return self._iter_segments(n_len, n_every, on_invalid)

    def segment(self, index: int, length: float = 1.0, every: float = 5.0) -> Segment:
        """Snapshot ``index`` of :meth:`segments` (``on_invalid="keep"``), read on its own.

        Lets the snapshots of one recording go to different workers: only the samples of
        this snapshot are read, and its ``problems`` are those :meth:`segments` would find.
        """
        n_len, n_every = self._segment_samples(length, every)
        n_seg = (self.n_samples - n_len) // n_every + 1
        if not (isinstance(index, int | np.integer) and 0 <= index < n_seg):
            raise DataError(f"snapshot index {index!r} is out of range: {self.path.name} has "
                            f"{n_seg} snapshot(s) of {length:g} s every {every:g} s")
        return self._make_segment(int(index), n_len, n_every)

    def _make_segment(self, k: int, n_len: int, n_every: int) -> Segment:
        u_name, y_name = self.channels
        a = k * n_every
        u, y = self.data(a, a + n_len)
        start = a / self.fs
        where = f"in snapshot {k} (t = {start:g} s)"
        problems = (_segment_problems(u, f"input '{u_name}' {where}")
                    + _segment_problems(y, f"output '{y_name}' {where}"))
        return Segment(
            u=u, y=y, fs=self.fs, index=k, start=start,
            metadata={
                "path": str(self.path), "format": self.format,
                "channels": self.channels, "units": dict(self.units),
                "start_sample": a, "stop_sample": a + n_len,
            },
            problems=tuple(problems),
        )

    def _iter_segments(self, n_len: int, n_every: int, on_invalid: str) -> Iterator[Segment]:
        n_seg = (self.n_samples - n_len) // n_every + 1
        for k in range(n_seg):
            seg = self._make_segment(k, n_len, n_every)
            if seg.problems:
                if on_invalid == "raise":
                    raise DataError(seg.problems[0])
                if on_invalid == "skip":
                    logger.warning("skipping snapshot %d of %s: %s", k, self.path.name,
                                   "; ".join(seg.problems))
                    continue
            yield seg


def _check_range(start: int, stop: int | None, n: int) -> tuple[int, int]:
    stop = n if stop is None else stop
    if not all(isinstance(v, int | np.integer) and not isinstance(v, bool)
               for v in (start, stop)):
        raise DataError(f"start and stop are sample indices (integers), got {start!r}, {stop!r}")
    start, stop = int(start), int(stop)
    if not 0 <= start <= stop <= n:
        raise DataError(
            f"sample range {start}:{stop} is outside the recording (0:{n}); "
            "use 0 <= start <= stop <= n_samples"
        )
    return start, stop


def select_pair(source: Source, channels: Sequence[ChannelKey] | None) -> tuple[str, str]:
    """Resolve the input and output channel names (both files' order when only two)."""
    names = source.names
    if channels is None:
        if len(names) == 2:
            return names[0], names[1]
        raise DataError(
            f"{source.path.name} has {len(names)} channel(s) ({', '.join(names)}); name the "
            "input and output: channels=(input, output), or --input/--output on the CLI"
        )
    if isinstance(channels, str | bytes) or len(channels) != 2:
        raise DataError(
            f"channels must be a pair (input, output), got {channels!r}; "
            f"channels in {source.path.name}: {', '.join(names)}"
        )
    u_name, y_name = source.resolve(channels[0]), source.resolve(channels[1])
    if u_name == y_name:
        raise DataError(f"input and output are the same channel '{u_name}'; choose two "
                        "different channels")
    return u_name, y_name


def pair_fs(source: Source, names: Sequence[str], fs: float | None) -> float:
    """Sampling rate of the named channels: the given ``fs`` or the one in the file."""
    file_fs = {n: source.channels[n].fs for n in names}
    known = {n: f for n, f in file_fs.items() if f is not None}
    if len(known) == 2:
        (a, fa), (b, fb) = known.items()
        if not math.isclose(fa, fb, rel_tol=1e-9):
            raise DataError(
                f"channel '{a}' is sampled at {fa:g} Hz but '{b}' at {fb:g} Hz; "
                "choose two channels sampled together or resample one of them first"
            )
    if fs is not None:
        if not (isinstance(fs, int | float | np.number) and math.isfinite(fs) and fs > 0):
            raise DataError(f"fs must be a positive sampling rate in Hz, got {fs!r}")
        if known and not math.isclose(next(iter(known.values())), fs, rel_tol=1e-9):
            logger.warning("fs = %g Hz given, overriding %g Hz stored in %s", fs,
                           next(iter(known.values())), source.path.name)
        return float(fs)
    if not known:
        raise FileFormatError(
            f"{source.path.name} does not store a sampling rate for "
            f"{', '.join(names)}; pass it: fs=... (CLI: --fs HZ)"
        )
    value = float(next(iter(known.values())))
    if not (math.isfinite(value) and value > 0):
        raise FileFormatError(
            f"{source.path.name} stores an invalid sampling rate ({value:g} Hz); pass the "
            "right one: fs=... (CLI: --fs HZ)"
        )
    return value
