"""The report of a sweep version (``workbench report SWP_ID``): its statistics tables and plots.

One small sweep (24 samples, two baselines, one short small-step scenario, one local worker) is
run once for the module; the report is built through the CLI and read back."""

from __future__ import annotations

import base64
import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest
from typer.testing import CliRunner

from workbench.datasets import Store
from workbench.pipelines.analysis.robustness import wilson_interval
from workbench.pipelines.cli.app import app
from workbench.pipelines.config.sweep import sweep_from_mapping
from workbench.pipelines.stages import STAGE_PREFIXES
from workbench.pipelines.stages.sweep import ClusterOptions, load_runs, sweep

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::ResourceWarning")

SWEEP = {
    "name": "report-test", "samples": 24, "sampler": "sobol", "seed": 3, "controllers": ["paper", "pid75"],
    "scenario": [{"name": "small", "stiffness_n_per_m": 50e3, "preload_n": 5000.0, "levels_n": [5300.0],
                  "step_duration_s": 1.5, "lead_s": 0.2, "kind": "small_steps", "envelope_check": True}],
    "spec": {"source": "paper"},
    # the compute delay makes some runs fail (overshoot, envelope): there is something to rank
    "params": {"stiffness_n_per_m": {"dist": "uniform", "low": 20e3, "high": 90e3},
               "moving_mass_kg": {"dist": "normal", "mean": 10.0, "std": 1.5},
               "compute_delay_samples": {"dist": "choice", "values": [0, 6]}},
}


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    root = tmp_path_factory.mktemp("store")
    store = Store(root, stage_prefixes=STAGE_PREFIXES)
    res = sweep(store, sweep_from_mapping(SWEEP), ClusterOptions(n_workers=1, chunk_size=12))
    version = store.load(res.id)
    out = CliRunner(env={"COLUMNS": "250"}).invoke(app, ["--store", str(root), "-q", "report", res.id, "--json"])
    assert out.exit_code == 0, out.output
    doc = json.loads(out.stdout)
    path = Path(doc["path"])
    return res.id, version, load_runs(version), path.read_text(encoding="utf-8"), path


class _Figures(HTMLParser):
    def __init__(self):
        super().__init__()
        self.figures: dict[str, str] = {}
        self._in: str | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "figure" and a.get("id"):
            self._in = a["id"]
        elif tag == "img" and self._in:
            self.figures[self._in] = a.get("src", "")

    def handle_endtag(self, tag):
        if tag == "figure":
            self._in = None


def test_the_report_has_a_sweep_section_with_its_plots(swept):
    vid, version, runs, html, _path = swept
    assert f'<section id="sweep-{vid}">' in html and "Robustness: Monte-Carlo sweep" in html
    parser = _Figures()
    parser.feed(html)
    for fig_id in ("fig-sweep-violation-0", "fig-sweep-worst-0"):
        src = parser.figures[fig_id]
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"


def test_pass_rates_carry_their_wilson_intervals(swept):
    vid, version, runs, html, _path = swept
    assert runs["feasible"].all()
    failed = {c: int((~g["passed"]).sum()) for c, g in runs.groupby("controller")}
    assert any(failed.values()) and any(n < 12 for n in failed.values()), failed  # failures and passes
    for controller, g in runs.groupby("controller"):
        k, n = int(g["passed"].sum()), len(g)
        lo, hi = wilson_interval(k, n)
        cell = f"{100 * k / n:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"
        vlo, vhi = 1 - hi, 1 - lo
        violation = f"{100 * (1 - k / n):.1f} [{100 * vlo:.1f}, {100 * vhi:.1f}]"
        section = html[html.index(f'<section id="sweep-{vid}">'):]
        assert cell in section and violation in section, (controller, cell)
        assert cell in html[:html.index("</section>")]  # also in the summary


def test_worst_runs_and_the_sensitivity_ranking_are_tabled(swept):
    vid, version, runs, html, _path = swept
    section = html[html.index(f'<section id="sweep-{vid}">'):]
    assert "Worst runs" in section and "failed specs" in section
    assert "moving mass [kg]" in section and "compute delay [samples]" in section  # units of the swept fields
    worst = version.tables["worst_runs"]
    worst_failed = worst[~worst["passed"]]
    assert len(worst_failed)
    # every worst run's sample number and seed is in the table (reproducible one by one)
    for r in worst_failed.itertuples():
        assert re.search(rf">{int(r.seed)}<", section), r.seed
    # the most influential parameter of a failure is named with its correlation
    sens = version.tables["sensitivity"]
    top = sens[(sens["spec"] == "all") & (sens["rank"] == 1)].dropna(subset=["spearman_rho"])
    assert len(top)
    for r in top.itertuples():
        assert f"{r.parameter} (ρ = {r.spearman_rho:+.2f}" in section
    assert "every rank correlation" in section and "every pass-rate row" in section


_LAYOUT_JS = """() => {
  const width = document.documentElement.clientWidth;
  const figures = {};
  for (const f of document.querySelectorAll('figure[id^="fig-sweep"]')) {
    const img = f.querySelector('img');
    figures[f.id] = !!img && img.complete && img.naturalWidth > 0;
  }
  return {width, scrollWidth: document.documentElement.scrollWidth, figures,
          boxes: document.querySelectorAll('section[id^="sweep-"] .tbl').length};
}"""


@pytest.mark.parametrize("viewport_width", [1280, 800])
def test_the_sweep_report_fits_the_page_in_headless_chromium(swept, viewport_width):
    """Wide tables (the worst runs, the ranking) scroll inside their box; every plot decodes."""
    from playwright.sync_api import sync_playwright

    *_, report = swept
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium",
                                     args=["--headless", "--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page(viewport={"width": viewport_width, "height": 900})
            page.goto(report.as_uri(), wait_until="load")
            out = page.evaluate(_LAYOUT_JS)
        finally:
            browser.close()
    assert out["scrollWidth"] <= out["width"]
    assert set(out["figures"]) == {"fig-sweep-violation-0", "fig-sweep-worst-0"} and all(out["figures"].values())
    assert out["boxes"] >= 4
