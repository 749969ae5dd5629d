"""The validate stage: the designed controller in closed loop on the simulated rig, against PID.

For each scenario (a set-point ladder or small steps at one stiffness) and each controller (the
design version's QFT controller ``qft``, the paper's published G and F ``paper``, the paper's PID
baselines ``pid75`` and ``pid30``) the stage runs the closed loop behind the safety supervisor,
records every channel into ``validation.mcap`` (topics prefixed ``/<scenario>/<controller>``),
computes per-step metrics into ``metrics.parquet`` and draws the figures. A safety stop ends that
run, keeps its data, marks the version ``aborted`` and the CLI exits non-zero with the reason.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import time
from typing import TYPE_CHECKING

from workbench.pipelines.config.campaign import ValidateOptions
from workbench.pipelines.config.scenarios import Scenario, load_scenarios
from workbench.pipelines.errors import PipelineError
from workbench.pipelines.figures.png import Drawing, render_all
from workbench.pipelines.stages.acquire import load_rig_params, safety_limits
from workbench.pipelines.stages.engine import (
    Artefacts,
    Stage,
    StageResult,
    StepFn,
    execute,
    no_progress,
    steps,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    import pandas as pd

    from workbench.datasets import Store
    from workbench.rig.base import Controller, Recording

log = logging.getLogger(__name__)

STAGE = "validate"
BASELINES = ("paper", "pid75", "pid30")
#: The paper's PIDs run with a first-order derivative filter (the paper does not give one; the raw
#: difference turns the 2 N load-cell noise into PWM chatter) and conditional integration
#: (back-calculation parks their slow integrators at -Kp e during a saturated transit, after which
#: the force stays short for seconds; see rig/ENERGY.md).
PID_DERIVATIVE_FILTER_S = 0.02


def controller_factories(design_version, baselines: tuple[str, ...], ts_s: float,
                         duty_limits: tuple[float, float]) -> dict:
    """name -> zero-argument factory of a fresh controller (each run starts from clean states)."""
    from workbench.design.pid import PidController

    unknown = set(baselines) - set(BASELINES)
    if unknown:
        raise PipelineError(f"unknown baseline(s) {sorted(unknown)}; valid: {', '.join(BASELINES)}")
    out: dict[str, Callable[[], Controller]] = {}
    if design_version is not None:
        spec = design_version.json["controller"]
        out["qft"] = lambda: controller_from_dict(spec, duty_limits=duty_limits)
    for name in baselines:
        if name == "paper":
            out["paper"] = lambda: paper_controller(ts_s, duty_limits=duty_limits)
        else:
            out[name] = functools.partial(PidController.from_paper, name, ts_s, duty_limits=duty_limits,
                                          derivative_filter_s=PID_DERIVATIVE_FILTER_S, anti_windup="clamp")
    return out


def _envelope_models(design_version):
    """Tl and Tu of the design's spec (the paper's when the design used the paper spec)."""
    from workbench.design import Spec

    spec = Spec.from_dict(design_version.json["spec"])
    if spec.tracking is None:
        return None, None
    return spec.tracking.tl(), spec.tracking.tu()


def controller_from_dict(d: dict, *, duty_limits: tuple[float, float]):
    """The QFT controller of a ``controller.json`` (its discrete G and F) with anti-windup."""
    from workbench.design import QftController, filter_from_dict

    g = filter_from_dict(d["G"]["discrete"])
    f = filter_from_dict(d["F"]["discrete"]) if "F" in d else None
    return QftController(g, f, duty_limits=duty_limits, anti_windup=True)


def paper_controller(ts_s: float, *, duty_limits: tuple[float, float]):
    """The published G (Eq. 8) and F (Eq. 9), acting on newtons, Tustin at ``ts_s``."""
    from workbench.design import QftController
    from workbench.design import discretise_filter as discretise
    from workbench.design.paper import paper_f, paper_g

    return QftController(discretise(paper_g(), ts_s), discretise(paper_f(), ts_s), duty_limits=duty_limits)


#: The force limit of a validation run: this much above the largest set-point (the specimen's limit).
FORCE_LIMIT_FACTOR = 1.25
FORCE_LIMIT_MARGIN_N = 500.0


def scenario_limits(sc: Scenario, params) -> dict[str, float]:
    """The rig's hardware limits, with the force limited to 1.25 x the largest set-point + 500 N."""
    limits = safety_limits(params)
    top = max(max(sc.levels_n), sc.preload_n)
    limits["force_max_n"] = min(limits["force_max_n"], FORCE_LIMIT_FACTOR * top + FORCE_LIMIT_MARGIN_N)
    return limits


