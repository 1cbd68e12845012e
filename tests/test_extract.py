"""Batch extraction over real TDMS files: executors agree, resume, failures recorded."""

import json

import numpy as np
import pytest
from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

from toolwatch._errors import DataError, ToolwatchError
from toolwatch.cli import main
from toolwatch.extract import extract_features
from toolwatch.features import SignalStatsExtractor, read_features, signal_statistics
from toolwatch.parallel import DaskExecutor, ProcessExecutor, SerialExecutor

#: a fragmented wide frame (pandas PerformanceWarning) anywhere in the batch is a failure
pytestmark = pytest.mark.filterwarnings("error::pandas.errors.PerformanceWarning")

FS = 2000.0
SECONDS = 6
LENGTH, EVERY = 1.0, 1.5  # 4 snapshots per 6-s recording: [0,1), [1.5,2.5), [3,4), [4.5,5.5)


def _signals(seed):
    rng = np.random.default_rng(seed)
    t = np.arange(int(SECONDS * FS)) / FS
    u = np.sin(2 * np.pi * 172.41 * t) + 0.1 * rng.normal(size=t.size)
    y = 0.5 * u + 0.2 * u**2 + 0.05 * rng.normal(size=t.size)
    return u, y


def _write_tdms(path, u, y, **props):
    chan = {"wf_increment": 1.0 / FS, "unit_string": "g"}
    with TdmsWriter(path) as writer:
        writer.write_segment([
            RootObject(properties=props), GroupObject("vib"),
            ChannelObject("vib", "spindle", u, properties=chan),
            ChannelObject("vib", "base", y, properties=chan),
        ])


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rec")
    files, signals = [], {}
    for i in range(3):
        u, y = _signals(i)
        path = folder / f"T1_L1_R{i + 1}.tdms"
        _write_tdms(path, u, y, tool="T1", layer=1, round=i + 1)
        files.append(path)
        signals[str(path.resolve())] = (u, y)
    return files, signals


def _expected(u, y):
    # independent route: slice the arrays written, not the recording's segments
    n_len, n_every = int(LENGTH * FS), int(EVERY * FS)
    starts = range(0, u.size - n_len + 1, n_every)
    return np.array([signal_statistics(y[a:a + n_len]) for a in starts])


def _run(files, out, executor=None, extractor=None, **kw):
    return extract_features(files, out, extractor or SignalStatsExtractor(),
                            length=LENGTH, every=EVERY, executor=executor, **kw)


def test_serial_matches_direct_statistics(recordings, tmp_path):
    files, signals = recordings
    summary = _run(files, tmp_path / "f.parquet")
    meta, X, names = read_features(tmp_path / "f.parquet")
    assert names == list(SignalStatsExtractor().names)
    assert summary.n_segments == len(meta) == 12
    assert summary.n_extracted == 12 and summary.n_failed == 0
    assert (meta["status"] == "ok").all()
    for path, (u, y) in signals.items():
        rows = (meta["file"] == path).to_numpy()
        np.testing.assert_allclose(X[rows], _expected(u, y), rtol=1e-12, atol=1e-12)
    first = meta[meta["file"] == str(files[1].resolve())]
    assert first["round"].tolist() == [2, 2, 2, 2]
    assert first["tool"].tolist() == ["T1"] * 4
    assert first["segment"].tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose(first["time"], [0.0, 1.5, 3.0, 4.5])


@pytest.mark.slow
def test_processes_and_dask_equal_serial(recordings, tmp_path):
    files, _ = recordings
    _run(files, tmp_path / "serial.parquet")
    with ProcessExecutor(n_workers=2) as ex:
        _run(files, tmp_path / "proc.parquet", ex, chunksize=3)
    with DaskExecutor(n_workers=2, processes=True) as ex:
        _run(files, tmp_path / "dask.parquet", ex)
    meta0, X0, _ = read_features(tmp_path / "serial.parquet")
    for name in ("proc", "dask"):
        meta, X, _ = read_features(tmp_path / f"{name}.parquet")
        np.testing.assert_array_equal(X, X0)
        assert meta.equals(meta0)


