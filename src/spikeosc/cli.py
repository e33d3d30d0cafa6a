"""The `spikeosc` console script: one Typer app, one subcommand module per job.

Each module in COMMAND_MODULES defines its subcommands with `@app.command()` on the app below;
importing it registers them. Errors meant for the user are raised as `UserError` (or one of the
package's error classes in USER_ERRORS) and printed as one line (no traceback) with exit code 2;
`RunFailed` is a run that completed but failed (exit 1); Ctrl-C exits 130.
"""

from __future__ import annotations

import importlib
import sys

import typer

app = typer.Typer(
    name="spikeosc",
    help="Task-space robot control with spiking silicon neurons (NEF, MuJoCo).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """Task-space robot control with spiking silicon neurons (NEF, MuJoCo)."""


COMMAND_MODULES = (
    "spikeosc.commands.reach",
    "spikeosc.commands.draw",
    "spikeosc.commands.energy",
    "spikeosc.commands.sweep",
    "spikeosc.commands.factor",
    "spikeosc.commands.build",
    "spikeosc.commands.export",
    "spikeosc.commands.bench",
    "spikeosc.commands.reproduce",
    "spikeosc.commands.drive",
    "spikeosc.commands.adapt",
)


class UserError(Exception):
    """A problem with the user's input, reported as one line with exit code 2."""


class RunFailed(Exception):
    """A run that completed but failed (a stage, a divergence, a watchdog): one line, exit code 1."""


EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

# The package's user-facing error classes, by module and name: each is bad input (exit 2) printed
# as one line. Imported lazily so that `spikeosc --help` does not pay for every subsystem, and
# tolerant of a module that is not importable here.
USER_ERRORS = (
    ("spikeosc.robots.model", "ModelError"),
    ("spikeosc.nef.compiled", "CompiledFileError"),
    ("spikeosc.runtime.controller", "ControllerConfigError"),
    ("spikeosc.factor.errors", "FactorizationError"),
    ("spikeosc.control.drawing", "DrawingError"),
    ("spikeosc.experiments.report", "ReportError"),
    ("spikeosc.experiments.io", "OutputError"),
    ("spikeosc.interop.nengo", "NengoUnavailable"),
)


try:  # Typer >= 0.16 bundles its own click
    from typer._click.exceptions import ClickException
except ImportError:  # pragma: no cover - older Typer on the real click
    from click.exceptions import ClickException


def _user_error_types() -> tuple[type, ...]:
    types: list[type] = [UserError]
    for module, name in USER_ERRORS:
        try:
            types.append(getattr(importlib.import_module(module), name))
        except (ImportError, AttributeError):
            continue
    return tuple(types)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _register() -> None:
    for name in COMMAND_MODULES:
        importlib.import_module(name)


def _run(argv: list[str] | None) -> int:
    _register()
    user_errors = _user_error_types()
    try:
        rv = app(args=argv, prog_name="spikeosc", standalone_mode=False)
    except user_errors as exc:
        typer.echo(f"error: {_one_line(exc)}", err=True)
        return EXIT_BAD_INPUT
    except RunFailed as exc:
        typer.echo(f"error: {_one_line(exc)}", err=True)
        return EXIT_FAILED
    except typer.Exit as exc:  # normally returned by Typer, below; raised only outside invoke
        rv = exc.exit_code
    except typer.Abort:
        typer.echo("aborted", err=True)
        return EXIT_FAILED
    except ClickException as exc:  # usage errors: click's message on one line, with where to look
        if type(exc).__name__ == "NoArgsIsHelpError":  # `spikeosc` alone: the help is the answer
            exc.show()
            return int(exc.exit_code)
        ctx = getattr(exc, "ctx", None)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        typer.echo(f"error: {_one_line(exc.format_message())}{hint}", err=True)
        return int(exc.exit_code)
    except MemoryError:
        typer.echo("error: out of memory; use smaller settings (fewer neurons, a coarser mesh, fewer reaches)",
                   err=True)
        return EXIT_FAILED
    except OSError as exc:  # disk full, permissions, a vanished directory: the run could not finish
        where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
        typer.echo(f"error: {exc.strerror or _one_line(exc)}{where}", err=True)
        return EXIT_FAILED
    # Under standalone_mode=False Typer returns an explicit typer.Exit's code, 130 for Ctrl-C
    # (KeyboardInterrupt -> Exit(130) inside its main), or the command's return value.
    if rv is None:
        return EXIT_OK
    if isinstance(rv, bool) or not isinstance(rv, int):
        return EXIT_OK
    if rv == EXIT_INTERRUPTED:
        typer.echo("interrupted", err=True)
    return int(rv)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (the console script passes it to sys.exit).

    0 ok, 1 the run completed but failed, 2 bad input, 130 interrupted. Errors meant for the
    user are one line on stderr; an unexpected exception is one line too, with the traceback
    only when SPIKEOSC_TRACEBACK=1.
    """
    import os

    try:
        return _run(argv)
    except KeyboardInterrupt:  # outside Typer's invoke: while importing, or while cleaning up
        typer.echo("interrupted", err=True)
        return EXIT_INTERRUPTED
    except Exception as exc:
        if os.environ.get("SPIKEOSC_TRACEBACK"):
            raise
        typer.echo(f"error: internal error ({type(exc).__name__}: {_one_line(exc)}); "
                   f"rerun with SPIKEOSC_TRACEBACK=1 for the traceback", err=True)
        return EXIT_FAILED


if __name__ == "__main__":
    # Run as `python -m spikeosc.cli`, this file is the module __main__, while the command
    # modules register on `spikeosc.cli.app`: call that module's main, not this copy's.
    from spikeosc.cli import main as package_main

    sys.exit(package_main())
