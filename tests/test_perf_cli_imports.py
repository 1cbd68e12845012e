"""Start-up of ``toolwatch extract``: no pandas, pydantic or heavy SciPy; same tables.

The batch writes its part files and merges them with pyarrow alone, and the CLI converts
plain option values without Typer's pydantic adapters. The tables must be what the
DataFrame route (``write_features``) writes for the same rows, and every option value
must come out as Typer's own coercion gives it (value and error).
"""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import typer
from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter
from typer._click.exceptions import BadParameter

from toolwatch.cli._common import _plain_coercion, app
from toolwatch.extract import extract_features
from toolwatch.features import SignalStatsExtractor, read_features, write_features
from toolwatch.features._arrow import to_float64
from toolwatch.features._table import meta_table

FS = 2000.0
HEAVY = ("pandas", "pydantic", "scipy.stats", "scipy.signal")


def _tdms(path: Path, seconds: float, seed: int, **props: object) -> Path:
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * FS)) / FS
    u = np.sin(2 * np.pi * 172.41 * t) + 0.1 * rng.normal(size=t.size)
    y = 0.5 * u + 0.2 * u**2 + 0.05 * rng.normal(size=t.size)
    chan = {"wf_increment": 1.0 / FS, "unit_string": "g"}
    with TdmsWriter(path) as writer:
        writer.write_segment([RootObject(properties=props), GroupObject("vib"),
                              ChannelObject("vib", "spindle", u, properties=chan),
                              ChannelObject("vib", "base", y, properties=chan)])
    return path