class _Interrupted(SignalStatsExtractor):
    """Same configuration as SignalStatsExtractor; stops the run like Ctrl-C after n calls."""

    def __init__(self, n):
        super().__init__()
        self.calls, self.n = 0, n

    def extract(self, u, y, fs):
        self.calls += 1
        if self.calls > self.n:
            raise KeyboardInterrupt
        return super().extract(u, y, fs)


class _Counting(SignalStatsExtractor):
    def __init__(self):
        super().__init__()
        self.calls = 0

    def extract(self, u, y, fs):
        self.calls += 1
        return super().extract(u, y, fs)


def test_resume_after_interruption_equals_uninterrupted(recordings, tmp_path):
    files, _ = recordings
    _run(files, tmp_path / "full.parquet")
    out = tmp_path / "resumed.parquet"
    with pytest.raises(KeyboardInterrupt):
        _run(files, out, extractor=_Interrupted(7), flush_every=3)
    assert not out.exists()
    assert len(list((tmp_path / "resumed.parquet.parts").glob("part-*.parquet"))) >= 2
    counting = _Counting()
    summary = _run(files, out, extractor=counting)
    assert summary.n_skipped == 7
    assert counting.calls == summary.n_extracted == 12 - 7
    assert not (tmp_path / "resumed.parquet.parts").exists()
    meta_full, X_full, _ = read_features(tmp_path / "full.parquet")
    meta, X, _ = read_features(out)
    np.testing.assert_array_equal(X, X_full)
    assert meta.equals(meta_full)
    # a rerun of a finished table computes nothing
    again = _Counting()
    summary = _run(files, out, extractor=again)
    assert again.calls == 0 and summary.n_skipped == 12 and summary.n_segments == 12


def test_corrupt_file_is_recorded_and_skipped(recordings, tmp_path):
    files, signals = recordings
    bad = tmp_path / "broken.tdms"
    bad.write_bytes(b"TDSm" + bytes(range(256)) * 4)
    out = tmp_path / "f.parquet"
    summary = _run([files[0], bad, files[1]], out)
    meta, X, _ = read_features(out)
    assert len(meta) == 4 + 1 + 4
    assert meta["file"].tolist()[4] == str(bad.resolve())
    row = meta.iloc[4]
    assert row["status"] == "error" and row["error"] and not pd_isna(row["error"])
    assert pd_isna(row["segment"])
    assert np.isnan(X[4]).all()
    assert (meta["status"] == "ok").sum() == 8
    assert summary.n_failed == 1
    assert summary.failures == [{"file": str(bad.resolve()), "segment": None,
                                 "error": row["error"]}]
    # the file fixed, a rerun fills it in and drops the stale error row
    u, y = signals[str(files[2].resolve())]
    _write_tdms(bad, u, y)
    summary = _run([files[0], bad, files[1]], out)
    meta, _, _ = read_features(out)
    assert summary.n_skipped == 8 and summary.n_extracted == 4
    assert (meta["status"] == "ok").all() and len(meta) == 12


def pd_isna(value):
    import pandas as pd

    return bool(pd.isna(value))


class _FailsOnQuietSegments(SignalStatsExtractor):
    def extract(self, u, y, fs):
        if np.std(y) < 1.0:
            raise DataError("output is too quiet for this test; raise the gain")
        return super().extract(u, y, fs)


def test_failing_and_invalid_segments_are_rows(tmp_path):
    u, y = _signals(5)
    y = y.copy()
    y[int(3 * FS):int(4 * FS)] = 0.0  # dead output in snapshot 2
    y[int(4.5 * FS):] *= 10.0  # loud in snapshot 3
    path = tmp_path / "r.tdms"
    _write_tdms(path, u, y)
    summary = _run([path], tmp_path / "f.parquet", extractor=_FailsOnQuietSegments())
    meta, X, _ = read_features(tmp_path / "f.parquet")
    assert meta["status"].tolist() == ["error", "error", "error", "ok"]
    assert "too quiet" in meta["error"].iloc[0]
    assert "constant" in meta["error"].iloc[2]
    assert np.isnan(X[:3]).all() and np.isfinite(X[3]).all()
    assert summary.n_failed == 3 and summary.n_extracted == 1


