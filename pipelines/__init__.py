"""The pipeline layer: the only package that joins the libraries (``rig``, ``ident``, ``design``)
with the store (``datasets``).

Its sub-packages are its layers, each importing only those below it::

    cli/        the Typer command line: options, rendering, exit codes
    stages/     acquire, identify, design, validate, energy, run: store in, store out
    report/     the HTML report of a version and its lineage
    figures/    matplotlib figures of results
    analysis/   computations joining two libraries (validation metrics, the energy experiment)
    io/         recordings and external records to and from files
    config/     campaign and scenario TOML files

``errors`` holds the pipeline's own error type.
"""

#: The distribution name (for ``importlib.metadata``).
DIST_NAME = "hybrid-actuator-workbench"
