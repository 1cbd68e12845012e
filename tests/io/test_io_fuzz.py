"""Fuzz suite of the readers (issue 15): damaged files of every format, read in a child
process; any exception other than the project's own error, any signal and any hang fails.

The corpus is fixed (``toolwatch.io._fuzz.corpus``, seed 0): mutations of valid files
written by the formats' own libraries. ``make fuzz`` runs the same over 10^5 files.
The hypothesis properties set one header field of each format to a random value.
"""

from __future__ import annotations

import collections

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from toolwatch.io._fuzz import EXT, KINDS, corpus, seeds
from toolwatch.io._fuzzrun import _Child, read_all

#: Damaged files per format in CI (10 formats, 2000 files: 15-30 s on 2 cores).
PER_KIND = 200


def _failures(outcomes):
    return [f"{o.outcome}: {o.path}: {o.detail}" for o in outcomes
            if o.outcome in ("crash", "signal", "hang")]


def test_corpus_is_seeded_and_damaged():
    a = list(corpus("wav", 30, seed=5))
    assert a == list(corpus("wav", 30, seed=5))
    assert a != list(corpus("wav", 30, seed=6))
    valid = {body for _, body in seeds("wav")}
    assert all(body not in valid for _, body in a)
    assert {name.split("-")[2].split(".")[0] for name, _ in corpus("npy", 200)} >= {
        "bitflip", "byteset", "truncate", "splice", "insert", "delete", "huge"}


@pytest.mark.slow
def test_fuzz_corpus_only_refusals(tmp_path):
    """The valid seed files are read; their damaged copies are read or refused."""
    valid, paths, kinds = [], [], {}
    for kind in KINDS:
        for name, body in seeds(kind):
            path = tmp_path / f"valid-{kind}-{name}{EXT[kind]}"
            path.write_bytes(body)
            valid.append(path)
        for name, body in corpus(kind, PER_KIND, seed=0):
            path = tmp_path / name
            path.write_bytes(body)
            paths.append(path)
            kinds[str(path)] = kind
    outcomes = list(read_all(valid + paths, timeout=20.0))
    assert len(outcomes) == len(valid) + len(paths)
    read_ok, damaged = outcomes[:len(valid)], outcomes[len(valid):]
    assert [o.outcome for o in read_ok] == ["ok"] * len(valid), [
        (o.path, o.detail) for o in read_ok if o.outcome != "ok"]
    assert _failures(damaged) == []
    counts = collections.Counter((kinds[o.path], o.outcome) for o in damaged)
    for kind in KINDS:  # the corpus reaches both the error path and the reading path
        assert counts[kind, "refused"] >= PER_KIND // 10, (kind, counts)


# ------------------------------------------------------------- header fields

#: (offset, width in bytes) of header fields of each kind's first seed file.
_HDF5_SUPERBLOCK = [(8, 1), (13, 1), (14, 1), (16, 2), (18, 2), (24, 8), (32, 8), (40, 8),
                    (48, 8), (64, 8), (72, 8), (80, 8)]
FIELDS = {
    "npz": [(4, 2), (6, 2), (8, 2), (14, 4), (18, 4), (22, 4), (26, 2), (28, 2),
            (-12, 4), (-16, 4), (-14, 2), (-6, 4), (-10, 2)],
    "tdms": [(4, 4), (8, 4), (12, 8), (20, 8), (28, 4)],
    "wav": [(4, 4), (16, 4), (20, 2), (22, 2), (24, 4), (28, 4), (32, 2), (34, 2), (40, 4)],
    "flac": [(4, 4), (8, 2), (10, 2), (12, 3), (15, 3), (18, 4), (22, 4)],
    "h5": _HDF5_SUPERBLOCK,
    "mat73": [(512 + a, w) for a, w in _HDF5_SUPERBLOCK] + [(124, 2), (126, 2)],
    "mat5": [(124, 2), (126, 2), (128, 4), (132, 4), (136, 4), (140, 4), (144, 4), (152, 4),
             (156, 4), (160, 4), (164, 4), (168, 4), (172, 4)],
    "mf4": [(28, 2), (72, 8), (80, 8), (88, 8), (96, 8), (104, 8), (112, 8), (120, 8)],
}


