"""Throughput of the rig simulation: simulated seconds per CPU second, against alternatives.

Measured (noise off unless said, start at rest at 5 kN, k = 50 kN/m, the identification PRBS
8 bits / Tb = 0.3 s / 0.45 ± 0.5):
* ``numba_open_loop``: one 60 s experiment through ``SimulatedRig.run_open_loop`` (one kernel call)
  at dt = 0.2 / 0.25 / 0.4 / 0.5 ms;
* ``numba_lockstep``: the same 60 s as 6000 ``SimulatedRig.step`` calls (noise on);
* ``pure_python``: the same RK4 code with ``NUMBA_DISABLE_JIT=1`` (subprocess, 0.5 s simulated);
* ``solve_ivp``: scipy RK45 / LSODA restarted every 10 ms on the compiled RHS, 3 s, with the error
  against the dt = 0.05 ms RK4 run (itself within ~1e-5 N of a 1 us reference, see rig_accuracy);
* ``numba_batch``: 1000 parameter variants (k, C_i, J varied) through ``simulate_batch``
  (``prange``), 10 s per variant; the equilibrium set-up (scipy) is timed separately;
* ``cold_compile``: first call of every kernel in a subprocess with an empty numba cache.

CPU time is ``time.process_time`` (all threads of the process). Writes
``benchmarks/results/rig_throughput.json``. Run: ``python benchmarks/rig_throughput.py``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
from scipy.integrate import solve_ivp

from workbench.rig import RigParams, SimulatedRig, prbs, simulate_batch
from workbench.rig import model as kernel
from workbench.rig.sim import operating_point

OUT = Path(__file__).resolve().parent / "results" / "rig_throughput.json"


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(), "machine": platform.machine(),
            "python": platform.python_version(), "cpu_count": os.cpu_count(), "numba": numba.__version__,
            "numba_threads": numba.get_num_threads(), "numpy": np.__version__, "loadavg": os.getloadavg()}


def timed(fn, repeats: int = 3) -> dict:
    cpu, wall = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return {"cpu_s_min": min(cpu), "cpu_s_median": statistics.median(cpu), "wall_s_min": min(wall),
            "wall_s_median": statistics.median(wall), "repeats": repeats}


def open_loop(p: RigParams, u: np.ndarray, noise: bool = False):
    rig = SimulatedRig(p, noise=noise)
    rig.start(5000.0)
    return rig.run_open_loop(u)


def lockstep(p: RigParams, u: np.ndarray) -> None:
    rig = SimulatedRig(p, seed=1)
    rig.start(5000.0)
    for v in u:
        rig.step(float(v))


_PURE = r"""
import json, time, numpy as np
from workbench.rig import RigParams, prbs, model
from workbench.rig.sim import operating_point
p = RigParams(); P = model.pack_params(p)
x0 = np.zeros(7); x0[:6] = operating_point(p, 5000.0).state
u = prbs()[:50]
c0 = time.process_time(); model.integrate_open_loop(x0, u, P, p.n_substeps, p.dt_s)
print(json.dumps({"simulated_s": 0.5, "cpu_s": time.process_time() - c0}))
"""

_COLD = r"""
import json, time, numpy as np
c0 = time.perf_counter()
from workbench.rig import RigParams, SimulatedRig, simulate_batch
rig = SimulatedRig(RigParams(), noise=False); rig.start(5000.0)
t1 = time.perf_counter(); rig.step(0.5); t2 = time.perf_counter()
rig.run_open_loop(np.full(10, 0.5)); t3 = time.perf_counter()
simulate_batch({"stiffness_n_per_m": [3e4, 5e4]}, np.full(10, 0.5)); t4 = time.perf_counter()
print(json.dumps({"import_and_rhs_s": t1 - c0, "integrate_period_s": t2 - t1, "integrate_open_loop_s": t3 - t2,
                  "integrate_batch_s": t4 - t3, "total_s": t4 - c0}))
