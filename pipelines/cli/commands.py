"""The stage commands of the CLI: acquire, identify, design, validate, run, report, energy, rig.

Each command parses its options, calls one stage function, prints ids (or ``--json``) on stdout
and exits non-zero with one line on stderr when something the user can fix went wrong.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import typer

from workbench.pipelines.cli.app import app, state, stderr
from workbench.pipelines.cli.output import ExitCode, emit_json, emit_table
from workbench.pipelines.cli.progress import progress_bar

rig_app = typer.Typer(help="Serve or inspect rigs.", no_args_is_help=True, rich_markup_mode="markdown")
app.add_typer(rig_app, name="rig")


def _print_results(results, as_json: bool) -> None:
    if as_json:
        emit_json([dataclasses.asdict(r) for r in results])
        return
    for r in results:
        tag = "cached" if r.cached else r.status
        extra = f"  ({r.reason})" if r.reason else ""
        label = f"  {r.label}" if r.label else ""
        typer.echo(f"{r.id}\t{r.stage}\t{tag}{label}{extra}")


def _exit_for(results) -> None:
    bad = [r for r in results if r.status != "complete"]
    if bad:
        for r in bad:
            stderr.print(f"[bold red]error:[/] {r.stage} {r.id} {r.status}: {r.reason}", highlight=False, soft_wrap=True)
        raise typer.Exit(int(ExitCode.SAFETY_STOP))


@app.command()
def acquire(
    ctx: typer.Context,
    campaign: Path = typer.Option(None, "--campaign", help="Campaign TOML (its acquire table is the plan)."),
    rig: str = typer.Option(None, "--rig", help="sim | tcp://HOST:PORT | replay:FILE.mcap (default sim)"),
    stiffness_n_per_m: list[float] = typer.Option(
        None, "--stiffness-n-per-m", "-k", help="Environment stiffness, N/m (repeatable) (default 30e3 50e3 75e3)."),
    preload_n: float = typer.Option(None, "--preload-n", help="Contact force at the start, N (default 5000)."),
    n_bits: int = typer.Option(None, "--prbs-bits", help="PRBS register length (default 8)."),
    amplitude: float = typer.Option(None, "--prbs-amplitude", help="PRBS bit magnitude, duty (default 0.5)."),
    bit_period_s: float = typer.Option(None, "--prbs-bit-period-s", help="PRBS bit period, s (default 0.3)."),
    n_periods: int = typer.Option(None, "--prbs-periods", help="PRBS periods (default 3)."),
    offset: float = typer.Option(None, "--prbs-offset", help="Operating-point duty (default 0.45)."),
    seed: int = typer.Option(None, "--seed", help="Noise seed (default 0)."),
    no_noise: bool = typer.Option(False, "--no-noise", help="Switch the load-cell noise off (simulation)."),
    rig_params: Path = typer.Option(None, "--rig-params", help="TOML of RigParams overrides (simulation)."),
    force: bool = typer.Option(False, "--force", help="Recompute even when the store has this experiment."),
    accept_mismatch: bool = typer.Option(
        False, "--accept-mismatch",
        help="Use a replay whose recorded stiffness, Ts, PRBS plan or rig parameters differ (named in the manifest)."),
    as_json: bool = typer.Option(False, "--json", help="Print the results as JSON."),
) -> None:
    """Run PRBS identification experiments, one store version per stiffness.

    The defaults reproduce the seed paper's experiments: 30, 50 and 75 kN/m, an 8-bit PRBS of
    +/-0.5 duty about 0.45 with a 0.3 s bit period and 3 periods, at a 5 kN preload.
    """
    from workbench.pipelines.config.campaign import load_campaign
    from workbench.pipelines.config.fields import check_fields
    from workbench.pipelines.stages.acquire import acquire as run_acquire

    plan = load_campaign(campaign).acquire
    prbs_changes: dict[str, Any] = {k: v for k, v in dict(
        n_bits=n_bits, amplitude=amplitude, bit_period_s=bit_period_s, n_periods=n_periods, offset=offset,
    ).items() if v is not None}
    changes: dict[str, Any] = {k: v for k, v in dict(rig=rig, preload_n=preload_n, seed=seed).items()
                               if v is not None}
    if stiffness_n_per_m:
        changes["stiffnesses_n_per_m"] = tuple(stiffness_n_per_m)
    if no_noise:
        changes["noise"] = False
    if rig_params is not None:
        changes["rig_params"] = str(rig_params)
    if prbs_changes:
        changes["prbs"] = dataclasses.replace(plan.prbs, **prbs_changes)
    plan = dataclasses.replace(plan, **changes)
    check_fields(plan)
    check_fields(plan.prbs, "prbs")
    st = state(ctx)
    results = run_acquire(st.store(), plan, force=force, accept_mismatch=accept_mismatch,
                          progress_factory=lambda d: progress_bar(d, enabled=st.verbosity >= 0))
    _print_results(results, as_json)
    _exit_for(results)


@app.command()
def identify(
    ctx: typer.Context,
    acquisitions: list[str] = typer.Argument(None, help="Acquisition version ids (prefixes, tags) to identify."),
    structure: str = typer.Option("P2", "--structure", help="Model structure: P1, P2, P2D, P2Z, P2U."),
    confidence: float = typer.Option(0.95, "--confidence", help="Confidence of the family envelope."),
    import_file: Path = typer.Option(
        None, "--import", help="Identify an external record: CSV, .dat, .mat, parquet or MCAP (a workbench "
                               "recording included)."),
    ts_s: float = typer.Option(None, "--ts-s", help="Sample period of the imported record, s (default: from "
                                                    "--time or the MCAP log times)."),
    input_col: str = typer.Option(None, "--input-col", "--input",
                                  help="Input: column (name or 0-based index), .mat variable, or MCAP channel "
                                       "(/rig/command/duty) or channel:field."),
    output_col: str = typer.Option(None, "--output-col", "--output",
                                   help="Output: column, variable, or MCAP channel or channel:field."),
    time_col: str = typer.Option(None, "--time", help="Time column of the imported record (s; ns/us/ms when its "
                                                      "name ends in _ns/_us/_ms or parquet says so)."),
    time_tolerance: float = typer.Option(
        0.01, "--time-tolerance", help="Largest deviation of a time step from the sample period, a fraction of it."),
    resample: bool = typer.Option(False, "--resample",
                                  help="Resample a non-uniform time base onto a uniform grid (else it is refused)."),
    estimate: str = typer.Option(None, "--estimate", help="Part to fit: START:STOP in samples (0:500) or seconds "
                                                          "(0s:20s); an end may be empty."),
    validate: str = typer.Option(None, "--validate", help="Part for compare and resid, same syntax (500:, 20s:); "
                                                          "default: the estimation part."),
    family_confidence: float = typer.Option(
        None, "--family-confidence", help="Make the imported P2 model a plant family at this confidence (an identify "
                                          "version that `design` takes)."),
    detrend: bool = typer.Option(True, "--detrend/--no-detrend", help="Remove the means first (imported records)."),
    force: bool = typer.Option(False, "--force", help="Recompute even when cached."),
    as_json: bool = typer.Option(False, "--json", help="Print the result (and the models) as JSON."),
) -> None:
    """Fit a process model with uncertainty to each experiment and build the plant family.

    Writes models.parquet, frf.parquet, family.json and the figures (measured against simulated
    force, and the frequency responses of all experiments with their models). With --import FILE:
    one record, split into --estimate and --validate parts, with compare and resid tables and
    figures; a family (and an identify version) only with --family-confidence.
    """
    from workbench.pipelines.config.campaign import IdentifyOptions
    from workbench.pipelines.config.fields import check_fields
    from workbench.pipelines.errors import PipelineError
    from workbench.pipelines.stages.identify import ImportOptions, identify_import
    from workbench.pipelines.stages.identify import identify as run_identify

    options = IdentifyOptions(structure=structure, confidence=confidence)
    check_fields(options, "identify")
    st = state(ctx)
    store = st.store()
    import_only = {"--ts-s": ts_s, "--input-col": input_col, "--output-col": output_col, "--time": time_col,
                   "--estimate": estimate, "--validate": validate, "--family-confidence": family_confidence,
                   "--resample": resample or None}
    if import_file is not None:
        if acquisitions:
            raise PipelineError("give either acquisition ids or --import FILE, not both")
        if input_col is None or output_col is None:
            raise PipelineError("--import needs --input-col and --output-col (--input/--output)")
        imp = ImportOptions(input_col=input_col, output_col=output_col, ts_s=ts_s, time_col=time_col,
                            time_tolerance=time_tolerance, resample=resample, estimate=estimate, validate=validate,
                            detrend=detrend, family_confidence=family_confidence)
        result = identify_import(store, import_file, imp, options=options, force=force)
    else:
        given = [k for k, v in import_only.items() if v is not None]
        if given:
            raise PipelineError(f"{', '.join(given)} only apply with --import FILE")
        if not acquisitions:
            raise PipelineError("give at least one acquisition id (see `workbench ls --stage acquire`)")
        result = run_identify(store, acquisitions, options, force=force,
                              progress_factory=lambda d: progress_bar(d, enabled=st.verbosity >= 0))
    _print_results([result], as_json)
    _exit_for([result])


class _DesignGroup(typer.core.TyperGroup):
    """``workbench design FAMILY`` runs a design; ``workbench design check ...`` verifies one."""

    def parse_args(self, ctx, args):
        if args and args[0] not in self.commands and args[0] not in ("--help", "-h"):
            args = ["new", *args]
        return super().parse_args(ctx, args)


design_app = typer.Typer(cls=_DesignGroup, no_args_is_help=True, rich_markup_mode="markdown",
                         help="QFT design from a plant family (`design FAMILY`), or `design check`.")
app.add_typer(design_app, name="design")


@design_app.command("new")
def design_new(
    ctx: typer.Context,
    family: str = typer.Argument(..., help="An identify version id (prefix, tag), 'paper', or a family file "
                                           "(a .toml with a plant expression in s, or a .csv of measured responses)."),
    spec: str = typer.Option("paper", "--spec", help="'paper' or a spec TOML file."),
    structure: str = typer.Option("paper", "--structure", help="Controller structure for loop shaping."),
    seed: int = typer.Option(0, "--seed", help="Seed of the loop-shaping search."),
    min_decay_rate: float | None = typer.Option(
        None, "--min-decay-rate", metavar="1/s",
        help="Closed-loop decay-rate intent of the loop shaping: the poles of the nominal plant's and the box "
             "corners' closed loops left of -this (default 4.95 / the spec's settling time; 0: none)."),
    force: bool = typer.Option(False, "--force", help="Recompute even when cached."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Design G and F for FAMILY: templates, bounds, loop shaping, prefilter, check, discretisation."""
    from workbench.pipelines.config.campaign import DesignOptions
    from workbench.pipelines.config.fields import check_fields
    from workbench.pipelines.stages.design import design as run_design

    st = state(ctx)
    options = DesignOptions(spec=spec, structure=structure, seed=seed, min_decay_rate_1_s=min_decay_rate)
    check_fields(options, "design")
    result = run_design(st.store(), family, options, force=force,
                        progress_factory=lambda d: progress_bar(d, enabled=st.verbosity >= 0))
    _print_results([result], as_json)
    _exit_for([result])


