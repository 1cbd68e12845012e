"""The ahead-of-time compiled kernels (toolwatch._aot): the same results as numba's JIT, no
numba in a process that extracts, a stale or missing module falls back to the JIT.

The AOT tests use the module built for this checkout if there is a current one (after
``make .venv/.installed``), else build one into a temporary folder (about 20 s); without
a C compiler they are skipped and only the JIT is tested.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toolwatch import _aot
from toolwatch._aot import KERNELS, KernelBuildError, kernel, kernel_status

FS = 51200.0

#: Run in a fresh interpreter: one segment through the default extractor, then the stages
#: one by one; what sys.modules held after the extraction; results into an .npz.
SCRIPT = r"""
import json, sys, warnings
import numpy as np
warnings.simplefilter("ignore")
data = np.load(sys.argv[1])
from toolwatch.features import NofrfExtractor
x, info = NofrfExtractor().extract_info(data["u"], data["y"], float(data["fs"]))
seen = {k: k in sys.modules for k in ("numba", "llvmlite", "scipy.linalg")}
from toolwatch import _aot
from toolwatch.narx import frols_signals, identify, lagged_gram
from toolwatch.nofrf import gales
u, y = data["u_model"], data["y_model"]
gram, dty = lagged_gram(u, y, 4, 4, 3)
fr = frols_signals(u, y, 4, 4, 3, max_terms=12)
model = identify(u, y, fs=2560.0, max_terms=12)
sim = model.simulate(u)
g1, g2, g3 = gales(model, 0.05 * np.sinc(np.linspace(-20, 20, 2048)), orders=3)
np.savez(sys.argv[2], x=x, gram=gram, dty=dty, frols=fr.indices, err=fr.err,
         terms=np.array([str(t) for t in model.terms]), coef=model.coef, sim=sim, g1=g1,
         g2=g2, g3=g3)
