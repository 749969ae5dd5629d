"""The ``workbench`` command line: parse options, call one stage, render, exit code.

Results (version ids, tables, ``--json``) go to stdout; logs and progress bars go to stderr.
Domain errors from the libraries are printed as one line on stderr with exit code 1; any other
exception keeps its traceback (it is a bug).
"""

from __future__ import annotations

import logging
import os
import sys

# The fits and simulations here work on small matrices; on a 2-core machine multi-threaded BLAS
# only fights over the cores (a P2 fit of 23 000 samples: 0.25 s single-threaded, 1.1 s default).
# Set before numpy is first imported; an explicit setting in the environment wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from dataclasses import dataclass
from importlib.metadata import version as _dist_version
from pathlib import Path

import typer
from rich.console import Console
from rich.logging import RichHandler
from rich.markup import escape
from typer.core import TyperGroup

from workbench.pipelines import DIST_NAME

DEFAULT_STORE = "./workbench-data"

stderr = Console(stderr=True)
stdout = Console(soft_wrap=True)  # results never wrap: a long id or path stays on its line

class _WorkbenchGroup(TyperGroup):
    """One exit-code table for every command (:class:`~workbench.pipelines.cli.output.ExitCode`).

    Domain errors (the user's problem) are one line on stderr and exit 1 — or 4 for a safety stop;
    an unexpected exception is a bug: its traceback goes to stderr with a hint to report it, exit 70.
    Usage errors keep click's exit 2.
    """

    def invoke(self, ctx):
        from workbench.pipelines.cli.output import ExitCode

        try:
            return super().invoke(ctx)
        except (typer.Exit, typer.Abort, KeyboardInterrupt):
            raise
        except Exception as exc:
            if callable(getattr(exc, "show", None)) and hasattr(exc, "exit_code"):
                raise  # click's own usage errors (typer vendors click: match by interface)
            if isinstance(exc, domain_errors()):
                stderr.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
                safety = type(exc).__name__ == "SafetyAbort"
                code = ExitCode.SAFETY_STOP if safety else getattr(exc, "exit_code", ExitCode.USER_ERROR)
                raise typer.Exit(int(code)) from None
            if os.environ.get("WORKBENCH_RAISE"):  # tests and debuggers want the exception itself
                raise
            import traceback

            traceback.print_exc(file=sys.stderr)
            stderr.print(f"[bold red]internal error:[/] {escape(type(exc).__name__)}: {escape(str(exc))}\n"
                         "This is a bug in workbench: please report it with the traceback above and the "
                         "command you ran.", highlight=False, soft_wrap=True)
            raise typer.Exit(int(ExitCode.INTERNAL)) from None


app = typer.Typer(
    name="workbench",
    cls=_WorkbenchGroup,
    help="From PRBS experiments on the hybrid actuator to a validated robust QFT force controller.",
    epilog="Exit codes: 0 ok; 1 user error (one line says what to do); 2 usage error; 3 a spec failed; "
           "4 a safety stop or an incomplete experiment (the data is kept); 70 an internal error (a bug: "
           "please report it).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
)


@dataclass
class AppState:
    """What the global options decide, handed to every command through ``ctx.obj``."""

    store_root: Path
    verbosity: int = 0

    def store(self, create: bool = True):
        """The store at ``store_root``; ``create=False`` (commands that only read) refuses a path
        that holds no store (one line, exit 1) instead of creating one."""
        from workbench.datasets import Store
        from workbench.pipelines.stages import STAGE_PREFIXES

        return Store(self.store_root, create=create, stage_prefixes=STAGE_PREFIXES)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"workbench {_dist_version(DIST_NAME)}")
        raise typer.Exit()


@app.callback()
def _global_options(
    ctx: typer.Context,
    store: Path = typer.Option(
        None, "--store", envvar="WORKBENCH_STORE", help=f"Store folder (default {DEFAULT_STORE})."
    ),
    verbose: int = typer.Option(0, "--verbose", "-v", count=True, help="More log output (repeatable)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Only errors on stderr."),
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    logging.basicConfig(
        level=level, format="%(message)s", handlers=[RichHandler(console=stderr, show_path=False)], force=True
    )
    root = Path(store) if store is not None else Path(os.environ.get("WORKBENCH_STORE", DEFAULT_STORE))
    ctx.obj = AppState(store_root=root, verbosity=-1 if quiet else verbose)


def state(ctx: typer.Context) -> AppState:
    return ctx.ensure_object(AppState) if ctx.obj is None else ctx.obj


def domain_errors() -> tuple[type[BaseException], ...]:
    """Exception classes that are the user's problem, not a bug: one line, exit 1."""
    classes: list[type[BaseException]] = []
    for module, names in (
        ("workbench.datasets", ("StoreError",)),
        ("workbench.rig", ("RigError", "RigParamError", "SafetyAbort", "SignalError")),
        ("workbench.pipelines.analysis.energy", ("EnergyTestError",)),
        ("workbench.design.pid", ("PidParamError",)),
        ("workbench.ident", ("IdentificationError", "IdentDataError")),
        ("workbench.design", ("SpecError", "DesignInfeasibleError", "DesignError")),
        ("workbench.pipelines.errors", ("PipelineError",)),
        ("workbench.pipelines.io.records", ("RecordError",)),
    ):
        mod = sys.modules.get(module)  # a module that was never imported cannot have raised
        if mod is None:
            continue
        classes.extend(getattr(mod, n) for n in names if hasattr(mod, n))
    return tuple(classes)


def _results_only_on_stdout() -> None:
    """Point file descriptor 1 at stderr and give Python's ``sys.stdout`` a private copy of the
    real stdout: what native code prints (LAPACK's ``** On entry to ...``, numba or OpenMP
    warnings) then lands on stderr, and stdout carries only the results this CLI prints."""
    try:
        sys.stdout.flush()
        results_fd = os.dup(1)
        os.dup2(2, 1)
    except OSError:  # no usable descriptors (an embedding host): leave them as they are
        return
    sys.stdout = os.fdopen(results_fd, "w", buffering=1, encoding=sys.stdout.encoding or "utf-8",
                           errors="backslashreplace", closefd=True)


def main() -> None:
    """Console-script entry point."""
    _results_only_on_stdout()
    app()


# Commands live in their own modules; importing them registers them on ``app``.
from workbench.pipelines.cli import commands, export_commands, store_commands, sweep_command  # noqa: E402,F401
