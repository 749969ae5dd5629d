"""The acquire stage: PRBS experiments on a rig, one store version per experiment.

The rig is chosen by a URL-like string: ``sim`` (the in-process simulation), ``tcp://HOST:PORT``
(a rig controller, or ``workbench rig serve``) or ``replay:FILE.mcap`` (a recording played back).
Each experiment is stored as ``recording.mcap`` (every channel, Foxglove-readable),
``samples.parquet`` (one row per sample) and a manifest. A safety stop or a lost connection keeps
the samples received so far in a version marked ``aborted`` / ``incomplete``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.pipelines.campaign import AcquirePlan
from workbench.pipelines.errors import PipelineError
from workbench.pipelines.progress import no_progress
from workbench.pipelines.provenance import code_version, environment
from workbench.pipelines.rigio import recording_table, table_to_recording, units_of, write_recording
from workbench.rig import RigParams
from workbench.rig.base import Rig

log = logging.getLogger(__name__)

STAGE = "acquire"

#: Reason codes of the safety supervisor (``workbench.rig.safety``); other reasons are rig failures.
SAFETY_REASONS = frozenset({"force_limit", "pressure_limit", "stroke_limit", "watchdog", "non_finite"})


@dataclass(frozen=True)
class StageResult:
    """What a stage run produced: the version id, whether it was a cache hit, and its status."""

    stage: str
    id: str
    cached: bool
    status: str = "complete"
    reason: str = ""
    label: str = ""


def load_rig_params(path: str) -> RigParams:
    return RigParams() if not path else RigParams.from_toml(Path(path))


def safety_limits(params: RigParams) -> dict[str, float]:
    """Supervisor limits derived from the rig's own ratings (never looser than the hardware)."""
    return {
        "force_max_n": 1.05 * params.relief_pressure_pa * params.piston_area_m2,
        "pressure_max_pa": 1.15 * params.relief_pressure_pa,
        "stroke_min_m": -0.002,
        "stroke_max_m": params.stroke_m + 0.002,
    }


def _replay_source(ref: str):
    from workbench.datasets import read_mcap, read_table
    from workbench.pipelines.rigio import mcap_table

    path = Path(ref)
    if not path.exists():
        raise PipelineError(f"replay: {path} does not exist")
    df = read_table(path) if path.suffix == ".parquet" else mcap_table(read_mcap(path))
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return df, digest


def open_rig(rig_ref: str, params: RigParams, *, seed: int, noise: bool) -> tuple[Rig, dict]:
    """Open the rig named by ``rig_ref``; returns the rig and what identifies it for the cache."""
    if rig_ref == "sim":
        from workbench.rig import SimulatedRig

        return SimulatedRig(params, seed=seed, noise=noise), {"rig": "sim", "rig_params": params.digest()}
    if rig_ref.startswith("tcp://"):
        from workbench.rig.net import NetworkRig

        rig = NetworkRig(rig_ref, setup={"stiffness_n_per_m": params.stiffness_n_per_m, "seed": seed,
                                         "noise": noise})
        # a real experiment is never a cache hit: the world may have changed
        return rig, {"rig": rig_ref, "acquired_at_ns": time.time_ns()}
    if rig_ref.startswith("replay:"):
        from workbench.rig.replay import ReplayRig

        df, digest = _replay_source(rig_ref.removeprefix("replay:"))
        return ReplayRig(table_to_recording(df)), {"rig": "replay", "replay_sha256": digest}
    raise PipelineError(f"unknown rig {rig_ref!r}: expected sim, tcp://HOST:PORT or replay:FILE")


def experiment_params(plan: AcquirePlan, stiffness_n_per_m: float) -> dict:
    """The canonical parameters of one experiment (the cache key's params)."""
    return {
        "stiffness_n_per_m": float(stiffness_n_per_m),
        "preload_n": plan.preload_n,
        "prbs": dataclasses.asdict(plan.prbs),
        "seed": plan.seed,
        "noise": plan.noise,
    }


