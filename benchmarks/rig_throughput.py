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
* ``cold_compile``: first call of every kernel in a subprocess with an empty numba cache;
* ``closed_loop``: the compiled closed loop (:mod:`workbench.rig.closed_loop`) on the validate
  stage's 20 s ladders at Ts = 10 ms (the paper's QFT G/F and pid75, noise on): the real-time
  factor of one scenario on one core (wall and CPU time, minimum and median of 15 rounds that
  interleave both controllers and the plant in a rotating order, each round after the
  calibration loop of ``benchmarks/_calibration.py``;
  rig start and equilibrium included, controller construction not; the kernel call alone is timed
  inside each run too), against the stepped loop (``compiled=False``) and against the plant alone
  (``integrate_open_loop``, the bound); the batch kernel (``run_closed_loop_batch``) on 1 and on 2
  numba threads, alternately, 7 rounds, the minimum of each: parallel efficiency t(1) / (2 t(2))
  of the kernel alone and of the whole call (with the per-case equilibrium set-up), each round's
  own, and the same for a trivially parallel loop timed in the same rounds (the control);
* ``validate_stage`` (opt-in): the validate stage function once on a design with the paper's G and F
  (default scenarios and baselines), compiled (the default: each scenario's controllers in one
  ``run_closed_loop_batch``) and with the stepped loop forced (each of those runs a
  ``run_closed_loop(compiled=False)``), and the stage's metrics tables of the two compared (bit
  for bit, and the largest relative difference of a float column).

CPU time is ``time.process_time`` (all threads of the process). Every section records
``os.getloadavg()`` before and after it. Writes ``benchmarks/results/rig_throughput.json``
(sections not run keep their previous results). Run: ``python benchmarks/rig_throughput.py``
(all but ``validate_stage``) or ``--sections closed_loop validate_stage``.
"""

from __future__ import annotations

import argparse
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

# single-threaded OpenBLAS, as the workbench command runs (workbench.pipelines.cli.app): otherwise
# the BLAS threads started by the QFT controller's set-up spin on the other core after it
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numba  # noqa: E402
import numpy as np  # noqa: E402
from _calibration import calibration_loop_s  # noqa: E402  (benchmarks/_calibration.py)
from scipy.integrate import solve_ivp  # noqa: E402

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


#: Interleaved rounds of the one-scenario closed-loop timing (each round: every controller and the plant once).
ROUNDS = 15
#: Alternating rounds of the batch kernel on 1 and on 2 threads.
BATCH_ROUNDS = 7


def _scenario_runs():
    """(params, controller factory, set-point, preload, seed) of the validate stage's first ladders."""
    import workbench.pipelines.cli  # noqa: F401  (loads the pipelines package in its import order)
    from workbench.design.pid import PidController
    from workbench.pipelines.config.scenarios import load_scenarios
    from workbench.pipelines.stages.validate import PID_DERIVATIVE_FILTER_S, paper_controller

    base = RigParams()
    lim = (base.duty_min, base.duty_max)
    makers = {"paper_qft": lambda: paper_controller(base.ts_s, duty_limits=lim),
              "pid75": lambda: PidController.from_paper("pid75", base.ts_s, duty_limits=lim,
                                                        derivative_filter_s=PID_DERIVATIVE_FILTER_S,
                                                        anti_windup="clamp")}
    scenarios = [sc for sc in load_scenarios("paper") if sc.kind == "ladder"]
    out = []
    for sc in scenarios:
        p = dataclasses.replace(base, stiffness_n_per_m=sc.stiffness_n_per_m)
        r, _ = sc.setpoint(base.ts_s)
        out.append((sc, p, r))
    return out, makers


@numba.njit(parallel=True)
def _control_prange(n: int, m: int) -> np.ndarray:
    # a trivially parallel loop: whether this machine can run 2 threads at once right now
    out = np.empty(n)
    for i in numba.prange(n):
        s = 0.0
        for j in range(m):
            s += np.sin(j * 1e-3 + i)
        out[i] = s
    return out


def _control_wall_s(threads: int) -> float:
    """Wall time of the trivially parallel loop on ``threads`` numba threads."""
    numba.set_num_threads(threads)
    w0 = time.perf_counter()
    _control_prange(4, 2_000_000)
    return time.perf_counter() - w0