"""


def subprocess_json(code: str, env_extra: dict) -> dict:
    env = {**os.environ, **env_extra}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def solve_ivp_run(p: RigParams, u: np.ndarray, method: str) -> tuple[np.ndarray, int]:
    P = kernel.pack_params(p)
    x = np.zeros(kernel.N_KSTATE)
    x[:6] = operating_point(p, 5000.0).state
    dx = np.empty(kernel.N_KSTATE)
    xk = np.zeros(kernel.N_KSTATE)
    atol = np.array([1e-4, 1e-3, 1.0, 1.0, 1e-10, 1e-8])
    force = np.empty(len(u))
    nfev = 0
    y = x[:6].copy()
    for k, uk in enumerate(u):
        def f(_t, yy, uk=uk):
            xk[:6] = yy
            kernel.rhs(xk, uk, P, dx)
            return dx[:6].copy()

        sol = solve_ivp(f, (0.0, p.ts_s), y, method=method, rtol=1e-6, atol=atol)
        nfev += sol.nfev
        y = sol.y[:, -1]
        force[k] = kernel.env_force(y[4], y[5], P)
    return force, nfev


def main() -> None:
    res: dict = {"what": "simulated seconds per CPU second of the hybrid actuator model", "machine": machine()}
    p = RigParams()
    u60 = prbs()[:6000]
    open_loop(p, u60[:10])  # make sure the kernels are compiled/loaded
    rows = []
    for dt in (2e-4, 2.5e-4, 4e-4, 5e-4):
        q = dataclasses.replace(p, dt_s=dt)
        t = timed(lambda q=q: open_loop(q, u60))
        t.update({"dt_s": dt, "simulated_s": 60.0, "simulated_s_per_cpu_s": 60.0 / t["cpu_s_min"]})
        rows.append(t)
        print("open loop", t, file=sys.stderr)
    res["numba_open_loop"] = rows
    t = timed(lambda: lockstep(p, u60), repeats=2)
    t.update({"dt_s": p.dt_s, "simulated_s": 60.0, "simulated_s_per_cpu_s": 60.0 / t["cpu_s_min"]})
    res["numba_lockstep"] = t
    print("lockstep", t, file=sys.stderr)
    pure = subprocess_json(_PURE, {"NUMBA_DISABLE_JIT": "1"})
    pure["simulated_s_per_cpu_s"] = pure["simulated_s"] / pure["cpu_s"]
    res["pure_python"] = pure
    print("pure python", pure, file=sys.stderr)
    # solve_ivp, 3 s
    u3 = u60[:300]
    ref = np.array(open_loop(dataclasses.replace(p, dt_s=5e-5), u3, False)["force_n"])[1:]
    ivp = []
    for method in ("RK45", "LSODA"):
        c0 = time.process_time()
        f, nfev = solve_ivp_run(p, u3, method)
        cpu = time.process_time() - c0
        ivp.append({"method": method, "rtol": 1e-6, "simulated_s": 3.0, "cpu_s": cpu,
                    "simulated_s_per_cpu_s": 3.0 / cpu, "nfev_per_step": nfev / len(u3),
                    "max_err_force_n_vs_rk4_0p05ms": float(np.max(np.abs(f - ref)))})
        print("solve_ivp", ivp[-1], file=sys.stderr)
    res["solve_ivp"] = ivp
    # batch of 1000 variants
    rng = np.random.default_rng(0)
    m, dur = 1000, 10.0
    var = {"stiffness_n_per_m": rng.uniform(30e3, 75e3, m),
           "internal_leakage_m3_per_s_pa": rng.uniform(2.5e-12, 4.0e-12, m),
           "rotor_inertia_kg_m2": rng.uniform(4e-4, 1.2e-3, m)}
    ub = u60[:int(dur / p.ts_s)]
    c0, w0 = time.process_time(), time.perf_counter()
    for r in range(m):
        operating_point(dataclasses.replace(p, **{k: float(v[r]) for k, v in var.items()}), 5000.0)
    setup = {"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - w0}
    simulate_batch({k: v[:4] for k, v in var.items()}, ub[:10])  # warm
    c0, w0 = time.process_time(), time.perf_counter()
    forces = simulate_batch(var, ub)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    res["numba_batch"] = {
        "n_variants": m, "simulated_s_per_variant": dur, "varied": list(var), "cpu_s_total": cpu, "wall_s_total": wall,
        "equilibrium_setup": setup, "cpu_s_integration_only": cpu - setup["cpu_s"],
        "variant_s_per_cpu_s_integration_only": m * dur / max(cpu - setup["cpu_s"], 1e-9),
        "variant_s_per_wall_s_total": m * dur / wall, "all_finite": bool(np.all(np.isfinite(forces)))}
    print("batch", res["numba_batch"], file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        res["cold_compile"] = subprocess_json(_COLD, {"NUMBA_CACHE_DIR": tmp})
    print("cold", res["cold_compile"], file=sys.stderr)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=2))
    print(OUT)


if __name__ == "__main__":
    main()
