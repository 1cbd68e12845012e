"""HDF5 files (and MATLAB v7.3 .mat files, which are HDF5) through h5py, read lazily.

Every numeric dataset with more than one sample is a channel named by its path
(``"accel/spindle"``); a 2-D dataset holds one channel per column along its shorter
dimension, named ``"<path>/<index>"`` or by a ``channel_names`` attribute. The sampling
rate comes from attributes of the dataset or its parent groups (``fs``,
``sampling_rate``, ``wf_increment``, ``dt`` ...), from a scalar dataset of that name, or
from a ``time`` vector beside the data.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._errors import FileFormatError
from toolwatch.io._recording import ChannelSource, Source
from toolwatch.io._util import (
    DT_KEYS,
    FS_KEYS,
    fs_from_attrs,
    fs_from_time,
    is_time_name,
    jsonable,
    unit_from_attrs,
)

_NAME_ATTRS = ("channel_names", "channels", "names", "columns")


#: Largest ratio of a dataset's declared bytes to its stored bytes (gzip's bound is ~1032).
MAX_EXPANSION = 1100
#: Declared bytes accepted without stored bytes (a small dataset of fill values).
FILL_ALLOWANCE = 1 << 20


def open_hdf5(path: Path, format: str = "hdf5") -> Source:
    """Open an HDF5 file without reading its data.

    The file is first opened, walked and sampled in a child process
    (:mod:`toolwatch.io._guard`): h5py can hang or crash on damaged attribute data.
    """
    from toolwatch.io._guard import run

    run("hdf5", path, options={"format": format})
    return open_hdf5_unguarded(path, format)


def open_hdf5_unguarded(path: Path, format: str = "hdf5") -> Source:
    """:func:`open_hdf5` in this process (what the guard's child runs)."""
    import h5py

    try:
        h5 = h5py.File(path, "r")
    except Exception as exc:  # noqa: BLE001 - h5py raises many types on damaged files
        message = " ".join(str(exc).split())[:200]
        raise FileFormatError(
            f"{path.name} is not a readable HDF5 file ({message}); check that the file is "
            "complete and not corrupt"
        ) from exc
    try:
        datasets: list[tuple[str, Any]] = []
        h5.visititems(lambda name, obj: datasets.append((name, obj))
                      if isinstance(obj, h5py.Dataset) else None)
        channels = _channels(path, h5, datasets)
        metadata = {"attributes": jsonable(dict(h5.attrs))}
    except FileFormatError:
        h5.close()
        raise
    except Exception as exc:  # noqa: BLE001 - h5py raises many types on damaged files
        h5.close()
        message = " ".join(str(exc).split())[:200]
        raise FileFormatError(
            f"{path.name} is a damaged HDF5 file ({type(exc).__name__}: {message}); copy it "
            "again from its source"
        ) from exc
    return Source(path, format, channels, metadata, closer=h5.close)


def _numeric(ds: Any) -> bool:
    return (ds.dtype.kind in "iuf" and ds.ndim in (1, 2) and ds.size > 1
            and not ds.name.split("/")[1].startswith("#"))


def _channels(path: Path, h5: Any, datasets: list[tuple[str, Any]]) -> list[ChannelSource]:
    skip = {k.casefold() for k in FS_KEYS + DT_KEYS}
    channels = []
    for name, ds in datasets:
        leaf = name.rsplit("/", 1)[-1]
        if not _numeric(ds) or is_time_name(leaf) or leaf.casefold() in skip:
            continue
        _check_storage(path, name, ds)
        attrs = dict(ds.attrs)
        fs = _find_fs(path, h5, ds)
        unit = unit_from_attrs(attrs)
        shape = ds.shape
        if ds.ndim == 1 or 1 in shape:
            axis = int(np.argmax(shape)) if ds.ndim == 2 else 0
            channels.append(ChannelSource(name, int(max(shape)), fs, unit,
                                          _vector_reader(ds, axis), jsonable(attrs)))
            continue
        time_axis = 0 if shape[0] >= shape[1] else 1
        n_cols = shape[1 - time_axis]
        labels = _column_names(attrs, n_cols, name)
        for j in range(n_cols):
            channels.append(ChannelSource(labels[j], int(shape[time_axis]), fs, unit,
                                          _column_reader(ds, time_axis, j), jsonable(attrs)))
    return channels


def _check_storage(path: Path, name: str, ds: Any) -> None:
    """Refuse a dataset whose declared shape needs far more bytes than the file stores."""
    declared = ds.dtype.itemsize
    for n in ds.shape:
        declared *= int(n)
    stored = int(ds.id.get_storage_size())
    size = path.stat().st_size
    if stored > size or declared > MAX_EXPANSION * stored + FILL_ALLOWANCE:
        raise FileFormatError(
            f"{path.name} is damaged: dataset '{name}' declares shape {tuple(ds.shape)} "
            f"({declared} bytes) but {stored} bytes are stored in a file of {size}; copy it "
            "again from its source")


def _column_names(attrs: dict[str, Any], n: int, name: str) -> list[str]:
    for key in _NAME_ATTRS:
        if key in attrs:
            raw = np.asarray(attrs[key]).reshape(-1)
            labels = [v.decode() if isinstance(v, bytes) else str(v) for v in raw]
            if len(labels) == n:
                return labels
    return [f"{name}/{j}" for j in range(n)]


def _find_fs(path: Path, h5: Any, ds: Any) -> float | None:
    fs = fs_from_attrs(dict(ds.attrs))
    group = ds.parent
    while fs is None:
        fs = fs_from_attrs(dict(group.attrs))
        if fs is None:
            for key, item in group.items():
                if getattr(item, "ndim", None) is None or item.dtype.kind not in "iuf":
                    continue
                if item.size == 1 and key.casefold() in FS_KEYS + DT_KEYS:
                    fs = fs_from_attrs({key: item[()]})
                    break
                if item.size > 1 and is_time_name(key) and item.size in ds.shape:
                    fs = fs_from_time(item[()], path, f"{item.name}")
                    break
        if group.name == "/":
            break
        group = group.parent
    return fs


def _vector_reader(ds: Any, axis: int) -> Any:
    def read(start: int, stop: int) -> np.ndarray:
        if ds.ndim == 1:
            return ds[start:stop]
        return ds[start:stop, 0] if axis == 0 else ds[0, start:stop]

    return read


def _column_reader(ds: Any, time_axis: int, j: int) -> Any:
    def read(start: int, stop: int) -> np.ndarray:
        return ds[start:stop, j] if time_axis == 0 else ds[j, start:stop]

    return read