def closed_loop_section() -> dict:
    from workbench.rig import closed_loop
    from workbench.rig.loop import run_closed_loop

    load0 = os.getloadavg()
    runs, makers = _scenario_runs()
    sc, p, r = runs[0]
    sim_s = len(r) * p.ts_s
    out: dict = {"scenario": sc.name, "simulated_s": sim_s, "ts_s": p.ts_s, "n_periods": len(r),
                 "dt_s": p.dt_s, "noise": sc.noise}
    run_closed_loop(SimulatedRig(p, seed=sc.seed), makers["pid75"](), r[:20], preload_n=sc.preload_n)  # compile
    x0 = np.zeros(kernel.N_KSTATE)
    x0[:6] = operating_point(p, sc.preload_n).state
    u = np.full(len(r), 0.45)
    P = kernel.pack_params(p)
    kernel.integrate_open_loop(x0, u[:5], P, p.n_substeps, p.dt_s)
    # the runs of each controller and of the plant alone interleaved, ROUNDS rounds (this machine's
    # speed drifts by tens of percent within seconds: the minimum over spread-out rounds is the
    # speed of the code, the median what a round gave); fresh controllers are built before the
    # clock starts (the QFT's discretisation is python-control)
    fresh = {name: [make() for _ in range(ROUNDS)] for name, make in makers.items()}
    laps: dict[str, dict[str, list[float]]] = {k: {"cpu": [], "wall": [], "kernel": []} for k in [*makers, "plant"]}
    calib: list[float] = []
    # the kernel call alone (closed_loop._run_one) timed inside each run: the rest of the run is
    # its Python set-up (rig start, equilibrium, controller realisation) and the recording
    one = closed_loop._run_one
    kernel_s: list[float] = []

    def timed_one(*args):
        w0 = time.perf_counter()
        res = one(*args)
        kernel_s.append(time.perf_counter() - w0)
        return res

    closed_loop._run_one = timed_one
    try:
        names = [*makers, "plant"]
        for i in range(ROUNDS):
            calib.append(calibration_loop_s())
            # the order rotates, so that no run always comes right after the calibration subprocess
            for name in names[i % len(names):] + names[:i % len(names)]:
                kernel_s.clear()
                c0, w0 = time.process_time(), time.perf_counter()
                if name == "plant":
                    kernel.integrate_open_loop(x0, u, P, p.n_substeps, p.dt_s)
                else:
                    run_closed_loop(SimulatedRig(p, seed=sc.seed), fresh[name].pop(), r, preload_n=sc.preload_n)
                laps[name]["cpu"].append(time.process_time() - c0)
                laps[name]["wall"].append(time.perf_counter() - w0)
                laps[name]["kernel"].append(kernel_s[0] if kernel_s else laps[name]["wall"][-1])
    finally:
        closed_loop._run_one = one

    def summary(name: str) -> dict:
        cpu, wall = laps[name]["cpu"], laps[name]["wall"]
        return {"cpu_s_min": min(cpu), "cpu_s_median": statistics.median(cpu), "wall_s_min": min(wall),
                "wall_s_median": statistics.median(wall), "repeats": len(wall)}

    single = {}
    for name, make in makers.items():
        t = summary(name)
        ts_ = timed(lambda make=make: run_closed_loop(SimulatedRig(p, seed=sc.seed), make(), r,
                                                      preload_n=sc.preload_n, compiled=False), repeats=1)
        single[name] = {"compiled": t, "stepped": ts_, "real_time_factor_compiled": sim_s / t["wall_s_min"],
                        "real_time_factor_compiled_median": sim_s / t["wall_s_median"],
                        # the kernel call alone, without the run's Python set-up and recording
                        "real_time_factor_kernel": sim_s / min(laps[name]["kernel"]),
                        "python_overhead_s_median": statistics.median(
                            w - k for w, k in zip(laps[name]["wall"], laps[name]["kernel"], strict=True)),
                        "real_time_factor_stepped": sim_s / ts_["wall_s_min"],
                        # on a loaded machine the process gets a fraction of a core: CPU time is the
                        # one-core figure (the run is single-threaded)
                        "real_time_factor_compiled_cpu": sim_s / t["cpu_s_min"],
                        "real_time_factor_stepped_cpu": sim_s / ts_["cpu_s_min"],
                        "speedup": ts_["wall_s_min"] / t["wall_s_min"],
                        "speedup_cpu": ts_["cpu_s_min"] / t["cpu_s_min"]}
        print("closed loop", name, single[name], file=sys.stderr)
    plant = summary("plant")
    plant["real_time_factor"] = sim_s / plant["wall_s_min"]
    plant["real_time_factor_median"] = sim_s / plant["wall_s_median"]
    plant["real_time_factor_cpu"] = sim_s / plant["cpu_s_min"]
    out["calibration_loop_s"] = {"min": min(calib), "max": max(calib), "rounds": len(calib)}
    out["one_scenario_one_core"] = single
    out["plant_only_integrate_open_loop"] = plant
    out["goal_real_time_factor"] = 500.0
    # batch: every ladder x both controllers, twice over (12 cases)
    cases = [closed_loop.LoopCase(q, make(), rr, s.preload_n, seed=s.seed + i)
             for i in range(2) for s, q, rr in runs for make in makers.values()]
    closed_loop.run_closed_loop_batch(cases[:2])  # compile the parallel kernel
    inner = closed_loop._run_batch
    kernel_s: list[float] = []

    def timed_kernel(*args):
        w0 = time.perf_counter()
        inner(*args)
        kernel_s.append(time.perf_counter() - w0)

    batch = {"n_cases": len(cases), "simulated_s_total": sum(len(c.setpoint_n) for c in cases) * p.ts_s}
    closed_loop._run_batch = timed_kernel
    try:
        # 1 and 2 threads alternately, BATCH_ROUNDS times, the minimum of each (as for one scenario:
        # a single pair of timings can straddle a change of the machine's speed); each round also
        # times a trivially parallel loop on 1 and 2 threads, the control: whether the machine
        # gave this process two whole cores at that moment
        _control_prange(2, 10)
        control: dict[int, list[float]] = {1: [], 2: []}
        paired: list[float] = []
        for _ in range(BATCH_ROUNDS):
            kernel_round = {}
            for threads in (1, 2):
                numba.set_num_threads(threads)
                kernel_s.clear()
                c0, w0 = time.process_time(), time.perf_counter()
                closed_loop.run_closed_loop_batch(cases)
                lap = {"wall_s_total": time.perf_counter() - w0, "wall_s_kernel": kernel_s[0],
                       "cpu_s_total": time.process_time() - c0}
                kernel_round[threads] = kernel_s[0]
                best = batch.get(f"threads_{threads}")
                batch[f"threads_{threads}"] = lap if best is None else {k: min(v, lap[k]) for k, v in best.items()}
                control[threads].append(_control_wall_s(threads))
            paired.append(kernel_round[1] / (2 * kernel_round[2]))
        batch["rounds"] = BATCH_ROUNDS
    finally:
        closed_loop._run_batch = inner
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    t1, t2 = batch["threads_1"], batch["threads_2"]
    batch["parallel_efficiency_kernel"] = t1["wall_s_kernel"] / (2 * t2["wall_s_kernel"])
    batch["parallel_efficiency_total"] = t1["wall_s_total"] / (2 * t2["wall_s_total"])
    # CPU time of both threads against one: the parallel overhead (1.0 = none); the wall-time
    # efficiency above is the scaling, meaningful only on an otherwise idle machine
    batch["cpu_ratio_1_over_2_threads"] = t1["cpu_s_total"] / t2["cpu_s_total"]
    batch["goal_parallel_efficiency"] = 0.9
    # each round's own efficiency (its 1- and 2-thread kernel timings), next to the minimum-based one
    batch["parallel_efficiency_kernel_per_round"] = paired
    # the same measure for a trivially parallel loop, timed in the same rounds: far below 1 means
    # the machine was busy and the wall-time efficiencies above say nothing about the kernel
    batch["control_trivial_prange_parallel_efficiency"] = min(control[1]) / (2 * min(control[2]))
    batch["control_trivial_prange_parallel_efficiency_per_round"] = [
        a / (2 * b) for a, b in zip(control[1], control[2], strict=True)]
    print("closed loop batch", batch, file=sys.stderr)
    out["batch"] = batch
    out["loadavg_before"] = load0
    out["loadavg_after"] = os.getloadavg()
    return out


