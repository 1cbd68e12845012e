"""ASAM MDF files (``.mf4`` MDF 4.x, ``.mdf`` MDF 3.x) through asammdf, read by sample range.

Every numeric channel that is not a master (time) channel is a channel, named as in the
file; a name that occurs in more than one channel group is named ``g<group>/<name>``.
The sampling rate is that of the channel group's master channel (uniformly spaced
timestamps in seconds, from its first samples), the unit is the channel's unit (its
conversion applied: physical values). Samples are read by record range
(``MDF.get(..., record_offset, record_count)``).

The file is first opened and sampled in a child process (:mod:`toolwatch.io._guard`),
so a damaged file that makes asammdf crash, hang or allocate without bound is refused
with one line.
"""

from __future__ import annotations

import collections
from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._errors import FileFormatError
from toolwatch.io._recording import ChannelSource, Source, one_line
from toolwatch.io._util import fs_from_time, jsonable

#: Timestamps read to find a channel group's sampling rate.
FS_PROBE = 4096


def open_mdf(path: Path) -> Source:
    """Open an MDF file without reading its samples (after a dry run in a child process)."""
    from toolwatch.io._guard import run

    run("mdf", path)
    return open_mdf_unguarded(path)


def open_mdf_unguarded(path: Path) -> Source:
    """:func:`open_mdf` in this process (what the guard's child runs)."""
    from asammdf import MDF

    try:
        mdf = MDF(str(path))
    except Exception as exc:  # noqa: BLE001 - asammdf raises many types on damaged files
        raise FileFormatError(
            f"{path.name} is not a readable MDF file ({type(exc).__name__}: "
            f"{one_line(exc)}); check that the file is complete"
        ) from exc
    try:
        channels = _channels(path, mdf)
        metadata = {"version": str(mdf.version),
                    "start_time": jsonable(getattr(mdf.header, "start_time", None)),
                    "comment": jsonable(getattr(mdf.header, "comment", ""))}
    except FileFormatError:
        mdf.close()
        raise
    except Exception as exc:  # noqa: BLE001 - asammdf raises many types on damaged files
        mdf.close()
        raise FileFormatError(
            f"{path.name} is a damaged MDF file ({type(exc).__name__}: {one_line(exc)}); "
            "copy it again from its source"
        ) from exc
    return Source(path, "mdf", channels, metadata, closer=mdf.close)


def _channels(path: Path, mdf: Any) -> list[ChannelSource]:
    found: list[tuple[int, int, str, int]] = []
    for g, group in enumerate(mdf.groups):
        master = mdf.masters_db.get(g)
        cycles = int(group.channel_group.cycles_nr)
        for i, ch in enumerate(group.channels):
            if i != master and cycles > 1:
                found.append((g, i, str(ch.name), cycles))
    counts = collections.Counter(name for _, _, name, _ in found)
    rates: dict[int, float | None] = {}
    channels = []
    for g, i, name, cycles in found:
        first = mdf.get(group=g, index=i, record_offset=0, record_count=1)
        if first.samples.dtype.kind not in "iufb" or first.samples.ndim != 1:
            continue
        if g not in rates:
            rates[g] = _group_fs(path, mdf, g, cycles, name)
        label = name if counts[name] == 1 else f"g{g}/{name}"
        channels.append(ChannelSource(label, cycles, rates[g], str(first.unit or ""),
                                      _slicer(mdf, g, i)))
    return channels


def _group_fs(path: Path, mdf: Any, g: int, cycles: int, name: str) -> float | None:
    if mdf.masters_db.get(g) is None:
        return None
    t = np.asarray(mdf.get_master(g, record_offset=0, record_count=min(cycles, FS_PROBE)),
                   dtype=np.float64)
    return fs_from_time(t, path, f"master channel of {name}")


def _slicer(mdf: Any, g: int, i: int) -> Any:
    def read(start: int, stop: int) -> np.ndarray:
        sig = mdf.get(group=g, index=i, record_offset=start, record_count=stop - start)
        return np.asarray(sig.samples, dtype=np.float64)

    return read
