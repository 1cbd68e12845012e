"""Posted segments: a two-channel ``.npy`` array or a TDMS file, checked before any work.

Limits are part of the service's configuration (:class:`UploadLimits`); everything that
fails a check raises a :class:`~toolwatch._errors.ToolwatchError` naming what is wrong, so
the service answers 4xx and stores nothing.
"""

from __future__ import annotations

import hashlib
import io
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from toolwatch._checks import check_signal_pair
from toolwatch._errors import DataError, FileFormatError, ToolwatchError

NPY_MAGIC = b"\x93NUMPY"
TDMS_MAGIC = b"TDSm"


class UploadTooLarge(ToolwatchError):
    """An upload over the configured byte or sample limit."""


@dataclass(frozen=True)
class UploadLimits:
    """Upload limits.

    Attributes
    ----------
    max_bytes : int
        Largest accepted upload (default 16 MiB: 1 s of two channels at 51.2 kHz in
        float64 is 0.8 MB).
    max_samples : int
        Most samples per channel.
    min_samples : int
        Fewest samples per channel.
    max_features : int
        Longest accepted feature vector (posted features).
    max_fs : float
        Highest accepted sampling rate in Hz (default 10 MHz, far above a vibration DAQ's;
        a rate of 1e300 Hz made the NOFRF decimation ask for an impossible filter).
    max_amplitude : float
        Largest accepted sample magnitude (default 1e12, beyond any accelerometer's range:
        samples near 1e300 overflowed the features to Inf/NaN).
    """

    max_bytes: int = 16 * 2**20
    max_samples: int = 2**20
    min_samples: int = 64
    max_features: int = 4096
    max_fs: float = 1e7
    max_amplitude: float = 1e12


@dataclass(frozen=True)
class SegmentData:
    """A checked segment: input ``u`` (spindle), output ``y`` (base), rate and digest."""

    u: np.ndarray
    y: np.ndarray
    fs: float
    digest: str


