"""Regression tests of the reader defects found by fuzzing (issue 15): each damaged file is
refused with one FileFormatError line, before any allocation of what it declares."""

from __future__ import annotations

import subprocess
import sys
import zipfile

import h5py
import numpy as np
import pytest
import soundfile as sf
from iofiles import FS, signals, write_npz, write_wav

from toolwatch._errors import FileFormatError
from toolwatch.cli import main
from toolwatch.io import describe, read
from toolwatch.io._fuzz import seeds


def _one_line_refusal(path, match, fs=None):
    with pytest.raises(FileFormatError, match=match) as info:
        with read(path, fs=fs) as rec:
            rec.data()
    assert "\n" not in str(info.value)
    return str(info.value)


def test_npy_header_declaring_2_to_the_40_samples_is_refused_before_allocation(tmp_path):
    path = tmp_path / "big.npy"
    with open(path, "wb") as fh:
        np.lib.format.write_array_header_1_0(
            fh, {"descr": "<f8", "fortran_order": False, "shape": (2, 2**40)})
        fh.write(np.zeros(64).tobytes())
    _one_line_refusal(path, r"big\.npy is truncated or damaged: the array declares shape "
                            r"\(2, 1099511627776\) of float64 \(17592186044416 bytes\) but "
                            r"512 bytes follow", fs=FS)


def test_npy_header_with_an_unbalanced_parenthesis(tmp_path):
    """NumPy raises tokenize.TokenError here (not ValueError): was an uncaught crash."""
    header = b"{'descr': '<f8', 'fortran_order': False, 'shape': ((4, 2), }"
    header += b" " * (118 - len(header)) + b"\n"
    path = tmp_path / "paren.npy"
    path.write_bytes(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header
                     + bytes(64))
    _one_line_refusal(path, r"paren\.npy is not a readable \.npy array: the array has no "
                            r"valid header \(TokenError", fs=FS)


def test_npz_with_a_bad_crc_is_refused_when_read(tmp_path):
    u, y = signals()
    data = bytearray(write_npz(tmp_path / "ok.npz", u, y).read_bytes())
    with zipfile.ZipFile(tmp_path / "ok.npz") as zf:
        info = zf.getinfo("spindle.npy")
    offset = info.header_offset + 30 + len(info.filename) + 200  # inside the data
    data[offset] ^= 0xFF
    path = tmp_path / "crc.npz"
    path.write_bytes(bytes(data))
    _one_line_refusal(path, r"channel 'spindle' \(BadZipFile: Bad CRC-32 .*truncated or "
                            r"corrupt")


def test_npz_member_declaring_a_huge_shape(tmp_path):
    """A member's header may not declare more bytes than the member holds."""
    path = tmp_path / "huge.npz"
    with zipfile.ZipFile(path, "w") as zf:
        with zf.open("spindle.npy", "w") as fh:
            np.lib.format.write_array_header_1_0(
                fh, {"descr": "<f8", "fortran_order": False, "shape": (2**40,)})
            fh.write(bytes(80))
        zf.writestr("fs.npy", b"")
    _one_line_refusal(path, r"huge\.npz is truncated or damaged: array 'spindle' declares "
                            r"shape \(1099511627776,\)")


def test_flac_streaminfo_declaring_2_46e9_samples(tmp_path):
    """The issue's FLAC: data() tried to allocate 36.7 GiB for a 6.8 kB file."""
    data = bytearray(seeds("flac")[0][1])
    fields = int.from_bytes(data[18:26], "big")
    total = 2_460_000_000
    fields = (fields & ~((1 << 36) - 1)) | total  # STREAMINFO: 36-bit total samples
    data[18:26] = fields.to_bytes(8, "big")
    path = tmp_path / "long.flac"
    path.write_bytes(bytes(data))
    with sf.SoundFile(str(path)) as handle:  # what libsndfile believes
        assert handle.frames == total
    _one_line_refusal(path, r"long\.flac is truncated or damaged: its header declares "
                            r"2460000000 frames but the last one cannot be decoded")


