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
from pathlib import Path
from typing import TYPE_CHECKING

from workbench.pipelines.config.campaign import AcquirePlan
from workbench.pipelines.errors import PipelineError
from workbench.pipelines.stages.engine import (
    Artefacts,
    Stage,
    StageResult,
    execute,
    no_progress,
    require_memory,
)
from workbench.pipelines.stages.provenance import environment
from workbench.rig import RigParams
from workbench.rig.base import Rig

if TYPE_CHECKING:  # numpy loads with the rig, when a stage computes (a cache hit needs neither)
    import numpy as np

    from workbench.datasets import Store

log = logging.getLogger(__name__)

STAGE = "acquire"

#: Reason codes of the safety supervisor (``workbench.rig.safety``); other reasons are rig failures.
SAFETY_REASONS = frozenset({"force_limit", "pressure_limit", "stroke_limit", "watchdog", "non_finite"})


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
    from workbench.pipelines.io.rigio import mcap_table

    path = Path(ref)
    if not path.exists():
        raise PipelineError(f"replay: {path} does not exist")
    metadata = None
    if path.suffix == ".parquet":
        df = read_table(path)
    else:
        data = read_mcap(path)
        df = mcap_table(data)
        manifest = data.manifest or {}
        experiment = manifest.get("experiment") or {}
        metadata = {"stiffness_n_per_m": experiment.get("stiffness_n_per_m"), "ts_s": manifest.get("ts_s"),
                    "prbs": experiment.get("prbs"), "rig_params": manifest.get("rig_params")}
        metadata = {k: v for k, v in metadata.items() if v is not None}
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return df, digest, metadata


def parse_rig_ref(rig_ref: str) -> tuple[str, str]:
    """``("sim", "")``, ``("tcp", "tcp://HOST:PORT")`` or ``("replay", FILE)``; checks the form (and
    that a replay file exists) without opening anything."""
    if rig_ref == "sim":
        return "sim", ""
    if rig_ref.startswith("tcp://"):
        from urllib.parse import urlsplit

        try:
            parts = urlsplit(rig_ref)
            port = parts.port
        except ValueError as exc:
            raise PipelineError(f"rig {rig_ref!r}: {exc}") from None
        if not parts.hostname or port is None or port == 0:
            raise PipelineError(f"rig {rig_ref!r}: expected tcp://HOST:PORT with a port in 1..65535")
        return "tcp", rig_ref
    if rig_ref.startswith("replay:"):
        path = Path(rig_ref.removeprefix("replay:"))
        if not path.is_file():
            raise PipelineError(f"replay: {path} does not exist")
        return "replay", str(path)
    raise PipelineError(f"unknown rig {rig_ref!r}: expected sim, tcp://HOST:PORT or replay:FILE")


def open_rig(rig_ref: str, params: RigParams, *, seed: int, noise: bool, expect: dict | None = None,
             accept_mismatch: bool = False) -> tuple[Rig, dict]:
    """Open the rig named by ``rig_ref``; returns the rig and what identifies it for the cache.

    A replay is checked against ``expect`` (stiffness, Ts, PRBS plan, rig parameters of the
    experiment asked for): a mismatch is refused unless ``accept_mismatch``.
    """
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
        from workbench.pipelines.io.rigio import table_to_recording
        from workbench.rig.base import RigError
        from workbench.rig.replay import ReplayRig

        df, digest, metadata = _replay_source(rig_ref.removeprefix("replay:"))
        try:
            replay = ReplayRig(table_to_recording(df), metadata=metadata, expect=expect,
                               accept_mismatch=accept_mismatch)
        except RigError as exc:
            raise PipelineError(f"replay: {exc}") from None
        key: dict = {"rig": "replay", "replay_sha256": digest}
        if replay.mismatches:
            key["replay_mismatch"] = list(replay.mismatches)
        return replay, key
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


#: Memory one sample of an experiment costs until it is stored (the rig's sample record, the
#: recording's channels and the samples table), a generous estimate.
BYTES_PER_SAMPLE = 1500


def n_samples(plan: AcquirePlan, ts_s: float) -> int:
    """Samples of one experiment of ``plan`` at the sample period ``ts_s``."""
    p = plan.prbs
    bits = (2 ** p.n_bits - 1) * p.n_periods
    return int(round(bits * p.bit_period_s / ts_s))