def segment_digest(u: np.ndarray, y: np.ndarray, fs: float) -> str:
    """SHA-256 of the samples (as float64) and the rate: equal data, equal digest."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(u, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(y, dtype="<f8").tobytes())
    h.update(np.float64(fs).tobytes())
    return h.hexdigest()


def features_digest(x: np.ndarray) -> str:
    """SHA-256 of a feature vector (as float64)."""
    return hashlib.sha256(np.ascontiguousarray(x, dtype="<f8").tobytes()).hexdigest()


def check_features(values: object, limits: UploadLimits) -> np.ndarray:
    """A posted feature vector as a finite 1-D float array."""
    try:
        x = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DataError("features must be a list of numbers") from exc
    if x.ndim != 1 or x.size == 0:
        raise DataError(f"features must be a non-empty 1-D list, got shape {x.shape}")
    if x.size > limits.max_features:
        raise UploadTooLarge(f"{x.size} features exceed the limit of {limits.max_features}")
    bad = ~np.isfinite(x)
    if bad.any():
        raise DataError(f"features hold {int(bad.sum())} NaN/Inf value(s), the first at "
                        f"position {int(np.flatnonzero(bad)[0])}; send finite values")
    return x


def parse_segment(
    payload: bytes,
    fs: float | None,
    limits: UploadLimits,
    channels: tuple[str, str] | None = None,
) -> SegmentData:
    """Check and decode a posted segment.

    Parameters
    ----------
    payload : bytes
        A ``.npy`` file holding a float array of shape ``(2, n)`` or ``(n, 2)`` (row or
        column 0 the input ``u``, 1 the output ``y``), or a TDMS file as a DAQ writes it.
    fs : float or None
        Sampling rate in Hz; required for ``.npy``, taken from the file for TDMS when None.
    limits : UploadLimits
        Size and shape limits.
    channels : (str, str), optional
        TDMS channel names of the input and output signals.
    """
    if len(payload) > limits.max_bytes:
        raise UploadTooLarge(f"upload of {len(payload)} bytes exceeds the limit of "
                             f"{limits.max_bytes} bytes; send shorter segments")
    if payload.startswith(NPY_MAGIC):
        if fs is None:
            raise DataError("fs is required with a .npy segment; send the sampling rate in Hz")
        u, y = _parse_npy(payload, limits)
    elif payload.startswith(TDMS_MAGIC):
        u, y, fs = _parse_tdms(payload, fs, limits, channels)
    else:
        raise FileFormatError("the upload is neither a .npy array nor a TDMS file; send "
                              "np.save output of shape (2, n) or a .tdms file")
    if not np.isfinite(fs) or not 0 < fs <= limits.max_fs:
        raise DataError(f"fs must be a positive number of Hz up to {limits.max_fs:g}, got "
                        f"{fs}")
    u, y = check_signal_pair(u, y, ("input", "output"), min_samples=limits.min_samples)
    peak = max(float(np.max(np.abs(u))), float(np.max(np.abs(y))))
    if peak > limits.max_amplitude:
        raise DataError(f"segment samples reach {peak:.3g}, above the limit of "
                        f"{limits.max_amplitude:g}; send the signals in physical units")
    return SegmentData(u=u, y=y, fs=float(fs), digest=segment_digest(u, y, fs))


def npy_header(payload: bytes) -> tuple[np.dtype, bool, tuple[int, ...], int]:
    """The dtype, Fortran order, shape and data offset of a ``.npy`` upload's header.

    Parsed with NumPy's header readers (format versions 1.0 and 2.0), without touching
    the data: any failure of the header (truncated, malformed, a declared shape that
    is not a tuple of sizes) is a :class:`FileFormatError`.
    """
    buf = io.BytesIO(payload)
    try:
        version = np.lib.format.read_magic(buf)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(buf)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(buf)
        else:
            raise FileFormatError(f"the .npy upload cannot be read: format version "
                                  f"{version[0]}.{version[1]} (accepted: 1.0, 2.0); send "
                                  "np.save output of a float array")
    except ToolwatchError:
        raise
    except Exception as exc:  # a hostile header: tokenize, literal_eval, dtype errors
        raise FileFormatError(f"the .npy upload cannot be read: its header is malformed "
                              f"({type(exc).__name__}: {' '.join(str(exc).split())[:160]}); "
                              "send np.save output of a float array") from None
    if not isinstance(shape, tuple) or not all(
        isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape
    ):
        raise FileFormatError(f"the .npy header declares shape {shape!r:.80}; send np.save "
                              "output of a float array")
    return np.dtype(dtype), bool(fortran), shape, buf.tell()


def _parse_npy(payload: bytes, limits: UploadLimits) -> tuple[np.ndarray, np.ndarray]:
    """Check the header's dtype, shape and size against the limits and the payload, then
    view the samples (``np.frombuffer``): nothing is allocated for a declared size."""
    dtype, fortran, shape, offset = npy_header(payload)
    if dtype.hasobject:
        raise FileFormatError("the .npy upload cannot be read: it declares Python objects "
                              "(a pickle), never loaded here; send a float array")
    if dtype.kind != "f" or dtype.fields is not None:
        raise DataError(f"segment array has dtype {dtype}; send float32 or float64 samples")
    if len(shape) != 2 or 2 not in shape:
        raise DataError(f"segment array has shape {shape}; send shape (2, n) or (n, 2) with "
                        "the input channel first")
    n = shape[1] if shape[0] == 2 else shape[0]
    if n > limits.max_samples:
        raise UploadTooLarge(f"segment of {n} samples per channel exceeds the limit of "
                             f"{limits.max_samples}")
    if n < limits.min_samples:
        raise DataError(f"segment has {n} samples per channel, need at least "
                        f"{limits.min_samples}")
    need = 2 * n * dtype.itemsize
    have = len(payload) - offset
    if have != need:
        state = "truncated" if have < need else "longer than declared"
        raise FileFormatError(f"the .npy upload is {state}: its header declares shape "
                              f"{shape} ({need} bytes of data), it carries {have}; send the "
                              "whole np.save output")
    arr = np.frombuffer(payload, dtype=dtype, count=2 * n, offset=offset)
    arr = arr.reshape(shape, order="F" if fortran else "C")
    data = arr if shape[0] == 2 else arr.T
    return data[0].astype(float), data[1].astype(float)


def _parse_tdms(
    payload: bytes, fs: float | None, limits: UploadLimits, channels: tuple[str, str] | None
) -> tuple[np.ndarray, np.ndarray, float]:
    from toolwatch.io import read

    with tempfile.TemporaryDirectory(prefix="toolwatch-upload-") as tmp:
        path = Path(tmp) / "segment.tdms"
        path.write_bytes(payload)
        try:
            with read(path, channels=channels, fs=fs) as rec:
                if rec.n_samples > limits.max_samples:
                    raise UploadTooLarge(f"TDMS segment of {rec.n_samples} samples per "
                                         f"channel exceeds the limit of {limits.max_samples}")
                u, y = rec.data(0, rec.n_samples)
                return np.asarray(u, dtype=float), np.asarray(y, dtype=float), float(rec.fs)
        except ToolwatchError:
            raise
        except Exception as exc:  # a hostile file the reader did not map: still a refusal
            raise FileFormatError(f"the TDMS upload cannot be read ({type(exc).__name__}: "
                                  f"{' '.join(str(exc).split())[:160]}); send the file as "
                                  "the DAQ wrote it") from None
