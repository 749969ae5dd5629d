"""`workbench run` (the default, the seed paper's campaign) from an empty store, then again.

Measures, each as a subprocess of the installed ``workbench`` command, in one run of this script:

* the bare CLI start (``workbench --version``, median of several),
* the first run from an empty store (every stage computed) with each stage's share,
* the cached rerun (every stage a cache hit; goal under 1 s and under 3x the bare CLI start),
  median of several,
* a run with one design parameter changed (only design, validate and report recomputed).

``--cold`` points numba at an empty cache folder (``NUMBA_CACHE_DIR``) so that the first run also
pays every compilation, as on a fresh clone; without it the cache next to the sources is used.
``--campaign short`` measures the CI campaign instead. The machine's load average is recorded
before every measurement. Writes ``benchmarks/results/pipeline_run[_cold][_short].json``.

Run: ``python benchmarks/pipeline_run.py [--cold] [--campaign short]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RESULTS = Path(__file__).parent / "results"


def workbench_command() -> list[str]:
    exe = Path(sys.executable).with_name("workbench")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "workbench.pipelines"]


def timed(args: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """(wall s, 1-min load average before, stdout) of one subprocess."""
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    out = subprocess.run(args, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed ({out.returncode}):\n{out.stderr[-3000:]}")
    return wall, load, out.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cold", action="store_true", help="empty numba cache: the first run compiles")
    ap.add_argument("--campaign", default=None, help="campaign name or TOML (default: the paper's)")
    ap.add_argument("--repeats", type=int, default=5, help="repeats of the cached rerun and --version")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="wb-bench-"))
    wb = workbench_command()
    env = {**os.environ, "WORKBENCH_STORE": str(tmp / "store"), "COLUMNS": "200"}
    if args.cold:
        env["NUMBA_CACHE_DIR"] = str(tmp / "numba-cache")
    campaign = [args.campaign] if args.campaign else []
    try:
        version = [timed([*wb, "--version"], env) for _ in range(args.repeats)]
        first_s, first_load, first_out = timed([*wb, "-q", "run", *campaign, "--json"], env)
        first = json.loads(first_out)
        cached = [timed([*wb, "-q", "run", *campaign, "--json"], env) for _ in range(args.repeats)]
        second = json.loads(cached[-1][2])
        camp = tmp / "seed1.toml"
        base = 'name = "seed1"\n[design]\nseed = 1\n'
        if args.campaign == "short":
            base = ('name = "seed1"\n[acquire.prbs]\nn_bits = 7\n[validate]\nscenarios = "short"\n'
                    'baselines = ["pid75"]\n[design]\nseed = 1\n')
        camp.write_text(base)
        changed_s, changed_load, changed_out = timed([*wb, "-q", "run", str(camp), "--json"], env)
        changed = json.loads(changed_out)
        version_s = statistics.median(v[0] for v in version)
        cached_s = statistics.median(c[0] for c in cached)
        stage_s = first["timings_s"]
        result = {
            "what": f"workbench run {args.campaign or 'paper (default)'}: first run from an empty store, cached "
                    "reruns, one design parameter changed; subprocess wall time of the installed command",
            "numba_cache": "empty (cold: every kernel compiles in the first run)" if args.cold else "warm",
            "machine": {"python": platform.python_version(), "machine": platform.machine(),
                        "cpus": os.cpu_count()},
            "cli_start_s": {"median": version_s, "all": [v[0] for v in version],
                            "load_avg_1min": [v[1] for v in version]},
            "first_run_s": first_s,
            "first_run_load_avg_1min": first_load,
            "first_run_stage_s": stage_s,
            "first_run_stage_share": {k: v / sum(stage_s.values()) for k, v in stage_s.items()},
            "first_run_computed": first["computed"],
            "cached_run_s": {"median": cached_s, "all": [c[0] for c in cached],
                             "load_avg_1min": [c[1] for c in cached]},
            "cached_run_computed": second["computed"],
            "cached_over_cli_start": cached_s / version_s,
            "goals": {"cached_run_s": 1.0, "cached_over_cli_start": 3.0, "first_run_s": 60.0 if args.cold else 30.0},
            "one_design_param_changed_s": changed_s,
            "one_design_param_changed_load_avg_1min": changed_load,
            "one_design_param_changed_computed": [r["stage"] for r in changed["results"] if not r["cached"]],
        }
        RESULTS.mkdir(exist_ok=True)
        name = "pipeline_run" + ("_cold" if args.cold else "") + (f"_{args.campaign}" if args.campaign else "")
        (RESULTS / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
        print(json.dumps(result, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
