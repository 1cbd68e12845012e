"""Dispatch a file to its reader by extension: one table, readers imported lazily."""

from __future__ import annotations

import importlib
import logging
import os
from collections.abc import Sequence
from pathlib import Path

from toolwatch._errors import FileFormatError, ToolwatchError
from toolwatch.io._recording import ChannelKey, Recording, Source, one_line

logger = logging.getLogger(__name__)

#: File extension -> (reader module, opener function, format description).
READERS: dict[str, tuple[str, str, str]] = {
    ".tdms": ("toolwatch.io._tdms", "open_tdms", "NI TDMS (LabVIEW, CompactDAQ)"),
    ".mat": ("toolwatch.io._matlab", "open_mat", "MATLAB v4/v5/v7 and v7.3"),
    ".h5": ("toolwatch.io._hdf5", "open_hdf5", "HDF5"),
    ".hdf5": ("toolwatch.io._hdf5", "open_hdf5", "HDF5"),
    ".hdf": ("toolwatch.io._hdf5", "open_hdf5", "HDF5"),
    ".wav": ("toolwatch.io._sound", "open_sound", "WAV audio"),
    ".flac": ("toolwatch.io._sound", "open_sound", "FLAC audio"),
    ".csv": ("toolwatch.io._csv", "open_csv", "CSV text"),
    ".tsv": ("toolwatch.io._csv", "open_csv", "tab-separated text"),
    ".npy": ("toolwatch.io._numpy", "open_npy", "NumPy array"),
    ".npz": ("toolwatch.io._numpy", "open_npz", "NumPy archive"),
    ".mf4": ("toolwatch.io._mdf", "open_mdf", "ASAM MDF 4"),
    ".mdf": ("toolwatch.io._mdf", "open_mdf", "ASAM MDF"),
}

#: Companion files that are not recordings themselves -> the file to open instead.
_COMPANIONS = {".tdms_index": ".tdms"}

#: Leading bytes of each format, to name the format of a file with a wrong extension.
_SIGNATURES: tuple[tuple[bytes, int, str], ...] = (
    (b"TDSm", 0, ".tdms"),
    (b"\x89HDF\r\n\x1a\n", 0, ".h5"),
    (b"\x89HDF\r\n\x1a\n", 512, ".mat"),
    (b"MATLAB", 0, ".mat"),
    (b"RIFF", 0, ".wav"),
    (b"fLaC", 0, ".flac"),
    (b"\x93NUMPY", 0, ".npy"),
    (b"PK\x03\x04", 0, ".npz"),
    (b"MDF     4", 0, ".mf4"),
    (b"MDF     3", 0, ".mdf"),
)


def supported_formats() -> dict[str, str]:
    """Supported file extensions and the format each one is read as."""
    return {ext: desc for ext, (_, _, desc) in READERS.items()}


def _sniff(path: Path) -> str | None:
    try:
        with open(path, "rb") as fh:
            head = fh.read(520)
    except OSError:
        return None
    for magic, offset, ext in _SIGNATURES:
        if head[offset:offset + len(magic)] == magic:
            return ext
    return None


def _siblings(path: Path) -> list[str]:
    parent = path.parent if str(path.parent) else Path(".")
    try:
        names = os.listdir(parent)
    except OSError:
        return []
    stem = path.name.split(".")[0].casefold()
    return sorted(n for n in names if n.split(".")[0].casefold() == stem
                  and Path(n).suffix.casefold() in READERS and n != path.name)


def open_source(path: str | os.PathLike[str]) -> Source:
    """Open any supported file as a :class:`Source` (all its channels)."""
    path = Path(path)
    ext = path.suffix.casefold()
    supported = ", ".join(READERS)
    if ext in _COMPANIONS:
        raise FileFormatError(
            f"{path.name} is an index file, not a recording; open the "
            f"{_COMPANIONS[ext]} file beside it ({path.with_suffix(_COMPANIONS[ext]).name})"
        )
    if not path.exists():
        near = _siblings(path)
        hint = f"; did you mean {' or '.join(near)}?" if near else ""
        raise FileFormatError(f"no such file: {path}{hint}")
    if path.is_dir():
        raise FileFormatError(f"{path} is a folder; give one recording file in it")
    if ext not in READERS:
        guess = _sniff(path)
        near = _siblings(path)
        if guess is not None:
            hint = f"; its content looks like {READERS[guess][2]}: rename it to *{guess}"
        elif near:
            hint = f"; did you mean {' or '.join(near)}?"
        else:
            hint = ""
        raise FileFormatError(
            f"cannot read '{ext or path.name}' files ({path.name}); supported: {supported}{hint}"
        )
    module_name, func_name, _ = READERS[ext]
    opener = getattr(importlib.import_module(module_name), func_name)
    logger.debug("reading %s with %s.%s", path, module_name, func_name)
    try:
        source: Source = opener(path)
    except ToolwatchError:
        raise
    except MemoryError as exc:
        raise FileFormatError(
            f"{path.name} declares more data than memory can hold; the file is damaged "
            "or too large to open"
        ) from exc
    except Exception as exc:  # noqa: BLE001 - every library failure is a bad file
        raise FileFormatError(
            f"{path.name} is a damaged {READERS[ext][2]} file ({type(exc).__name__}: "
            f"{one_line(exc)}); copy it again from its source"
        ) from exc
    return source


def read(
    path: str | os.PathLike[str],
    channels: Sequence[ChannelKey] | None = None,
    fs: float | None = None,
) -> Recording:
    """Open a DAQ recording and choose its input and output channels.

    The reader is chosen by the file extension (:func:`supported_formats`); each reader
    uses the format's own library (npTDMS, scipy.io, h5py, soundfile, pandas, NumPy,
    asammdf).
    No samples are read until :meth:`Recording.data` or :meth:`Recording.segments`.

    Parameters
    ----------
    path : str or path-like
        The recording.
    channels : (input, output), optional
        The input (spindle, ``u``) and output (workpiece base, ``y``) channels, each a
        name (``"group/channel"`` for TDMS; a unique last part such as ``"spindle"`` is
        enough) or an integer index in file order. May be omitted when the file holds
        exactly two channels: they are taken in file order.
    fs : float, optional
        Sampling rate in Hz. Needed when the file does not store one (.npy, CSV without
        a time column); overrides the file's value otherwise (with a logged warning if
        they differ).

    Returns
    -------
    Recording

    Raises
    ------
    FileFormatError
        Missing file, unsupported extension (the message lists the supported ones),
        truncated or corrupt file, or no sampling rate in the file and none given.
    DataError
        Unknown channel (the message lists the channels of the file), or input and
        output of different length or sampling rate.

    See Also
    --------
    Recording.segments : the paper's 1-s snapshots every 5 s.
    describe : per-channel statistics of every channel of a file.

    Examples
    --------
    >>> rec = read("T1_L1_R1.tdms", channels=("accel/spindle", "accel/base"))
    ... # doctest: +SKIP
    >>> for seg in rec.segments(length=1.0, every=5.0):  # doctest: +SKIP
    ...     print(seg.index, seg.start, seg.u.shape)
    """
    return Recording(open_source(path), channels=channels, fs=fs)
