"""``workbench sweep``: Monte-Carlo validation sweeps on Dask distributed."""

from __future__ import annotations

from pathlib import Path

import typer

from workbench.pipelines.cli.app import app, state, stderr
from workbench.pipelines.cli.output import ExitCode, emit_json, emit_table
from workbench.pipelines.cli.progress import progress_bar


@app.command("sweep")
def sweep_command(
    ctx: typer.Context,
    definition: str = typer.Argument(..., help="A sweep TOML file, or the built-in 'paper'."),
    samples: int = typer.Option(None, "--samples", min=1, help="Number of samples (overrides the file's)."),
    scheduler: str = typer.Option(None, "--scheduler",
                                  help="tcp://HOST:PORT of a running Dask scheduler (default: a local cluster)."),
    workers: int = typer.Option(None, "--workers", min=1,
                                help="Worker processes of the local cluster (default one per core)."),
    chunk: int = typer.Option(None, "--chunk", min=1, help="Samples per Dask task (default 25)."),
    force: bool = typer.Option(False, "--force", help="Recompute even when cached."),
    as_json: bool = typer.Option(False, "--json", help="Print the version id and the statistics as JSON."),
) -> None:
    """Run controllers x scenarios over a sample of rig physics; one `sweep` version with every run.

    Prints the version id and, per controller and scenario, the fraction of runs that met every
    spec with its 95 % Wilson interval. A killed sweep, run again, recomputes only the chunks that
    did not finish. Ctrl-C cancels the cluster's work (finished chunks are kept).
    """
    from workbench.pipelines.config.sweep import load_sweep
    from workbench.pipelines.stages.sweep import DEFAULT_CHUNK, ClusterOptions
    from workbench.pipelines.stages.sweep import sweep as run_sweep

    sweep_def = load_sweep(Path(definition) if definition != "paper" else definition).with_samples(samples)
    options = ClusterOptions(scheduler=scheduler, n_workers=workers, chunk_size=chunk or DEFAULT_CHUNK)
    st = state(ctx)
    store = st.store()
    try:
        result = run_sweep(store, sweep_def, options,
                           force=force, progress_factory=lambda d: progress_bar(d, enabled=st.verbosity >= 0))
    except KeyboardInterrupt:
        stderr.print("[bold red]interrupted:[/] the sweep was cancelled; finished chunks are kept and a new run "
                     "computes only the rest", highlight=False)
        raise typer.Exit(130) from None
    version = store.load(result.id)
    rates = version.tables["pass_rates"]
    if as_json:
        emit_json({"id": result.id, "cached": result.cached, "status": result.status,
                   "pass_rates": rates.to_dict(orient="records")})
    else:
        typer.echo(f"{result.id}\tsweep\t{'cached' if result.cached else result.status}")
        overall = rates[rates["spec"] == "all"]
        emit_table(("controller", "scenario", "runs", "passed", "pass_rate", "95% CI"),
                   [(r.controller, r.scenario, r.runs, r.passed, f"{r.pass_rate:.3f}",
                     f"[{r.ci_low:.3f}, {r.ci_high:.3f}]") for r in overall.itertuples()],
                   title=f"sweep {sweep_def.name}: runs meeting every spec", right=("runs", "passed", "pass_rate"))
    if result.status != "complete":
        raise typer.Exit(int(ExitCode.SAFETY_STOP))
