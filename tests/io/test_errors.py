"""Bad input: one-line errors from Python, exit code 2 and one stderr line from the CLI."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from iofiles import FS, N, signals, write_hdf5, write_npy, write_tdms
from nptdms import ChannelObject, TdmsWriter

from toolwatch._errors import DataError, FileFormatError
from toolwatch.cli import main
from toolwatch.io import describe, read


def _cli(capsys, *args):
    code = main(["info", *map(str, args)])
    err = capsys.readouterr().err
    return code, err


def assert_cli_fails(capsys, match, *args):
    code, err = _cli(capsys, *args)
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    import re

    assert re.search(match, lines[0]), lines[0]


# ----------------------------------------------------------------- files


def test_missing_file(tmp_path, capsys):
    with pytest.raises(FileFormatError, match=r"no such file: .*nope\.tdms$"):
        read(tmp_path / "nope.tdms")
    assert_cli_fails(capsys, r"no such file", tmp_path / "nope.tdms")


def test_missing_file_suggests_a_sibling(tmp_path, capsys):
    u, y = signals()
    write_hdf5(tmp_path / "run1.h5", u, y)
    with pytest.raises(FileFormatError, match=r"did you mean run1\.h5\?"):
        read(tmp_path / "run1.tdms")
    assert_cli_fails(capsys, r"did you mean run1\.h5", tmp_path / "run1.tdms")


def test_unknown_extension_lists_supported(tmp_path, capsys):
    path = tmp_path / "x.xyz"
    path.write_text("1,2\n3,4\n")
    match = r"cannot read '\.xyz' files \(x\.xyz\); supported: \.tdms, \.mat, .*\.npz"
    with pytest.raises(FileFormatError, match=match):
        read(path)
    assert_cli_fails(capsys, match, path)


def test_wrong_extension_names_the_content(tmp_path):
    u, y = signals()
    path = write_tdms(tmp_path / "x.dat", u, y)
    with pytest.raises(FileFormatError, match=r"looks like NI TDMS.*rename it to \*\.tdms"):
        read(path)


def test_tdms_index_points_to_tdms(tmp_path):
    path = tmp_path / "r.tdms_index"
    path.write_bytes(b"TDSh")
    with pytest.raises(FileFormatError, match=r"index file.*open the \.tdms file .*r\.tdms"):
        read(path)


def _tdms_bytes(tmp_path):
    u, y = signals()
    return write_tdms(tmp_path / "full.tdms", u, y).read_bytes()


def test_truncated_tdms(tmp_path, capsys):
    data = _tdms_bytes(tmp_path)
    path = tmp_path / "half.tdms"
    path.write_bytes(data[: len(data) // 2 + 1000])
    with pytest.raises(FileFormatError, match=r"half\.tdms is truncated"):
        read(path)
    assert_cli_fails(capsys, r"truncated", path)


def test_tdms_garbage(tmp_path, capsys):
    path = tmp_path / "g.tdms"
    path.write_bytes(b"\x00garbage" * 64)
    with pytest.raises(FileFormatError, match=r"g\.tdms is not a readable TDMS file"):
        read(path)
    assert_cli_fails(capsys, r"not a readable TDMS file", path)


def test_hdf5_garbage_and_truncated(tmp_path, capsys):
    path = tmp_path / "g.h5"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(FileFormatError, match=r"g\.h5 is not a readable HDF5 file"):
        read(path)
    assert_cli_fails(capsys, r"not a readable HDF5 file", path)
    u, y = signals()
    data = write_hdf5(tmp_path / "full.h5", u, y).read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(FileFormatError, match=r"cut\.h5"):
        with read(cut, channels=("spindle", "base")) as rec:
            rec.data()
    assert_cli_fails(capsys, r"cut\.h5", cut)


@pytest.mark.parametrize("name, payload, match", [
    ("g.mat", b"MATLAB 5.0 MAT-file" + b"\x01" * 300, r"g\.mat is (a damaged|not a) MATLAB"),
    ("g.mat", b"just text", r"g\.mat is not a MATLAB \.mat file"),
    ("g.wav", b"RIFF\x00\x00garbage" * 10, r"g\.wav is not a readable audio file"),
    ("g.npy", b"\x93NUMPY\x01\x00garbage", r"g\.npy is not a readable \.npy array"),
    ("g.npz", b"PK\x03\x04garbage", r"g\.npz is not a readable \.npz archive"),
    ("g.csv", b"a,b\n1,2\n3,x\n", r"g\.csv is not a numeric table"),
    ("g.csv", b"", r"g\.csv has no header row"),
])
def test_corrupt_files(tmp_path, capsys, name, payload, match):
    path = tmp_path / name
    path.write_bytes(payload)
    with pytest.raises(FileFormatError, match=match):
        read(path, fs=FS)
    assert_cli_fails(capsys, match, path, "--fs", FS)


def test_truncated_npy(tmp_path):
    u, y = signals()
    data = write_npy(tmp_path / "full.npy", u, y).read_bytes()
    path = tmp_path / "cut.npy"
    path.write_bytes(data[: len(data) // 2])
    # the declared shape is checked against the file size before anything is allocated
    match = (r"cut\.npy is truncated or damaged: the array declares shape \(4000, 2\) of "
             r"float64 \(64000 bytes\) but 31936 bytes follow")
    with pytest.raises(FileFormatError, match=match):
        read(path, fs=FS)


def test_missing_fs_says_pass_fs(tmp_path, capsys):
    u, y = signals()
    path = write_npy(tmp_path / "r.npy", u, y)
    match = r"r\.npy does not store a sampling rate .*pass it: fs=\.\.\. \(CLI: --fs HZ\)"
    with pytest.raises(FileFormatError, match=match):
        read(path)
    assert_cli_fails(capsys, r"--fs HZ", path)


@pytest.mark.parametrize("fs", [0.0, -5.0, float("nan")])
def test_bad_fs(tmp_path, fs):
    u, y = signals()
    with pytest.raises(DataError, match=r"fs must be a positive sampling rate"):
        read(write_npy(tmp_path / "r.npy", u, y), fs=fs)


# ----------------------------------------------------------------- channels


def test_unknown_channel_lists_channels(tmp_path, capsys):
    u, y = signals()
    path = write_tdms(tmp_path / "r.tdms", u, y)
    match = (r"no channel 'spindel' in r\.tdms; did you mean 'accel/spindle'\? "
             r"channels: accel/spindle, accel/base")
    with pytest.raises(DataError, match=match):
        read(path, channels=("spindel", "base"))
    assert_cli_fails(capsys, match, path, "--input", "spindel", "--output", "base")


def test_channel_index_out_of_range(tmp_path):
    u, y = signals()
    with pytest.raises(DataError, match=r"channel index 5 is out of range: r\.tdms has 2"):
        read(write_tdms(tmp_path / "r.tdms", u, y), channels=(0, 5))


def test_same_channel_twice(tmp_path):
    u, y = signals()
    with pytest.raises(DataError, match=r"input and output are the same channel"):
        read(write_tdms(tmp_path / "r.tdms", u, y), channels=("spindle", 0))


def test_three_channels_need_names(tmp_path):
    u, y = signals()
    path = write_tdms(tmp_path / "r.tdms", u, y, extra=u)
    with pytest.raises(DataError, match=r"has 3 channel\(s\) .*name the input and output"):
        read(path)


def test_only_one_of_input_output(tmp_path, capsys):
    u, y = signals()
    path = write_tdms(tmp_path / "r.tdms", u, y)
    assert_cli_fails(capsys, r"give both --input and --output", path, "--input", "spindle")


def test_channels_of_different_length(tmp_path, capsys):
    u, y = signals()
    path = tmp_path / "r.h5"
    with h5py.File(path, "w") as f:
        f.attrs["fs"] = FS
        f["u"] = u
        f["y"] = y[:3000]
    match = r"input 'u' has 4000 samples but output 'y' has 3000; choose two channels"
    with pytest.raises(DataError, match=match):
        read(path, channels=("u", "y"))
    assert_cli_fails(capsys, match, path, "--input", "u", "--output", "y")


def test_channels_of_different_rate(tmp_path, capsys):
    u, y = signals()
    path = tmp_path / "r.tdms"
    with TdmsWriter(str(path)) as w:
        w.write_segment([ChannelObject("g", "u", u, properties={"wf_increment": 1 / FS}),
                         ChannelObject("g", "y", y, properties={"wf_increment": 1 / 1000})])
    match = r"channel 'g/u' is sampled at 2000 Hz but 'g/y' at 1000 Hz"
    with pytest.raises(DataError, match=match):
        read(path)
    assert_cli_fails(capsys, match, path)


# ----------------------------------------------------------------- signal content


def _bad(tmp_path, kind):
    u, y = signals()
    if kind == "nan":
        y = y.copy()
        y[[2517, 2600, 3999]] = np.nan
    elif kind == "inf":
        u = u.copy()
        u[2100] = np.inf
    elif kind == "dead":
        y = np.full(N, 0.25)
    elif kind == "clipped":
        u = np.clip(u, -0.35, 0.35)
    return write_hdf5(tmp_path / f"{kind}.h5", u, y)


BAD = {
    "nan": (r"output 'accel/base' in snapshot 1 \(t = 1 s\) has 2 NaN/Inf value\(s\), "
            r"the first at sample 517", r"output 'accel/base' has 3 NaN value\(s\), "
            r"the first at sample 2517"),
    "inf": (r"input 'accel/spindle' in snapshot 1 \(t = 1 s\) has 1 Inf/Inf value\(s\), "
            r"the first at sample 100", r"input 'accel/spindle' has 1 Inf value\(s\), the "
            r"first at sample 2100"),
    "dead": (r"output 'accel/base' in snapshot 0 \(t = 0 s\) is constant \(0.25 over 1000 "
             r"samples\)", r"output 'accel/base' is constant \(0.25 over 4000 samples\)"),
    "clipped": (r"input 'accel/spindle' in snapshot 0 \(t = 0 s\) is clipped: [\d.]+% of its "
                r"samples sit at the rails \[-0.35, 0.35\]", r"input 'accel/spindle' is "
                r"clipped: [\d.]+% of its samples sit at the rails \[-0.35, 0.35\]"),
}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_bad_signal_content(tmp_path, capsys, kind):
    seg_match, file_match = BAD[kind]
    path = _bad(tmp_path, kind)
    channels = ("accel/spindle", "accel/base")
    with read(path, channels=channels) as rec, pytest.raises(DataError, match=seg_match):
        list(rec.segments(length=0.5, every=1.0))
    with pytest.raises(DataError, match=file_match):
        describe(path, channels=channels).raise_for_problems()
    assert_cli_fails(capsys, file_match, path, "--input", channels[0], "--output", channels[1])


def test_snapshot_longer_than_recording(tmp_path, capsys):
    u, y = signals()
    path = write_tdms(tmp_path / "r.tdms", u, y)
    match = (r"a snapshot of 5 s \(10000 samples\) is longer than the recording \(2 s, 4000 "
             r"samples\); use length <= 2")
    with read(path) as rec, pytest.raises(DataError, match=match):
        rec.segments(length=5.0)
    assert_cli_fails(capsys, match, path, "--length", 5)


@pytest.mark.parametrize("length, every", [(0, 1), (-1, 1), (1, 0), (float("inf"), 1)])
def test_bad_segment_arguments(tmp_path, length, every):
    u, y = signals()
    with read(write_tdms(tmp_path / "r.tdms", u, y)) as rec:
        with pytest.raises(DataError, match=r"segment (length|every) must be a positive"):
            rec.segments(length=length, every=every)


@pytest.mark.parametrize("start, stop", [(-1, 10), (10, 5), (0, N + 1), (0.5, 10)])
def test_bad_sample_range(tmp_path, start, stop):
    u, y = signals()
    with read(write_tdms(tmp_path / "r.tdms", u, y)) as rec:
        with pytest.raises(DataError, match=r"sample|start and stop"):
            rec.data(start, stop)
