"""Responsiveness of the QFT studio: what a drag costs in the page, and the dense check over HTTP.

The page's drag update is timed in headless Chromium (the system's, through Playwright) with
performance.now() around the page's own update handler, the one a mouse move calls: the gain
(``studio.setOffset``) and a zero's corner (the element changed, then ``studio.draw``). The handler
redraws the Nichols chart's loop and the bound readouts (``*_handler_ms``); the pole-zero and Bode
views follow at the next animation frame (``*_all_views_ms``: from the handler's start until they
are drawn). The dense check is ``POST /api/check``
for the paper's problem (the paper's G and F over the paper's family, 600 frequencies), the same
document as ``workbench design check --json``, timed end to end from a client on the same machine.
Medians of N; the machine's load averages are recorded before and after (2 shared cores: read the
numbers with them).

Run: python benchmarks/studio_latency.py [--n 50] [--n-check 20]  → benchmarks/results/studio_latency.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "studio_latency.json"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]

DRAG_JS = """async ([n, what]) => {
  const s = window.studio, S = s.state, out = [];
  document.getElementById("auto-bands").checked = false;  // no server request while timing the page
  const iz = S.G.findIndex((e) => e.kind === "real_zero");
  const w0 = iz >= 0 ? S.G[iz].w : 1;
  for (let i = 0; i < n; i++) {
    const t0 = performance.now();
    if (what === "gain") s.setOffset(((i % 20) - 10) * 0.5);
    else { S.G[iz].w = w0 * (1 + 0.02 * ((i % 10) - 5)); s.draw(); }
    const handler = performance.now() - t0;
    // the pole-zero and Bode views follow at the next frame; then the browser paints
    await new Promise((r) => requestAnimationFrame(() => setTimeout(r, 0)));
    out.push([handler, S.sideDoneAt - t0]);
  }
  return out;
}"""


def stats(xs: list[float]) -> dict[str, float]:
    ys = sorted(xs)
    return {"n": len(ys), "median": statistics.median(ys), "p90": ys[int(0.9 * (len(ys) - 1))],
            "min": ys[0], "max": ys[-1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="drag updates timed per kind")
    ap.add_argument("--n-check", type=int, default=20, help="dense-check requests timed")
    ap.add_argument("--out", type=Path, default=RESULTS, help="where the JSON goes")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    out: dict = {"what": "workbench studio: page drag update (Chromium) and dense check over HTTP",
                 "machine": {"platform": platform.platform(), "python": sys.version.split()[0],
                             "cpu_count": os.cpu_count(), "loadavg_at_start": os.getloadavg()}}
    tmp = tempfile.mkdtemp(prefix="studio_bench_")
    proc = subprocess.Popen([sys.executable, "-m", "workbench.pipelines", "--store", str(Path(tmp) / "store"),
                             "studio", "--no-browser", "--port", "0"], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    try:
        url = proc.stdout.readline().strip()
        base, token = url.split("/?token=")
        t0 = time.perf_counter()
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=shutil.which("chromium") or "/usr/bin/chromium", args=ARGS)
            page = browser.new_page(viewport={"width": 1300, "height": 1000})
            page.goto(url + "#shape")
            page.wait_for_selector("body[data-ready=shape]", state="attached", timeout=900_000)
            out["first_problem_s"] = time.perf_counter() - t0  # templates and bounds, once per server
            out["browser"] = browser.version
            page.wait_for_function("Number(document.body.dataset.bands || 0) > 0", timeout=900_000)
            for what in ("gain", "zero"):
                page.evaluate(DRAG_JS, [5, what])  # warm up
                timed = page.evaluate(DRAG_JS, [args.n, what])
                out[f"drag_{what}_handler_ms"] = stats([h for h, _ in timed])  # Nichols chart and readouts
                out[f"drag_{what}_all_views_ms"] = stats([a for _, a in timed])  # + pole-zero and Bode views
            problem = page.evaluate("({G: window.studio.state.problem.G, F: window.studio.state.problem.F})")
            browser.close()
        body = json.dumps({"family": "paper", "spec": "paper", "G": {"elements": problem["G"]},
                           "F": {"elements": problem["F"]}}).encode()
        times = []
        for i in range(args.n_check + 1):
            req = urllib.request.Request(base + "/api/check", method="POST", data=body,
                                         headers={"X-Workbench-Token": token, "Content-Type": "application/json"})
            t1 = time.perf_counter()
            with urllib.request.urlopen(req, timeout=600) as r:
                doc = json.load(r)
            if i:  # the first request builds nothing more than the others, but warms the caches
                times.append(1000 * (time.perf_counter() - t1))
        out["dense_check_http_ms"] = stats(times)
        out["dense_check_grid"] = {"n_plants": doc["n_plants"], "n_omega": doc["n_omega"], "passed": doc["passed"]}
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(tmp, ignore_errors=True)
    out["machine"]["loadavg_at_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
