"""Integration error of the rig model against a very fine RK4 reference (dt = 1 us).

Cases (noise off, start at rest at 5 kN):
* ``prbs3s_k75``: 3 s of the identification PRBS (8 bits, Tb = 0.3 s, 0.45 ± 0.5) at 75 kN/m,
  dt from 2 ms to 0.05 ms: max |error| of force and p_A over all samples.
* ``prbs60s_k50``: the 60 s PRBS experiment at 50 kN/m, dt = 0.2 ms (the default) and 0.25 ms.
* ``closed_loop_pid75_k75``: lockstep ``step()`` under the paper's 75 kN/m PID (gains converted by
  ``workbench.paper``; a plain positional PID written here, not the project controller) on
  the paper ladder 2-4-6-8 kN, 20 s at 75 kN/m: max |error| of force and duty vs the 1 us run.
* ``valve_spool_steps_k10``: the valve-controlled rig (the same RK4 loop, ``rig.hydraulics``) at the
  energy tests' 10 kN/m and 10 kg, 5 s of 0.2 s spool steps of ±0.3 about the hold command from
  1 kN: max |error| of force and p_A, relative error of the supply volume.

Writes ``benchmarks/results/rig_accuracy.json``. Run: ``python benchmarks/rig_accuracy.py [case ...]``
(all cases by default; naming cases re-runs only those and updates them in the existing file).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np

from workbench.paper import (
    PAPER_ENERGY_LOAD_KG,
    PAPER_ENERGY_STIFFNESS_N_PER_M,
    PAPER_LADDER_N,
    PAPER_LADDER_STEP_S,
    PAPER_PIDS,
    PAPER_PRBS_AMPLITUDE,
    PAPER_PRBS_N_BITS,
)
from workbench.rig import RigError, RigParams, SimulatedRig, ValveRig, ladder, prbs

OUT = Path(__file__).resolve().parent / "results" / "rig_accuracy.json"
REF_DT_S = 1e-6


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(), "machine": platform.machine(),
            "python": platform.python_version(), "cpu_count": os.cpu_count(), "numba": numba.__version__,
            "numpy": np.__version__, "loadavg": os.getloadavg()}


def run(p: RigParams, duty: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray, float]:
    rig = SimulatedRig(dataclasses.replace(p, dt_s=dt_s), noise=False)
    rig.start(5000.0)
    t0 = time.process_time()
    rec = rig.run_open_loop(duty)
    return np.array(rec["force_n"]), np.array(rec["pressure_a_pa"]), time.process_time() - t0


def closed_loop(p: RigParams, dt_s: float) -> tuple[np.ndarray, np.ndarray, float]:
    """PID (duty per N) in lockstep on the ladder; returns force, duty and CPU time."""
    q = dataclasses.replace(p, dt_s=dt_s)
    kp, ki, kd = PAPER_PIDS["pid75"].gains_si()
    levels = np.array(PAPER_LADDER_N)
    r = ladder(levels, PAPER_LADDER_STEP_S, q.ts_s)
    rig = SimulatedRig(q, noise=False)
    s = rig.start(float(levels[0]))
    u0, integ, e_prev = rig.equilibrium_duty, 0.0, 0.0
    f, u = np.empty(len(r)), np.empty(len(r))
    t0 = time.process_time()
    for k, rk in enumerate(r):
        e = rk - s.force_n
        integ += ki * e * q.ts_s
        uk = float(np.clip(u0 + kp * e + integ + kd * (e - e_prev) / q.ts_s, -1.0, 1.0))
        e_prev = e
        s = rig.step(uk)
        f[k], u[k] = s.force_n, uk
    return f, u, time.process_time() - t0


def valve_run(p: RigParams, steps: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Valve rig from rest at 1 kN, spool command u0 + steps; force, p_A, final supply volume, CPU time."""
    rig = ValveRig(dataclasses.replace(p, dt_s=dt_s), noise=False)
    rig.start(1000.0)
    u0 = rig.equilibrium_duty
    t0 = time.process_time()
    samples = [rig.step(u0 + float(du)) for du in steps]
    cpu = time.process_time() - t0
    volume = float(rig.extra_channels()["supply_volume_m3"][-1])
    return (np.array([s.force_n for s in samples]), np.array([s.pressure_a_pa for s in samples]), volume, cpu)