def _modules_after(code: str, heavy: tuple[str, ...] = HEAVY) -> dict[str, list[str]]:
    """Run ``code`` in a fresh interpreter; the heavy modules it imported, and its output."""
    probe = (f"{code}\nimport sys, json\n"
             f"print(json.dumps(sorted(m for m in sys.modules if m in {heavy!r})))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True)
    return {"imported": json.loads(out.stdout.strip().splitlines()[-1]),
            "stdout": out.stdout.splitlines()}


def test_cli_extract_of_one_file_imports_no_pandas_pydantic_or_heavy_scipy(tmp_path):
    rec = _tdms(tmp_path / "one.tdms", 1.0, 0, tool="T1")
    out = tmp_path / "one.parquet"
    args = ["extract", str(rec), "-o", str(out), "--every", "1", "--overwrite",
            "--workers", "1"]
    run = _modules_after(f"from toolwatch.cli import main\nassert main({args!r}) == 0")
    assert run["imported"] == [], run
    meta, X, names = read_features(out)  # and it wrote the table
    assert len(meta) == 1 and meta["status"].tolist() == ["ok"] and X.shape == (1, len(names))


def test_cli_extract_with_a_pool_imports_none_of_them_in_parent_or_workers(tmp_path):
    rec = _tdms(tmp_path / "two.tdms", 2.0, 1, tool="T1")
    cmd = [sys.executable, "-X", "importtime", "-m", "toolwatch", "extract", str(rec),
           "-o", str(tmp_path / "two.parquet"), "--every", "1", "--workers", "2"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    # -X importtime passes to the spawned workers: one numpy line per interpreter
    imported = re.findall(r"^import time:.*\|\s*(\S+)$", out.stderr, re.M)
    assert imported.count("numpy") >= 2, out.stderr[-2000:]
    assert sorted(set(imported) & set(HEAVY)) == []


@pytest.mark.parametrize("argv", [["--help"], ["extract", "--help"]])
def test_help_imports_no_pandas_pydantic_numpy_or_rich(argv):
    run = _modules_after("import contextlib, io\nfrom toolwatch.cli import main\n"
                         "with contextlib.redirect_stdout(io.StringIO()):\n"
                         f"    assert main({argv!r}) == 0",
                         (*HEAVY, "numpy", "rich.console", "pyarrow"))
    assert run["imported"] == [], run


# ------------------------------------------------------------------- tables as before

def _by_dataframe(path: Path, tmp_path: Path) -> pa.Table:
    """The same rows written by the DataFrame route (read with pandas, write_features)."""
    return pq.read_table(_write_again(path, tmp_path))


def test_extracted_table_is_the_dataframe_routes_table(tmp_path):
    files = [_tdms(tmp_path / f"r{i}.tdms", 4.0, i, tool="T1", layer=1, round=i + 1)
             for i in range(2)]
    file_meta = {str(f): {"operator": name, "feed": 0.1 * (i + 1), "batch": i + 3}
                 for i, (f, name) in enumerate(zip(files, ["ann", "bo"], strict=True))}
    out = tmp_path / "t.parquet"
    # three part files of the same layout, merged with pyarrow
    summary = extract_features(files, out, SignalStatsExtractor(), length=1.0, every=1.0,
                               file_meta=file_meta, flush_every=3)
    table = pq.read_table(out)
    assert table.equals(_by_dataframe(out, tmp_path), check_metadata=True)
    types = {f.name: str(f.type) for f in table.schema}
    assert types["tool"] == types["operator"] == types["warnings"] == "large_string"
    assert types["layer"] == types["segment"] == types["batch"] == "int64"
    assert types["wear"] == types["feed"] == "double"
    assert table.column("wear").null_count == table.num_rows  # unknown wear is null
    assert summary.n_segments == table.num_rows == 8 and summary.failures == []

    # a rerun resumes from the merged table and changes nothing
    again = extract_features(files, out, SignalStatsExtractor(), length=1.0, every=1.0,
                             file_meta=file_meta)
    assert again.n_skipped == 8 and pq.read_table(out).equals(table, check_metadata=True)


def test_unreadable_files_and_partial_columns_read_back_as_the_dataframe_routes(tmp_path):
    """Parts of different layouts (a column empty in one part) take the DataFrame route."""
    files = [_tdms(tmp_path / f"r{i}.tdms", 4.0, i, tool="T1") for i in range(2)]
    short = _tdms(tmp_path / "short.tdms", 0.3, 9)  # too short for a snapshot: a row
    bad = tmp_path / "bad.tdms"
    bad.write_bytes(b"not a tdms file")
    file_meta = {str(files[0]): {"operator": "ann", "feed": 0.1, "batch": 3},
                 str(files[1]): {"feed": 0.2, "batch": 4}}
    out = tmp_path / "t.parquet"
    summary = extract_features([*files, short, bad], out, SignalStatsExtractor(),
                               length=1.0, every=1.0, file_meta=file_meta, flush_every=3)
    assert summary.n_segments == 10
    assert [f["segment"] for f in summary.failures] == [None, None]
    meta, X, names = read_features(out)
    ref_meta, ref_X, _ = read_features(_write_again(out, tmp_path))
    pd.testing.assert_frame_equal(meta, ref_meta, check_dtype=False)
    np.testing.assert_array_equal(X, ref_X)
    assert meta["operator"].tolist()[:4] == ["ann"] * 4 and meta["operator"][4:].isna().all()
    assert meta["segment"].isna().tolist() == [False] * 8 + [True] * 2


def _write_again(path: Path, tmp_path: Path) -> Path:
    meta, X, names, config = read_features(path, with_config=True)
    doc = json.loads(pq.read_schema(path).metadata[b"toolwatch"])
    return write_features(tmp_path / "again.parquet", meta, X, names, config,
                          extraction=doc["extraction"])


def test_resume_of_a_table_in_another_layout_gives_todays_types(tmp_path):
    rec = _tdms(tmp_path / "r.tdms", 3.0, 1, tool="T2")
    out = tmp_path / "t.parquet"
    extract_features([rec], out, SignalStatsExtractor(), length=1.0, every=1.0)
    fresh = pq.read_table(out)
    # the same table with 32-bit string offsets (an older pandas wrote these)
    old = fresh.cast(pa.schema([pa.field(f.name, pa.string()) if f.type == pa.large_string()
                                else f for f in fresh.schema], metadata=fresh.schema.metadata))
    pq.write_table(old, out)
    summary = extract_features([rec], out, SignalStatsExtractor(), length=1.0, every=1.0)
    assert summary.n_skipped == 3
    assert pq.read_table(out).equals(fresh, check_metadata=True)


@pytest.mark.parametrize("values", [
    [None, None], ["a", None], [1, 2], [1, None], [1.5, None], [1, 2.5], [True, False],
    [True, None], [float("nan"), 2.0], [np.int64(3), None], ["a", 1.0], [2**70, 1],
])
def test_meta_table_types_extra_columns_as_pandas_does(values):
    columns = {"tool": ["T1", None], "layer": [1, None], "round": [2.0, 3],
               "segment": [0, 1], "time": [0.0, math.nan], "wear": [None, 150],
               "file": ["a", "b"], "status": ["ok", "error"], "error": [None, "x"],
               "warnings": [None, "w"], "extra": values}
    frame = pd.DataFrame(columns)
    frame["warnings"] = frame["warnings"].astype("string")
    try:
        expected = pa.Table.from_pandas(_meta_of(frame), preserve_index=False)
    except (pa.ArrowException, OverflowError, TypeError, ValueError) as exc:
        with pytest.raises(type(exc)):
            meta_table(columns, strings=("warnings",))
        return
    got = meta_table(columns, strings=("warnings",))
    assert got.equals(expected), (got.schema, expected.schema)


def _meta_of(frame: pd.DataFrame) -> pd.DataFrame:
    """The metadata columns as write_features stores them (read back from its file)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = write_features(Path(tmp) / "m.parquet", frame, np.empty((len(frame), 0)), [])
        meta = pq.read_table(path).to_pandas()
    for col, kind in {"layer": "Int64", "round": "Int64", "segment": "Int64"}.items():
        meta[col] = meta[col].astype(kind)
    return meta


def test_float_column_read_back_with_nulls_and_offsets():
    column = pa.chunked_array([pa.array([1.0, None, 3.0]), pa.array([4.0, 5.0]).slice(1)])
    np.testing.assert_array_equal(to_float64(column), [1.0, np.nan, 3.0, 5.0])


# ------------------------------------------------------------- option values as Typer's

VALUES = ["1", "-2", "+3", "007", "0", "2.5", "1.", ".5", "1e3", "-1E-2", "1_0", "x", "",
          " 1", "nan", "inf", "a.tdms", "-"]


def _params():
    group = typer.main.get_command(app)
    ctx = group.make_context("toolwatch", ["--help"], resilient_parsing=True)
    for name in group.list_commands(ctx):
        command = group.get_command(ctx, name)
        sub = command.make_context(name, [], parent=ctx, resilient_parsing=True)
        for param in command.get_params(sub):
            yield f"{name} {param.name}", param, sub


def _outcome(runtime, value, param, ctx):
    try:
        result = runtime.coerce(value, param=param, ctx=ctx)
    except BadParameter as exc:
        return ("error", exc.format_message())
    return ("ok", type(result).__name__, repr(result))


def test_plain_option_values_come_out_as_typers_own_coercion():
    # Typer's private coercion module (0.29): without it the CLI keeps Typer's own path
    build_runtime_param = pytest.importorskip("typer._coercion").build_runtime_param
    checked = 0
    for label, param, ctx in _params():
        original = build_runtime_param(param.type_descriptor)
        param._runtime_param = None
        _plain_coercion([param])
        plain = param._runtime_param
        if plain is None:  # not a plain type: Typer's coercion is kept
            continue
        arity = param.type_descriptor.tuple_arity
        samples = [(v,) * arity for v in VALUES] if arity else (
            [(v,) for v in VALUES] if param.nargs == -1 or param.multiple else VALUES)
        for value in [*samples, None, param.default, True, 1.5, 2]:
            param._runtime_param = plain
            assert _outcome(plain, value, param, ctx) == \
                _outcome(original, value, param, ctx), (label, value)
            checked += 1
    assert checked > 500  # every command's plain options were compared
