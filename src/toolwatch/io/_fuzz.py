"""A seeded corpus of damaged recordings, for the fuzz tests of the readers and the service.

Valid two-channel files of every supported format are written by the formats' own
libraries (NumPy, npTDMS, soundfile, h5py, scipy.io, asammdf, plain text), then
damaged by :func:`mutate`. The same ``(kind, n, seed)`` always gives the same bytes.

API (stable: the service's upload fuzz test uses it)
---------------------------------------------------
KINDS    -- the corpus kinds: ``npy npz tdms wav flac csv h5 mat5 mat73 mf4``
EXT      -- kind -> file extension to write a body to (``"mat5"`` -> ``".mat"``)
seeds    -- ``seeds(kind) -> list[tuple[str, bytes]]``: the valid files of a kind
mutate   -- ``mutate(data: bytes, rng: numpy.random.Generator) -> bytes``: one damage
corpus   -- ``corpus(kind, n, seed=0) -> Iterator[tuple[str, bytes]]``: ``n`` damaged
            files ``(name, body)``; ``name`` is ``"<kind>-<index>-<operator><ext>"``
            and every body differs from the valid file it was made from

The damage operators (:data:`OPERATORS`) are those of the hardening issue: bit flips,
bytes set to boundary values, truncation, splices of the file into itself, inserted and
deleted byte runs, an empty file, and huge integers (2**31 - 1, 2**32 - 1, 2**40,
2**63 - 1 ...) written over 2, 4 or 8 bytes. Half of the offsets fall in the first 512
bytes, where the headers and declared sizes are.
"""

from __future__ import annotations

import functools
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

#: Corpus kinds, in the order the fuzz suite runs them.
KINDS = ("npy", "npz", "tdms", "wav", "flac", "csv", "h5", "mat5", "mat73", "mf4")

#: File extension of each kind.
EXT = {"npy": ".npy", "npz": ".npz", "tdms": ".tdms", "wav": ".wav", "flac": ".flac",
       "csv": ".csv", "h5": ".h5", "mat5": ".mat", "mat73": ".mat", "mf4": ".mf4"}

#: Sampling rate of the valid files (Hz) and samples per channel (small: fast fuzzing).
FS = 1000.0
N = 400

_HUGE = (2**15 - 1, 2**16 - 1, 2**31 - 1, 2**31, 2**32 - 1, 2**40, 2**48, 2**62, 2**63 - 1,
         2**64 - 1)
_BOUNDARY = (0x00, 0xFF, 0x7F, 0x80, 0x01, 0xFE)

OPERATORS = ("bitflip", "byteset", "truncate", "splice", "insert", "delete", "empty", "huge")
#: Relative frequency of each operator (an empty file needs few copies).
_WEIGHTS = np.array([3.0, 2.0, 2.0, 1.0, 1.0, 1.0, 0.05, 3.0])
_WEIGHTS /= _WEIGHTS.sum()


def _signals(n: int = N) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) / FS
    noise = np.random.default_rng(3).standard_normal((2, n))
    u = 0.5 * np.sin(2 * np.pi * 37.0 * t) + 0.02 * noise[0]
    y = 0.3 * np.sin(2 * np.pi * 37.0 * t + 0.4) + 0.02 * noise[1]
    return u, y


def _write_npy(d: Path, u: np.ndarray, y: np.ndarray) -> list[Path]:
    np.save(d / "a.npy", np.column_stack([u, y]))
    np.save(d / "b.npy", np.vstack([u, y]).astype(np.float32))
    np.save(d / "c.npy", np.round(np.column_stack([u, y]) * 3000).astype(np.int16))
    return [d / "a.npy", d / "b.npy", d / "c.npy"]


def _write_npz(d: Path, u: np.ndarray, y: np.ndarray) -> list[Path]:
    np.savez(d / "a.npz", spindle=u, base=y, fs=np.array(FS))
    np.savez_compressed(d / "b.npz", time=np.arange(u.size) / FS,
                        accel=np.column_stack([u, y]).astype(np.float32))
    return [d / "a.npz", d / "b.npz"]


