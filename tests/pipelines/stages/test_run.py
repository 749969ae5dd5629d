"""The whole pipeline end to end through the CLI on the simulated rig: the short campaign.

One store is shared by the module (a copy of the session's short campaign, run once from empty);
the tests then check the cache, the report, the lineage and the resume after a kill.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from html.parser import HTMLParser
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.conftest import copy_store
from workbench.datasets import Store
from workbench.pipelines.cli.app import app

ENV = {"COLUMNS": "250"}


@pytest.fixture(scope="module")
def campaign_store(short_campaign, tmp_path_factory):
    """(root, summary) of this module's copy of the short campaign's store (``short_campaign`` in
    tests/conftest.py: ``workbench run short --json`` from empty, once per session); the tests
    here run more campaigns into it."""
    src, summary = short_campaign
    return copy_store(src, tmp_path_factory.mktemp("store") / "store", summary)


def test_first_run_computes_every_stage(campaign_store):
    _root, summary = campaign_store
    stages = [r["stage"] for r in summary["results"]]
    assert stages == ["acquire"] * 3 + ["identify", "design", "validate", "report"]
    assert summary["computed"] == len(stages)
    assert all(r["status"] == "complete" for r in summary["results"])
    assert Path(summary["report"]).is_file()


def test_second_run_is_all_cache_hits(campaign_store):
    root, first = campaign_store
    res = CliRunner(env=ENV).invoke(app, ["--store", str(root), "-q", "run", "short", "--json"])
    assert res.exit_code == 0, res.output
    second = json.loads(res.stdout)
    assert second["computed"] == 0
    assert [r["id"] for r in second["results"]] == [r["id"] for r in first["results"]]


#: Libraries a cache hit must not load (they cost most of the start-up of a stage that computes).
HEAVY = ("numpy", "scipy", "pandas", "pyarrow", "control", "matplotlib", "numba", "mcap")


def _loaded_heavy(importtime_stderr: str) -> set[str]:
    """Top-level packages of ``HEAVY`` named in ``python -X importtime`` output."""
    names = {line.rsplit("|", 1)[-1].strip() for line in importtime_stderr.splitlines() if "|" in line}
    return {n.split(".")[0] for n in names} & set(HEAVY)


def test_a_cached_run_loads_no_numerical_library(campaign_store):
    """The cache-hit path (CLI, campaign, preflight, every stage's key and lookup, the summary)
    imports neither numpy nor anything above it: they load only when a stage computes."""
    root, first = campaign_store
    out = subprocess.run([sys.executable, "-X", "importtime", "-m", "workbench.pipelines", "--store", str(root),
                          "-q", "run", "short", "--json"], capture_output=True, text=True, env={**os.environ, **ENV})
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout)["computed"] == 0
    assert _loaded_heavy(out.stderr) == set()


def test_preflight_and_the_stage_modules_load_no_numerical_library():
    code = ("from workbench.pipelines.config.campaign import load_campaign\n"
            "from workbench.pipelines.stages import acquire, design, identify, report, run, validate\n"
            "for name in ('paper', 'short'):\n"
            "    c = load_campaign(name)\n"
            "    run.preflight(c)\n"
            "    params = acquire.load_rig_params(c.acquire.rig_params)\n"
            "    acquire.experiment_params(c.acquire, 30e3) | {'rig_params': params.digest()}\n")
    out = subprocess.run([sys.executable, "-X", "importtime", "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert _loaded_heavy(out.stderr) == set()


def test_changing_one_parameter_recomputes_only_what_depends_on_it(campaign_store, tmp_path):
    root, first = campaign_store
    camp = tmp_path / "c.toml"
    camp.write_text('name = "short"\n[acquire.prbs]\nn_bits = 7\n[validate]\nscenarios = "short"\n'
                    'baselines = ["pid75"]\n[design]\nseed = 1\n')
    res = CliRunner(env=ENV).invoke(app, ["--store", str(root), "-q", "run", str(camp), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    by_stage = {r["stage"]: r for r in out["results"]}
    assert all(r["cached"] for r in out["results"] if r["stage"] in ("acquire", "identify"))
    assert not by_stage["design"]["cached"] and not by_stage["validate"]["cached"]


def test_lineage_and_verify(campaign_store):
    root, summary = campaign_store
    val = next(r["id"] for r in summary["results"] if r["stage"] == "validate")
    store = Store(root)
    lin = store.lineage(val)
    assert set(lin["stage"]) == {"validate", "design", "identify", "acquire"}
    assert store.verify().ok


class _Images(HTMLParser):
    def __init__(self):
        super().__init__()
        self.srcs: list[str] = []

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.srcs.append(dict(attrs).get("src", ""))


def test_report_embeds_every_figure(campaign_store):
    """The validation stage's stored figures are all embedded; the identify and design figures are
    drawn by the report from the stored artefacts (fits, FRF, Nichols chart, templates, Bode...)."""
    from workbench.pipelines.report.build import DESIGN_FIGURES

    root, summary = campaign_store
    html = Path(summary["report"]).read_text()
    parser = _Images()
    parser.feed(html)
    store = Store(root)
    stored_png: list[str] = []
    stored_svg: list[str] = []
    for r in summary["results"]:
        if r["stage"] in ("validate", "energy"):
            for name in store.load(r["id"]).manifest.get("figures", {}):
                (stored_svg if name.endswith(".svg") else stored_png).append(name)
    n_ident = 1  # the FRF; the fits (long traces) are inline SVG, zoomable
    assert all(f'<figure id="fig-fit-{i}" class="fig zoom"><svg' in html for i in range(3))
    # the ladders and envelopes (long traces) are stored as SVG and embedded inline, zoomable
    assert len(stored_svg) >= 3 and "fig_ladder_50kN.svg" in stored_svg and stored_png == ["fig_comparison.png"]
    assert all(f'<figure id="stored-{Path(n).stem}" class="fig zoom"><svg' in html for n in stored_svg)
    assert len(parser.srcs) == len(stored_png) + n_ident + len(DESIGN_FIGURES)
    assert all(s.startswith("data:image/png;base64,") for s in parser.srcs)
    assert html.count('id="stored-') == len(stored_png) + len(stored_svg)
    assert "QFT against" in html and "Lineage" in html


def test_killed_run_resumes_from_the_last_published_version(campaign_store, tmp_path):
    """SIGKILL the campaign once a stage has been published in this run; the rerun reuses it.

    The store starts as a copy of the module's campaign without its validation and report (so the
    killed run computes the validation, publishes it and is killed while the report is built: the
    rerun must find the validation and everything before it in the cache)."""
    import shutil

    src, summary = campaign_store
    root = tmp_path / "store"
    shutil.copytree(src, root)
    val_id = next(r["id"] for r in summary["results"] if r["stage"] == "validate")
    Store(root).remove(val_id, cascade=True)
    kept = set(Store(root).catalog()["id"])
    env = {**os.environ, **ENV, "WORKBENCH_STORE": str(root)}
    proc = subprocess.Popen([sys.executable, "-m", "workbench.pipelines", "-q", "run", "short"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    published: list[str] = []
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            cat = Store(root).catalog()
            published = [i for i in cat["id"] if i not in kept]
            if published:
                break
            time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert published, "nothing was published before the kill"
    res = CliRunner(env=ENV).invoke(app, ["--store", str(root), "-q", "run", "short", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    cached = [r["id"] for r in out["results"] if r["cached"]]
    assert set(published) <= set(cached)
    assert val_id in published   # the same content gets the same id
    assert Store(root).verify().ok


def test_bad_campaign_file_is_named(tmp_path):
    camp = tmp_path / "c.toml"
    camp.write_text("[validate]\nbaseline = ['pid75']\n")
    res = CliRunner(env=ENV).invoke(app, ["--store", str(tmp_path / "s"), "run", str(camp)])
    assert res.exit_code == 1
    assert re.search(r"unknown key 'validate.baseline'.*did you mean 'baselines'", res.output)


#: The Debian Chromium (tests/system-deps.sh installs it) driven by Playwright; never a downloaded browser.
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]

#: In the page: the page's width, the elements sticking out of it (outside a scroll box), the
#: figures (loaded images, inline SVG), the summary and any request that left the file.
_LAYOUT_JS = """() => {
  const width = document.documentElement.clientWidth;
  const inScrollBox = (el) => {
    for (let p = el.parentElement; p; p = p.parentElement) {
      const ox = getComputedStyle(p).overflowX;
      if (ox === 'auto' || ox === 'scroll' || ox === 'hidden') return true;
    }
    return false;
  };
  const wide = [];
  for (const el of document.body.querySelectorAll('*')) {
    const r = el.getBoundingClientRect();
    if (r.width > 0 && r.right > width + 0.5 && !inScrollBox(el))
      wide.push(el.tagName + (el.id ? '#' + el.id : '') + '.' + el.className + ' ' + Math.round(r.right));
  }
  const figures = {};
  for (const f of document.querySelectorAll('figure[id]')) {
    const img = f.querySelector('img');
    figures[f.id] = img ? (img.complete && img.naturalWidth > 0) : !!f.querySelector('svg');
  }
  const summary = document.getElementById('summary');
  const first = document.querySelector('section');
  return {width, scrollWidth: document.documentElement.scrollWidth, wide, figures,
          summary: summary ? summary.innerText : null, firstSection: first ? first.id : null,
          scrollBoxes: document.querySelectorAll('.tbl').length,
          details: Array.from(document.querySelectorAll('details > summary')).map(s => s.innerText)};
}"""


@pytest.mark.parametrize("viewport_width", [1280, 800])
def test_report_renders_in_headless_chromium(campaign_store, viewport_width):
    """The campaign's report as a browser shows it: nothing wider than the page (wide tables scroll
    inside their box), every figure present and decoded, the summary first, the file self-contained."""
    from playwright.sync_api import sync_playwright

    from workbench.pipelines.report.build import DESIGN_FIGURES

    _root, summary = campaign_store
    path = Path(summary["report"])
    assert path.stat().st_size < 10 * 2**20
    requests: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": viewport_width, "height": 900})
            page.on("request", lambda r: requests.append(r.url))
            page.goto(path.as_uri(), wait_until="load")
            out = page.evaluate(_LAYOUT_JS)
            # a long trace (a fit, a validation ladder) zooms under the wheel and a double click resets it
            zooms = []
            for fig_id in ("fig-fit-0", "stored-fig_ladder_50kN"):
                svg = page.locator(f"#{fig_id} svg")
                svg.scroll_into_view_if_needed()
                box = svg.bounding_box()
                assert box is not None
                home = svg.get_attribute("viewBox")
                page.mouse.move(box["x"] + 0.3 * box["width"], box["y"] + 0.2 * box["height"])
                page.mouse.wheel(0, -300)
                page.wait_for_function(f"(h) => document.querySelector('#{fig_id} svg').getAttribute('viewBox') !== h",
                                       arg=home)
                zoomed = [float(x) for x in (svg.get_attribute("viewBox") or "").split()]
                svg.dblclick()
                zooms.append((home, zoomed, svg.get_attribute("viewBox")))
            # the check itself: an element wider than the page outside a scroll box is seen
            page.evaluate("() => document.body.insertAdjacentHTML('beforeend', "
                          "'<p id=\"too-wide\" style=\"width: 3000px\">x</p>')")
            control = page.evaluate(_LAYOUT_JS)
        finally:
            browser.close()
    assert out["scrollWidth"] <= out["width"], out["wide"][:10]
    assert out["wide"] == []
    for home, zoomed, reset in zooms:
        width0 = float((home or "").split()[2])
        assert 0 < zoomed[2] < width0 and reset == home
    assert control["scrollWidth"] > control["width"] and any("too-wide" in w for w in control["wide"])
    figures = out["figures"]
    assert set(DESIGN_FIGURES) <= set(figures)
    assert {"fig-frf", "fig-fit-0", "fig-fit-1", "fig-fit-2"} <= set(figures)
    assert any(f.startswith("stored-fig_") for f in figures)  # the validation stage's figures
    assert all(figures.values()), [k for k, ok in figures.items() if not ok]
    assert out["firstSection"] == "summary" and out["summary"].lstrip().startswith("Summary")
    for what in ("Identified", "Designed", "Validated", "K [N/duty]", "T1 [s]", "holds"):
        assert what in out["summary"]
    assert any(d.startswith("all step metrics") for d in out["details"])
    assert out["scrollBoxes"] >= 5
    assert [u for u in requests if not u.startswith(("file:", "data:"))] == []
