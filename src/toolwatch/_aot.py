"""Compiled kernels: numba's ahead-of-time (AOT) module when present and current, else its JIT.

The sequential loops of the extraction path (NARX dictionary plan and product sums, FROLS
selection, free runs, GALEs) are numba kernels in ``narx/_kernels.py`` and
``nofrf/_gale_kernels.py``. Calling them through numba's JIT costs every process about
half a second of CPU before the first result, even with the machine code cached on disk
(numba imports itself and its typing and lowering registries first). ``numba.pycc``
compiles the same kernels once into an ordinary extension module, which imports in well
under a millisecond without numba.

:func:`kernel` returns the AOT function when the module built for this source, numba,
Python and CPU is found, else the JIT dispatcher (importing the kernel module and numba:
the behaviour without an AOT module, machine code cached by numba's ``cache=True``).
Either way the arguments are checked against the one signature the kernel is compiled for
(``TypeError`` otherwise): compiled code never sees an array of another dtype, dimension
or memory layout.

Where the module lives: ``$TOOLWATCH_KERNEL_DIR`` if set, else ``_kernels_aot/`` beside the
package when writable, else ``$XDG_CACHE_HOME/toolwatch`` (``~/.cache/toolwatch``). Its
name carries a key of everything it was built for, so builds for several Pythons or CPUs
can share a folder. ``TOOLWATCH_JIT=1`` forces the JIT. Build with ``toolwatch kernels
--build`` or ``python -m toolwatch._aot build``.

This module is at the package root, below every stage: it imports no stage at import
time; it imports the kernel modules by name, only for the JIT or a build.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import operator
import os
import re
import sys
import sysconfig
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from toolwatch._errors import ToolwatchError

__all__ = ["KERNELS", "KernelBuildError", "KernelStatus", "build", "kernel", "kernel_status"]

_PACKAGE = Path(__file__).resolve().parent

#: Source files of the kernels, relative to the package: their text (and :data:`KERNELS`)
#: is part of the key.
SOURCES = ("narx/_kernels.py", "nofrf/_gale_kernels.py")

#: name -> (module, function, return type, argument types): the one signature each kernel
#: is compiled for, in numba's notation. ``f8`` / ``i8`` alone are scalars (float, int);
#: with ``[...]`` C-contiguous arrays (``[::1]`` 1-d, ``[:, ::1]`` 2-d).
KERNELS: dict[str, tuple[str, str, str, tuple[str, ...]]] = {
    "walk": ("toolwatch.narx._kernels", "_walk", "UniTuple(i8[::1], 2)",
             ("i8", "i8", "i8")),
    "pair_ranks": ("toolwatch.narx._kernels", "_pair_ranks", "none",
                   ("i8[:, ::1]", "i8[::1]", "i8[:, ::1]", "i4[:, ::1]", "i8[::1]")),
    "product_sums": ("toolwatch.narx._kernels", "_product_sums", "UniTuple(f8[::1], 2)",
                     ("f8[:, ::1]", "f8[::1]", "i8[::1]", "i8[::1]", "b1[::1]", "i8", "i8",
                      "i8[::1]", "i8")),
    "select": ("toolwatch.narx._kernels", "_select", "Tuple((i8[::1], f8[::1]))",
               ("f8[:, ::1]", "f8[::1]", "f8", "i8", "f8", "f8")),
    "simulate": ("toolwatch.narx._kernels", "_simulate_kernel", "f8[::1]",
                 ("f8[::1]", "f8[::1]", "i8[:, ::1]", "i8[:, ::1]", "f8[::1]")),
    "free_run_errors": ("toolwatch.narx._kernels", "_free_run_errors",
                        "Tuple((f8[::1], b1[::1]))",
                        ("f8[:, ::1]", "f8[:, ::1]", "f8[::1]", "f8[:, ::1]", "i8[:, ::1]",
                         "i8", "f8")),
    "gale": ("toolwatch.nofrf._gale_kernels", "_gale_kernel", "f8[:, ::1]",
             ("f8[::1]", "i8", "i8", "i8", "f8[::1]", "f8[::1]", "i8[:, ::1]", "i8[:, ::1]",
              "i8[::1]", "i8[::1]", "i8[:, ::1]", "i8[:, ::1]", "i8[:, ::1]")),
}

_STEM = "_toolwatch_kernels"
_DTYPES = {"f8": np.dtype(np.float64), "i8": np.dtype(np.int64), "i4": np.dtype(np.int32),
           "b1": np.dtype(np.bool_)}


class KernelBuildError(ToolwatchError):
    """The AOT kernel module could not be built (no C compiler, no writable folder, ...)."""


# ---------------------------------------------------------------------------- the key
def _numba_version() -> str:
    """numba's version, read from its files (importing numba is what this module avoids)."""
    spec = importlib.util.find_spec("numba")
    if spec is None or not spec.submodule_search_locations:
        return "absent"
    folder = Path(next(iter(spec.submodule_search_locations)))
    try:
        found = re.search(r'"version":\s*"([^"]+)"', (folder / "_version.py").read_text())
    except OSError:
        found = None
    if found:
        return found.group(1)
    infos = sorted(folder.parent.glob("numba-*.dist-info"))
    return infos[-1].name[len("numba-"):-len(".dist-info")] if infos else "unknown"


