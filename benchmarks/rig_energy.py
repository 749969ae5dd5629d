"""Benchmark: energy of the hybrid actuator against the valve-controlled system (paper section 3).

Runs :func:`workbench.pipelines.analysis.energy.compare_energy` on the three 40 s tests for

* the required grid: load-cell noise off/on x derivative filter off/on (tau_d = 30 ms);
* sensitivities: tau_d = 20 / 50 ms, 1 N of noise, derivative on the measurement, back-calculation
  anti-windup, a 1.5 L/min fixed pump, a valve without null leakage;
* the integration step: dt = Ts/50 (the default) against Ts/200 (the reference), noise off;

and writes the savings tables (every accounting pair), energies, rms tracking errors, wall and
CPU times and the machine to ``benchmarks/results/rig_energy.json``.

Run: ``python benchmarks/rig_energy.py`` (about 1 minute on 2 cores).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from workbench.design.paper import force_n_to_paper
from workbench.paper import PAPER_ENERGY_SAVINGS_PERCENT
from workbench.pipelines.analysis.energy import compare_energy
from workbench.rig.params import RigParams
from workbench.rig.valve import ValveParams

OUT = Path(__file__).resolve().parent / "results" / "rig_energy.json"
SEED = 1
TAU_D_S = 0.03


def _describe(value: object) -> object:
    """A JSON-able option: scalars as they are, a params dataclass as its fields that differ from the default."""
    if dataclasses.is_dataclass(value):
        default = type(value)()
        return {f.name: getattr(value, f.name) for f in dataclasses.fields(value)
                if getattr(value, f.name) != getattr(default, f.name)}
    return value


def _case(label: str, **kw) -> dict:
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    res = compare_energy(seed=SEED, **kw)
    wall, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu
    rows = res.table()
    for row in rows:
        row["rms_error_hybrid_dan"] = float(force_n_to_paper(row["rms_error_hybrid_n"]))
        row["rms_error_valve_dan"] = float(force_n_to_paper(row["rms_error_valve_n"]))
    assumptions = dict(res.assumptions)
    print(f"{label:32s} " + "  ".join(
        f"{r['test']}: {r['saving_hybrid_no_regen_vs_valve_fixed_pump_percent']:6.1f} % "
        f"({r['saving_hybrid_no_regen_vs_valve_on_demand_percent']:6.1f} % on demand)" for r in rows)
        + f"   [{wall:.1f} s]", file=sys.stderr)
    return {"label": label, "options": {k: _describe(v) for k, v in kw.items()},
            "assumptions": assumptions, "rows": rows, "wall_s": wall, "cpu_s": cpu}


def main() -> None:
    base = RigParams()
    cases = []
    # warm-up: numba compilation (cached on disk after the first run)
    compare_energy(("step",), duration_s=0.5)
    for noise in (False, True):
        for tau in (None, TAU_D_S):
            cases.append(_case(f"noise {'on' if noise else 'off'}, filter {tau or 'off'}", noise=noise,
                               derivative_filter_s=tau))
    sens = [
        ("noise on, filter 20 ms", {"noise": True, "derivative_filter_s": 0.02}),
        ("noise on, filter 50 ms", {"noise": True, "derivative_filter_s": 0.05}),
        ("noise 1 N, filter off", {"noise": True, "params": dataclasses.replace(base, load_cell_noise_n=1.0)}),
        ("noise off, D on measurement", {"noise": False, "derivative_on": "measurement"}),
        ("noise off, back-calculation", {"noise": False, "anti_windup": "back_calculation"}),
        ("noise on, pump 1.5 L/min", {"noise": True, "valve": ValveParams(pump_flow_m3_s=1.5e-3 / 60.0)}),
        ("noise off, no null leakage", {"noise": False, "valve": ValveParams(null_leakage_m3_s=0.0)}),
    ]
    sensitivity = [_case(label, **kw) for label, kw in sens]
    fine = dataclasses.replace(base, dt_s=base.ts_s / 200.0)
    ref = _case("noise off, dt = Ts/200", noise=False, params=fine)
    default = cases[0]
    step_accuracy = {}
    for r_def, r_ref in zip(default["rows"], ref["rows"], strict=True):
        step_accuracy[r_def["test"]] = {
            k: abs(r_def[k] - r_ref[k]) for k in r_def if k.endswith("_j") or k.endswith("_percent")}
    result = {
        "benchmark": "rig_energy",
        "measured": ("energy of the hybrid actuator and of the valve-controlled system on the paper's "
                     "section 3 tests (40 s each, k = 10 kN/m, m = 10 kg, Table 2 PIDs), under every "
                     "accounting; savings = 100 (E_valve - E_hybrid) / E_valve; time of one "
                     "compare_energy call (3 tests, both systems)"),
        "paper_savings_percent": PAPER_ENERGY_SAVINGS_PERCENT,
        "seed": SEED,
        "grid": cases,
        "sensitivity": sensitivity,
        "integration_step": {"reference": ref,
                             "abs_difference_default_vs_ts_over_200": step_accuracy},
        "machine": {"platform": platform.platform(), "machine": platform.machine(),
                    "processor": platform.processor(), "python": platform.python_version(),
                    "cpu_count": os.cpu_count(), "numpy": np.__version__,
                    "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None},
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp = OUT.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2, default=float))
    tmp.replace(OUT)
    print(str(OUT))


if __name__ == "__main__":
    main()
