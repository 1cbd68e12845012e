"""NumPy .npy (memory-mapped) and .npz (named arrays) recordings.

A .npy file holds one array, 1-D (one channel) or 2-D with one channel per column along
its shorter dimension, named ``"0"``, ``"1"``, ...; it has no sampling rate, so ``fs``
must be given. It is memory-mapped, so only the samples asked for are read. In a .npz
file every numeric array with more than one sample is a channel named by its key (a 2-D
array gives ``"key/0"``, ``"key/1"``, ...); a scalar ``fs`` (or ``dt`` ...) array or a
``time``/``t`` vector gives the sampling rate. Arrays of a .npz are decompressed whole
the first time they are read.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._errors import FileFormatError
from toolwatch.io._recording import ChannelSource, Source, one_line
from toolwatch.io._util import DT_KEYS, FS_KEYS, fs_from_attrs, fs_from_time, is_time_name


def _columns(arr: Any) -> list[ChannelSource]:
    if arr.dtype.kind not in "iuf" or arr.ndim not in (1, 2) or arr.size < 2:
        return []
    if arr.ndim == 1 or 1 in arr.shape:
        flat = arr.reshape(-1)
        return [ChannelSource("0", int(flat.size), None, "", _slicer(flat))]
    cols = arr if arr.shape[0] >= arr.shape[1] else arr.T
    return [ChannelSource(str(j), int(cols.shape[0]), None, "", _slicer(cols[:, j]))
            for j in range(cols.shape[1])]


def _slicer(column: Any) -> Any:
    def read(start: int, stop: int) -> np.ndarray:
        return np.array(column[start:stop], dtype=np.float64)

    return read


#: Largest ratio of an archive member's size to its compressed size (deflate's bound is
#: ~1032) ...
MAX_EXPANSION = 1100
#: ... above this many bytes (small members carry headers and padding).
SMALL_MEMBER = 1 << 16


def _header(fh: Any, path: Path, available: int, what: str) -> tuple[tuple[int, ...], Any]:
    """Shape and dtype from a .npy header, checked against the ``available`` data bytes.

    Nothing is allocated before the declared ``prod(shape) * itemsize`` bytes are known
    to be present.
    """
    fmt = np.lib.format
    start = fh.tell()
    try:
        version = fmt.read_magic(fh)
        read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
        shape, _, dtype = read(fh)
    except Exception as exc:  # noqa: BLE001 - NumPy raises ValueError, TokenError, ...
        raise FileFormatError(
            f"{path.name} is not a readable .npy array: {what} has no valid header "
            f"({type(exc).__name__}: {one_line(exc)}); save it again with np.save / np.savez"
        ) from exc
    shape = tuple(int(n) for n in shape)
    if dtype.hasobject:
        raise FileFormatError(f"{path.name}: {what} holds Python objects (pickled), not "
                              "numbers; toolwatch does not load pickles: save numeric arrays")
    declared = dtype.itemsize * math.prod(shape)
    present = available - (fh.tell() - start)
    if declared > present:
        raise FileFormatError(
            f"{path.name} is truncated or damaged: {what} declares shape {shape} of "
            f"{dtype} ({declared} bytes) but {max(present, 0)} bytes follow its header; "
            "copy the complete file")
    return shape, dtype


def open_npy(path: Path) -> Source:
    """Memory-map a .npy file (its header checked against the file size first)."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        _header(fh, path, size, "the array")
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - NumPy raises many types on damaged files
        raise FileFormatError(
            f"{path.name} is not a readable .npy array ({type(exc).__name__}: "
            f"{one_line(exc)}); save it again with np.save"
        ) from exc
    metadata = {"shape": list(arr.shape), "dtype": str(arr.dtype)}
    return Source(path, "npy", _columns(arr), metadata)


def _members(archive: Any, path: Path) -> dict[str, tuple[tuple[int, ...], Any]]:
    """Shape and dtype of every array of an archive, sizes checked before any loading."""
    size = path.stat().st_size
    out = {}
    for info in archive.zip.infolist():
        if not info.filename.endswith(".npy"):
            continue
        key = info.filename[:-4]
        if info.compress_size > size or (
                info.file_size > SMALL_MEMBER
                and info.file_size > MAX_EXPANSION * info.compress_size):
            raise FileFormatError(
                f"{path.name} is damaged: array '{key}' declares {info.file_size} bytes "
                f"from {info.compress_size} compressed bytes in a file of {size}; save it "
                "again with np.savez")
        with archive.zip.open(info) as fh:
            out[key] = _header(fh, path, info.file_size, f"array '{key}'")
    return out


def open_npz(path: Path) -> Source:
    """Open a .npz archive; each array is loaded when first read."""
    try:
        archive = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - zipfile/zlib raise many types
        raise FileFormatError(
            f"{path.name} is not a readable .npz archive ({type(exc).__name__}: "
            f"{one_line(exc)}); save it again with np.savez"
        ) from exc
    if not hasattr(archive, "zip"):
        raise FileFormatError(f"{path.name} holds one array, not an archive of named arrays; "
                              "rename it to .npy")
    try:
        headers = _members(archive, path)
        keys = list(archive.files)
        small = {k: archive[k] for k in keys
                 if k.casefold() in FS_KEYS + DT_KEYS or is_time_name(k)}
    except FileFormatError:
        archive.close()
        raise
    except Exception as exc:  # noqa: BLE001 - zipfile/zlib raise many types
        archive.close()
        raise FileFormatError(
            f"{path.name} is not a readable .npz archive ({type(exc).__name__}: "
            f"{one_line(exc)}); save it again with np.savez"
        ) from exc
    fs = fs_from_attrs({k: v for k, v in small.items() if v.size == 1})
    for key, value in small.items():
        if fs is None and value.size > 1 and is_time_name(key):
            fs = fs_from_time(value, path, key)
    channels: list[ChannelSource] = []
    for key in keys:
        if key in small or key not in headers:
            continue
        channels.extend(_lazy_columns(archive, key, fs, headers[key]))
    return Source(path, "npz", channels, {"arrays": keys}, closer=archive.close)


def _lazy_columns(archive: Any, key: str, fs: float | None,
                  header: tuple[tuple[int, ...], Any]) -> list[ChannelSource]:
    shape, dtype = header
    if dtype.kind not in "iuf" or len(shape) not in (1, 2) or int(np.prod(shape)) < 2:
        return []
    loaded: dict[str, np.ndarray] = {}

    def column(j: int | None, axis: int) -> Any:
        def read(start: int, stop: int) -> np.ndarray:
            if "a" not in loaded:
                loaded["a"] = archive[key]
            arr = loaded["a"]
            if j is None:
                return np.asarray(arr.reshape(-1)[start:stop], dtype=np.float64)
            return np.asarray(arr[start:stop, j] if axis == 0 else arr[j, start:stop],
                              dtype=np.float64)

        return read

    if len(shape) == 1 or 1 in shape:
        return [ChannelSource(key, int(max(shape)), fs, "", column(None, 0))]
    axis = 0 if shape[0] >= shape[1] else 1
    return [ChannelSource(f"{key}/{j}", int(shape[axis]), fs, "", column(j, axis))
            for j in range(shape[1 - axis])]