def min_transit_time_s(params, r_from_n: float, r_to_n: float, max_time_s: float) -> float:
    """The shortest time in which the rig can move the contact force from ``r_from_n`` to ``r_to_n``:
    full duty (towards the target) from rest at ``r_from_n``, noise off. ``inf`` if it cannot
    within ``max_time_s`` (the physical slew limit that a step is judged against)."""
    import numpy as np

    from workbench.rig import SimulatedRig

    rig = SimulatedRig(params, noise=False)
    rig.start(r_from_n)
    duty = params.duty_max if r_to_n > r_from_n else params.duty_min
    n = int(np.ceil(max_time_s / params.ts_s))
    rec = rig.run_open_loop(np.full(n, duty))
    f = np.asarray(rec["force_n"])
    reached = np.nonzero(f >= r_to_n)[0] if r_to_n > r_from_n else np.nonzero(f <= r_to_n)[0]
    return float(reached[0] * params.ts_s) if len(reached) else float("inf")


def _settling_time(design_version) -> float:
    from workbench.design import Spec
    from workbench.pipelines.analysis.metrics import DEFAULT_SETTLE_S

    spec = Spec.from_dict(design_version.json["spec"])
    st = getattr(spec.tracking, "settling_time_s", None) if spec.tracking is not None else None
    return float(st) if st else DEFAULT_SETTLE_S


def scenarios_params(scenarios: tuple[Scenario, ...]) -> list[dict]:
    return [dataclasses.asdict(s) for s in scenarios]


STAGE_DEF = Stage(STAGE, __name__)


def validate(store: Store, design_ref: str, options: ValidateOptions, *, force: bool = False,
             progress_factory=None, spec_ref: str | None = None, before_compute=None) -> StageResult:
    """Run every scenario with every controller; one store version with the recordings and metrics.

    ``design_ref``: a design version, or a controller TOML (:mod:`workbench.pipelines.config.controller`;
    its discrete coefficients run as given, a continuous one is discretised by Tustin at the rig's
    sample period). For a controller file ``spec_ref`` ('paper', the default, or a spec TOML) gives
    the Tl/Tu envelope and the settling time the steps are judged against; a design version
    carries its own spec. ``before_compute()``, if given, is called when the validation is
    computed (not on a cache hit), before it starts (as for :func:`~workbench.pipelines.stages.design.design`)."""
    from workbench.pipelines.config.controller import controller_file_key, is_controller_file

    from_file = is_controller_file(design_ref)
    inputs: list[str]
    if from_file:
        from workbench.pipelines.stages.design import spec_key

        spec_ref = spec_ref or "paper"
        design_id, inputs = design_ref, []
        extra = {**controller_file_key(design_ref), **spec_key(spec_ref)}
    else:
        if spec_ref is not None:
            raise PipelineError("--spec goes with a controller TOML; a design version carries its own spec")
        design_id = store.resolve(design_ref)
        info = store.show(design_id)
        if info["stage"] != "design" or "controller.json" not in {a["name"] for a in info["artefacts"]}:
            raise PipelineError(f"{design_id} is a {info['stage']} version; validate takes a design version "
                                "(one with a controller.json) or a controller TOML")
        inputs, extra = [design_id], {}
    scenarios = load_scenarios(options.scenarios)
    base_params = load_rig_params("")
    params = {"scenarios": scenarios_params(scenarios), "baselines": list(options.baselines),
              "rig_params": base_params.digest(), **extra}

    def compute(step: StepFn) -> Artefacts:
        if before_compute is not None:
            before_compute()
        source = _FileDesign(design_ref, spec_ref or "paper", base_params.ts_s) if from_file else None
        return _compute(store, design_id, scenarios, options, base_params, params, progress_factory, step,
                        source=source)

    # each scenario (its controllers run together) has its own progress line; then one line per step: the
    # metrics, the figures and the recording written
    with steps(progress_factory, "validate") as step:
        return execute(store, STAGE_DEF, params, inputs, lambda: compute(step), force=force)


class _FileDesign:
    """What validate reads of a design version (``json["controller"]``, ``json["spec"]``), for a
    controller file and a spec."""

    def __init__(self, path: str, spec_ref: str, ts_s: float) -> None:
        from workbench.pipelines.config.controller import load_controller
        from workbench.pipelines.stages.design import load_spec

        self.id = path
        self.json = {"controller": load_controller(path).controller_json(ts_s),
                     "spec": load_spec(spec_ref).to_dict()}