def _cpu() -> str:
    """This CPU, as the AOT code depends on it: vendor, model and feature flags on Linux
    (``/proc/cpuinfo``), LLVM's host CPU name and features elsewhere."""
    lines = []
    try:  # the first processor's block only: the whole file is slow on many cores
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if not line.strip():
                    break
                lines.append(line)
    except OSError:
        pass
    fields = dict(line.split(":", 1) for line in lines if ":" in line)
    wanted = ("vendor_id", "model name", "flags", "CPU implementer", "CPU part", "Features")
    ident = {k.strip(): v.strip() for k, v in fields.items() if k.strip() in wanted}
    if not ident:
        import llvmlite.binding as llvm  # not Linux: LLVM's view of the host

        ident = {"llvm": llvm.get_host_cpu_name(),
                 "features": llvm.get_host_cpu_features().flatten()}
    model = ident.get("model name", ident.get("llvm", "unknown CPU"))
    digest = hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:12]
    return f"{model} [{digest}]"


def _source_hash() -> str:
    digest = hashlib.sha256(json.dumps(KERNELS, sort_keys=True).encode())
    for rel in SOURCES:
        digest.update(rel.encode() + b"\0" + (_PACKAGE / rel).read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def build_for() -> dict[str, str]:
    """What an AOT module must have been built for to be used in this process."""
    return {"source": _source_hash(), "numba": _numba_version(),
            "python": f"{sys.implementation.cache_tag} {sys.version.split()[0]}",
            "cpu": _cpu()}


def _key(info: dict[str, str]) -> str:
    text = json.dumps({k: info[k] for k in ("source", "numba", "python", "cpu")},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ---------------------------------------------------------------------------- folders
def _user_cache() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "toolwatch"


def kernel_dirs() -> list[Path]:
    """Folders searched for the AOT module, first match wins."""
    override = os.environ.get("TOOLWATCH_KERNEL_DIR")
    if override:
        return [Path(override).expanduser()]
    return [_PACKAGE / "_kernels_aot", _user_cache()]


def build_dir() -> Path:
    """Where :func:`build` writes: ``$TOOLWATCH_KERNEL_DIR``, else beside the package when
    writable, else the user cache folder."""
    override = os.environ.get("TOOLWATCH_KERNEL_DIR")
    if override:
        return Path(override).expanduser()
    return _PACKAGE / "_kernels_aot" if os.access(_PACKAGE, os.W_OK) else _user_cache()


def _suffix() -> str:
    return str(sysconfig.get_config_var("EXT_SUFFIX") or ".so")


# ---------------------------------------------------------------------------- loading
_loaded: dict[str, ModuleType | None] = {}


def _jit_forced() -> bool:
    return os.environ.get("TOOLWATCH_JIT", "").strip() not in ("", "0")


def _module_name(wanted: dict[str, str]) -> str:
    """The AOT module's name for a build key (:func:`build_for`)."""
    return f"{_STEM}_{_key(wanted)}"


def _current_paths(wanted: dict[str, str]) -> tuple[str, list[Path]]:
    """The module name built for ``wanted`` and its files in :func:`kernel_dirs`, in
    search order."""
    name = _module_name(wanted)
    paths = [folder / f"{name}{_suffix()}" for folder in kernel_dirs()]
    return name, [path for path in paths if path.is_file()]


def _load_aot() -> ModuleType | None:
    """The current AOT module, or None (JIT forced, not built, stale or unloadable)."""
    if "module" in _loaded:
        return _loaded["module"]
    module = None
    if not _jit_forced():
        name, paths = _current_paths(build_for())
        for path in paths:
            try:
                spec = importlib.util.spec_from_file_location(name, path)
                assert spec is not None and spec.loader is not None
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
            except (ImportError, OSError, AssertionError):
                module = None
                continue
            if all(hasattr(module, k) for k in KERNELS):
                break
            module = None
    _loaded["module"] = module
    return module


def _checker(code: str) -> Callable[[Any], Any]:
    """A function that returns its argument as kernel argument ``code`` wants it, or raises
    TypeError: arrays must already have the dtype, dimension and C layout (never copied:
    some are outputs); ints must be integers (``operator.index``), floats real numbers."""
    if "[" not in code:
        return operator.index if code == "i8" else float
    dtype, ndim = _DTYPES[code.split("[")[0]], code.count(",") + 1

    def check(a: Any) -> Any:
        if not (isinstance(a, np.ndarray) and a.dtype == dtype and a.ndim == ndim
                and a.flags.c_contiguous):
            got = (f"{a.dtype} {a.ndim}-d{'' if a.flags.c_contiguous else ' non-contiguous'}"
                   if isinstance(a, np.ndarray) else type(a).__name__)
            raise TypeError(f"kernel argument must be a C-contiguous {ndim}-d {dtype} "
                            f"array, got {got}")
        return a

    return check


def kernel(name: str) -> Callable[..., Any]:
    """Kernel ``name`` of :data:`KERNELS`: the AOT function if current, else the JIT one,
    behind a check of the arguments against the kernel's one signature."""
    module_name, func, _ret, args = KERNELS[name]
    module = _load_aot()
    fn = getattr(module, name) if module is not None else getattr(
        importlib.import_module(module_name), func)
    checks = tuple(_checker(code) for code in args)

    def call(*values: Any) -> Any:
        if len(values) != len(checks):
            raise TypeError(f"kernel {name} takes {len(checks)} arguments, got {len(values)}")
        return fn(*[c(v) for c, v in zip(checks, values, strict=True)])

    call.__name__ = call.__qualname__ = name
    call.__doc__ = f"Kernel {module_name}.{func} ({'AOT' if module else 'JIT'})."
    return call


def using_aot() -> bool:
    """Whether :func:`kernel` gives the AOT functions in this process."""
    return _load_aot() is not None


# ---------------------------------------------------------------------------- status
@dataclass(frozen=True)
class KernelStatus:
    """Where the kernels of this process come from.

    ``state`` is ``"current"``, ``"stale"``, ``"not built"`` or ``"forced JIT"``;
    ``message`` one line saying so; ``path`` the current module (if any).
    """

    state: str
    message: str
    path: Path | None
    wanted: dict[str, str]


def _manifests(folders: list[Path]) -> list[tuple[Path, dict[str, Any]]]:
    """The build records found in ``folders``, oldest first."""
    found = []
    for folder in folders:
        for path in folder.glob(f"{_STEM}_*.json"):
            try:
                found.append((path.stat().st_mtime, path, json.loads(path.read_text())))
            except (OSError, ValueError):
                continue
    return [(path, manifest) for _, path, manifest in sorted(found, key=lambda f: f[0])
            if isinstance(manifest, dict) and isinstance(manifest.get("built_for"), dict)]


def kernel_status() -> KernelStatus:
    """The status line of ``toolwatch kernels``."""
    wanted = build_for()
    folders = kernel_dirs()
    current = next(iter(_current_paths(wanted)[1]), None)
    if _jit_forced():
        where = f" ({current})" if current else ""
        return KernelStatus("forced JIT", f"forced JIT (TOOLWATCH_JIT is set): numba's JIT "
                            f"with its cache; a current module exists{where}" if current else
                            "forced JIT (TOOLWATCH_JIT is set): numba's JIT with its cache",
                            current, wanted)
    if current is not None:
        return KernelStatus("current", f"compiled, current: {current}", current, wanted)
    others = _manifests(folders)
    if others:
        path, manifest = others[-1]
        built = manifest["built_for"]
        differ = [f"{k} {built.get(k, '?')} (now {wanted[k]})" for k in wanted
                  if built.get(k) != wanted[k]]
        return KernelStatus("stale", f"stale: built for {', '.join(differ)} "
                            f"({path.with_suffix('')}); numba's JIT is used, run "
                            "'toolwatch kernels --build'", None, wanted)
    return KernelStatus("not built", "not built: JIT with numba's cache (build with "
                        "'toolwatch kernels --build')", None, wanted)


# ---------------------------------------------------------------------------- build
def _entry(name: str, dispatcher: Any) -> Callable[..., Any]:
    """A thin Python function calling ``dispatcher``: pycc compiles the exported function
    with default flags, the kernel it calls keeps its own (fastmath, inlined helpers)."""
    import inspect

    params = ", ".join(inspect.signature(dispatcher.py_func).parameters)
    namespace: dict[str, Any] = {"_kernel": dispatcher}
    exec(f"def {name}({params}):\n    return _kernel({params})\n", namespace)  # noqa: S102
    return namespace[name]


def build(folder: Path | None = None) -> Path:
    """Compile :data:`KERNELS` into an extension module for this CPU; return its path.

    Raises :class:`KernelBuildError` (one line) when it cannot: no C compiler, numba
    missing, the folder not writable. Written atomically: a process never loads half a file.
    """
    import shutil
    import tempfile
    import warnings

    target = Path(folder) if folder is not None else build_dir()
    wanted = build_for()
    name = _module_name(wanted)
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise KernelBuildError(f"cannot create the kernel folder {target}: "
                               f"{exc.strerror or exc}") from exc
    compiler = (os.environ.get("CC") or "cc").split()[0]
    if shutil.which(compiler) is None and shutil.which("gcc") is None:
        raise KernelBuildError("no C compiler found (cc, gcc)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's pending deprecation, at build only
        try:
            import llvmlite.binding as llvm
            from numba.pycc import CC
        except ImportError as exc:
            raise KernelBuildError(f"numba is needed to build the kernels: {exc}") from exc
    with tempfile.TemporaryDirectory(dir=target, prefix=".build-") as tmp:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pycc's pending deprecation, at build only
            cc = CC(name)
            cc.output_dir = tmp
            cc.target_cpu = "host"
            cc.verbose = False
            for export, (module_name, func, ret, args) in KERNELS.items():
                dispatcher = getattr(importlib.import_module(module_name), func)
                cc.export(export, f"{ret}({', '.join(args)})")(_entry(export, dispatcher))
            try:
                cc.compile()
            except Exception as exc:  # noqa: BLE001 - compiler or linker failure: one line
                text = " ".join(str(exc).split())[:200]
                raise KernelBuildError(f"compiling the kernels failed ({type(exc).__name__}: "
                                       f"{text})") from exc
        built = next(Path(tmp).glob(f"{name}*"), None)
        if built is None:
            raise KernelBuildError(f"the compiler wrote no module {name} in {tmp}")
        final = target / f"{name}{_suffix()}"
        os.replace(built, final)
        manifest = {"built_for": wanted, "llvm_cpu": llvm.get_host_cpu_name(),
                    "kernels": {k: f"{v[2]}({', '.join(v[3])})" for k, v in KERNELS.items()}}
        scratch = Path(tmp) / "manifest.json"
        scratch.write_text(json.dumps(manifest, indent=1, sort_keys=True))
        os.replace(scratch, target / f"{name}.json")
    _prune(target, wanted, name)
    _loaded.clear()
    return final


def _prune(folder: Path, wanted: dict[str, str], keep: str) -> None:
    """Remove the modules in ``folder`` built for this Python and CPU but another source or
    numba (they can never be current again here); builds for other machines stay."""
    for path, manifest in _manifests([folder]):
        built = manifest["built_for"]
        stem = path.stem
        if stem == keep or any(built.get(k) != wanted[k] for k in ("python", "cpu")):
            continue
        for old in (path, folder / f"{stem}{_suffix()}"):
            old.unlink(missing_ok=True)


def _main(argv: list[str]) -> int:
    """``python -m toolwatch._aot [build|status]``: one line on stdout (stderr if failing)."""
    if argv[:1] == ["build"]:
        try:
            path = build()
        except Exception as exc:  # noqa: BLE001 - an install step: one line, never a traceback
            reason = (str(exc) if isinstance(exc, KernelBuildError)
                      else f"{type(exc).__name__}: {exc}")
            print(f"toolwatch kernels not compiled ahead of time ({' '.join(reason.split())}); "
                  "numba's JIT will be used", file=sys.stderr)
            return 1
        print(f"toolwatch kernels compiled: {path}")
        return 0
    if argv[:1] in ([], ["status"]):
        print(kernel_status().message)
        return 0
    print("usage: python -m toolwatch._aot [build|status]", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