def validate_stage_section() -> dict:
    """The validate stage once on a design with the paper's G and F, compiled and stepped."""
    import workbench.pipelines.cli  # noqa: F401
    from workbench.datasets import Store
    from workbench.design import controller_dict
    from workbench.design.paper import paper_f, paper_g, paper_spec
    from workbench.pipelines.config.campaign import ValidateOptions
    from workbench.pipelines.stages.validate import validate
    from workbench.rig import closed_loop, loop
    from workbench.rig.safety import SafetyLimits, SafetySupervisor

    out: dict = {"design": "paper G (Eq. 8) and F (Eq. 9) as a design version", "options": "ValidateOptions()"}
    real = closed_loop.run_closed_loop_batch

    def forced(cases):
        # the stage runs every scenario's controllers through run_closed_loop_batch: stepped, each
        # case is its own run_closed_loop(compiled=False) on the same rig, supervisor and set-points
        recs = []
        for c in cases:
            rig = SimulatedRig(c.params, seed=c.seed, noise=c.noise)
            sup = SafetySupervisor.from_limits(rig, SafetyLimits() if c.limits is None else c.limits)
            recs.append(loop.run_closed_loop(sup, c.controller, c.setpoint_n, preload_n=c.preload_n,
                                             compute_delay_samples=c.compute_delay_samples, compiled=False))
            rig.close()
        return recs

    tables: dict = {}
    for mode in ("compiled", "stepped"):
        load0 = os.getloadavg()

        with tempfile.TemporaryDirectory() as tmp:
            store = Store(Path(tmp) / "store")
            with store.draft("design", {"bench": "paper"}, [], "bench") as d:
                d.write_json("controller", controller_dict(paper_g(), paper_f(), 0.01))
                d.write_json("spec", paper_spec().to_dict())
            if mode == "stepped":
                closed_loop.run_closed_loop_batch = forced
            try:
                c0, w0 = time.process_time(), time.perf_counter()
                res = validate(store, d.id, ValidateOptions(), force=True)
                wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            finally:
                closed_loop.run_closed_loop_batch = real
            tables[mode] = store.load(res.id).tables["metrics"]
        out[mode] = {"wall_s": wall, "cpu_s": cpu, "status": res.status, "loadavg_before": load0,
                     "loadavg_after": os.getloadavg()}
        print("validate stage", mode, out[mode], file=sys.stderr)
    out["speedup"] = out["stepped"]["wall_s"] / out["compiled"]["wall_s"]
    # the metrics table of the stage (every scenario x controller), compiled against stepped
    a, b = tables["compiled"], tables["stepped"]
    num = [c for c in a.columns if a[c].dtype.kind == "f"]
    out["metrics_rows"] = len(a)
    out["metrics_bit_identical"] = bool(a.equals(b))
    out["metrics_other_columns_equal"] = bool(a.drop(columns=num).equals(b.drop(columns=num)))
    rel = {c: float(np.nanmax(np.abs(a[c] - b[c]) / np.maximum(np.abs(b[c]), 1e-300), initial=0.0)) for c in num}
    out["metrics_max_rel_diff"] = max(rel.values(), default=0.0)
    out["metrics_columns_not_bit_identical"] = {c: v for c, v in rel.items() if not a[c].equals(b[c])}
    print("validate stage metrics:", {k: v for k, v in out.items() if k.startswith("metrics")}, file=sys.stderr)
    return out


SECTIONS = ("throughput", "closed_loop", "validate_stage")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", nargs="+", choices=SECTIONS, default=["throughput", "closed_loop"])
    args = ap.parse_args()
    res: dict = json.loads(OUT.read_text()) if OUT.exists() else {}
    res.update({"what": "simulated seconds per CPU second of the hybrid actuator model", "machine": machine()})
    if "throughput" in args.sections:
        res.update(throughput_section())
    if "closed_loop" in args.sections:
        res["closed_loop"] = closed_loop_section()
    if "validate_stage" in args.sections:
        res["validate_stage"] = validate_stage_section()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=2))
    print(OUT)


def throughput_section() -> dict:
    res: dict = {"loadavg_before": os.getloadavg()}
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
    res["loadavg_after"] = os.getloadavg()
    return res


if __name__ == "__main__":
    main()
