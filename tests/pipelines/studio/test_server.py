"""``workbench studio`` as a real subprocess on 127.0.0.1 (real HTTP) on a copy of a store holding
the short campaign (``workbench run short``, built once per session: ``short_campaign`` in
tests/conftest.py), and the page in a real headless Chromium (Playwright driving the system's
/usr/bin/chromium; no browser download): the shaping view opens the campaign's design version
(``latest:design``) and its Nichols chart shows that version's bounds (its stored bounds table)
and loop; dragging the gain, editing a zero, dragging another in the pole-zero view and a pole's
marker along the loop change the readouts to the server's Python computation for the new G (within
0.01 dB); "save" in the page publishes a design version that ``workbench ls`` lists with its check
result; the automatic shaping runs from the page and its result replaces G; the store view lists
the catalog with the campaign's versions, renders the campaign's report, draws the lineage and
compares the two designs on one Nichols chart among their bounds; the shaping view opens the
user's own family, spec and controller files."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import copy_store
from workbench.design import Spec

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def server(short_campaign, tmp_path_factory):
    """The studio serving a copy of the short campaign's store (the browser test saves into it)."""
    src, summary = short_campaign
    root, summary = copy_store(src, tmp_path_factory.mktemp("studio_srv") / "store", summary)
    proc = subprocess.Popen([sys.executable, "-m", "workbench.pipelines", "--store", str(root), "studio",
                             "--no-browser", "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("http://127.0.0.1:") and "?token=" in url, (url, proc.stderr.read())
        yield url, root, summary
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _post(base: str, token: str, path: str, body: dict):
    req = urllib.request.Request(base + path, method="POST", data=json.dumps(body).encode(),
                                 headers={"X-Workbench-Token": token, "Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=600) as r:
        return json.load(r)


def _cli(root, *args):
    res = subprocess.run([sys.executable, "-m", "workbench.pipelines", "--store", str(root), *args],
                         capture_output=True, text=True, timeout=600, env={**os.environ, "COLUMNS": "250"})
    assert res.returncode == 0, (args, res.stderr)
    return res


def _drag(page, at: dict, dx: float, dy: float) -> None:
    """Press the mouse at the page pixel ``at`` ({"x", "y"}), move it by (dx, dy) in steps, release."""
    page.mouse.move(at["x"], at["y"])
    page.mouse.down()
    page.mouse.move(at["x"] + dx, at["y"] + dy, steps=6)
    page.mouse.up()


def _readouts_match_python(page, base: str, token: str, g: list[dict]) -> int:
    """The page's readouts against the server's Python computation for ``g`` on the page's problem
    (within 0.01 dB); how many margins were compared."""
    shown = page.evaluate("""() => { const out = {};
        for (const td of document.querySelectorAll('#readouts td')) out[td.id] = td.dataset.margin;
        return out; }""")
    ref = page.evaluate("({family: window.studio.state.problem.family, spec: window.studio.state.problem.spec})")
    want = _post(base, token, "/api/readouts", {**ref, "G": {"elements": g}})["margin_db"]
    n_compared = 0
    for spec, values in want.items():
        for i, v in enumerate(values):
            got = shown[f"ro-{spec}-{i}"]
            if v is None:
                assert got == ""
            else:
                assert abs(float(got) - v) < 0.01, (spec, i, got, v)
                n_compared += 1
    return n_compared


def _get(url: str, headers: dict | None = None):
    return urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=60)


def test_the_server_listens_on_loopback_and_wants_its_token(server):
    url, _root, summary = server
    base, token = url.split("/?token=")
    with pytest.raises(urllib.error.HTTPError) as err:
        _get(base + "/api/versions")
    assert err.value.code == 401
    with pytest.raises(urllib.error.HTTPError) as err:
        _get(base + "/api/problem", {"X-Workbench-Token": token[:-1]})
    assert err.value.code == 401
    with _get(base + "/api/versions", {"X-Workbench-Token": token}) as r:
        assert sorted(row["id"] for row in json.load(r)) == sorted(r["id"] for r in summary["results"])
    with _get(url) as r:  # the printed URL opens the page and sets the cookie
        assert r.status == 200 and "workbench_studio_token" in r.headers.get("set-cookie", "")


def test_a_remote_bind_needs_allow_remote(tmp_path):
    res = subprocess.run([sys.executable, "-m", "workbench.pipelines", "--store", str(tmp_path / "s"), "studio",
                          "--no-browser", "--port", "0", "--host", "0.0.0.0"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 1 and "--allow-remote" in res.stderr



def _load(page, **fields: str) -> dict:
    """Fill the shaping view's problem fields, press "load" and wait for the new problem."""
    page.evaluate("document.body.dataset.ready = ''")
    for name in ("family", "spec", "controller", "version"):
        if name in fields:
            page.fill(f"#{name}", fields[name])
    page.click("#load")
    page.wait_for_selector("body[data-ready=shape]", timeout=300_000)
    return page.evaluate("""() => { const P = window.studio.state.problem;
        return {family: P.family, spec: P.spec, controller: P.controller, version: P.version,
                omegas: P.omegas_rad_s, phases: P.phases_deg, combined: P.intervals.combined}; }""")


def _chart_traces(page) -> list[list]:
    return page.evaluate("""[...document.getElementById('nichols-bg').data,
        ...document.getElementById('nichols-fg').data].map(t => [t.name, t.fill || '', t.y || []])""")


def _bound_rows(omegas, phases, per_omega) -> list[tuple]:
    """(omega, phase, lo, hi) of every forbidden interval the page holds (open ends: -inf/+inf)."""
    return sorted((w, ph, -math.inf if lo is None else lo, math.inf if hi is None else hi)
                  for w, per_phase in zip(omegas, per_omega, strict=True)
                  for ph, ivs in zip(phases, per_phase, strict=True) for lo, hi in ivs)


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="no chromium (tests/system-deps.sh installs it)")
def test_the_shaping_and_store_views_in_chromium(server, tmp_path):
    from playwright.sync_api import sync_playwright

    from workbench.datasets import Store
    from workbench.pipelines.stages.design import load_family
    from workbench.pipelines.studio.problem import response_of_elements

    url, root, summary = server
    base, token = url.split("/?token=")
    ids = {r["stage"]: r["id"] for r in summary["results"]}
    campaign = [r["id"] for r in summary["results"]]
    store = Store(root)
    design = store.load(ids["design"])
    g_design = design.json["controller"]["G"]["continuous"]
    bounds_table = design.tables["bounds"]
    family = load_family(store, ids["identify"])[0]
    store.close()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 1000})
            page.goto(url + "#shape")
            page.wait_for_selector("body[data-ready=shape]", timeout=300_000)
            # open the campaign's design version: its family (the identified one), spec and G
            P = _load(page, version="latest:design")
            assert (P["family"], P["spec"], P["version"]) == (ids["identify"], "paper", "latest:design")
            # the chart's bounds are the design version's (its stored bounds table, combined)
            sub = bounds_table[bounds_table["spec"] == "combined"]
            want = sorted(zip(sub["omega_rad_s"], sub["phase_deg"], sub["lo_db"], sub["hi_db"], strict=True))
            got = _bound_rows(P["omegas"], P["phases"], P["combined"])
            assert len(got) == len(want) > 100
            np.testing.assert_allclose(np.array(got), np.array(want), atol=1e-9)
            traces = _chart_traces(page)
            names = [n for n, _, _ in traces]
            assert sum(1 for n, fill, _ in traces if n.startswith("B(") and fill == "toself") == len(P["omegas"]) == 9
            assert "L0 = G P0" in names
            # and its loop: G of the version's controller.json times the identified family's P0
            g = page.evaluate("window.studio.state.G")
            w = np.array(P["omegas"])
            g_want = np.polyval(g_design["num"], 1j * w) / np.polyval(g_design["den"], 1j * w)
            np.testing.assert_allclose(response_of_elements(g, w), g_want, rtol=1e-8)
            marks = next(y for n, _, y in traces if n == "design ω" and len(y) == len(w))  # not the legend entry
            np.testing.assert_allclose(marks, 20 * np.log10(np.abs(g_want * family.nominal_response(w))), atol=1e-6)
            assert _readouts_match_python(page, base, token, g) >= 9
            # drag the loop up with the mouse (shift + drag on the chart)
            box = page.locator("#nichols").bounding_box()
            x, y = box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5
            page.keyboard.down("Shift")
            page.mouse.move(x, y)
            page.mouse.down()
            page.mouse.move(x, y - 40, steps=5)
            page.mouse.up()
            page.keyboard.up("Shift")
            offset_db = page.evaluate("window.studio.state.offsetDb")
            assert offset_db > 1.0
            # edit the first real zero by number
            iz = next(i for i, e in enumerate(g) if e["kind"] == "real_zero")
            page.fill(f"#elements-{iz}-w", "7.5")
            page.press(f"#elements-{iz}-w", "Tab")
            new_g = [dict(e) for e in g]
            new_g[iz]["w"] = 7.5
            k0 = next(i for i, e in enumerate(new_g) if e["kind"] == "gain")
            new_g[k0]["k"] *= 10 ** (offset_db / 20)
            old = page.evaluate("window.studio.state.G")  # the page changed its G, not a copy
            assert old[iz]["w"] == 7.5
            assert _readouts_match_python(page, base, token, new_g) >= 9
            # drag another zero sideways in the pole-zero view: its corner moves, the readouts follow
            jz = next(i for i, e in enumerate(g) if e["kind"] == "real_zero" and i != iz)
            before = page.evaluate("window.studio.state.G")[jz]["w"]
            _drag(page, page.evaluate(f"window.studio.pzPixel('G', {jz})"), 40, 25)
            dragged = page.evaluate("window.studio.effectiveG()")
            assert dragged[jz]["kind"] == "real_zero" and dragged[jz]["w"] > before * 1.2
            assert _readouts_match_python(page, base, token, dragged) >= 9
            # drag a pole's marker along the loop on the Nichols chart: its corner goes where the loop is
            ip = next(i for i, e in enumerate(g) if e["kind"] == "real_pole")
            before = page.evaluate("window.studio.state.G")[ip]["w"]
            _drag(page, page.evaluate(f"window.studio.elementPixel({ip})"), 5, 40)
            dragged = page.evaluate("window.studio.effectiveG()")
            assert dragged[ip]["kind"] == "real_pole" and dragged[ip]["w"] > before * 1.05
            assert page.evaluate("window.studio.state.offsetDb") == offset_db  # not a gain drag, not a zoom
            assert _readouts_match_python(page, base, token, dragged) >= 9
            # the bands over the family come from the server's dense check of the page's G and F
            page.wait_for_function("Number(document.body.dataset.bands || 0) > 0", timeout=300_000)
            names = page.evaluate("document.getElementById('step').data.map(t => t.name)")
            assert "F T over the family" in names and "Tu" in names
            # save in the browser: a new design version, listed by `workbench ls` with its check result
            want_g = page.evaluate("window.studio.effectiveG()")
            want_f = page.evaluate("window.studio.state.F")
            page.click("#save")
            page.wait_for_selector("#saved", timeout=600_000)
            saved = page.get_attribute("#saved", "data-id")
            check = _post(base, token, "/api/check", {"family": ids["identify"], "spec": "paper",
                                                       "G": {"elements": want_g}, "F": {"elements": want_f}})
            failed = [r["spec"] for r in check["rows"] if r["checked"] and not r["passed"]]
            ls = _cli(root, "ls")
            assert saved in ls.stdout and saved not in campaign
            row = next(r for r in json.loads(_cli(root, "ls", "--json").stdout) if r["id"] == saved)
            assert row["stage"] == "design" and row["params"]["structure"] == "hand"
            assert row["params"]["family"] == ids["identify"] and row["inputs"] == [ids["identify"]]
            assert row["reason"] == ("check passed" if check["passed"] else "check failed: " + ", ".join(failed))
            assert ("check passed" if check["passed"] else "check failed") in page.inner_text("#saved")
            # shape automatically from here (the quick search), then use what it found
            page.select_option("#auto-budget", "quick")
            page.click("#auto")
            page.wait_for_selector("body[data-job=done]", state="attached", timeout=300_000)
            page.click("#auto-apply")
            applied = page.evaluate("window.studio.state.G")
            assert applied != want_g
            assert [e["kind"] for e in applied].count("real_zero") == [e["kind"] for e in g].count("real_zero")
            # a report of the saved design, which the store view then shows
            rep = json.loads(_cli(root, "report", saved, "--json").stdout)
            assert rep
            # the store view lists the catalog: the campaign's versions, then the saved design and its report
            page.goto(base + "/#store")
            page.wait_for_selector("body[data-ready=store]", timeout=60_000)
            listed = page.eval_on_selector_all("#catalog tr[data-id]", "els => els.map(e => e.dataset.id)")
            assert listed == [r["id"] for r in json.loads(_cli(root, "ls", "--json").stdout)]
            assert sorted(listed[:-2]) == sorted(campaign) and listed[-2:] == [saved, rep["id"]]
            page.click(f"#catalog tr[data-id='{ids['identify']}']")
            page.click("button.tbl[data-t=models]")
            page.wait_for_selector("#table-out table")
            assert "t1_s (s)" in page.inner_text("#table-out")
            # the campaign's report, rendered in the page
            page.click(f"#catalog tr[data-id='{ids['report']}']")
            frame = page.frame_locator("#report")
            # (wait for this report's own title: the frame may still show the report it showed before)
            frame.locator("h1", has_text=ids["validate"]).first.wait_for(timeout=60_000)
            text = frame.locator("body").inner_text()
            assert "QFT against" in text and ids["validate"] in text
            # the saved design: its lineage graph and its report
            page.click(f"#catalog tr[data-id='{saved}']")
            page.wait_for_selector(f"#lineage a.node[data-id='{saved}']", state="attached", timeout=60_000)
            nodes = page.eval_on_selector_all("#lineage a.node", "els => els.map(e => e.dataset.id)")
            assert {saved, ids["identify"], rep["id"]} <= set(nodes)
            frame = page.frame_locator("#report")
            frame.locator("h1", has_text=saved).first.wait_for(timeout=60_000)
            assert saved in frame.locator("body").inner_text()
            # the campaign's design and the saved one side by side: both loops among the (same) bounds
            page.fill("#cmp-a", ids["design"])
            page.fill("#cmp-b", saved)
            page.click("#compare")
            page.wait_for_selector("body[data-compared=design]", state="attached", timeout=60_000)
            cmp = page.evaluate("document.getElementById('compare-nichols').data.map(t => [t.name, t.fill || ''])")
            assert sum(1 for n, f in cmp if n.startswith("bounds of both") and f == "toself") == 9
            assert [n for n, _ in cmp if n.startswith("L0 of")] == [f"L0 of {ids['design'][:20]}", f"L0 of {saved[:20]}"]
            # the user's own problem: a family and a spec TOML of examples/ and a controller TOML
            ctrl = tmp_path / "g.toml"
            ctrl.write_text("[G]\nnum = [0.0025, 0.005]\nden = [0.0333, 1.0]\n[F]\nnum = [3.0]\nden = [1.0, 3.0]\n")
            example = Path(__file__).resolve().parents[3] / "examples" / "integrator_tracking"
            files = {"family": str(example / "family.toml"), "spec": str(example / "spec.toml"),
                     "controller": str(ctrl)}
            page.goto(base + "/#shape")
            page.wait_for_selector("body[data-ready=shape]", timeout=300_000)
            P = _load(page, **files, version="")
            assert (P["family"], P["spec"], P["controller"], P["version"]) == (*files.values(), None)
            traces = _chart_traces(page)
            assert sum(1 for n, fill, _ in traces if n.startswith("B(") and fill == "toself") == len(P["omegas"])
            assert P["omegas"] == sorted(Spec.from_toml(example / "spec.toml").omegas_rad_s)
            g = page.evaluate("window.studio.state.G")
            w = np.array(P["omegas"])
            np.testing.assert_allclose(response_of_elements(g, w),
                                       np.polyval([0.0025, 0.005], 1j * w) / np.polyval([0.0333, 1.0], 1j * w), rtol=1e-9)
            assert _readouts_match_python(page, base, token, g) >= 7
        finally:
            browser.close()
