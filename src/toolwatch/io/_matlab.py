"""MATLAB .mat files: v4/v5/v7 through scipy.io.loadmat, v7.3 (HDF5) through h5py.

The version is read from the file header, so a v7.3 file is routed to the HDF5 reader
automatically. Every numeric variable with more than one sample is a channel; a matrix
holds one channel per column along its shorter dimension (``"data/0"``, ``"data/1"``);
fields of a struct are named ``"struct/field"``. The sampling rate is a scalar variable
``fs`` (or ``Fs``, ``sampling_rate``, ``dt`` ...) beside the data or a ``time``/``t``
vector.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._errors import FileFormatError
from toolwatch.io._guard import loadmat
from toolwatch.io._recording import ChannelSource, Source, one_line
from toolwatch.io._util import DT_KEYS, FS_KEYS, fs_from_attrs, fs_from_time, is_time_name


def open_mat(path: Path) -> Source:
    """Open a MATLAB file; v7.3 files are opened lazily with h5py.

    A v4-v7 file is parsed by ``scipy.io.loadmat`` in a child process
    (:mod:`toolwatch.io._guard`), after its top-level element sizes have been checked
    against the file size: scipy can crash on a damaged element-type byte.
    """
    from scipy.io.matlab import matfile_version

    try:
        with open(path, "rb") as fh:
            major, minor = matfile_version(fh)
    except Exception as exc:  # noqa: BLE001 - scipy raises many types on short files
        message = one_line(exc)
        raise FileFormatError(
            f"{path.name} is not a MATLAB .mat file ({message}); save it again with save(...)"
        ) from exc
    if major == 2:
        from toolwatch.io._hdf5 import open_hdf5

        source = open_hdf5(path, format="mat-v7.3")
        source.metadata["mat_version"] = "7.3"
        return source
    if major == 1:
        check_v5_elements(path)
    variables, header = loadmat(path)
    metadata: dict[str, Any] = {"mat_version": f"{4 if major == 0 else 5}", "header": header}
    return Source(path, "mat", _channels(path, variables, ""), metadata)


#: MAT v5 data type of a compressed element (miCOMPRESSED): its data is not padded.
_MI_COMPRESSED = 15


def check_v5_elements(path: Path) -> None:
    """Refuse a MAT v5 file whose top-level element tags declare more bytes than it holds.

    The file is a 128-byte header and a sequence of elements, each an 8-byte tag (type,
    byte count; a small-element tag packs both in 4 bytes) followed by its data, padded
    to 8 bytes unless compressed (MATLAB "MAT-File Format", section 1).
    """
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(128)
        order = "<" if head[126:128] == b"IM" else ">"
        offset = 128
        while offset < size:
            fh.seek(offset)
            tag = fh.read(8)
            if len(tag) < 8:
                raise FileFormatError(
                    f"{path.name} is a damaged MATLAB file: truncated, {size - offset} "
                    "byte(s) after the last complete element; save it again from MATLAB")
            mtype, nbytes = np.frombuffer(tag, dtype=f"{order}u4")
            if mtype >> 16:  # small data element: data inside the tag
                offset += 8
                continue
            if nbytes > size - offset - 8:
                raise FileFormatError(
                    f"{path.name} is a damaged MATLAB file: the element at byte {offset} declares "
                    f"type {int(mtype)} and {int(nbytes)} bytes, but {size - offset - 8} "
                    "follow; save it again from MATLAB")
            pad = 0 if mtype == _MI_COMPRESSED else (-int(nbytes)) % 8
            offset += 8 + int(nbytes) + pad


def _channels(path: Path, variables: dict[str, Any], prefix: str) -> list[ChannelSource]:
    fs_vars = {k: v for k, v in variables.items() if k.casefold() in FS_KEYS + DT_KEYS}
    fs = fs_from_attrs(fs_vars)
    arrays: dict[str, np.ndarray] = {}
    channels: list[ChannelSource] = []
    for key, value in variables.items():
        if isinstance(value, dict):
            channels.extend(_channels(path, value, f"{prefix}{key}/"))
            continue
        arr = np.asarray(value)
        if arr.dtype.kind not in "iuf" or arr.size < 2 or arr.ndim > 2 or key in fs_vars:
            continue
        if is_time_name(key):
            if fs is None:
                fs = fs_from_time(arr, path, prefix + key)
            continue
        arrays[key] = arr
    for key, arr in arrays.items():
        name = prefix + key
        if arr.ndim == 1 or 1 in arr.shape:
            channels.append(_in_memory(name, arr.reshape(-1), fs))
            continue
        cols = arr if arr.shape[0] >= arr.shape[1] else arr.T
        channels.extend(_in_memory(f"{name}/{j}", cols[:, j], fs) for j in range(cols.shape[1]))
    return channels


def _in_memory(name: str, data: np.ndarray, fs: float | None) -> ChannelSource:
    def read(start: int, stop: int) -> np.ndarray:
        return data[start:stop]

    return ChannelSource(name, int(data.size), fs, "", read)