def _write_tdms(d: Path, u: np.ndarray, y: np.ndarray) -> list[Path]:
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    props = {"wf_increment": 1.0 / FS, "wf_start_offset": 0.0}
    out = []
    for name, n_seg in (("a.tdms", 1), ("b.tdms", 3)):
        bounds = np.linspace(0, u.size, n_seg + 1).astype(int)
        with TdmsWriter(str(d / name)) as writer:
            for a, b in zip(bounds[:-1], bounds[1:], strict=True):
                writer.write_segment([
                    RootObject({"name": "T1 L1 R1"}), GroupObject("accel"),
                    ChannelObject("accel", "spindle", u[a:b],
                                  properties={**props, "unit_string": "m/s^2"}),
                    ChannelObject("accel", "base", y[a:b],
                                  properties={**props, "unit_string": "g"})])
        out.append(d / name)
    return out


def _write_sound(subtypes: tuple[str, ...], ext: str) -> Callable[..., list[Path]]:
    def write(d: Path, u: np.ndarray, y: np.ndarray) -> list[Path]:
        import soundfile as sf

        out = []
        for j, subtype in enumerate(subtypes):
            path = d / f"{j}{ext}"
            sf.write(path, np.column_stack([u, y]), int(FS), subtype=subtype)
            out.append(path)
        return out

    return write


def _write_csv(d: Path, u: np.ndarray, y: np.ndarray) -> list[Path]:
    t = np.arange(u.size) / FS
    a = d / "a.csv"
    a.write_text("# operator: test\ntime [s],spindle [m/s^2],base [g]\n" + "".join(
        f"{ti!r},{ui!r},{yi!r}\n" for ti, ui, yi in zip(t.tolist(), u.tolist(), y.tolist(),
                                                      strict=True)))
    b = d / "b.csv"
    b.write_text("# fs: 1000\nspindle;base\n" + "".join(
        f"{ui:.6f};{yi:.6f}\n" for ui, yi in zip(u.tolist(), y.tolist(), strict=True)))
    return [a, b]


def _write_h5(d: Path, u: np.ndarray, y: np.ndarray) -> list[Path]:
    import h5py

    with h5py.File(d / "a.h5", "w") as f:
        f.attrs["operator"] = "test"
        g = f.create_group("accel")
        g.attrs["fs"] = FS
        g.create_dataset("spindle", data=u).attrs["unit"] = "m/s^2"
        g.create_dataset("base", data=y).attrs["unit"] = "g"
    with h5py.File(d / "b.h5", "w") as f:
        ds = f.create_dataset("run/data", data=np.column_stack([u, y]), chunks=(100, 2),
                              compression="gzip")
        ds.attrs["channel_names"] = ["spindle", "base"]
        ds.attrs["sampling_rate"] = FS
    return [d / "a.h5", d / "b.h5"]


def _write_mat5(d: Path, u: np.ndarray, y: np.ndarray) -> list[Path]:
    import scipy.io

    scipy.io.savemat(d / "a.mat", {"spindle": u[:, None], "base": y[:, None], "fs": FS})
    scipy.io.savemat(d / "b.mat", {"run": {"spindle": u, "base": y, "Fs": FS}},
                     do_compression=True)
    scipy.io.savemat(d / "c.mat", {"data": np.column_stack([u, y]), "fs": FS}, format="4")
    return [d / "a.mat", d / "b.mat", d / "c.mat"]