def test_truncated_flac(tmp_path):
    data = seeds("flac")[1][1]
    path = tmp_path / "cut.flac"
    path.write_bytes(data[: len(data) * 2 // 3])
    _one_line_refusal(path, r"cut\.flac is truncated or damaged")


def test_truncated_wav_is_refused_with_frame_counts(tmp_path):
    """libsndfile reads a cut WAV as a shorter recording, without a word."""
    u, y = signals()
    data = write_wav(tmp_path / "full.wav", u, y).read_bytes()
    path = tmp_path / "cut.wav"
    path.write_bytes(data[:-8 * 1000])  # FLOAT, 2 channels: 8 bytes a frame
    with sf.SoundFile(str(path)) as handle:
        assert handle.frames == 3000  # libsndfile alone: a shorter recording
    _one_line_refusal(path, r"cut\.wav is truncated: 3000 of 4000 frames present")


def test_wav_with_unfinalised_data_size_is_read(tmp_path):
    """A data size of 0xFFFFFFFF declares nothing (streaming writers): not 'truncated'."""
    u, y = signals()
    data = bytearray(write_wav(tmp_path / "full.wav", u, y).read_bytes())
    at = data.index(b"data") + 4
    data[at:at + 4] = (0xFFFFFFFF).to_bytes(4, "little")
    path = tmp_path / "stream.wav"
    path.write_bytes(bytes(data))
    with read(path) as rec:
        np.testing.assert_allclose(rec.data()[0], u, atol=2e-7)


def _mat_that_crashes_scipy(tmp_path):
    data = bytearray(seeds("mat5")[0][1])
    data[184] = 0  # one byte of the first variable's sub-element tags
    path = tmp_path / "segv.mat"
    path.write_bytes(bytes(data))
    return path


def test_mat_v5_byte_that_segfaults_scipy_is_refused(tmp_path, capsys):
    path = _mat_that_crashes_scipy(tmp_path)
    plain = subprocess.run([sys.executable, "-c", "import sys, scipy.io; "
                            "scipy.io.loadmat(sys.argv[1])", str(path)],
                           capture_output=True, timeout=120)
    assert plain.returncode < 0, "plain scipy.io.loadmat no longer crashes on this file"
    _one_line_refusal(path, r"segv\.mat is a damaged MATLAB file \(scipy\.io\.loadmat\): its "
                            r"parser crashed on it \(signal \d+\)")
    assert main(["info", str(path)]) == 2  # `toolwatch info` lives on: exit 2, one line
    err = capsys.readouterr().err
    assert [ln for ln in err.splitlines() if ln.startswith("error:")] == [err.strip()]
    # and the next file is read by a fresh worker
    u, y = signals()
    import scipy.io

    scipy.io.savemat(tmp_path / "ok.mat", {"spindle": u, "base": y, "fs": FS})
    with read(tmp_path / "ok.mat") as rec:
        np.testing.assert_array_equal(rec.data()[1], y)


@pytest.mark.parametrize("size", [45, 46, 130])
def test_short_mat_files(tmp_path, size):
    """45-46-byte files raised IndexError inside scipy."""
    data = seeds("mat5")[0][1][:size]
    path = tmp_path / "short.mat"
    path.write_bytes(data)
    _one_line_refusal(path, r"short\.mat is (not a MATLAB \.mat file|a damaged MATLAB file)")


def test_mat_element_declaring_more_bytes_than_the_file(tmp_path):
    data = bytearray(seeds("mat5")[0][1])
    data[132:136] = (2**31 - 1).to_bytes(4, "little")  # first element's byte count
    path = tmp_path / "big.mat"
    path.write_bytes(bytes(data))
    _one_line_refusal(path, r"big\.mat is a damaged MATLAB file: the element at byte 128 "
                            r"declares type 14 and 2147483647 bytes")


def test_hdf5_dataset_shape_beyond_its_storage(tmp_path):
    u, y = signals()
    path = tmp_path / "fill.h5"
    with h5py.File(path, "w") as f:
        f.attrs["fs"] = FS
        f.create_dataset("spindle", data=u)
        f.create_dataset("base", shape=(2**36,), dtype="f8", chunks=(4096,))  # no data
    _one_line_refusal(path, r"fill\.h5 is damaged: dataset 'base' declares shape "
                            r"\(68719476736,\) \(549755813888 bytes\) but 0 bytes are stored")


def test_parser_time_limit(tmp_path, monkeypatch):
    """A parse that does not end is refused (h5py spun > 90 s on some damaged files).

    The 'file' is a named pipe that no one writes to: opening it blocks forever.
    """
    import os

    path = tmp_path / "never.h5"
    os.mkfifo(path)
    monkeypatch.setenv("TOOLWATCH_PARSE_TIMEOUT", "2")
    _one_line_refusal(path, r"never\.h5 could not be parsed within 2 s \(the HDF5 file "
                            r"\(h5py\) parser hangs on it\)")
    monkeypatch.delenv("TOOLWATCH_PARSE_TIMEOUT")
    u, y = signals()  # the next file gets a fresh worker
    path = tmp_path / "ok.h5"
    with h5py.File(path, "w") as f:
        f.attrs["fs"] = FS
        f.create_dataset("spindle", data=u)
        f.create_dataset("base", data=y)
    assert describe(path).channels[1].n_samples == y.size


def test_library_errors_while_reading_samples_become_file_format_errors(tmp_path):
    """A failure inside a reader (here libsndfile's) names the channel and the range."""
    u, y = signals()
    path = write_wav(tmp_path / "r.wav", u, y)
    with read(path) as rec:
        src = rec._source.channels["0"]

        def broken(start, stop):
            raise sf.LibsndfileError(1, "Internal psf_fseek() failed.")

        src.reader = broken
        match = r"^r\.wav: cannot read samples 0:10 of channel '0' \(LibsndfileError: .*psf_fseek"
        with pytest.raises(FileFormatError, match=match):
            rec.data(0, 10)


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_hanging_parser_does_not_outlive_a_killed_caller(tmp_path):
    """A caller killed while the guard's worker hangs leaves no orphan: the worker ends
    itself 2 s after the time limit (a 10^5-file fuzz run had left five spinning)."""
    import os
    import signal
    import time

    fifo = tmp_path / "never.h5"
    os.mkfifo(fifo)
    env = dict(os.environ, TOOLWATCH_PARSE_TIMEOUT="2")
    caller = subprocess.Popen(
        [sys.executable, "-c", "import sys; from toolwatch.io import read; read(sys.argv[1])",
         str(fifo)], env=env)
    children = f"/proc/{caller.pid}/task/{caller.pid}/children"
    worker, deadline = None, time.monotonic() + 60
    while worker is None and time.monotonic() < deadline:
        with open(children) as fh:
            pids = fh.read().split()
        worker = int(pids[0]) if pids else None
        time.sleep(0.05)
    assert worker is not None, "the guard's worker did not start"
    time.sleep(0.5)  # the worker is now blocked opening the pipe
    os.kill(caller.pid, signal.SIGKILL)
    caller.wait()
    t0 = time.monotonic()
    assert _alive(worker)  # orphaned, still blocked: what the backstop is for
    while _alive(worker) and time.monotonic() - t0 < 30:
        time.sleep(0.1)
    assert not _alive(worker)
    assert time.monotonic() - t0 < 10


@pytest.mark.parametrize("damage, library_error", [
    ("deflate", r"(zlib\.)?error: Error -3 while decompressing"),
    ("method", r"NotImplementedError: That compression method is not supported"),
])
def test_npz_zlib_and_compression_method_errors(tmp_path, damage, library_error):
    """Was: zlib.error and NotImplementedError out of a compressed .npz."""
    u, y = signals()
    np.savez_compressed(tmp_path / "ok.npz", spindle=u, base=y, fs=np.array(FS))
    data = bytearray((tmp_path / "ok.npz").read_bytes())
    with zipfile.ZipFile(tmp_path / "ok.npz") as zf:
        info = zf.getinfo("spindle.npy")
    local = info.header_offset  # local file header: name and extra lengths at 26, 28
    start = local + 30 + int.from_bytes(data[local + 26:local + 28], "little") + \
        int.from_bytes(data[local + 28:local + 30], "little")
    if damage == "deflate":
        data[start:start + 8] = b"\xff" * 8  # the first deflate block header
    else:
        central = data.index(b"PK\x01\x02")
        while data[central + 46:central + 46 + len(info.filename)] != info.filename.encode():
            central = data.index(b"PK\x01\x02", central + 4)
        data[central + 10:central + 12] = (99).to_bytes(2, "little")  # central directory
    path = tmp_path / "bad.npz"
    path.write_bytes(bytes(data))
    _one_line_refusal(path, r"bad\.npz.*" + library_error)


def test_guarded_reads_of_a_relative_path_after_a_chdir(tmp_path, monkeypatch):
    """The parser guard's worker outlives a change of directory: a relative path given
    after one names the caller's file, not one in the worker's first directory."""
    first, second = tmp_path / "a", tmp_path / "b"
    first.mkdir()
    second.mkdir()
    data = seeds("h5")[0][1]
    name = "rec.h5"
    (first / name).write_bytes(data)
    (second / name).write_bytes(data)
    monkeypatch.chdir(first)
    with read(name) as rec:  # starts (or reuses) the worker in a
        n = rec.n_samples
    (first / name).unlink()
    monkeypatch.chdir(second)
    with read(name) as rec:  # a relative path resolved in b, where the caller is now
        assert rec.n_samples == n
