"""The ``toolwatch`` command.

Every stage is a subcommand working on files. Conventions for all of them:

- ``--json`` prints one JSON document on stdout instead of tables;
- exit code 0 on success, 2 on bad input with a one-line reason on stderr (no traceback;
  ``toolwatch --debug CMD`` shows it), 1 on an internal error;
- long work shows a Rich progress bar on stderr when it is a terminal.

Command bodies stay short: they parse options, call the stage's Python API and print.

The commands live in one module per group: ``_simulate`` (simulate), ``_data`` (info,
identify, nofrf, extract, features-report), ``_monitor`` (train, monitor), ``_wear``
(wear-train, wear-estimate), ``_study`` (study, demo, report, replicate), ``_serve``
(serve), ``_service`` (watch), ``_kernels`` (kernels); importing them registers them on ``app``.
"""

from __future__ import annotations

import sys

from typer.exceptions import Abort, Exit, TyperException

from toolwatch._errors import ToolwatchError
from toolwatch.cli import (  # noqa: F401 - importing a module registers its commands
    _data,
    _kernels,
    _monitor,
    _serve,
    _service,
    _simulate,
    _study,
    _wear,
)
from toolwatch.cli._common import app, err_console

__all__ = ["app", "main"]


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code (0 ok, 1 internal error, 2 bad input)."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    try:
        result = app(args=args, prog_name="toolwatch", standalone_mode=False)
    except Exit as exc:
        return int(exc.exit_code)
    except Abort:
        err_console.print("aborted", highlight=False)
        return 1
    except TyperException as exc:  # usage errors: one line naming the help, exit code 2
        ctx = getattr(exc, "ctx", None)
        show = getattr(exc, "show", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and show is not None:
            show()  # bare `toolwatch`: the help itself
        elif ctx is not None:
            _fail(f"{exc.format_message().rstrip('.')}; see '{ctx.command_path} --help'")
        else:
            _fail(exc.format_message())
        return int(exc.exit_code)
    except ToolwatchError as exc:
        if debug:
            raise
        _fail(str(exc))
        return 2
    except (FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError,
            PermissionError) as exc:  # a path given by the user: bad input
        if debug:
            raise
        hint = _PATH_HINTS.get(type(exc), "")
        _fail(f"{exc.strerror or exc}: {exc.filename}{hint}" if exc.filename else str(exc))
        return 2
    except KeyboardInterrupt:
        err_console.print("interrupted", highlight=False)
        return 130
    except Exception as exc:  # noqa: BLE001 - last resort: one line, not a traceback
        if debug:
            raise
        _fail(f"internal error ({type(exc).__name__}: {exc}); rerun with --debug and report it")
        return 1
    return result if isinstance(result, int) else 0


#: What to do about an OS error on a path the user gave.
_PATH_HINTS: dict[type[OSError], str] = {
    FileNotFoundError: "; check the path",
    FileExistsError: "; a file is in the way of a folder to create: give another path",
    IsADirectoryError: "; give a file, not a folder",
    NotADirectoryError: "; a file is in the way of a folder: give another path",
    PermissionError: "; check the permissions or give another path",
}


def _fail(message: str) -> None:
    line = " ".join(message.split())
    sys.stderr.write(f"error: {line}\n")
    sys.stderr.flush()
