"""Report build time and size: the HTML of a campaign's validate version, built from its store.

Run: python benchmarks/report_build.py STORE [REF]   → benchmarks/results/report_build.json
(``REF`` defaults to ``latest:validate``; make a store with ``workbench --store STORE run short``).
Measures, after one warm-up build (imports, numba, fonts), the wall and CPU time of each of three
builds and the size of the file, with the machine load (``os.getloadavg``) before and after.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

from workbench.datasets import Store
from workbench.pipelines.report.build import report_html
from workbench.pipelines.stages import STAGE_PREFIXES

RESULTS = Path(__file__).resolve().parent / "results" / "report_build.json"


def main() -> None:
    root = Path(sys.argv[1])
    ref = sys.argv[2] if len(sys.argv) > 2 else "latest:validate"
    store = Store(root, stage_prefixes=STAGE_PREFIXES)
    vid = store.resolve(ref)
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    html = report_html(store, vid)
    first_s = time.perf_counter() - t0
    wall, cpu = [], []
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        html = report_html(store, vid)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    out = {
        "version": vid, "html_bytes": len(html.encode()), "n_img": html.count("<img "),
        "n_inline_svg": html.count('class="fig zoom"><svg'),
        "first_build_s": first_s, "build_wall_s": wall, "build_cpu_s": cpu,
        "median_wall_s": statistics.median(wall), "median_cpu_s": statistics.median(cpu),
        "loadavg_before": load_before, "loadavg_after": os.getloadavg(),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
