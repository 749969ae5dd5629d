"""Benchmark: numba compile time of the rig kernels (cold cache) and their load time (warm cache).

Each measurement runs in a fresh interpreter with ``NUMBA_CACHE_DIR`` pointing at a temporary
directory: the first run compiles and writes the cache, the second loads it. Times the first call
of every public hybrid kernel (``rhs``, ``env_force``, ``integrate_period``,
``integrate_open_loop``, ``integrate_batch``) and of one ``ValveRig`` step; writes
``benchmarks/results/rig_compile_time.json``.

Every time is given as wall and as CPU time of the child process (the machine is shared). To time
another version of the package, pass a directory holding a ``workbench/rig`` tree: it is put first
on ``PYTHONPATH`` and the result is written to ``rig_compile_time_<dirname>.json`` instead.

Run: ``python benchmarks/rig_compile_time.py [other_version_dir]`` (about 1 minute on 2 cores).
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
c0 = time.process_time()
import numpy as np
from workbench.rig import model
from workbench.rig.params import RigParams
t_import = time.perf_counter() - t0
p = RigParams()
P = model.pack_params(p)
x = np.zeros(model.N_KSTATE)
x[2] = 1e6
times = {"import_s": t_import, "import_cpu_s": time.process_time() - c0}


def timed(key, fn):
    t, c = time.perf_counter(), time.process_time()
    fn()
    times[key + "_s"] = time.perf_counter() - t
    times[key + "_cpu_s"] = time.process_time() - c


timed("rhs", lambda: model.rhs(x, 0.4, P, np.empty(model.N_KSTATE)))
timed("env_force", lambda: model.env_force(0.1, 0.0, P))
timed("integrate_period", lambda: model.integrate_period(x, 0.4, P, 50, 2e-4))
timed("integrate_open_loop", lambda: model.integrate_open_loop(x, np.full(3, 0.4), P, 50, 2e-4))
timed("integrate_batch", lambda: model.integrate_batch(np.tile(x, (2, 1)), np.full(3, 0.4), np.tile(P, (2, 1)),
                                                       50, 2e-4))
from workbench.rig.valve import ValveRig
rig = ValveRig(p, noise=False)
rig.start(1000.0)
timed("valve_first_step", lambda: rig.step(0.0))
times["total_s"] = time.perf_counter() - t0
times["total_cpu_s"] = time.process_time() - c0
times["rig_file"] = model.__file__
print(json.dumps(times))
"""


def _run(cache_dir: str, pythonpath: str | None) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join([pythonpath, *filter(None, [os.environ.get("PYTHONPATH")])])
    done = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    other = sys.argv[1] if len(sys.argv) > 1 else None
    out = OUT if other is None else OUT.with_name(f"rig_compile_time_{Path(other).name}.json")
    with tempfile.TemporaryDirectory() as cache:
        cold = _run(cache, other)
        warm = _run(cache, other)
        n_files = sum(1 for _ in Path(cache).rglob("*.nbi"))
    result = {"benchmark": "rig_compile_time",
              "measured": "first-call times of the rig kernels in a fresh interpreter, cold then warm numba cache",
              "cold": cold, "warm": warm, "n_cache_index_files": n_files,
              "load_average": list(os.getloadavg()), "cpu_count": os.cpu_count()}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
