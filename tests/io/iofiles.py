"""Writers of small recordings in every supported format, through the formats' libraries."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import scipy.io
import soundfile as sf
from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

FS = 2000.0
N = 4000


def signals(n: int = N, fs: float = FS) -> tuple[np.ndarray, np.ndarray]:
    """A spindle-like and a base-like test signal, bounded in (-1, 1) for audio formats."""
    t = np.arange(n) / fs
    noise = np.random.default_rng(7).standard_normal((2, n))
    u = 0.5 * np.sin(2 * np.pi * 37.3 * t) + 0.1 * np.cos(2 * np.pi * 211.0 * t) + 0.02 * noise[0]
    y = 0.3 * np.sin(2 * np.pi * 37.3 * t + 0.4) + 0.05 * np.sin(2 * np.pi * 401.0 * t) \
        + 0.02 * noise[1]
    return u, y


def write_tdms(path: Path, u: np.ndarray, y: np.ndarray, fs: float = FS,
               n_segments: int = 4, extra: np.ndarray | None = None) -> Path:
    """Two (or three) channels in group 'accel', written in ``n_segments`` TDMS segments."""
    props = {"wf_increment": 1.0 / fs, "wf_start_offset": 0.0}
    bounds = np.linspace(0, len(u), n_segments + 1).astype(int)
    with TdmsWriter(str(path)) as writer:
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            objs = [RootObject({"name": "T1 L1 R1", "author": "test"}), GroupObject("accel"),
                    ChannelObject("accel", "spindle", u[a:b],
                                  properties={**props, "unit_string": "m/s^2"}),
                    ChannelObject("accel", "base", y[a:b],
                                  properties={**props, "unit_string": "g"})]
            if extra is not None:
                objs.append(ChannelObject("accel", "spare", extra[a:b], properties=props))
            writer.write_segment(objs)
    return path


def write_hdf5(path: Path, u: np.ndarray, y: np.ndarray, fs: float = FS) -> Path:
    with h5py.File(path, "w") as f:
        f.attrs["operator"] = "test"
        g = f.create_group("accel")
        g.attrs["fs"] = fs
        g.create_dataset("spindle", data=u).attrs["unit"] = "m/s^2"
        g.create_dataset("base", data=y).attrs["unit"] = "g"
    return path


def write_mat5(path: Path, u: np.ndarray, y: np.ndarray, fs: float = FS) -> Path:
    scipy.io.savemat(path, {"spindle": u[:, None], "base": y[:, None], "fs": fs})
    return path


def write_mat73(path: Path, u: np.ndarray, y: np.ndarray, fs: float = FS) -> Path:
    """A MATLAB v7.3 file as MATLAB writes it: 512-byte header, column-major arrays."""
    header = (b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 "
              b"HDF5 schema 1.00 .")
    with h5py.File(path, "w", userblock_size=512) as f:
        for name, x in (("spindle", u), ("base", y)):
            ds = f.create_dataset(name, data=x[None, :])  # MATLAB N x 1 is HDF5 (1, N)
            ds.attrs["MATLAB_class"] = np.bytes_("double")
        f.create_dataset("fs", data=np.array([[fs]])).attrs["MATLAB_class"] = np.bytes_("double")
    with open(path, "r+b") as fh:
        fh.write(header.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02IM")
    return path


def write_wav(path: Path, u: np.ndarray, y: np.ndarray, fs: float = FS) -> Path:
    sf.write(path, np.column_stack([u, y]), int(fs), subtype="FLOAT")
    return path


def write_flac(path: Path, u: np.ndarray, y: np.ndarray, fs: float = FS) -> Path:
    sf.write(path, np.column_stack([u, y]), int(fs), subtype="PCM_24")
    return path


def write_csv(path: Path, u: np.ndarray, y: np.ndarray, fs: float = FS) -> Path:
    t = np.arange(len(u)) / fs
    with open(path, "w") as fh:
        fh.write("# operator: test\n")
        fh.write("time [s],spindle [m/s^2],base [g]\n")
        for row in zip(t, u, y, strict=True):
            fh.write(",".join(repr(float(v)) for v in row) + "\n")
    return path


def write_npy(path: Path, u: np.ndarray, y: np.ndarray, fs: float = FS) -> Path:
    np.save(path, np.column_stack([u, y]))
    return path


def write_npz(path: Path, u: np.ndarray, y: np.ndarray, fs: float = FS) -> Path:
    np.savez(path, spindle=u, base=y, fs=np.array(fs))
    return path


def write_mf4(path: Path, u: np.ndarray, y: np.ndarray, fs: float = FS) -> Path:
    """Two channels in one channel group, written by asammdf (MDF 4.10)."""
    from asammdf import MDF, Signal

    t = np.arange(len(u)) / fs
    mdf = MDF(version="4.10")
    mdf.append([Signal(u, t, name="spindle", unit="m/s^2"), Signal(y, t, name="base", unit="g")],
               comment="T1 L1 R1")
    mdf.save(path, overwrite=True)
    mdf.close()
    return path


#: format -> (file name, writer, input channel, output channel, fs stored in file,
#: exact values (False for 24-bit FLAC), units)
FORMATS = {
    "tdms": ("rec.tdms", write_tdms, "accel/spindle", "accel/base", True, True,
             ("m/s^2", "g")),
    "hdf5": ("rec.h5", write_hdf5, "accel/spindle", "accel/base", True, True, ("m/s^2", "g")),
    "mat5": ("rec.mat", write_mat5, "spindle", "base", True, True, ("", "")),
    "mat73": ("rec.mat", write_mat73, "spindle", "base", True, True, ("", "")),
    "wav": ("rec.wav", write_wav, "0", "1", True, False, ("", "")),
    "flac": ("rec.flac", write_flac, "0", "1", True, False, ("FS", "FS")),
    "csv": ("rec.csv", write_csv, "spindle", "base", True, True, ("m/s^2", "g")),
    "npy": ("rec.npy", write_npy, "0", "1", False, True, ("", "")),
    "npz": ("rec.npz", write_npz, "spindle", "base", True, True, ("", "")),
    "mf4": ("rec.mf4", write_mf4, "spindle", "base", True, True, ("m/s^2", "g")),
}