def test_resume_refuses_a_different_configuration(recordings, tmp_path):
    files, _ = recordings
    out = tmp_path / "f.parquet"
    _run(files[:1], out)
    with pytest.raises(DataError, match="extracted with a different configuration"):
        extract_features(files[:1], out, SignalStatsExtractor(channel="input"),
                         length=LENGTH, every=EVERY)
    with pytest.raises(DataError, match="different configuration"):
        extract_features(files[:1], out, SignalStatsExtractor(), length=LENGTH, every=2.0)
    summary = extract_features(files[:1], out, SignalStatsExtractor(channel="input"),
                               length=LENGTH, every=EVERY, overwrite=True)
    assert summary.n_extracted == 4


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"files": []}, "no recordings given"),
        ({"output": "features.csv"}, "must be a .parquet file"),
        ({"output": "/no/such/folder/f.parquet"}, "does not exist"),
        ({"flush_every": 0}, "flush_every must be a positive integer"),
    ],
)
def test_bad_arguments(recordings, tmp_path, kwargs, message):
    args = {"files": recordings[0], "output": tmp_path / "f.parquet"} | kwargs
    with pytest.raises(ToolwatchError, match=message):
        extract_features(args.pop("files"), args.pop("output"), SignalStatsExtractor(),
                         executor=SerialExecutor(), **args)


