"""Throughput of Monte-Carlo sweeps: closed-loop runs per CPU second, and the Dask speed-up 1 -> 2 workers.

Measured on the paper's 20 s set-point ladder at 50 kN/m (the validation stage's ``ladder_50kN``),
controllers ``paper`` (the published G/F), ``pid75`` and ``pid30``, physics sampled as in the
built-in ``paper`` sweep (Sobol, seed 0):

* ``runs_per_cpu_s``: :func:`workbench.pipelines.stages.sweep.run_chunk` in this process on a
  chunk of ``--samples-cpu`` samples (after one warm-up chunk that loads the numba cache): runs per
  CPU second (``time.process_time``), wall and CPU time, and the first (cache-loading) chunk;
* ``speedup``: the same chunks through Dask, on a ``LocalCluster`` of 1 and then of 2
  single-threaded worker processes (each warmed up with one chunk first: numba loads its cache in
  every worker process), wall time of ``run_chunks`` for ``--samples-dask`` samples in chunks of
  ``--chunk``; speed-up = t(1) / t(2) (goal >= 1.8 on 2 idle cores);
* ``worker_first_chunk_s``: the first chunk in a fresh worker (the numba cache load cost).

``os.getloadavg()`` is recorded before and after each section (the machine may be shared: a
speed-up measured under load says little). Writes ``benchmarks/results/sweep.json``.
``--paper-store STORE`` also times the built-in ``paper`` sweep (``paper_sweep_wall_s``).
Run: ``python benchmarks/sweep.py [--samples-cpu 8] [--samples-dask 96] [--chunk 8] [--paper-store STORE]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "results" / "sweep.json"


def machine() -> dict:
    import dask
    import distributed
    import numba
    import numpy as np

    return {"platform": platform.platform(), "python": platform.python_version(), "cpu_count": os.cpu_count(),
            "numba": numba.__version__, "numpy": np.__version__, "dask": dask.__version__,
            "distributed": distributed.__version__}


def common_and_samples(n: int):
    import dataclasses

    from workbench.datasets import Store
    from workbench.pipelines.config.scenarios import paper_scenarios
    from workbench.pipelines.config.sweep import paper_sweep
    from workbench.pipelines.stages import sweep as S
    from workbench.pipelines.stages.acquire import load_rig_params

    ladder = next(s for s in paper_scenarios() if s.name == "ladder_50kN")
    d = dataclasses.replace(paper_sweep(), controllers=("paper", "pid75", "pid30"), scenarios=(ladder,),
                            samples=n, spec=dataclasses.replace(paper_sweep().spec, source="paper"))
    base = load_rig_params("")
    with tempfile.TemporaryDirectory() as tmp:
        ctr, designs = S._controllers(Store(tmp), d, base.ts_s, (base.duty_min, base.duty_max))
    judge = S._judge(d, designs, base.ts_s)
    samples = d.samples_table(base)
    names = tuple(c for c in samples.columns if c not in ("sample", "seed"))
    return S.SweepCommon(base.to_dict(), ctr, d.scenarios, judge, names), samples


def runs_per_cpu_s(n: int) -> dict:
    from workbench.pipelines.stages.sweep import run_chunk

    common, samples = common_and_samples(n + 2)
    t0, c0 = time.perf_counter(), time.process_time()
    run_chunk(common, samples.iloc[:2].reset_index(drop=True))
    first = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    chunk = samples.iloc[2:].reset_index(drop=True)
    t0, c0 = time.perf_counter(), time.process_time()
    df = run_chunk(common, chunk)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"runs": len(df), "scenario": "ladder_50kN (20 s)", "controllers": [c for c, _ in common.controllers],
            "wall_s": wall, "cpu_s": cpu, "runs_per_cpu_s": len(df) / cpu, "runs_per_wall_s": len(df) / wall,
            "warmup_chunk_2_samples": first, "safety_stops": int((df["aborted"] != "").sum())}


def dask_wall(n_workers: int, n: int, chunk: int) -> dict:
    from distributed import Client, LocalCluster

    from workbench.pipelines.stages.sweep import ClusterOptions, run_chunk, run_chunks

    common, samples = common_and_samples(n)
    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        warm = samples.iloc[:1].reset_index(drop=True)
        t0 = time.perf_counter()
        # one warm-up task per worker (numba loads its on-disk cache in every new process)
        futs = [client.submit(run_chunk, common, warm, workers=[w], pure=False) for w in client.scheduler_info()["workers"]]
        client.gather(futs)
        first = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run_chunks(common, samples, cache_dir=Path(tmp), code_version="bench",
                       options=ClusterOptions(scheduler=cluster.scheduler_address, chunk_size=chunk))
            wall = time.perf_counter() - t0
    runs = len(samples) * len(common.controllers)
    return {"workers": n_workers, "runs": runs, "chunk": chunk, "wall_s": wall, "runs_per_wall_s": runs / wall,
            "worker_first_chunk_s": first}


def paper_sweep_wall(store: Path) -> dict:
    """Wall time of the built-in ``paper`` sweep, a subprocess of the installed command."""
    import shutil
    import subprocess

    exe = Path(sys.executable).with_name("workbench")
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "store"
        shutil.copytree(store, copy, ignore=shutil.ignore_patterns("sweep-chunks", "reports"))
        load0 = os.getloadavg()
        t0 = time.perf_counter()
        out = subprocess.run([str(exe), "--store", str(copy), "-q", "sweep", "paper", "--force", "--json"],
                             capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if out.returncode != 0:
            raise SystemExit(f"workbench sweep paper failed:\n{out.stderr[-3000:]}")
        doc = json.loads(out.stdout)
    runs = sum(r["runs"] for r in doc["pass_rates"] if r["spec"] == "all")
    return {"wall_s": wall, "runs": runs, "runs_per_wall_s": runs / wall, "loadavg_before": load0,
            "loadavg_after": os.getloadavg(), "sweep_id": doc["id"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples-cpu", type=int, default=8)
    ap.add_argument("--samples-dask", type=int, default=96)
    ap.add_argument("--chunk", type=int, default=8)
    ap.add_argument("--paper-store", type=Path, default=None, metavar="STORE",
                    help="also time `workbench sweep paper` (1000 samples x 4 controllers) on a copy of STORE, "
                         "which must hold a design (`workbench run`); the copy has no chunk cache")
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    out: dict = {"what": "closed-loop runs of the paper's 20 s ladder per CPU second, and the Dask speed-up "
                         "from 1 to 2 worker processes", "machine": machine()}
    load0 = os.getloadavg()
    out["runs_per_cpu_s"] = {**runs_per_cpu_s(args.samples_cpu), "loadavg_before": load0,
                             "loadavg_after": os.getloadavg()}
    print(json.dumps(out["runs_per_cpu_s"], indent=1), file=sys.stderr)
    res = {}
    for k in (1, 2):
        load0 = os.getloadavg()
        res[k] = {**dask_wall(k, args.samples_dask, args.chunk), "loadavg_before": load0,
                  "loadavg_after": os.getloadavg()}
        print(json.dumps(res[k], indent=1), file=sys.stderr)
    out["speedup"] = {"one_worker": res[1], "two_workers": res[2],
                      "speedup_1_to_2": res[1]["wall_s"] / res[2]["wall_s"], "goal": 1.8}
    out["paper_sweep_wall_s"] = paper_sweep_wall(args.paper_store) if args.paper_store else None
    out["notes"] = ["paper_sweep_wall_s: `workbench sweep paper --force` on a copy of --paper-store without its "
                    "chunk cache (a LocalCluster of one worker per core); null when --paper-store is not given.",
                    "Load averages are os.getloadavg() on a 2-core machine shared with other jobs: a speed-up "
                    "under a load above the core count is not the code's."]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(OUT, file=sys.stderr)


if __name__ == "__main__":
    main()
