"""Benchmark: numba compile time of the rig kernels (cold cache) and their load time (warm cache).

Each measurement runs in a fresh interpreter with ``NUMBA_CACHE_DIR`` pointing at a temporary
directory: the first run compiles and writes the cache, the second loads it. Times the first call
of every public hybrid kernel (``rhs``, ``env_force``, ``integrate_period``,
``integrate_open_loop``, ``integrate_batch``) and of one ``ValveRig`` step; writes
``benchmarks/results/rig_compile_time.json``.

Run: ``python benchmarks/rig_compile_time.py`` (about 1 minute on 2 cores).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

OUT = Path(__file__).resolve().parent / "results" / "rig_compile_time.json"

_CHILD = r"""
import json, time
t0 = time.perf_counter()
import numpy as np
from workbench.rig import model
from workbench.rig.params import RigParams
t_import = time.perf_counter() - t0
p = RigParams()
P = model.pack_params(p)
x = np.zeros(model.N_KSTATE)
x[2] = 1e6
times = {"import_s": t_import}
t = time.perf_counter(); model.rhs(x, 0.4, P, np.empty(model.N_KSTATE)); times["rhs_s"] = time.perf_counter() - t
t = time.perf_counter(); model.env_force(0.1, 0.0, P); times["env_force_s"] = time.perf_counter() - t
t = time.perf_counter(); model.integrate_period(x, 0.4, P, 50, 2e-4); times["integrate_period_s"] = time.perf_counter() - t
t = time.perf_counter(); model.integrate_open_loop(x, np.full(3, 0.4), P, 50, 2e-4)
times["integrate_open_loop_s"] = time.perf_counter() - t
t = time.perf_counter(); model.integrate_batch(np.tile(x, (2, 1)), np.full(3, 0.4), np.tile(P, (2, 1)), 50, 2e-4)
times["integrate_batch_s"] = time.perf_counter() - t
from workbench.rig.valve import ValveRig
rig = ValveRig(p, noise=False)
rig.start(1000.0)
t = time.perf_counter(); rig.step(rig.equilibrium_duty); times["valve_first_step_s"] = time.perf_counter() - t
times["total_s"] = time.perf_counter() - t0
print(json.dumps(times))
"""


def _run(cache_dir: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    done = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    with tempfile.TemporaryDirectory() as cache:
        cold = _run(cache)
        warm = _run(cache)
        n_files = sum(1 for _ in Path(cache).rglob("*.nbi"))
    result = {"benchmark": "rig_compile_time",
              "measured": "first-call times of the rig kernels in a fresh interpreter, cold then warm numba cache",
              "cold": cold, "warm": warm, "n_cache_index_files": n_files,
              "load_average": list(os.getloadavg()), "cpu_count": os.cpu_count()}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