def excitation(plan: AcquirePlan, ts_s: float, duty_limits: tuple[float, float]) -> np.ndarray:
    from workbench.rig import prbs

    p = plan.prbs
    return prbs(n_bits=p.n_bits, amplitude=p.amplitude, bit_period_s=p.bit_period_s,
                n_periods=p.n_periods, offset=p.offset, ts_s=ts_s, limits=duty_limits)


def acquire_one(store, plan: AcquirePlan, stiffness_n_per_m: float, *, force: bool = False,
                progress_factory=None) -> StageResult:
    """Run (or find in the cache) one PRBS experiment at one stiffness."""
    from workbench.rig.loop import run_open_loop

    base = load_rig_params(plan.rig_params)
    params = dataclasses.replace(base, stiffness_n_per_m=float(stiffness_n_per_m))
    label = f"{stiffness_n_per_m / 1e3:g} kN/m"
    key_params = experiment_params(plan, stiffness_n_per_m)
    rig_key = {"rig": plan.rig}
    if plan.rig == "sim":
        rig_key["rig_params"] = params.digest()
        key_params |= rig_key
        if not force:
            hit = store.find_cached(STAGE, key_params, [], code_version(STAGE))
            if hit:
                log.info("acquire %s: cache hit %s", label, hit)
                return StageResult(STAGE, hit, True, label=label)

    rig, rig_key = open_rig(plan.rig, params, seed=plan.seed, noise=plan.noise)
    key_params |= rig_key
    duty = excitation(plan, params.ts_s, (params.duty_min, params.duty_max))
    log.info("acquire %s: %d samples (%.0f s) on %s", label, len(duty), len(duty) * params.ts_s, plan.rig)
    t_wall = time.perf_counter()
    start_ns = time.time_ns()  # the acquisition clock at sample 0: the recording's absolute log times
    try:
        with (progress_factory or no_progress)(f"acquire {label}") as progress:
            rec = run_open_loop(rig, duty, preload_n=plan.preload_n, supervisor_limits=safety_limits(params),
                                progress=progress)
    finally:
        rig.close()
    wall_s = time.perf_counter() - t_wall

    status, reason = "complete", ""
    if rec.aborted:
        reason = rec.aborted
        # a safety stop is "aborted"; a rig or connection failure leaves the experiment "incomplete"
        status = "aborted" if reason in SAFETY_REASONS else "incomplete"
    manifest = {
        "experiment": key_params,
        "label": label,
        "rig_id": rig.rig_id,
        "ts_s": params.ts_s,
        "n_samples": len(rec),
        "n_commanded": int(len(duty)),
        "n_late": rec.n_late,
        "n_missing": rec.n_missing,
        "events": list(rec.events),
        "outcome": {"status": status, "reason": reason},
        "equilibrium_duty": getattr(rig, "equilibrium_duty", None),
        "rig_params": params.to_dict(),
        "wall_time_s": wall_s,
        "environment": environment(),
    }
    with store.draft(STAGE, key_params, [], code_version(STAGE)) as d:
        session = {"stage": STAGE, "rig_id": rig.rig_id, "label": label}
        with d.recording("recording", session=session, manifest=manifest, start_ns=start_ns) as mc:
            write_recording(mc, rec, t0_ns=start_ns, rig_id=rig.rig_id)
        table = recording_table(rec, extra={"stiffness_n_per_m": float(stiffness_n_per_m)})
        d.write_table("samples", table, units=units_of(table.columns) | {"stiffness_n_per_m": "N/m"})
        d.manifest.update(manifest)
        if status != "complete":
            d.status = status
            d.reason = reason
    log.info("acquire %s: %s %s", label, d.id, status)
    return StageResult(STAGE, d.id, False, status, reason, label)


def acquire(store, plan: AcquirePlan, *, force: bool = False, progress_factory=None) -> list[StageResult]:
    """All experiments of a plan, one version each."""
    return [acquire_one(store, plan, k, force=force, progress_factory=progress_factory)
            for k in plan.stiffnesses_n_per_m]