def _scenario_runs(sc: Scenario, rig_params, r, factories, progress_factory):
    """(controller name, Recording, wall-clock start in ns, rig id) of each controller on scenario
    ``sc``, all of them at once in the compiled batch kernel (numba threads over the runs; each
    Recording equals its own ``run_closed_loop``: every controller of the stage exports its
    state-space realisation). The start time gives the MCAP its absolute log times."""
    from workbench.rig import SimulatedRig
    from workbench.rig.closed_loop import LoopCase, run_closed_loop_batch

    limits = scenario_limits(sc, rig_params)
    controllers = {name: make() for name, make in factories.items()}
    rig_id = SimulatedRig(rig_params, seed=sc.seed, noise=sc.noise).rig_id
    start_ns = time.time_ns()
    with (progress_factory or no_progress)(f"validate {sc.name} ({', '.join(controllers)})") as cb:
        recs = run_closed_loop_batch([LoopCase(rig_params, c, r, sc.preload_n, seed=sc.seed, noise=sc.noise,
                                               limits=limits) for c in controllers.values()])
        if cb is not None:
            cb(len(r), len(r))
    return [(name, rec, start_ns, rig_id) for name, rec in zip(controllers, recs, strict=True)]


def _compute(store: Store, design_id, scenarios, options: ValidateOptions, base_params, params,
             progress_factory, step: StepFn, source=None) -> Artefacts:
    import pandas as pd

    from workbench.pipelines.analysis.metrics import Limits, step_rows
    from workbench.pipelines.io.rigio import write_recording
    design_version = store.load(design_id) if source is None else source
    ts_s = base_params.ts_s
    limits = Limits(duty_min=base_params.duty_min, duty_max=base_params.duty_max,
                    relief_pressure_pa=base_params.relief_pressure_pa, stroke_m=base_params.stroke_m)
    tl, tu = _envelope_models(design_version)
    settle_s = _settling_time(design_version)
    factories = controller_factories(design_version, tuple(options.baselines), ts_s,
                                     (base_params.duty_min, base_params.duty_max))
    rows: list[dict] = []
    runs: dict[str, dict] = {}
    events: list[dict] = []
    aborted: list[str] = []
    recorded: list[tuple[str, Recording, int, str]] = []
    judged: list[tuple[Recording, list, list[float], dict, Scenario]] = []
    n_total = len(scenarios) * len(factories)
    done = 0
    for sc in scenarios:
        rig_params = dataclasses.replace(base_params, stiffness_n_per_m=sc.stiffness_n_per_m)
        r, sp_steps = sc.setpoint(ts_s)
        transit = [min_transit_time_s(rig_params, a, b, 2 * sc.step_duration_s) for _, a, b in sp_steps]
        runs[sc.name] = {}
        for name, rec, start_ns, rig_id in _scenario_runs(sc, rig_params, r, factories, progress_factory):
            done += 1
            runs[sc.name][name] = rec
            recorded.append((f"/{sc.name}/{name}", rec, start_ns, rig_id))
            if rec.aborted:
                aborted.append(f"{sc.name}/{name}: {rec.aborted}")
                events.extend({**e, "scenario": sc.name, "controller": name} for e in rec.events)
            judged.append((rec, sp_steps, transit, {"scenario": sc.name, "controller": name, "kind": sc.kind,
                                                     "stiffness_n_per_m": sc.stiffness_n_per_m}, sc))
            log.info("validate %s %s (%d/%d)%s", sc.name, name, done, n_total,
                     f" ABORTED {rec.aborted}" if rec.aborted else "")

    for i, (rec, sp_steps, transit, base, sc) in enumerate(judged):
        step("metrics", i / len(judged))
        rows.extend(step_rows(rec, sp_steps, ts_s=ts_s, limits=limits, tl=tl, tu=tu,
                              envelope_check=sc.envelope_check, base=base,
                              min_transit_s=transit, settle_s=settle_s))

    def write_validation(d) -> None:
        with d.recording("validation", session={"stage": STAGE, "design": design_id},
                         manifest={"design": design_id, "params": params}) as mc:
            for i, (prefix, rec, start_ns, rig_id) in enumerate(recorded):
                step("recording", i / len(recorded))
                write_recording(mc, rec, prefix=prefix, t0_ns=start_ns, rig_id=rig_id)

    art = Artefacts(writers=[write_validation])
    metrics = pd.DataFrame(rows)
    art.table("metrics", metrics, units={"t_start_s": "s", "from_n": "N", "to_n": "N", "step_n": "N",
                                             "settling_time_s": "s", "rise_time_s": "s", "sse_n": "N",
                                             "iae_n_s": "N*s", "time_saturated_s": "s",
                                             "peak_pressure_pa": "Pa", "energy_j": "J",
                                             "envelope_excess_n": "N", "stiffness_n_per_m": "N/m"})
    _figures(art, scenarios, runs, metrics, ts_s, tl, tu, step)
    summary = summary_table(metrics)
    art.table("summary", summary, units={})
    # the same rows as JSON, so that `workbench run` can print them from a cache hit without pandas
    art.json["summary"] = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}
                           for row in summary.to_dict(orient="records")]
    art.manifest.update({
        "design": design_id,
        "scenarios": [s.name for s in scenarios],
        "controllers": list(factories),
        "report_tables": ["summary", "metrics"],
        "aborted_runs": aborted,
        "events": events,
        "notes": [
            "Steps flagged 'limited' are those the actuator cannot physically complete within the step: "
            "the fastest transit (full duty from rest, on the simulated rig with the noise off) plus the "
            "spec's settling time exceeds the step's duration (slew limit) and the response did not settle, "
            "or the relief "
            "valve or the end of the stroke was reached. They are reported with the binding limit and "
            "not counted as failures; steps whose duty saturates only during part of the transit count.",
            "The envelope check compares the load-cell force with the step responses of Tl and Tu "
            "scaled to each step, within 2 % of the step; the same 5-sample centred moving average is "
            "applied to the force and to both bounds (which keeps the check necessary for the true "
            "response) so that the 2 N load-cell noise does not decide it.",
        ],
    })
    if aborted:
        art.status = "aborted"
        art.reason = "; ".join(aborted)
    return art


