"""``workbench studio`` as a real subprocess on 127.0.0.1 (real HTTP), and the page in a real
headless Chromium (Playwright driving the system's /usr/bin/chromium; no browser download):
the Nichols chart shows the bounds and the loop, dragging the gain and editing a zero change the
readouts to the server's Python computation for the new G (within 0.01 dB), the store view lists
the catalog."""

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

    url, _root, vid = server
    base, token = url.split("/?token=")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 1000})
            page.goto(url + "#shape")
            page.wait_for_selector("body[data-ready=shape]", timeout=300_000)
            traces = page.evaluate("document.getElementById('nichols').data.map(t => [t.name, t.fill || ''])")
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
            shown = page.evaluate("""() => { const out = {};
                for (const td of document.querySelectorAll('#readouts td')) out[td.id] = td.dataset.margin;
                return out; }""")
            # the Python computation for the same new G (on the server, from the bounds it holds)
            new_g = [dict(e) for e in g]
            new_g[iz]["w"] = 7.5
            k0 = next(i for i, e in enumerate(new_g) if e["kind"] == "gain")
            new_g[k0]["k"] *= 10 ** (offset_db / 20)
            req = urllib.request.Request(base + "/api/readouts", method="POST",
                                         data=json.dumps({"family": "paper", "spec": "paper",
                                                          "G": {"elements": new_g}}).encode(),
                                         headers={"X-Workbench-Token": token, "Content-Type": "application/json"})
            with urllib.request.urlopen(req, timeout=120) as r:
                want = json.load(r)["margin_db"]
            old = page.evaluate("window.studio.state.G")  # the page changed its G, not a copy
            assert old[iz]["w"] == 7.5
            n_compared = 0
            for spec, values in want.items():
                for i, v in enumerate(values):
                    got = shown[f"ro-{spec}-{i}"]
                    if v is None:
                        assert got == ""
                    else:
                        assert abs(float(got) - v) < 0.01, (spec, i, got, v)
                        n_compared += 1
            assert n_compared >= 9
            # the store view lists the catalog and opens a version's table with units
            page.goto(base + "/#store")
            page.wait_for_selector("body[data-ready=store]", timeout=60_000)
            assert page.locator("#catalog tr[data-id]").count() == 1
            page.click(f"#catalog tr[data-id='{vid}']")
            page.click("button.tbl[data-t=steps]")
            page.wait_for_selector("#table-out table")
            assert "force_n (N)" in page.inner_text("#table-out")
        finally:
            browser.close()