class _Worker:
    """One long-lived reading child for all examples, restarted after it dies."""

    def __init__(self):
        self.child = _Child(20.0)

    def ask(self, path):
        if not self.child.alive:
            self.child = _Child(20.0)
        return self.child.ask(str(path), 20.0)


@pytest.fixture(scope="module")
def worker():
    w = _Worker()
    yield w
    w.child.close()


def _values(width):
    top = (1 << (8 * width)) - 1
    return st.one_of(st.sampled_from([0, 1, top, top >> 1, (top >> 1) + 1]),
                     st.integers(0, top))


_FIELD_CASES = [(kind, field) for kind, fields in FIELDS.items() for field in fields]


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_header_fields_only_refusals(tmp_path_factory, worker, data):
    """One header field of a valid file set to any value: read, or refused with one line."""
    kind, (offset, width) = data.draw(st.sampled_from(_FIELD_CASES))
    value = data.draw(_values(width))
    big = data.draw(st.booleans()) and kind in ("mat5", "mf4", "flac")
    body = bytearray(seeds(kind)[0][1])
    at = offset % len(body)
    body[at:at + width] = value.to_bytes(width, "big" if big else "little")
    path = tmp_path_factory.mktemp("field") / f"f{EXT[kind]}"
    path.write_bytes(bytes(body))
    outcome, detail = worker.ask(path)
    assert outcome in ("ok", "refused"), (kind, offset, width, value, outcome, detail)


_DESCR = st.sampled_from(["<f8", ">f8", "<f4", "<i2", "|u1", "|b1", "<c16", "|O", "S10",
                          "<U3", "V8", "<f2", "<i8", "not-a-type", "", "<M8[s]"])


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(descr=_DESCR, fortran=st.booleans(),
       shape=st.lists(st.integers(0, 2**63 - 1) | st.integers(0, 5000), max_size=3))
def test_npy_header_fields_only_refusals(tmp_path_factory, worker, descr, fortran, shape):
    """Any dtype, order and shape in a .npy header over the samples of a valid file."""
    header = repr({"descr": descr, "fortran_order": fortran, "shape": tuple(shape)})
    header += " " * (-(len(header) + 11) % 64) + "\n"
    payload = np.column_stack(np.random.default_rng(1).standard_normal((2, 400))).tobytes()
    path = tmp_path_factory.mktemp("npy") / "f.npy"
    path.write_bytes(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little")
                     + header.encode("latin-1") + payload)
    outcome, detail = worker.ask(path)
    assert outcome in ("ok", "refused"), (descr, fortran, shape, outcome, detail)


_CELL = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)),
                max_size=12)


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(comment=_CELL, names=st.lists(_CELL, min_size=1, max_size=4),
       delimiter=st.sampled_from([",", ";", "\t", " "]))
def test_csv_header_fields_only_refusals(tmp_path_factory, worker, comment, names, delimiter):
    """Any ``# fs:`` value, column names and delimiter over numeric rows."""
    rows = np.random.default_rng(2).standard_normal((50, len(names)))
    text = f"# fs: {comment}\n" + delimiter.join(names) + "\n" + "".join(
        delimiter.join(repr(float(v)) for v in row) + "\n" for row in rows)
    path = tmp_path_factory.mktemp("csv") / "f.csv"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    outcome, detail = worker.ask(path)
    assert outcome in ("ok", "refused"), (comment, names, delimiter, outcome, detail)


def _no_constants(constant):
    raise AssertionError(f"{constant} in JSON output: not strict JSON")


def test_cli_info_json_on_damaged_files(tmp_path, capsys):
    """Was: 48 'internal error' exits, a SIGBUS and a timeout on 216 files through
    `toolwatch info --json`. Now: exit 0 with strict JSON, or exit 2 with one line."""
    import json

    from toolwatch.cli import main

    for kind in KINDS:
        for name, body in corpus(kind, 4, seed=3):
            path = tmp_path / name
            path.write_bytes(body)
            args = ["info", str(path), "--json"] + (["--fs", "1000"] if kind == "npy" else [])
            code = main(args)
            out, err = capsys.readouterr()
            assert code in (0, 2), (name, code, err)
            if code == 0:
                json.loads(out, parse_constant=_no_constants)
            else:
                lines = err.strip().splitlines()
                assert len(lines) == 1 and lines[0].startswith("error: "), (name, err)