def summary_table(metrics: pd.DataFrame) -> pd.DataFrame:
    import numpy as np
    import pandas as pd

    rows = []
    for (scenario, controller), g in metrics.groupby(["scenario", "controller"], sort=False):
        counted = g[~g["limited"]]
        env = g[g["envelope_checked"]]
        rows.append({
            "scenario": scenario, "controller": controller,
            "stiffness_kN_per_m": float(g["stiffness_n_per_m"].iloc[0]) / 1e3,
            "steps": int(len(g)), "limited": int(g["limited"].sum()),
            "passed": int(counted["passed"].sum()), "counted": int(len(counted)),
            "worst_overshoot_pct": float(100 * counted["overshoot"].max()) if len(counted) else np.nan,
            "worst_sse_pct": float(100 * counted["sse_rel"].abs().max()) if len(counted) else np.nan,
            "worst_settling_s": float(counted["settling_time_s"].max()) if len(counted) else np.nan,
            "inside_envelope": f"{int(env['inside_envelope'].sum())}/{len(env)}" if len(env) else "-",
            "energy_j": float(g["energy_j"].sum()),
        })
    return pd.DataFrame(rows)


def _figures(art: Artefacts, scenarios, runs, metrics, ts_s, tl, tu, step: StepFn) -> None:
    """The ladders and envelopes as SVG (long traces: the report zooms them), the comparison as PNG;
    built and drawn side by side (:func:`render_all`)."""
    from workbench.pipelines.figures.validate import comparison_figure, envelope_figure, ladder_figure

    figures: list[tuple[str, Drawing, str]] = []   # (file name, drawing, caption)
    for i, sc in enumerate(scenarios):
        step("figures", 0.5 * i / len(scenarios))
        title = f"{sc.name}: {sc.stiffness_n_per_m / 1e3:g} kN/m"
        if sc.envelope_check and "qft" in runs[sc.name]:
            _, sp_steps = sc.setpoint(ts_s)
            build = functools.partial(envelope_figure, f"{title}, QFT with the Tl/Tu envelope", runs[sc.name]["qft"],
                                      sp_steps, ts_s, tl, tu)
            figures.append((f"fig_{sc.name}_envelope.svg", Drawing(build, "svg"),
                            f"{title}: QFT response inside the Tl/Tu step envelope"))
        build = functools.partial(ladder_figure, title + " (force against set-point)", runs[sc.name])
        figures.append((f"fig_{sc.name}.svg", Drawing(build, "svg"), f"{title}: force against set-point, every controller"))
    if (metrics["kind"] == "ladder").any():
        figures.append(("fig_comparison.png", Drawing(functools.partial(comparison_figure, metrics)),
                        "QFT against PID across the stiffness range (ladder)"))
    step("figures", 0.5)
    for (name, _, caption), drawn in zip(figures, render_all([d for _, d, _ in figures]), strict=True):
        art.figure(name, drawn.encode() if isinstance(drawn, str) else drawn, caption)
