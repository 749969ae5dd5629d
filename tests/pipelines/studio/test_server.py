"""``workbench studio`` as a real subprocess on 127.0.0.1 (real HTTP), and the page in a real
headless Chromium (Playwright driving the system's /usr/bin/chromium; no browser download):
the Nichols chart shows the bounds and the loop, dragging the gain, editing a zero, dragging
another in the pole-zero view and a pole's marker along the loop change the readouts to the server's Python computation for the new G
(within 0.01 dB); "save" in the page publishes a design version that ``workbench ls`` lists with its
check result; the store view lists the catalog, draws the lineage and renders the report; the
automatic shaping runs from the page and its result replaces G."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import urllib.error
import urllib.request

import pytest

from tests.pipelines.studio.conftest import small_store

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    root = tmp_path_factory.mktemp("studio_srv") / "store"
    vid = small_store(root)
    proc = subprocess.Popen([sys.executable, "-m", "workbench.pipelines", "--store", str(root), "studio",
                             "--no-browser", "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("http://127.0.0.1:") and "?token=" in url, (url, proc.stderr.read())
        yield url, root, vid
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
    """The page's readouts against the server's Python computation for ``g`` (within 0.01 dB);
    how many margins were compared."""
    shown = page.evaluate("""() => { const out = {};
        for (const td of document.querySelectorAll('#readouts td')) out[td.id] = td.dataset.margin;
        return out; }""")
    want = _post(base, token, "/api/readouts", {"family": "paper", "spec": "paper", "G": {"elements": g}})["margin_db"]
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
    url, _root, vid = server
    base, token = url.split("/?token=")
    with pytest.raises(urllib.error.HTTPError) as err:
        _get(base + "/api/versions")
    assert err.value.code == 401
    with _get(base + "/api/versions", {"X-Workbench-Token": token}) as r:
        assert [row["id"] for row in json.load(r)] == [vid]
    with _get(url) as r:  # the printed URL opens the page and sets the cookie
        assert r.status == 200 and "workbench_studio_token" in r.headers.get("set-cookie", "")


def test_a_remote_bind_needs_allow_remote(tmp_path):
    res = subprocess.run([sys.executable, "-m", "workbench.pipelines", "--store", str(tmp_path / "s"), "studio",
                          "--no-browser", "--port", "0", "--host", "0.0.0.0"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 1 and "--allow-remote" in res.stderr


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="no chromium (tests/system-deps.sh installs it)")
def test_the_shaping_and_store_views_in_chromium(server):
    from playwright.sync_api import sync_playwright

    url, root, vid = server
    base, token = url.split("/?token=")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 1000})
            page.goto(url + "#shape")
            page.wait_for_selector("body[data-ready=shape]", timeout=300_000)
            traces = page.evaluate("""[...document.getElementById('nichols-bg').data,
                ...document.getElementById('nichols-fg').data].map(t => [t.name, t.fill || ''])""")
            names = [n for n, _ in traces]
            assert sum(1 for n, fill in traces if n.startswith("B(") and fill == "toself") == 9
            assert "L0 = G P0" in names and "design ω" in names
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
            g = page.evaluate("window.studio.state.G")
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
            check = _post(base, token, "/api/check", {"family": "paper", "spec": "paper", "G": {"elements": want_g},
                                                       "F": {"elements": want_f}})
            failed = [r["spec"] for r in check["rows"] if r["checked"] and not r["passed"]]
            ls = _cli(root, "ls")
            assert saved in ls.stdout
            row = next(r for r in json.loads(_cli(root, "ls", "--json").stdout) if r["id"] == saved)
            assert row["stage"] == "design" and row["params"]["structure"] == "hand"
            assert row["reason"] == ("check passed" if check["passed"] else "check failed: " + ", ".join(failed))
            assert ("check passed" if check["passed"] else "check failed") in page.inner_text("#saved")
            # a report of it, which the store view then shows
            rep = json.loads(_cli(root, "report", saved, "--json").stdout)
            assert rep
            # the store view lists the catalog and opens a version's table with units
            page.goto(base + "/#store")
            page.wait_for_selector("body[data-ready=store]", timeout=60_000)
            listed = page.eval_on_selector_all("#catalog tr[data-id]", "els => els.map(e => e.dataset.id)")
            assert listed == [vid, saved, rep["id"]], (listed, _cli(root, "ls").stdout)
            page.click(f"#catalog tr[data-id='{vid}']")
            page.click("button.tbl[data-t=steps]")
            page.wait_for_selector("#table-out table")
            assert "force_n (N)" in page.inner_text("#table-out")
            # the saved design: its lineage graph and its report, rendered in the page
            page.click(f"#catalog tr[data-id='{saved}']")
            page.wait_for_selector(f"#lineage a.node[data-id='{saved}']", state="attached", timeout=60_000)
            nodes = page.eval_on_selector_all("#lineage a.node", "els => els.map(e => e.dataset.id)")
            assert saved in nodes and any(n.startswith("report") for n in nodes)
            frame = page.frame_locator("#report")
            frame.locator("h1").first.wait_for(timeout=60_000)
            assert saved in frame.locator("body").inner_text()
            # shape automatically from here (the quick search), then use what it found
            page.goto(base + "/#shape")
            page.wait_for_selector("body[data-ready=shape]", timeout=300_000)
            page.select_option("#auto-budget", "quick")
            page.click("#auto")
            page.wait_for_selector("body[data-job=done]", state="attached", timeout=300_000)
            page.click("#auto-apply")
            applied = page.evaluate("window.studio.state.G")
            assert applied != g and [e["kind"] for e in applied].count("real_zero") == 3
        finally:
            browser.close()