def _write_mat73(d: Path, u: np.ndarray, y: np.ndarray) -> list[Path]:
    import h5py

    header = (b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 "
              b"HDF5 schema 1.00 .")
    path = d / "a.mat"
    with h5py.File(path, "w", userblock_size=512) as f:
        for name, x in (("spindle", u), ("base", y)):
            f.create_dataset(name, data=x[None, :]).attrs["MATLAB_class"] = np.bytes_("double")
        f.create_dataset("fs", data=np.array([[FS]])).attrs["MATLAB_class"] = np.bytes_("double")
    with open(path, "r+b") as fh:
        fh.write(header.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02IM")
    return [path]


def _write_mf4(d: Path, u: np.ndarray, y: np.ndarray) -> list[Path]:
    from asammdf import MDF, Signal

    t = np.arange(u.size) / FS
    mdf = MDF(version="4.10")
    mdf.append([Signal(u, t, name="spindle", unit="m/s^2"), Signal(y, t, name="base", unit="g")])
    path = d / "a.mf4"
    mdf.save(path, overwrite=True)
    mdf.close()
    return [path]


_WRITERS: dict[str, Callable[[Path, np.ndarray, np.ndarray], list[Path]]] = {
    "npy": _write_npy, "npz": _write_npz, "tdms": _write_tdms,
    "wav": _write_sound(("FLOAT", "PCM_16", "PCM_24"), ".wav"),
    "flac": _write_sound(("PCM_16", "PCM_24"), ".flac"),
    "csv": _write_csv, "h5": _write_h5, "mat5": _write_mat5, "mat73": _write_mat73,
    "mf4": _write_mf4,
}


@functools.cache
def _seeds(kind: str) -> tuple[tuple[str, bytes], ...]:
    if kind not in _WRITERS:
        raise ValueError(f"unknown corpus kind {kind!r}; kinds: {', '.join(KINDS)}")
    u, y = _signals()
    with tempfile.TemporaryDirectory(prefix="toolwatch-fuzz-") as tmp:
        paths = _WRITERS[kind](Path(tmp), u, y)
        return tuple((p.stem, p.read_bytes()) for p in paths)


def seeds(kind: str) -> list[tuple[str, bytes]]:
    """The valid files of one kind: ``(name, body)`` pairs, written by the real libraries.

    Each holds two channels of :data:`N` samples at :data:`FS` Hz (a ``.npy`` file holds no
    rate: read it with ``fs=FS``).
    """
    return list(_seeds(kind))


def _offset(size: int, rng: np.random.Generator) -> int:
    if size == 0:
        return 0
    if rng.random() < 0.5:
        return int(rng.integers(0, min(size, 512)))
    return int(rng.integers(0, size))


def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    """One random damage of ``data`` (see :data:`OPERATORS`), never equal to ``data``.

    Parameters
    ----------
    data : bytes
        A valid file.
    rng : numpy.random.Generator
        The source of randomness (seed it for a reproducible corpus).

    Returns
    -------
    bytes
    """
    return _mutate(data, rng)[1]


def _mutate(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    for _ in range(100):
        op = OPERATORS[int(rng.choice(len(OPERATORS), p=_WEIGHTS))]
        out = _apply(op, bytearray(data), rng)
        if out != data:
            return op, out
    return "empty", b"" if data else b"\x00"


def _apply(op: str, buf: bytearray, rng: np.random.Generator) -> bytes:
    size = len(buf)
    if op == "empty" or size == 0:
        return b""
    if op == "bitflip":
        for _ in range(int(rng.integers(1, 9))):
            i = _offset(size, rng)
            buf[i] ^= 1 << int(rng.integers(0, 8))
    elif op == "byteset":
        for _ in range(int(rng.integers(1, 5))):
            buf[_offset(size, rng)] = _BOUNDARY[int(rng.integers(0, len(_BOUNDARY)))]
    elif op == "truncate":
        cut = _offset(size, rng) if rng.random() < 0.5 else int(rng.integers(0, size))
        del buf[cut:]
    elif op == "splice":
        a, b = sorted(int(v) for v in rng.integers(0, size, 2))
        dest = _offset(size, rng)
        chunk = bytes(buf[a:b + 1])
        buf[dest:dest + len(chunk)] = chunk
    elif op == "insert":
        at = _offset(size, rng)
        buf[at:at] = rng.integers(0, 256, int(rng.integers(1, 65)), dtype=np.uint8).tobytes()
    elif op == "delete":
        at = _offset(size, rng)
        del buf[at:at + int(rng.integers(1, 65))]
    elif op == "huge":
        width = (2, 4, 8)[int(rng.integers(0, 3))]
        value = _HUGE[int(rng.integers(0, len(_HUGE)))] % (1 << (8 * width))
        at = min(_offset(size, rng), max(0, size - width))
        big = rng.random() < 0.25
        buf[at:at + width] = value.to_bytes(width, "big" if big else "little")
    return bytes(buf)


def corpus(kind: str, n: int, seed: int = 0) -> Iterator[tuple[str, bytes]]:
    """``n`` damaged files of one kind, the same for the same ``(kind, n, seed)``.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    n : int
        Number of files.
    seed : int
        Seed of the mutations.

    Yields
    ------
    name : str
        ``"<kind>-<index>-<operator><ext>"``, e.g. ``"npy-00017-huge.npy"``: a file name to
        write the body to (the extension selects the reader).
    body : bytes
        The damaged file; never equal to a valid seed file's bytes.
    """
    valid = _seeds(kind)
    rng = np.random.default_rng([seed, KINDS.index(kind)])
    for i in range(n):
        _, data = valid[i % len(valid)]
        op, body = _mutate(data, rng)
        yield f"{kind}-{i:05d}-{op}{EXT[kind]}", body