def test_cli_extract(recordings, tmp_path, capsys):
    files, _ = recordings
    out = tmp_path / "f.parquet"
    code = main(["extract", *map(str, files), "-o", str(out), "--features", "stats",
                 "--length", str(LENGTH), "--every", str(EVERY), "--workers", "1", "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["n_segments"] == 12 and doc["n_failed"] == 0
    assert read_features(out)[1].shape == (12, 8)


def test_cli_extract_bad_input_exit_2(recordings, tmp_path, capsys):
    files, _ = recordings
    code = main(["extract", str(files[0]), "-o", str(tmp_path / "f.csv"), "--features", "stats"])
    assert code == 2
    assert "must be a .parquet file" in capsys.readouterr().err
    code = main(["extract", str(files[0]), "-o", str(tmp_path / "f.parquet"),
                 "--features", "stats", "--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"])
    assert code == 2
    assert "choose one of" in capsys.readouterr().err


class _CallNumber:
    """Feature = how many segments this copy of the extractor has seen."""

    kind = "call_number"
    names = ["call"]

    def __init__(self):
        self.calls = 0

    def extract(self, u, y, fs):
        self.calls += 1
        return np.array([self.calls], dtype=float)

    def to_config(self):
        return {"kind": self.kind}


@pytest.mark.slow
def test_worker_keeps_one_copy_of_the_extractor(recordings, tmp_path):
    # caches an extractor builds (the NOFRF plan) must survive from segment to segment
    files, _ = recordings
    with ProcessExecutor(n_workers=1) as ex:
        _run(files, tmp_path / "f.parquet", ex, extractor=_CallNumber())
    _, X, _ = read_features(tmp_path / "f.parquet")
    np.testing.assert_array_equal(X[:, 0], np.arange(1, 13))


def test_cli_extract_reports_failures(recordings, tmp_path, capsys):
    files, _ = recordings
    bad = tmp_path / "broken.tdms"
    bad.write_bytes(b"not a tdms file at all")
    out = tmp_path / "f.parquet"
    code = main(["extract", str(files[0]), str(bad), "-o", str(out), "--features", "stats",
                 "--length", str(LENGTH), "--every", str(EVERY), "--workers", "1"])
    assert code == 0
    captured = capsys.readouterr()
    assert "5 rows, 4 extracted, 0 already done, 1 failed" in captured.out
    assert f"failed: 1 file unreadable: {bad.resolve()} holds no numeric" in captured.err


def _two_sets():
    return {"out": SignalStatsExtractor(), "in": SignalStatsExtractor(channel="input")}


def _run_sets(files, folder, executor=None, extractors=None, **kw):
    extractors = extractors or _two_sets()
    outputs = {name: folder / f"features_{name}.parquet" for name in extractors}
    return extract_features(files, outputs, extractors, length=LENGTH, every=EVERY,
                            executor=executor, **kw), outputs


def test_several_feature_sets_from_one_read_equal_single_runs(recordings, tmp_path):
    files, _ = recordings
    summaries, outputs = _run_sets(files, tmp_path)
    for name, extractor in _two_sets().items():
        _run(files, tmp_path / f"single_{name}.parquet", extractor=extractor)
        meta0, X0, names0 = read_features(tmp_path / f"single_{name}.parquet")
        meta, X, names = read_features(outputs[name])
        assert names == names0
        np.testing.assert_array_equal(X, X0)
        assert meta.equals(meta0)
        assert summaries[name].n_extracted == 12 and summaries[name].n_segments == 12


def test_several_sets_resume_each_table_on_its_own(recordings, tmp_path):
    files, _ = recordings
    # one set done before: a combined run computes only the other one
    _run(files, tmp_path / "features_out.parquet", extractor=SignalStatsExtractor())
    counting = _Counting()
    summaries, outputs = _run_sets(files, tmp_path,
                                   extractors={"out": SignalStatsExtractor(), "in": counting})
    assert summaries["out"].n_skipped == 12 and summaries["out"].n_extracted == 0
    assert summaries["in"].n_extracted == 12 and counting.calls == 12
    # _Counting computes the same statistics as the table done before
    np.testing.assert_array_equal(read_features(outputs["in"])[1],
                                  read_features(outputs["out"])[1])
    again = _Counting()
    summaries, _ = _run_sets(files, tmp_path, extractors={"out": again, "in": _Counting()})
    assert again.calls == 0 and all(s.n_skipped == 12 for s in summaries.values())


def test_several_sets_need_one_output_each(recordings, tmp_path):
    files, _ = recordings
    with pytest.raises(DataError, match="one output table per set"):
        extract_features(files, tmp_path / "f.parquet", _two_sets())
    same = {"out": tmp_path / "f.parquet", "in": tmp_path / "f.parquet"}
    with pytest.raises(DataError, match="same output table"):
        extract_features(files, same, _two_sets())
    with pytest.raises(DataError, match="need several extractors"):
        extract_features(files, {"out": tmp_path / "f.parquet"}, SignalStatsExtractor())


def _refuse_main_process_reads(*args, **kwargs):
    raise AssertionError("a snapshot was read in the main process")


@pytest.mark.slow
def test_snapshots_are_read_in_the_workers(recordings, tmp_path, monkeypatch):
    # the main process only plans (opens files, counts snapshots); spawned workers read
    from toolwatch.io import Recording

    files, _ = recordings
    _run_sets(files, tmp_path)
    monkeypatch.setattr(Recording, "data", _refuse_main_process_reads)
    folder = tmp_path / "proc"
    folder.mkdir()
    with ProcessExecutor(n_workers=2) as ex:
        summaries, outputs = _run_sets(files, folder, ex, chunksize=2)
    for name in outputs:
        assert summaries[name].n_extracted == 12
        meta0, X0, _ = read_features(tmp_path / f"features_{name}.parquet")
        meta, X, _ = read_features(outputs[name])
        np.testing.assert_array_equal(X, X0)
        assert meta.equals(meta0)


class _DivergingNofrf(SignalStatsExtractor):
    """NOFRFs of a fixed model at an amplitude that grows with the segment's output level.

    The real ``nofrf`` raises the real NofrfConvergenceWarning above some amplitude.
    """

    kind = "diverging_nofrf"
    names = ["G1", "G2", "G3"]

    def extract(self, u, y, fs):
        from toolwatch.nofrf import Excitation, nofrf

        result = nofrf(_milling_like_model(), Excitation.paper(2560.0).scaled(_scale(y)),
                       orders=3)
        return result.features()[0][[0, 41, 122]]

    def to_config(self):
        return {"kind": self.kind}


def _scale(y):
    return 1e-3 if np.std(y) < 1.0 else 1.0


def _milling_like_model():
    from toolwatch.narx import NarxModel, Term

    theta = 2 * np.pi * 172.41 / 2560.0
    terms = [Term((1,)), Term((2,)), Term((), (1,)), Term((), (2,)), Term((1, 1)),
             Term((1, 2)), Term((1,), (1,)), Term((2,), (2,)), Term((), (1, 2)),
             Term((1, 1, 2)), Term((1,), (1, 1)), Term((1, 1), (2,)), Term((), (1, 1, 1))]
    coef = [2 * 0.95 * np.cos(theta), -0.95**2, 0.05, -0.02, 0.08, -0.05, 0.04, 0.03, 0.02,
            -0.01, 0.015, 0.01, 0.005]
    return NarxModel(terms, coef, fs=2560.0)


def test_extractor_warnings_are_recorded_per_segment_and_summarised_once(tmp_path):
    import warnings

    from toolwatch.nofrf import Excitation, NofrfConvergenceWarning, nofrf

    u, y = _signals(6)
    y = y.copy()
    y[int(4.5 * FS):] *= 10.0  # snapshot 3 loud: full amplitude, diverging series
    path = tmp_path / "r.tdms"
    _write_tdms(path, u, y)
    with warnings.catch_warnings(record=True) as shown:
        warnings.simplefilter("always")
        summary = _run([path], tmp_path / "f.parquet", extractor=_DivergingNofrf())
    assert not [w for w in shown if issubclass(w.category, NofrfConvergenceWarning)]
    meta, _, _ = read_features(tmp_path / "f.parquet")
    warned = meta["warnings"].notna().tolist()
    assert warned == [False, False, False, True]
    assert meta["warnings"].iloc[3].startswith("NofrfConvergenceWarning: the Volterra series")
    # independent route: the ratio nofrf itself reports at that amplitude
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ratio = nofrf(_milling_like_model(), Excitation.paper(2560.0), orders=3)
    ratios = ratio.convergence_ratios
    worst = float(ratios[np.flatnonzero(ratios >= 1)[0]])  # the first diverging order's
    assert summary.warnings == [
        "1 of 4 segments: Volterra series not converging at the excitation amplitude, "
        f"ratio up to {worst:.3g} (first: {path.name} segment 3)"]
    assert summary.to_dict()["warnings"] == summary.warnings


def test_warning_summary_counts_segments_not_messages():
    from toolwatch.extract import warning_summary

    rows = [None, "NofrfConvergenceWarning: x = 2 >= 1; lower\nOtherWarning: beware",
            float("nan"), "NofrfConvergenceWarning: x = 35.5 >= 1; lower", ""]
    assert warning_summary(rows) == [
        "2 of 5 segments: Volterra series not converging at the excitation amplitude, "
        "ratio up to 35.5",
        "1 of 5 segments: OtherWarning (e.g. beware)"]
    assert warning_summary([None, None]) == []


def test_several_sets_record_failures_in_every_table(recordings, tmp_path):
    files, _ = recordings
    bad = tmp_path / "broken.tdms"
    bad.write_bytes(b"TDSm" + bytes(range(256)) * 4)
    u, y = _signals(5)
    y = y.copy()
    y[int(3 * FS):int(4 * FS)] = 0.0  # dead output in snapshot 2
    dead = tmp_path / "dead.tdms"
    _write_tdms(dead, u, y)
    summaries, outputs = _run_sets([files[0], bad, dead], tmp_path)
    for name, path in outputs.items():
        meta, X, _ = read_features(path)
        assert len(meta) == 4 + 1 + 4
        assert meta["status"].tolist() == ["ok"] * 4 + ["error"] + ["ok", "ok", "error", "ok"]
        assert pd_isna(meta["segment"].iloc[4]) and "constant" in meta["error"].iloc[7]
        assert np.isnan(X[[4, 7]]).all()
        assert summaries[name].n_failed == 2 and summaries[name].n_extracted == 7
