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

DIST_NAME = "hybrid-actuator-workbench"
DEFAULT_STORE = "./workbench-data"

stderr = Console(stderr=True)
stdout = Console()

class _WorkbenchGroup(TyperGroup):
    """Turns domain errors into one line on stderr and exit code 1, under CliRunner too."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except Exception as exc:
            if not isinstance(exc, domain_errors()):
                raise
            stderr.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(getattr(exc, "exit_code", 1)) from None


app = typer.Typer(
    name="workbench",
    cls=_WorkbenchGroup,
    help="From PRBS experiments on the hybrid actuator to a validated robust QFT force controller.",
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
        ("workbench.pipelines.energy", ("EnergyTestError",)),
        ("workbench.design.pid", ("PidParamError",)),
        ("workbench.ident", ("IdentificationError", "IdentDataError")),
        ("workbench.design", ("SpecError", "DesignInfeasibleError", "DesignError")),
        ("workbench.pipelines.errors", ("PipelineError",)),
        ("workbench.pipelines.records", ("RecordError",)),
    ):
        mod = sys.modules.get(module)  # a module that was never imported cannot have raised
        if mod is None:
            continue
        classes.extend(getattr(mod, n) for n in names if hasattr(mod, n))
    return tuple(classes)


def main() -> None:
    """Console-script entry point."""
    app()


# Commands live in their own modules; importing them registers them on ``app``.
from workbench.pipelines import commands, store_commands  # noqa: E402,F401
