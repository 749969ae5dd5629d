"""Screenshots of an HTML report for the README: the summary and the Nichols chart.

    .venv/bin/python docs/screenshots.py STORE/reports/<id>.html [--out docs/img]

Renders the report in the Debian Chromium (``/usr/bin/chromium``, installed by
``tests/system-deps.sh``) through Playwright, the same way the browser test does, and writes
``report_summary.png`` and ``report_nichols.png`` (palette PNGs, a few hundred KB at most).
"""

from __future__ import annotations

import argparse
import io
import logging
from pathlib import Path

from PIL import Image
from playwright.sync_api import sync_playwright

log = logging.getLogger("screenshots")

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SHOTS = {"report_summary.png": "#summary", "report_nichols.png": "#fig-nichols"}
MAX_HEIGHT_PX = 1400


def _save_small(png: bytes, path: Path) -> None:
    """Quantised to a 128-colour palette (the report is flat colours and text: nothing is lost)."""
    img = Image.open(io.BytesIO(png)).convert("RGB")
    if img.height > MAX_HEIGHT_PX:
        img = img.crop((0, 0, img.width, MAX_HEIGHT_PX))
    img.quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", type=Path)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "img")
    ap.add_argument("--width", type=int, default=1360)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": args.width, "height": 900})
            page.goto(args.report.resolve().as_uri(), wait_until="load")
            for name, selector in SHOTS.items():
                _save_small(page.locator(selector).screenshot(), args.out / name)
                print(f"{args.out / name}: {(args.out / name).stat().st_size / 1024:.0f} KB")
        finally:
            browser.close()


if __name__ == "__main__":
    main()