def valve_case() -> dict:
    p10 = dataclasses.replace(RigParams(), stiffness_n_per_m=PAPER_ENERGY_STIFFNESS_N_PER_M,
                              moving_mass_kg=PAPER_ENERGY_LOAD_KG)
    steps = np.repeat(np.random.default_rng(2).choice([-0.3, 0.3], size=25), 20)  # 5 s
    f_ref, pa_ref, vol_ref, cpu_ref = valve_run(p10, steps, REF_DT_S)
    rows = []
    for dt in (1e-3, 5e-4, 2.5e-4, 2e-4, 1e-4):
        try:
            f, pa, vol, cpu = valve_run(p10, steps, dt)
            rows.append({"dt_s": dt, "max_err_force_n": float(np.max(np.abs(f - f_ref))),
                         "max_err_pressure_a_pa": float(np.max(np.abs(pa - pa_ref))),
                         "rel_err_supply_volume": abs(vol - vol_ref) / vol_ref, "cpu_s": cpu})
        except RigError as exc:
            rows.append({"dt_s": dt, "diverged": True, "detail": str(exc)})
        print(rows[-1], file=sys.stderr)
    return {"duration_s": 5.0, "stiffness_n_per_m": PAPER_ENERGY_STIFFNESS_N_PER_M, "reference_cpu_s": cpu_ref, "rows": rows,
            "machine": machine()}


def main() -> None:
    only = sys.argv[1:]
    if only:
        known = {"valve_spool_steps_k10": valve_case}
        unknown = sorted(set(only) - set(known))
        if unknown:
            raise SystemExit(f"unknown case(s) {unknown}: this script re-runs only {sorted(known)} alone")
        results = json.loads(OUT.read_text()) if OUT.is_file() else {"cases": {}}
        for name in only:
            results["cases"][name] = known[name]()
        OUT.write_text(json.dumps(results, indent=2))
        print(OUT)
        return
    u_full = prbs(n_bits=PAPER_PRBS_N_BITS, amplitude=PAPER_PRBS_AMPLITUDE, bit_period_s=0.3, n_periods=3,
                  offset=0.45)
    results: dict = {"what": "max abs error vs an RK4 reference at dt = 1 us, noise off (hybrid cases start at "
                             "rest at 5 kN)",
                     "reference_dt_s": REF_DT_S, "machine": machine(), "cases": {}}
    # --- 3 s at k = 75 -----------------------------------------------------------------------
    p75 = dataclasses.replace(RigParams(), stiffness_n_per_m=75e3)
    u3 = u_full[:300]
    f_ref, pa_ref, cpu_ref = run(p75, u3, REF_DT_S)
    rows = []
    for dt in (2e-3, 1e-3, 5e-4, 4e-4, 2.5e-4, 2e-4, 1e-4, 5e-5):
        try:
            f, pa, cpu = run(p75, u3, dt)
            rows.append({"dt_s": dt, "max_err_force_n": float(np.max(np.abs(f - f_ref))),
                         "max_err_pressure_a_pa": float(np.max(np.abs(pa - pa_ref))), "cpu_s": cpu,
                         "diverged": bool(not np.all(np.isfinite(f)))})
        except RigError as exc:
            rows.append({"dt_s": dt, "diverged": True, "detail": str(exc)})
        print(rows[-1], file=sys.stderr)
    results["cases"]["prbs3s_k75"] = {"duration_s": 3.0, "stiffness_n_per_m": 75e3, "reference_cpu_s": cpu_ref,
                                      "rows": rows}
    # --- 60 s at k = 50 ----------------------------------------------------------------------
    p50 = RigParams()
    u60 = u_full[:6000]
    f_ref, pa_ref, cpu_ref = run(p50, u60, REF_DT_S)
    rows = []
    for dt in (2.5e-4, 2e-4):
        f, pa, cpu = run(p50, u60, dt)
        rows.append({"dt_s": dt, "max_err_force_n": float(np.max(np.abs(f - f_ref))),
                     "max_err_pressure_a_pa": float(np.max(np.abs(pa - pa_ref))), "cpu_s": cpu,
                     "simulated_s_per_cpu_s": 60.0 / cpu})
        print(rows[-1], file=sys.stderr)
    results["cases"]["prbs60s_k50"] = {"duration_s": 60.0, "stiffness_n_per_m": 50e3, "reference_cpu_s": cpu_ref,
                                       "rows": rows}
    # --- closed loop, lockstep ---------------------------------------------------------------
    f_ref, u_ref, cpu_ref = closed_loop(p75, REF_DT_S)
    rows = []
    for dt in (1e-3, 5e-4, 4e-4, 2.5e-4, 2e-4, 1e-4):
        try:
            f, u, cpu = closed_loop(p75, dt)
            rows.append({"dt_s": dt, "max_err_force_n": float(np.max(np.abs(f - f_ref))),
                         "max_err_duty": float(np.max(np.abs(u - u_ref))), "cpu_s": cpu})
        except RigError as exc:
            rows.append({"dt_s": dt, "diverged": True, "detail": str(exc)})
        print(rows[-1], file=sys.stderr)
    results["cases"]["closed_loop_pid75_k75"] = {"duration_s": 20.0, "stiffness_n_per_m": 75e3,
                                                 "reference_cpu_s": cpu_ref, "rows": rows}
    # --- the valve-controlled rig ------------------------------------------------------------
    results["cases"]["valve_spool_steps_k10"] = valve_case()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(results, indent=2))
    print(OUT)


if __name__ == "__main__":
    main()
