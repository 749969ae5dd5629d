"""Fingerprint of the rig models: SHA-256 of the arrays of fixed-seed runs (refactor check).

Runs the hybrid model (``SimulatedRig`` stepping and ``run_open_loop`` with load-cell noise,
``integrate_open_loop``, ``integrate_period``, ``integrate_batch`` through ``simulate_batch``, the
right-hand side at random states) and the valve-controlled rig on fixed seeds with PRBS and
square-wave inputs, and writes one hash per array plus a few summary numbers to
``benchmarks/results/rig_model_hashes.json`` (or the path given as the first argument).
Run it before and after a change to the kernels and compare the two files: a bit-identical
refactor leaves every hybrid hash unchanged.

Run: ``python benchmarks/rig_model_hashes.py [out.json]`` (about 20 s once compiled).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np

from workbench.rig import model
from workbench.rig.params import RigParams
from workbench.rig.signals import prbs
from workbench.rig.sim import SimulatedRig, operating_point, simulate_batch
from workbench.rig.valve import ValveParams, ValveRig

OUT = Path(__file__).resolve().parent / "results" / "rig_model_hashes.json"


def _h(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes()).hexdigest()


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else OUT
    res: dict[str, object] = {}
    p = RigParams()
    u = prbs(n_bits=7, amplitude=0.5, bit_period_s=0.1, n_periods=1, offset=0.45)  # 12.7 s
    # SimulatedRig stepping with noise (seed 7)
    rig = SimulatedRig(p, seed=7)
    s = [rig.start(5000.0)] + [rig.step(float(d)) for d in u[:400]]
    res["sim_step"] = _h([[getattr(x, n) for n in x.as_dict()] for x in s])
    rec = rig.run_open_loop(u[400:])
    res["sim_open_loop"] = _h(np.column_stack([rec[n] for n in rec.columns]))
    # integrate_open_loop / integrate_period on k = 30 kN/m, preload 1.5 kN (motor reversals)
    p30 = dataclasses.replace(p, stiffness_n_per_m=30e3)
    P = model.pack_params(p30)
    x0 = np.zeros(model.N_KSTATE)
    x0[:model.N_STATES] = operating_point(p30, 1500.0).state
    traj = model.integrate_open_loop(x0, u, P, p30.n_substeps, p30.dt_s)
    res["integrate_open_loop"] = _h(traj)
    x = x0.copy()
    rows = []
    for d in u[:500]:
        model.integrate_period(x, float(d), P, p30.n_substeps, p30.dt_s)
        rows.append(x.copy())
    res["integrate_period"] = _h(np.array(rows))
    # contact lost and end stops: large negative duty, then large positive duty
    hard = np.concatenate([np.full(150, -1.0), np.full(300, 1.0), np.full(100, -0.3)])
    res["integrate_open_loop_hard"] = _h(model.integrate_open_loop(x0, hard, P, p30.n_substeps, p30.dt_s))
    # batch of variants (prange) with noise
    force = simulate_batch({"stiffness_n_per_m": [30e3, 50e3, 75e3], "internal_leakage_m3_per_s_pa":
                            [3.2e-12, 2.5e-12, 4e-12]}, u[:800], noise=True, seed=3)
    res["integrate_batch"] = _h(force)
    # right-hand side at random states
    rng = np.random.default_rng(11)
    dx = np.empty(model.N_KSTATE)
    rh = []
    for _ in range(200):
        xs = np.array([rng.normal(5, 10), rng.normal(100, 200), rng.normal(3e6, 3e6), rng.normal(3e5, 1e6),
                       rng.uniform(-0.01, 0.31), rng.normal(0, 0.05), 0.0])
        model.rhs(xs, float(rng.uniform(-1.2, 1.2)), P, dx)
        rh.append(dx.copy())
    res["rhs"] = _h(np.array(rh))
    # valve rig: noise, PRBS about the hold command, 10 kN/m
    p10 = dataclasses.replace(p, stiffness_n_per_m=10e3, moving_mass_kg=10.0)
    vr = ValveRig(p10, ValveParams(), seed=4)
    s = [vr.start(1000.0)]
    uv = vr.equilibrium_duty + 0.05 * (u[:600] - 0.45)
    s += [vr.step(float(d)) for d in uv]
    arr = np.array([[getattr(x, n) for n in x.as_dict()] for x in s])
    res["valve_step"] = _h(arr)
    extra = vr.extra_channels()
    res["valve_extra"] = _h(np.column_stack([extra[n] for n in sorted(extra)]))
    res["valve_final_force_n"] = float(arr[-1, 3])
    res["valve_supply_volume_m3"] = float(extra["supply_volume_m3"][-1])
    res["hybrid_final_position_m"] = float(traj[-1, 4])
    res["load_average"] = list(os.getloadavg())
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(out)


if __name__ == "__main__":
    main()
