"""``toolwatch kernels``: where the compiled kernels come from, and ``--build`` to compile them."""

from __future__ import annotations

import typer

from toolwatch.cli._common import app, emit_json


@app.command("kernels")
def kernels(
    build: bool = typer.Option(False, "--build", help="Compile the kernels ahead of time for "
                               "this CPU (needs numba and a C compiler; about 20 s)."),
    as_json: bool = typer.Option(False, "--json", help="Print the status as JSON."),
) -> None:
    """Show whether the extraction kernels are compiled ahead of time (no numba at start-up)
    or run by numba's JIT, and where the compiled module lives.

    The module is looked for in $TOOLWATCH_KERNEL_DIR if set, else beside the package,
    then in $XDG_CACHE_HOME/toolwatch (~/.cache/toolwatch); TOOLWATCH_JIT=1 forces the JIT.
    """
    from toolwatch._aot import KernelBuildError, build_dir, kernel_dirs, kernel_status
    from toolwatch._aot import build as build_kernels

    built = None
    if build:
        try:
            built = build_kernels()
        except KernelBuildError as exc:  # one line, exit 2
            raise KernelBuildError(f"kernels not built: {exc}; numba's JIT stays in use") from exc
    status = kernel_status()
    if as_json:
        emit_json({"state": status.state, "message": status.message,
                   "path": None if status.path is None else str(status.path),
                   "built": None if built is None else str(built),
                   "build_for": status.wanted, "search": [str(p) for p in kernel_dirs()],
                   "build_dir": str(build_dir())})
        return
    typer.echo(status.message)