print(json.dumps({"aot": _aot.using_aot(), "after_extract": seen}))
"""


def _segment() -> dict[str, np.ndarray]:
    """A 1-s two-channel 51.2 kHz segment with quadratic and cubic content, and a 2560 Hz
    pair for the stages called one by one."""
    rng = np.random.default_rng(7)
    t = np.arange(int(FS)) / FS
    u = np.sin(2 * np.pi * 172.41 * t) + 0.4 * np.sin(2 * np.pi * 344.82 * t + 1.0)
    u = u + 0.3 * rng.standard_normal(t.size)
    lin = np.convolve(u, [0.6, 0.25, -0.1], mode="same")
    y = lin + 0.15 * lin**2 + 0.05 * lin**3 + 0.02 * rng.standard_normal(t.size)
    um = rng.standard_normal(2560)
    ym = np.zeros_like(um)
    for k in range(2, len(um)):
        ym[k] = (0.5 * ym[k - 1] - 0.2 * ym[k - 2] + 0.8 * um[k - 1] + 0.1 * um[k - 2] ** 2
                 - 0.05 * ym[k - 1] * um[k - 1])
    ym += 0.01 * rng.standard_normal(ym.size)
    return {"u": u, "y": y, "fs": np.array(FS), "u_model": um, "y_model": ym}


def _run(tmp: Path, tag: str, env: dict[str, str]) -> tuple[dict, dict[str, np.ndarray]]:
    data = tmp / "segment.npz"
    if not data.exists():
        np.savez(data, **_segment())
    script = tmp / "aot_script.py"
    script.write_text(SCRIPT)
    out = tmp / f"{tag}.npz"
    full = {k: v for k, v in os.environ.items() if k not in ("TOOLWATCH_JIT",
                                                            "TOOLWATCH_KERNEL_DIR")}
    full.update(env)
    done = subprocess.run([sys.executable, str(script), str(data), str(out)],
                          capture_output=True, text=True, env=full, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    with np.load(out) as z:
        arrays = {k: z[k] for k in z.files}
    return json.loads(done.stdout.strip().splitlines()[-1]), arrays


@pytest.fixture(scope="module")
def aot_dir(tmp_path_factory) -> Path:
    """A folder holding a current AOT module (the checkout's, or one built here)."""
    saved = {k: os.environ.pop(k, None) for k in ("TOOLWATCH_JIT", "TOOLWATCH_KERNEL_DIR")}
    try:
        status = kernel_status()
        if status.state == "current" and status.path is not None:
            return status.path.parent
        folder = tmp_path_factory.mktemp("kernels")
        try:
            _aot.build(folder)
        except KernelBuildError as exc:
            pytest.skip(f"no AOT module: {exc}")
        return folder
    finally:
        for k, v in saved.items():
            if v is not None:
                os.environ[k] = v


@pytest.fixture(scope="module")
def both_runs(aot_dir, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("runs")
    aot = _run(tmp, "aot", {"TOOLWATCH_KERNEL_DIR": str(aot_dir)})
    jit = _run(tmp, "jit", {"TOOLWATCH_KERNEL_DIR": str(aot_dir), "TOOLWATCH_JIT": "1"})
    return aot, jit


def test_aot_and_jit_give_the_same_features_terms_and_signals(both_runs):
    (aot_flags, aot), (jit_flags, jit) = both_runs
    assert aot_flags["aot"] is True and jit_flags["aot"] is False
    np.testing.assert_array_equal(aot["frols"], jit["frols"])  # selected terms identical
    np.testing.assert_array_equal(aot["terms"], jit["terms"])
    for key in ("x", "gram", "dty", "err", "coef", "sim", "g1", "g2", "g3"):
        np.testing.assert_allclose(aot[key], jit[key], rtol=1e-12, atol=0, err_msg=key)
    # found on x86-64 (znver3), numba 0.68.1: bit for bit
    assert all(np.array_equal(aot[k], jit[k]) for k in ("x", "gram", "sim", "g3"))


def test_a_process_extracting_with_the_aot_module_never_imports_numba(both_runs):
    (aot_flags, _), (jit_flags, _) = both_runs
    assert aot_flags["after_extract"]["numba"] is False
    assert aot_flags["after_extract"]["llvmlite"] is False
    assert jit_flags["after_extract"]["numba"] is True  # the JIT path is really the JIT


def test_importing_the_stages_imports_neither_numba_nor_scipy_linalg(aot_dir):
    code = ("import sys, toolwatch.preprocess, toolwatch.narx, toolwatch.nofrf, toolwatch._aot\n"
            "print(toolwatch._aot.using_aot(), 'numba' in sys.modules, "
            "'scipy.linalg' in sys.modules)")
    env = {**os.environ, "TOOLWATCH_KERNEL_DIR": str(aot_dir)}
    env.pop("TOOLWATCH_JIT", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True)
    assert out.stdout.split() == ["True", "False", "False"], out.stderr


@pytest.fixture
def fresh_aot(monkeypatch, aot_dir):
    """toolwatch._aot with an empty load cache, looking in ``aot_dir`` only."""
    monkeypatch.setenv("TOOLWATCH_KERNEL_DIR", str(aot_dir))
    monkeypatch.delenv("TOOLWATCH_JIT", raising=False)
    monkeypatch.setattr(_aot, "_loaded", {})
    return aot_dir


def test_the_module_is_current_and_loads(fresh_aot):
    status = kernel_status()
    assert status.state == "current" and status.message.startswith("compiled, current")
    assert _aot.using_aot()


def test_a_stale_module_means_the_jit_and_status_says_what_changed(fresh_aot, monkeypatch):
    real = _aot._source_hash()
    monkeypatch.setattr(_aot, "_source_hash", lambda: "0" * 16)  # the kernels' source edited
    assert not _aot.using_aot()
    status = kernel_status()
    assert status.state == "stale"
    assert status.message.startswith(f"stale: built for source {real} (now {'0' * 16})")
    walk = kernel("walk")  # the JIT dispatcher, same results as ever
    assert "JIT" in (walk.__doc__ or "")
    depth, var = walk(2, 2, 6)
    np.testing.assert_array_equal(depth, [0, 1, 2, 2, 1, 2])
    np.testing.assert_array_equal(var, [-1, 0, 0, 1, 1, 1])


def test_a_module_for_another_numba_or_cpu_is_stale(fresh_aot, tmp_path, monkeypatch):
    for path in fresh_aot.glob("_toolwatch_kernels_*"):
        if not path.name.startswith("."):
            shutil.copy(path, tmp_path / path.name)
    monkeypatch.setenv("TOOLWATCH_KERNEL_DIR", str(tmp_path))
    monkeypatch.setattr(_aot, "_cpu", lambda: "Another CPU [000000000000]")
    assert not _aot.using_aot()
    assert kernel_status().message.startswith("stale: built for cpu ")


def test_nothing_built_means_the_jit(monkeypatch, tmp_path):
    monkeypatch.setenv("TOOLWATCH_KERNEL_DIR", str(tmp_path))
    monkeypatch.delenv("TOOLWATCH_JIT", raising=False)
    monkeypatch.setattr(_aot, "_loaded", {})
    assert not _aot.using_aot()
    status = kernel_status()
    assert status.state == "not built"
    assert status.message.startswith("not built: JIT with numba's cache")


def test_where_the_module_is_looked_for_and_written(monkeypatch, tmp_path):
    monkeypatch.delenv("TOOLWATCH_KERNEL_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    package = Path(_aot.__file__).resolve().parent
    assert _aot.kernel_dirs() == [package / "_kernels_aot", tmp_path / "cache" / "toolwatch"]
    monkeypatch.setattr(_aot.os, "access", lambda path, mode: False)  # a read-only install
    assert _aot.build_dir() == tmp_path / "cache" / "toolwatch"
    monkeypatch.setenv("TOOLWATCH_KERNEL_DIR", str(tmp_path / "k"))
    assert _aot.kernel_dirs() == [tmp_path / "k"] and _aot.build_dir() == tmp_path / "k"


def test_toolwatch_jit_forces_the_jit(fresh_aot, monkeypatch):
    monkeypatch.setenv("TOOLWATCH_JIT", "1")
    assert not _aot.using_aot()
    assert kernel_status().state == "forced JIT"


@pytest.mark.parametrize("jit", [False, True])
def test_wrong_argument_types_are_refused_never_computed(fresh_aot, monkeypatch, jit):
    if jit:
        monkeypatch.setenv("TOOLWATCH_JIT", "1")
    select = kernel("select")
    gram = np.eye(3)
    dty = np.array([1.0, 0.5, 0.2])
    chosen, _ = select(gram, dty, 2.0, 2, 1e-10, -1.0)
    np.testing.assert_array_equal(chosen, [0, 1])
    with pytest.raises(TypeError, match="C-contiguous 2-d float64 array, got float64 2-d "
                                        "non-contiguous"):
        select(np.asfortranarray(np.arange(9.0).reshape(3, 3)), dty, 2.0, 2, 1e-10, -1.0)
    with pytest.raises(TypeError, match="got float32 2-d"):
        select(gram.astype(np.float32), dty, 2.0, 2, 1e-10, -1.0)
    with pytest.raises(TypeError, match="cannot be interpreted as an integer"):
        select(gram, dty, 2.0, 2.0, 1e-10, -1.0)
    with pytest.raises(TypeError, match="takes 6 arguments, got 5"):
        select(gram, dty, 2.0, 2, 1e-10)
    with pytest.raises(TypeError, match="2-d int32 array, got int64 2-d"):
        kernel("pair_ranks")(np.zeros((1, 1), np.int64), np.zeros(1, np.int64),
                             np.zeros((2, 2), np.int64), np.zeros((1, 1), np.int64),
                             np.zeros(1, np.int64))


def test_every_kernel_signature_names_known_types():
    for name, (module, func, ret, args) in KERNELS.items():
        assert module.startswith("toolwatch.") and func.startswith("_"), name
        for code in args:
            assert code.split("[")[0] in _aot._DTYPES, (name, code)
            assert "[" not in code or code.endswith("::1]"), (name, code)  # C layout only
        assert ret


def test_the_build_without_a_compiler_is_one_line_and_changes_nothing(tmp_path):
    empty = tmp_path / "bin"
    empty.mkdir()
    env = {**os.environ, "PATH": str(empty), "CC": "no-such-cc",
           "TOOLWATCH_KERNEL_DIR": str(tmp_path / "k")}
    done = subprocess.run([sys.executable, "-m", "toolwatch._aot", "build"],
                          capture_output=True, text=True, env=env, check=False)
    assert done.returncode == 1 and done.stdout == ""
    assert done.stderr.strip().splitlines() == [
        "toolwatch kernels not compiled ahead of time (no C compiler found (cc, gcc)); "
        "numba's JIT will be used"]
    assert not list((tmp_path / "k").glob("_toolwatch_kernels_*"))


#: The command as the lead registers it (cli/__init__.py); in a child process, so that the
#: shared Typer app of this test session is left as it is (test_cli_contract lists it).
CLI = ("import sys, toolwatch.cli._kernels\n"
       "from toolwatch.cli import main\n"
       "sys.exit(main(sys.argv[1:]))")


def _cli(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess:
    full = {k: v for k, v in os.environ.items() if k not in ("TOOLWATCH_JIT",
                                                            "TOOLWATCH_KERNEL_DIR")}
    full.update(env)
    return subprocess.run([sys.executable, "-c", CLI, *args], capture_output=True, text=True,
                          env=full, check=False)


def test_cli_kernels_prints_the_status(aot_dir, tmp_path):
    done = _cli(["kernels"], {"TOOLWATCH_KERNEL_DIR": str(aot_dir)})
    assert done.returncode == 0 and done.stdout.startswith("compiled, current: "), done.stderr
    done = _cli(["kernels", "--json"], {"TOOLWATCH_KERNEL_DIR": str(aot_dir)})
    doc = json.loads(done.stdout)
    assert doc["state"] == "current" and doc["search"] == [str(aot_dir)]
    done = _cli(["kernels"], {"TOOLWATCH_KERNEL_DIR": str(tmp_path)})
    assert done.stdout.startswith("not built: JIT with numba's cache")


def test_cli_kernels_build_failure_is_exit_2_one_line(tmp_path):
    done = _cli(["kernels", "--build"], {"TOOLWATCH_KERNEL_DIR": str(tmp_path),
                                         "PATH": str(tmp_path), "CC": "no-such-cc"})
    assert done.returncode == 2
    assert done.stderr == ("error: kernels not built: no C compiler found (cc, gcc); "
                           "numba's JIT stays in use\n")
