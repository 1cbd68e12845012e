"""WAV and FLAC recordings through soundfile (libsndfile), read lazily by frame range.

Channels have no names in these formats: they are ``"0"``, ``"1"``, ... in file order
and are chosen by index. The sampling rate is the file's sample rate; samples are
returned as float64; integer PCM is scaled to [-1, 1), so its unit is ``"FS"`` (full
scale), while float files keep their values and have no unit.

A WAV file whose data chunk is shorter than its header declares is refused ("truncated:
N of M frames"), and so is a file (FLAC) whose declared last frame cannot be decoded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np

from toolwatch._errors import FileFormatError
from toolwatch.io._recording import ChannelSource, Source, one_line


def open_sound(path: Path) -> Source:
    """Open a WAV/FLAC file without reading its frames."""
    import soundfile as sf

    check_wav_data_size(path)
    try:
        handle = sf.SoundFile(str(path))
    except Exception as exc:  # noqa: BLE001 - libsndfile errors, TypeError, ValueError
        raise FileFormatError(
            f"{path.name} is not a readable audio file ({one_line(exc)}); check that it is "
            "a complete WAV/FLAC recording"
        ) from exc
    try:
        _check_last_frame(handle, path)
    except FileFormatError:
        handle.close()
        raise
    metadata: dict[str, Any] = {
        "format": handle.format, "subtype": handle.subtype,
        "tags": {k: v for k, v in handle.copy_metadata().items() if v},
    }
    cache: dict[str, Any] = {}

    def reader(j: int) -> Any:
        def read(start: int, stop: int) -> np.ndarray:
            key = (start, stop)
            if cache.get("range") != key:
                handle.seek(start)
                cache["range"] = key
                cache["block"] = handle.read(stop - start, dtype="float64", always_2d=True)
            return np.array(cache["block"][:, j])

        return read

    unit = "" if handle.subtype.startswith("FLOAT") or handle.subtype == "DOUBLE" else "FS"
    channels = [
        ChannelSource(str(j), int(handle.frames), float(handle.samplerate), unit, reader(j))
        for j in range(handle.channels)
    ]
    return Source(path, "sound", channels, metadata, closer=handle.close)


def _check_last_frame(handle: Any, path: Path) -> None:
    """Refuse a file whose header declares frames that cannot be decoded (FLAC STREAMINFO).

    libsndfile believes the declared frame count; reading then fails, or allocates what
    the header declares, only when ``data()`` reaches the missing part.
    """
    frames = int(handle.frames)
    if frames <= 0:
        return
    try:
        handle.seek(frames - 1)
        got = handle.read(1, dtype="float64", always_2d=True).shape[0]
        handle.seek(0)
    except Exception as exc:  # noqa: BLE001 - libsndfile errors of a damaged file
        got, reason = 0, f" ({one_line(exc)})"
    else:
        reason = ""
    if got != 1:
        raise FileFormatError(
            f"{path.name} is truncated or damaged: its header declares {frames} frames but "
            f"the last one cannot be decoded{reason}; copy the complete file")


def check_wav_data_size(path: Path) -> None:
    """Refuse a RIFF WAV file whose data chunk is shorter than its header declares.

    A WAV file cut short (a copy or a recorder that stopped) keeps the data size its
    header declared; libsndfile then reads the frames that are there as if the recording
    were shorter. toolwatch refuses it instead, with the frame counts: "truncated: N of
    M frames". A data size of 0 or 0xFFFFFFFF (a writer that never finalised the header,
    or RF64) declares nothing and is not checked.
    """
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(12)
        if len(head) < 12 or head[:4] not in (b"RIFF", b"RIFX") or head[8:12] != b"WAVE":
            return
        order: Literal["little", "big"] = "little" if head[:4] == b"RIFF" else "big"
        block_align = 0
        offset = 12
        while offset + 8 <= size:
            fh.seek(offset)
            chunk = fh.read(8)
            cid, csize = chunk[:4], int.from_bytes(chunk[4:8], order)
            if cid == b"fmt ":
                fmt = fh.read(16)
                if len(fmt) == 16:
                    block_align = int.from_bytes(fmt[12:14], order)
            elif cid == b"data":
                present = size - offset - 8
                if csize in (0, 0xFFFFFFFF) or csize <= present or block_align <= 0:
                    return
                raise FileFormatError(
                    f"{path.name} is truncated: {present // block_align} of "
                    f"{csize // block_align} frames present (its data chunk declares "
                    f"{csize} bytes, {present} follow); copy the complete file")
            offset += 8 + csize + (csize & 1)
