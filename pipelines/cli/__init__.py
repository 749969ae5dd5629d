"""The command line: the Typer application and its commands (the only layer with a console and exit codes).

``app`` defines the global options and turns domain errors into one line on stderr;
``commands`` holds the pipeline commands (acquire, identify, design, validate, run, report, energy,
rig serve), ``store_commands`` the store's (ls, show, lineage, verify, gc, tag), ``progress`` the
rich progress bars handed to the stages as plain callbacks.
"""

from workbench.pipelines.cli.app import app, main

__all__ = ["app", "main"]