def check_size(plan: AcquirePlan, ts_s: float) -> None:
    """Refuse a plan whose experiments would not fit in memory, before anything runs."""
    n = n_samples(plan, ts_s)
    require_memory(f"a PRBS of {n:,} samples ({n * ts_s / 3600:.1f} h at Ts = {ts_s * 1e3:g} ms)",
                   float(n) * BYTES_PER_SAMPLE)


def excitation(plan: AcquirePlan, ts_s: float, duty_limits: tuple[float, float]) -> np.ndarray:
    from workbench.rig import prbs

    p = plan.prbs
    return prbs(n_bits=p.n_bits, amplitude=p.amplitude, bit_period_s=p.bit_period_s,
                n_periods=p.n_periods, offset=p.offset, ts_s=ts_s, limits=duty_limits)


STAGE_DEF = Stage(STAGE, __name__)


def acquire_one(store: Store, plan: AcquirePlan, stiffness_n_per_m: float, *, force: bool = False,
                progress_factory=None, accept_mismatch: bool = False) -> StageResult:
    """Run (or find in the cache) one PRBS experiment at one stiffness.

    Only the simulated rig is a cache hit (same parameters, seed and code give the same samples);
    an experiment on a real rig or a replay is always run: the world may have changed.
    """
    base = load_rig_params(plan.rig_params)
    params = dataclasses.replace(base, stiffness_n_per_m=float(stiffness_n_per_m))
    check_size(plan, params.ts_s)
    label = f"{stiffness_n_per_m / 1e3:g} kN/m"
    key_params = experiment_params(plan, stiffness_n_per_m)
    if plan.rig == "sim":
        key_params |= {"rig": "sim", "rig_params": params.digest()}
        return execute(store, STAGE_DEF, key_params, [],
                       lambda: _compute(plan, params, key_params, label, progress_factory),
                       force=force, label=label)
    # the rig's identity (a replay's digest, the acquisition time) is part of the key: open it first
    expect = {"stiffness_n_per_m": float(stiffness_n_per_m), "ts_s": params.ts_s,
              "prbs": dataclasses.asdict(plan.prbs), "rig_params": params.to_dict()}
    rig, rig_key = open_rig(plan.rig, params, seed=plan.seed, noise=plan.noise, expect=expect,
                            accept_mismatch=accept_mismatch)
    key_params |= rig_key
    return execute(store, STAGE_DEF, key_params, [],
                   lambda: _compute(plan, params, key_params, label, progress_factory, rig=rig, rig_key=rig_key),
                   force=force, cacheable=False, label=label)


def _compute(plan: AcquirePlan, params: RigParams, key_params: dict, label: str, progress_factory,
             rig: Rig | None = None, rig_key: dict | None = None) -> Artefacts:
    from workbench.pipelines.io.rigio import recording_table, units_of, write_recording
    from workbench.rig.loop import run_open_loop

    if rig is None:
        rig, rig_key = open_rig(plan.rig, params, seed=plan.seed, noise=plan.noise)
    rig_key = rig_key or {}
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
    if rig_key.get("replay_mismatch"):
        manifest["replay_mismatch"] = list(rig_key["replay_mismatch"])
        if status == "complete":
            reason = "replay mismatch accepted: " + "; ".join(rig_key["replay_mismatch"])
    session = {"stage": STAGE, "rig_id": rig.rig_id, "label": label}

    def write(d) -> None:
        with d.recording("recording", session=session, manifest=manifest, start_ns=start_ns) as mc:
            write_recording(mc, rec, t0_ns=start_ns, rig_id=rig.rig_id)

    art = Artefacts(writers=[write], manifest=manifest, status=status, reason=reason, label=label)
    table = recording_table(rec, extra={"stiffness_n_per_m": float(key_params["stiffness_n_per_m"])})
    art.table("samples", table, units=units_of(table.columns) | {"stiffness_n_per_m": "N/m"})
    return art


def acquire(store: Store, plan: AcquirePlan, *, force: bool = False, progress_factory=None,
            accept_mismatch: bool = False) -> list[StageResult]:
    """All experiments of a plan, one version each (``accept_mismatch``: see :func:`open_rig`)."""
    return [acquire_one(store, plan, k, force=force, progress_factory=progress_factory,
                        accept_mismatch=accept_mismatch)
            for k in plan.stiffnesses_n_per_m]

