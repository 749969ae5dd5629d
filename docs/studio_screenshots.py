"""Screenshots of the QFT studio for the README: the shaping view on the paper's problem (the
Nichols chart, G and F, the pole-zero view, the dense check, the readouts, the Bode, prefilter and
step-response views) and the store view (a design's lineage graph and its report), taken in
headless Chromium (the system's, through Playwright) from a real server.

    python docs/studio_screenshots.py [--store PATH]   # writes docs/img/studio_shaping.png, studio_store.png
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", type=Path, help="store to browse (default: a new one with the paper's G saved)")
    ap.add_argument("--out", type=Path, default=HERE / "img")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    tmp = tempfile.mkdtemp(prefix="studio_shots_")
    store = args.store or Path(tmp) / "store"
    proc = subprocess.Popen([sys.executable, "-m", "workbench.pipelines", "--store", str(store), "studio",
                             "--no-browser", "--port", "0"], stdout=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().strip()
        args.out.mkdir(parents=True, exist_ok=True)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=shutil.which("chromium") or "/usr/bin/chromium", args=ARGS)
            page = browser.new_page(viewport={"width": 1300, "height": 1000})
            page.goto(url + "#shape")
            page.wait_for_selector("body[data-ready=shape]", state="attached", timeout=600_000)
            saved = None
            if args.store is None:  # a store with one version to show: the paper's G, saved from the page
                page.click("#save")
                page.wait_for_selector("#saved", timeout=600_000)
                saved = page.get_attribute("#saved", "data-id")
            page.wait_for_function("Number(document.body.dataset.bands || 0) > 0", timeout=600_000)
            page.screenshot(path=str(args.out / "studio_shaping.png"), full_page=True)
            if saved is not None:  # and its report, for the store view
                subprocess.run([sys.executable, "-m", "workbench.pipelines", "--store", str(store), "-q",
                                "report", saved], check=True, stdout=subprocess.DEVNULL)
            page.goto(url.split("?")[0] + "#store")
            page.wait_for_selector("body[data-ready=store]", state="attached", timeout=60_000)
            first = page.locator("#catalog tr[data-id^=dsg]" if saved is None else f"#catalog tr[data-id='{saved}']").first
            if first.count():
                first.click()
                page.wait_for_selector("#lineage svg", timeout=60_000)
            page.set_viewport_size({"width": 1300, "height": 1250})
            page.wait_for_timeout(1500)  # the report's frame loads
            page.screenshot(path=str(args.out / "studio_store.png"), full_page=False)
            browser.close()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
        shutil.rmtree(tmp, ignore_errors=True)
    for name in ("studio_shaping.png", "studio_store.png"):
        print(args.out / name, os.path.getsize(args.out / name), "bytes")


if __name__ == "__main__":
    main()
