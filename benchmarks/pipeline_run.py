"""`workbench run` (the default, the seed paper's campaign) from an empty store, then again.

Measures the wall time of the first run (every stage computed), of the second run (every stage a
cache hit; goal under 3 s) and of a run with one design parameter changed (only design, validate
and report recomputed), each as a subprocess of the installed command, and the per-stage timings
the first run reports. Writes ``benchmarks/results/pipeline_run.json``.

Run: ``python benchmarks/pipeline_run.py`` (about 2 minutes on 2 cores).
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).parent / "results" / "pipeline_run.json"


def run(store: Path, *args: str) -> tuple[float, dict]:
    env = {**os.environ, "WORKBENCH_STORE": str(store), "COLUMNS": "200"}
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "workbench.pipelines", "-q", "run", *args, "--json"], env=env,
                         capture_output=True, text=True, check=True)
    return time.perf_counter() - t0, json.loads(out.stdout)


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="wb-bench-"))
    try:
        store = tmp / "store"
        first_s, first = run(store)
        second_s, second = run(store)
        camp = tmp / "seed1.toml"
        camp.write_text("[design]\nseed = 1\n")
        changed_s, changed = run(store, str(camp))
        result = {
            "what": "workbench run, default campaign (3 PRBS experiments of 230 s, identification, QFT design, "
                    "validation of 8 scenarios x 4 controllers, report), subprocess wall time",
            "machine": {"python": platform.python_version(), "machine": platform.machine(),
                        "cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]},
            "first_run_s": first_s,
            "first_run_stage_s": first["timings_s"],
            "first_run_computed": first["computed"],
            "second_run_s": second_s,
            "second_run_computed": second["computed"],
            "second_run_goal_s": 3.0,
            "one_design_param_changed_s": changed_s,
            "one_design_param_changed_computed": [r["stage"] for r in changed["results"] if not r["cached"]],
        }
        OUT.parent.mkdir(exist_ok=True)
        OUT.write_text(json.dumps(result, indent=2))
        print(json.dumps(result, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