@design_app.command("check")
def design_check(
    ctx: typer.Context,
    family: str = typer.Option("paper", "--family", help="'paper', an identify version id, or a family file "
                                                         "(.toml plant expression or .csv of measured responses)."),
    controller: str = typer.Option("paper", "--controller",
                                   help="'paper', a design version id, or a controller TOML ([G] and optional [F]: "
                                        "num/den or zeros/poles/gain; ts_s for coefficients in z)."),
    spec: str = typer.Option("paper", "--spec", help="'paper' or a spec TOML file."),
    n_omega: int = typer.Option(600, "--n-omega", help="Frequency points of the dense grid (>= 500)."),
    as_json: bool = typer.Option(False, "--json", help="Print the full check report as JSON."),
) -> None:
    """Verify a controller over a family on a dense grid: every spec, stability, step envelope.

    Exit code 0 when every spec holds, 3 when the check ran and found violations.
    """
    from workbench.pipelines.stages.design import check_command

    report = check_command(state(ctx).store(), family=family, controller=controller, spec=spec,
                           n_omega=n_omega)
    if as_json:
        emit_json(report.to_dict())
    else:
        _render_check(report)
    if not report.passed:
        raise typer.Exit(int(ExitCode.SPEC_FAILED))


def _render_check(report) -> None:
    """The check as a table: one row per spec, its worst case over the family and where."""
    rows = []
    for row in report.rows:
        result = "pass" if row.passed else ("FAIL" if row.checked else "not checked")
        if row.omega_rad_s is not None:
            where = f"{row.omega_rad_s:.3g} rad/s"
        elif row.t_s is not None:
            where = f"t = {row.t_s:.3g} s"
        else:
            where = "-"
        plant = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.params.items())
        rows.append((row.spec, result, _number(row.value, ".4g"), _number(row.limit, ".4g"),
                     _number(row.margin, "+.4g"), row.unit, where, plant or "-"))
    emit_table(("spec", "result", "worst", "limit", "margin", "unit", "where", "plant"), rows,
               title=f"check over {report.n_plants} plants x {report.n_omega} frequencies: the worst case of "
                     "each spec", right=("worst", "limit", "margin"))
    typer.echo("passed" if report.passed else "FAILED: " + ", ".join(r.spec for r in report.failed()))


