"""How results reach stdout: tables that never wrap when piped, strict JSON, one exit-code table.

* Tables: on a terminal a rich table as wide as the terminal (``COLUMNS`` honoured); when stdout is
  not a terminal (a pipe, a file, ``CliRunner``) plain tab-separated values with one header line,
  so that ``workbench ls | cut -f1`` works and hashes are never broken across lines.
* JSON: strict (RFC 8259): NaN and infinities become ``null``; numpy scalars become numbers
  (:mod:`workbench.pipelines.io.strict_json`, shared with the studio's API).
* Exit codes: :class:`ExitCode`, documented in ``workbench --help``.
"""

from __future__ import annotations

import enum
import sys
from collections.abc import Iterable, Sequence
from typing import Any

from workbench.pipelines.io.strict_json import dumps, plain

__all__ = ["ExitCode", "dumps", "emit_json", "emit_table", "is_terminal", "plain"]


class ExitCode(enum.IntEnum):
    """The exit codes of every ``workbench`` command."""

    OK = 0
    #: a user error: bad input, unknown id, a refusal (one line on stderr says what to do)
    USER_ERROR = 1
    #: a usage error: unknown option or command, missing argument (click's own)
    USAGE = 2
    #: the command ran and a spec failed (``design check``, a design that does not pass)
    SPEC_FAILED = 3
    #: a safety stop, or an experiment left incomplete (the data is kept)
    SAFETY_STOP = 4
    #: an internal error: a bug, reported with a hint to file it
    INTERNAL = 70


def emit_json(value: Any, *, sort_keys: bool = False) -> None:
    sys.stdout.write(dumps(value, sort_keys=sort_keys) + "\n")
    sys.stdout.flush()


def is_terminal() -> bool:
    isatty = getattr(sys.stdout, "isatty", None)
    return bool(isatty and isatty())


def _cell(value: Any) -> str:
    text = "-" if value is None else str(value)
    return text.replace("\t", " ").replace("\n", " ")


def blank_line() -> None:
    """An empty line on stdout: it separates two tables (piped, two tab-separated blocks)."""
    sys.stdout.write("\n")
    sys.stdout.flush()


def emit_table(columns: Sequence[str], rows: Iterable[Sequence[Any]], *, title: str = "",
               right: Iterable[str] = ()) -> None:
    """A table on stdout: rich on a terminal, TSV (header line first) otherwise."""
    rows = [list(r) for r in rows]
    if not is_terminal():
        if title:  # the title is context, not data: it goes where the logs go
            sys.stderr.write(title + "\n")
        out = sys.stdout
        out.write("\t".join(columns) + "\n")
        for r in rows:
            out.write("\t".join(_cell(v) for v in r) + "\n")
        out.flush()
        return
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    right = set(right)
    table = Table(title=title or None)
    for col in columns:
        table.add_column(col, justify="right" if col in right else "left", overflow="fold")
    for r in rows:
        table.add_row(*(escape(_cell(v)) for v in r))  # data, never rich markup
    Console().print(table)