@app.command()
def validate(
    ctx: typer.Context,
    design_id: str = typer.Argument(..., help="A design version id (prefix, tag), or a controller TOML "
                                              "([G] and optional [F], continuous or with ts_s in z)."),
    spec: str = typer.Option(None, "--spec", help="With a controller TOML: 'paper' (default) or a spec TOML, "
                                                  "for the Tl/Tu step envelope and the settling time."),
    scenarios: str = typer.Option("paper", "--scenarios", help="'paper', 'short' or a scenarios TOML file."),
    baselines: str = typer.Option("paper,pid75,pid30", "--baselines",
                                  help="Comma-separated: paper (the published G, F), pid75, pid30; '' for none."),
    force: bool = typer.Option(False, "--force", help="Recompute even when cached."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Run the design's controller in closed loop on set-point ladders across stiffnesses, against PID.

    Writes validation.mcap (every run, every channel), metrics.parquet (one row per step) and the
    figures. Exits 2 when a run was stopped by the safety supervisor (the data is kept).
    """
    from workbench.pipelines.config.campaign import ValidateOptions
    from workbench.pipelines.stages.validate import validate as run_validate

    names = tuple(b.strip() for b in baselines.split(",") if b.strip())
    st = state(ctx)
    result = run_validate(st.store(), design_id, ValidateOptions(scenarios=scenarios, baselines=names),
                          force=force, progress_factory=lambda d: progress_bar(d, enabled=st.verbosity >= 0),
                          spec_ref=spec)
    _print_results([result], as_json)
    _exit_for([result])


@app.command()
def run(
    ctx: typer.Context,
    campaign: str = typer.Argument(None, help="Campaign TOML, or a built-in name: paper (default), short."),
    force: list[str] = typer.Option(None, "--force", help="Recompute this stage on purpose (repeatable)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Run the whole campaign: acquire, identify, design, validate, report.

    Every stage whose inputs, parameters and code are unchanged is a cache hit.
    """
    import time

    from workbench.pipelines.config.campaign import load_campaign
    from workbench.pipelines.stages.run import run_campaign

    t0 = time.perf_counter()
    st = state(ctx)
    summary = run_campaign(st.store(), load_campaign(campaign), force=tuple(force or ()),
                           progress_factory=lambda d: progress_bar(d, enabled=st.verbosity >= 0))
    wall = time.perf_counter() - t0
    if as_json:
        emit_json({
            "campaign": summary.campaign, "wall_time_s": wall, "computed": summary.n_computed,
            "results": [dataclasses.asdict(r) for r in summary.results], "timings_s": summary.timings_s,
            "summary": summary.summary_rows, "report": str(summary.report_path)})
        return
    emit_table(("stage", "version", "status", "label"),
               [(r.stage, r.id, "cached" if r.cached else r.status, r.label) for r in summary.results],
               title=f"campaign {summary.campaign}: {summary.n_computed} computed, "
                     f"{len(summary.results) - summary.n_computed} cached, {wall:.1f} s")
    emit_table(("scenario", "controller", "steps", "passed", "limited", "worst overshoot %", "worst sse %"),
               [(row["scenario"], row["controller"], row["steps"], row["passed"], row["limited"],
                 _number(row["worst_overshoot_pct"], ".1f"), _number(row["worst_sse_pct"], ".2f"))
                for row in summary.summary_rows],
               title="validation: steps that passed (limited steps are flagged, not counted)",
               right=("steps", "passed", "limited", "worst overshoot %", "worst sse %"))
    typer.echo(f"report: {summary.report_path}")


def _number(value, spec: str) -> str:
    """``value`` formatted, or "-" when it is missing (None from JSON, NaN from a table)."""
    if value is None or value != value:
        return "-"
    return format(value, spec)


@app.command()
def report(
    ctx: typer.Context,
    version: str = typer.Argument(..., help="Any version id (prefix, tag): the report covers its lineage."),
    out: Path = typer.Option(None, "--out", help="Folder to export the HTML into (default STORE/reports)."),
    force: bool = typer.Option(False, "--force", help="Rebuild even when cached."),
    as_json: bool = typer.Option(False, "--json", help="Print the report version and the HTML path as JSON."),
) -> None:
    """Write one self-contained HTML report (figures embedded) of a version and its whole lineage."""
    from workbench.pipelines.stages.report import build_report

    st = state(ctx)
    store = st.store(create=False)
    result, path = build_report(store, version, force=force, out_dir=out,
                                progress_factory=lambda d: progress_bar(d, enabled=st.verbosity >= 0))
    if as_json:
        emit_json({**dataclasses.asdict(result), "of": store.resolve(version), "path": str(path)})
        return
    typer.echo(f"{result.id}\t{path}")


def sim_rig_factory(params_file: Path | None, *, default_noise: bool = True):
    """A factory of simulated rigs for ``serve``: the client's setup may set stiffness, seed, noise."""
    from workbench.rig import RigParams, SimulatedRig
    from workbench.rig.net import SetupRefused

    base = RigParams() if params_file is None else RigParams.from_toml(params_file)
    allowed = {"stiffness_n_per_m", "seed", "noise"}

    def factory(setup: dict):
        unknown = set(setup) - allowed
        if unknown:
            raise SetupRefused(f"unknown setup key(s) {sorted(unknown)}; this rig accepts {sorted(allowed)}")
        params = base
        if "stiffness_n_per_m" in setup:
            params = dataclasses.replace(base, stiffness_n_per_m=float(setup["stiffness_n_per_m"]))
        return SimulatedRig(params, seed=int(setup.get("seed", 0)), noise=bool(setup.get("noise", default_noise)))

    return factory


@rig_app.command("serve")
def rig_serve(
    host: str = typer.Option("127.0.0.1", "--host", help="Address to bind (loopback; others need --allow-remote)."),
    port: int = typer.Option(7600, "--port", min=0, max=65535,
                             help="TCP port, 0-65535 (0 picks a free one and prints it)."),
    pace: str = typer.Option("lockstep", "--pace", help="lockstep (as fast as the client) or realtime (1/Ts)."),
    rig_params: Path = typer.Option(None, "--rig-params", help="TOML of RigParams overrides."),
    max_connections: int = typer.Option(None, "--max-connections", help="Stop after this many connections."),
    allow_remote: bool = typer.Option(False, "--allow-remote",
                                      help="Allow a non-loopback --host (needs a token: --token-file or "
                                           "WORKBENCH_RIG_TOKEN)."),
    token_file: Path = typer.Option(None, "--token-file", help="File holding the shared secret (HMAC challenge)."),
    watchdog_s: float = typer.Option(0.05, "--watchdog-s", help="Realtime: safe state after this long without a command, s."),
    idle_timeout_s: float = typer.Option(30.0, "--idle-timeout-s", help="Lockstep: safe state and drop after this long idle, s."),
    handshake_timeout_s: float = typer.Option(2.0, "--handshake-timeout-s", help="Longest handshake, s."),
    stop_ramp_per_s: float = typer.Option(10.0, "--stop-ramp-per-s", help="Duty ramp rate of a safety stop, 1/s."),
    stroke_margin_m: float = typer.Option(0.01, "--stroke-margin-m", help="Stroke limit inside each end stop, m."),
    record: Path = typer.Option(None, "--record", help="Write what the rig side saw and did to this MCAP file."),
) -> None:
    """Serve the simulated rig over TCP with the network-rig protocol (rig/PROTOCOL.md).

    The rig side runs its own safety supervisor (limits from the rig parameters; a client can
    only tighten them), a watchdog and a duty ramp to 0 on every stop. Clients (`workbench acquire
    --rig tcp://HOST:PORT`, `workbench.rig.net.NetworkRig`) may set the stiffness, seed and noise
    in their setup. Stop with Ctrl-C.
    """
    import contextlib
    import math
    import threading

    from workbench.pipelines.errors import PipelineError
    from workbench.rig import RigParams
    from workbench.rig.base import RigParamError
    from workbench.rig.net import (
        RigServer,
        ServerConfig,
        format_url,
        is_loopback,
        load_token,
        rig_side_limits,
    )

    params = RigParams() if rig_params is None else RigParams.from_toml(rig_params)
    try:
        token = load_token(token_file)
        if not is_loopback(host) and not allow_remote:
            raise PipelineError(f"--host {host} is not a loopback address: serving a rig to the network needs "
                                "--allow-remote and a shared token (--token-file or WORKBENCH_RIG_TOKEN)")
        config = ServerConfig(pace=pace, limits=rig_side_limits(params, stroke_margin_m=stroke_margin_m),
                              watchdog_s=watchdog_s, idle_timeout_s=idle_timeout_s,
                              handshake_timeout_s=handshake_timeout_s, stop_ramp_per_s=stop_ramp_per_s, token=token)
    except RigParamError as exc:
        raise PipelineError(str(exc)) from None
    with contextlib.ExitStack() as stack:
        recorder = None
        if record is not None:
            from workbench.datasets import McapRecorder

            mc = stack.enter_context(McapRecorder(record, session={"stage": "rig_serve", "pace": pace,
                                                                   "rig_params": params.digest()}))
            lock = threading.Lock()

            def recorder(topic: str, t_ns: int, message) -> None:
                clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in message.items()}
                with lock:
                    mc.write(topic, t_ns, clean)
        try:
            server = RigServer(sim_rig_factory(rig_params), host, port, config=config, allow_remote=allow_remote,
                               recorder=recorder)
        except RigParamError as exc:
            raise PipelineError(str(exc)) from None

        def ready(h: str, p: int) -> None:
            url = format_url(h, p)
            typer.echo(url)
            auth = ", token required" if token is not None else ""
            stderr.print(f"serving the simulated rig on {url} ({pace}{auth}); Ctrl-C stops", highlight=False)

        try:
            server.serve_forever(max_connections=max_connections, ready_callback=ready)
        except KeyboardInterrupt:
            stderr.print("stopped")


@app.command()
def energy(
    ctx: typer.Context,
    tests: str = typer.Option("step,sine,saw", "--tests", help="Comma-separated tests: step, sine, saw."),
    noise: bool = typer.Option(False, "--noise/--no-noise", help="2 N rms load-cell noise on or off."),
    derivative_filter_s: float = typer.Option(None, "--derivative-filter-s",
                                              help="Derivative filter time constant, s (none: raw difference)."),
    seed: int = typer.Option(0, "--seed", help="Noise seed."),
    force: bool = typer.Option(False, "--force", help="Recompute even when cached."),
    as_json: bool = typer.Option(False, "--json", help="Print the energy table as JSON."),
) -> None:
    """Energy of the hybrid actuator against a valve-controlled system (paper section 3, k = 10 kN/m).

    Prints the saving of each test under both accountings of the valve system (fixed pump, on
    demand) next to the paper's 60.71 / 55.72 / 43.01 %.
    """
    from workbench.pipelines.stages.energy import energy as run_energy

    names = tuple(t.strip() for t in tests.split(",") if t.strip())
    st = state(ctx)
    store = st.store()
    result = run_energy(store, tests=names, noise=noise, derivative_filter_s=derivative_filter_s, seed=seed,
                        force=force, progress_factory=lambda d: progress_bar(d, enabled=st.verbosity >= 0))
    df = store.load(result.id).tables["energy"]
    if as_json:
        emit_json(df.to_dict(orient="records"))
        return
    emit_table(("test", "hybrid J", "valve fixed-pump J", "valve on-demand J", "saving vs fixed %",
                "saving vs on-demand %", "paper %"),
               [(r["test"], f"{r['hybrid_no_regen_j']:.0f}", f"{r['valve_fixed_pump_j']:.0f}",
                 f"{r['valve_on_demand_j']:.0f}", f"{r['saving_hybrid_no_regen_vs_valve_fixed_pump_percent']:.1f}",
                 f"{r['saving_hybrid_no_regen_vs_valve_on_demand_percent']:.1f}", f"{r['paper_saving_percent']:.2f}")
                for _, r in df.iterrows()],
               title=f"energy {result.id} ({'cached' if result.cached else 'computed'}; noise "
                     f"{'on' if noise else 'off'}, derivative filter {derivative_filter_s or 'off'})",
               right=("hybrid J", "valve fixed-pump J", "valve on-demand J", "saving vs fixed %",
                      "saving vs on-demand %", "paper %"))
    typer.echo(f"{result.id}\t{result.stage}\t{'cached' if result.cached else result.status}")


@app.command()
def studio(
    ctx: typer.Context,
    host: str = typer.Option("127.0.0.1", "--host", help="Address to bind (loopback; others need --allow-remote)."),
    port: int = typer.Option(8765, "--port", min=0, max=65535, help="TCP port (0 picks a free one)."),
    no_browser: bool = typer.Option(False, "--no-browser", help="Do not open a browser; only print the URL."),
    allow_remote: bool = typer.Option(False, "--allow-remote", help="Allow a non-loopback --host."),
    family: str = typer.Option("paper", "--family", help="The family the shaping view opens: 'paper', an identify "
                               "version id, or a family file (.toml plant expression or .csv of measured responses)."),
    spec: str = typer.Option("paper", "--spec", help="The spec it opens: 'paper' or a spec TOML file."),
    controller: str = typer.Option("paper", "--controller", help="The starting G and F: 'paper', a design version "
                                   "id, or a controller TOML ([G] and optional [F], as `design check` takes it)."),
) -> None:
    """The QFT studio in the browser: shape G on the Nichols chart among the bounds, check, save; browse the store.

    Prints the URL with a random token (every request without it gets 401). Stop with Ctrl-C.
    The shaping view opens --family, --spec and --controller (the inputs of `design check`).
    """
    from workbench.pipelines.studio.server import serve

    st = state(ctx)

    def ready(url: str) -> None:
        typer.echo(url)
        stderr.print(f"the studio serves the store {st.store_root} on {url.split('?')[0]}; Ctrl-C stops",
                     highlight=False)
        if not no_browser:
            import webbrowser

            webbrowser.open(url)

    try:
        serve(st.store_root, host=host, port=port, allow_remote=allow_remote, ready=ready, family=family, spec=spec,
              controller=controller)
    except KeyboardInterrupt:
        stderr.print("stopped")
