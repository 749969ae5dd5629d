"""The studio's JSON API through FastAPI's TestClient: the token guard, the design problem, the
readouts, the check (the same document as ``workbench design check --json``), tables and save; the
user's own family, spec and controller files (as ``design check --family --spec --controller``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from tests.pipelines.studio.conftest import TOKEN


def _paper_polys():
    from workbench.design import tf_coeffs
    from workbench.design.paper import paper_f, paper_g

    return [c.tolist() for c in tf_coeffs(paper_g())], [c.tolist() for c in tf_coeffs(paper_f())]


def test_requests_without_the_token_get_401(client, studio_store):
    bare = TestClient(client.app)
    for path in ("/", "/api/versions", "/openapi.json", "/static/studio.js", "/vendor/plotly.min.js"):
        assert bare.get(path).status_code == 401, path
        assert bare.get(path, headers={"X-Workbench-Token": "wrong"}).status_code == 401, path
    assert bare.get("/api/versions", params={"token": TOKEN[:-1]}).status_code == 401
    # the token in the query once sets a cookie: the next request needs nothing else
    r = bare.get("/", params={"token": TOKEN})
    assert r.status_code == 200 and "Nichols" not in r.text and "studio.js" in r.text
    assert bare.get("/api/versions").status_code == 200
    assert "/api/check" in client.get("/openapi.json").json()["paths"]


def test_versions_and_a_paginated_table_with_units(client, studio_store):
    _root, vid = studio_store
    rows = client.get("/api/versions").json()
    assert vid in [r["id"] for r in rows]
    assert client.get("/api/versions", params={"stage": "design"}).json() == [] or all(
        r["stage"] == "design" for r in client.get("/api/versions", params={"stage": "design"}).json())
    assert client.get("/api/versions", params={"status": "aborted"}).json() == []
    info = client.get(f"/api/versions/{vid}").json()
    assert info["tables"] == ["steps"] and all("path" not in a for a in info["artefacts"])
    t = client.get(f"/api/versions/{vid}/tables/steps", params={"offset": 1, "limit": 1}).json()
    assert t["total"] == 3 and t["rows"] == [[0.01, 1.5]] and t["units"] == {"t_s": "s", "force_n": "N"}
    assert client.get(f"/api/versions/{vid}/tables/nope").status_code == 400
    assert client.get("/api/versions/nosuchid").status_code in (400, 404)


def test_problem_has_closed_bounds_nominal_plant_and_the_papers_G(paper_problem):
    from workbench.design.paper import PAPER_DESIGN_OMEGAS_RAD_S, paper_g
    from workbench.pipelines.studio.problem import response_of_elements

    p = paper_problem
    assert p["omegas_rad_s"] == list(PAPER_DESIGN_OMEGAS_RAD_S)
    assert set(p["specs"]) == {"robust_stability", "sensitivity", "tracking", "combined"}
    for xs, ys in p["regions"]["combined"]:  # every region is a closed polygon
        assert len(xs) == len(ys) > 3
        pts = [(x, y) for x, y in zip(xs, ys, strict=True) if x is not None]
        assert pts[0] == pts[-1] or (xs[-1] is None and (xs[0], ys[0]) in pts)
    w = np.array(p["omegas_rad_s"])
    g = np.asarray(paper_g()(1j * w), dtype=complex).ravel()
    np.testing.assert_allclose(response_of_elements(p["G"], w), g, rtol=1e-9)
    assert len(p["nominal"]["design"]["re"]) == len(w)


def test_readouts_are_the_bounds_violation_depth(client, paper_problem):
    from workbench.design import bounds, templates
    from workbench.design.paper import paper_family, paper_g, paper_spec

    r = client.post("/api/readouts", json={"family": "paper", "spec": "paper", "G": {"elements": paper_problem["G"]}})
    assert r.status_code == 200, r.text
    margins = r.json()["margin_db"]
    # independently: the bounds' own violation depth of the paper's G (the cache holds the same bounds)
    fam, spec = paper_family(), paper_spec()
    bnd = bounds(templates(fam, spec.omegas_rad_s), spec)
    loop = np.asarray(paper_g()(1j * bnd.omegas_rad_s), dtype=complex).ravel() * bnd.nominal_response
    for name in ("robust_stability", "sensitivity", "tracking", "combined"):
        want = -bnd.violation_db(loop, name)
        got = np.array([np.inf if v is None else v for v in margins[name]])
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_check_endpoint_equals_design_check_json(client, studio_store):
    from workbench.pipelines.cli import app

    root, _ = studio_store
    res = CliRunner().invoke(app, ["--store", str(root), "design", "check", "--family", "paper",
                                   "--controller", "paper", "--spec", "paper", "--json"])
    assert res.exit_code in (0, 3), res.output
    cli_doc = json.loads(res.stdout)
    g, f = _paper_polys()
    r = client.post("/api/check", json={"family": "paper", "spec": "paper", "G": {"num": g[0], "den": g[1]},
                                        "F": {"num": f[0], "den": f[1]}})
    assert r.status_code == 200, r.text
    assert r.json() == cli_doc
    assert (res.exit_code == 0) == cli_doc["passed"]


@pytest.mark.parametrize("body", [
    {"G": {"elements": [{"kind": "real_zero", "w": 0}]}},
    {"G": {"elements": [{"kind": "gain"}]}},
    {"G": {"elements": []}},
    {"G": {"num": [1.0], "den": [0.0]}},
    {"G": {}},
    {"family": "nosuch", "G": {"elements": [{"kind": "gain", "k": 1.0}]}},
])
def test_bad_controllers_are_400_not_500(client, paper_problem, body):
    for path in ("/api/readouts", "/api/check"):
        r = client.post(path, json=body)
        assert r.status_code in (400, 404, 422), (path, r.status_code, r.text)
        assert "Traceback" not in r.text


def test_save_publishes_a_checked_design_version(client, studio_store, paper_problem):
    from workbench.datasets import Store
    from workbench.pipelines.cli import app

    root, _ = studio_store
    g = [dict(e) for e in paper_problem["G"]]
    g[0]["k"] *= 1.1  # a hand-made change of the paper's G
    r = client.post("/api/designs", json={"family": "paper", "spec": "paper", "G": {"elements": g},
                                          "F": {"elements": paper_problem["F"]}})
    assert r.status_code == 200, r.text
    saved = r.json()
    check = client.post("/api/check", json={"family": "paper", "spec": "paper", "G": {"elements": g},
                                            "F": {"elements": paper_problem["F"]}}).json()
    assert saved["passed"] == check["passed"]
    assert saved["failed_specs"] == [row["spec"] for row in check["rows"] if row["checked"] and not row["passed"]]
    store = Store(root, create=False)
    cat = store.catalog()
    row = cat[cat["id"] == saved["id"]].iloc[0]
    assert row["stage"] == "design" and row["params"]["structure"] == "hand" and row["inputs"] == []
    assert row["params"]["elements"]["G"] == g
    v = store.load(saved["id"])
    assert v.json["check"] == check and v.manifest["passed"] == check["passed"]
    assert "controller" in v.json and "bounds" in v.tables
    ls = CliRunner().invoke(app, ["--store", str(root), "ls"])
    assert saved["id"] in ls.stdout
    # the version opens in the shaping view with the saved G
    p = client.get("/api/problem", params={"version": saved["id"]}).json()
    w = np.array(p["omegas_rad_s"])
    from workbench.pipelines.studio.problem import response_of_elements

    np.testing.assert_allclose(response_of_elements(p["G"], w), response_of_elements(g, w), rtol=1e-8)


EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "integrator_tracking"
#: a hand-written G (PI-lead, gains scaled as the example's k: see examples/README.md) and F by roots
USER_CONTROLLER = """[G]
num = [0.0025, 0.005]
den = [0.0333, 1.0]
[F]
zeros = []
poles = [-3.0]
gain = 3.0
"""


@pytest.fixture(scope="module")
def user_files(tmp_path_factory):
    ctrl = tmp_path_factory.mktemp("user") / "g.toml"
    ctrl.write_text(USER_CONTROLLER)
    return {"family": str(EXAMPLE / "family.toml"), "spec": str(EXAMPLE / "spec.toml"), "controller": str(ctrl)}


def test_the_users_family_spec_and_controller_files_check_as_design_check_does(client, studio_store, user_files):
    """A family TOML and a spec TOML of examples/ with a controller TOML: the problem the studio
    opens has the spec's frequencies and the file's G and F, and its check is the document
    `workbench design check --family --spec --controller --json` prints."""
    from workbench.design import Spec
    from workbench.pipelines.cli import app
    from workbench.pipelines.studio.problem import response_of_elements

    root, _ = studio_store
    r = client.get("/api/problem", params=user_files)
    assert r.status_code == 200, r.text
    p = r.json()
    assert (p["family"], p["spec"], p["controller"]) == (user_files["family"], user_files["spec"],
                                                          user_files["controller"])
    spec = Spec.from_toml(EXAMPLE / "spec.toml")
    w = np.array(p["omegas_rad_s"])
    np.testing.assert_allclose(w, np.unique(np.r_[spec.omegas_rad_s]))
    assert p["family_info"]["file"] == "family.toml"
    # G and F as the file gives them (independently of the parser: the coefficients written above)
    s = 1j * w
    np.testing.assert_allclose(response_of_elements(p["G"], w),
                               np.polyval([0.0025, 0.005], s) / np.polyval([0.0333, 1.0], s), rtol=1e-9)
    np.testing.assert_allclose(response_of_elements(p["F"], w), 3.0 / (s + 3.0), rtol=1e-9)
    res = CliRunner().invoke(app, ["--store", str(root), "design", "check", "--family", user_files["family"],
                                   "--spec", user_files["spec"], "--controller", user_files["controller"], "--json"])
    assert res.exit_code in (0, 3), res.output
    cli_doc = json.loads(res.stdout)
    body = {"family": p["family"], "spec": p["spec"], "G": p["coefficients"]["G"], "F": p["coefficients"]["F"]}
    assert client.post("/api/check", json=body).json() == cli_doc
    # the page's elements (roots of the coefficients) give the same check to rounding
    by_el = client.post("/api/check", json={**body, "G": {"elements": p["G"]}, "F": {"elements": p["F"]}}).json()
    assert by_el["passed"] == cli_doc["passed"]
    for a, b in zip(by_el["rows"], cli_doc["rows"], strict=True):
        assert a["spec"] == b["spec"] and a["passed"] == b["passed"]
        if b["value"] is not None:
            assert a["value"] == pytest.approx(b["value"], rel=1e-6, abs=1e-9)


def test_a_design_saved_for_files_reopens_with_those_files(client, user_files):
    p = client.get("/api/problem", params=user_files).json()
    ref = {"family": p["family"], "spec": p["spec"]}
    saved = client.post("/api/designs", json={**ref, "G": {"elements": p["G"]}, "F": {"elements": p["F"]}})
    assert saved.status_code == 200, saved.text
    vid = saved.json()["id"]
    bare = client.get("/api/problem", params={"version": vid})
    assert bare.status_code == 400 and "family.toml" in bare.json()["detail"]
    again = client.get("/api/problem", params={"version": vid, **ref})
    assert again.status_code == 200, again.text
    w = np.array(p["omegas_rad_s"])
    from workbench.pipelines.studio.problem import response_of_elements

    np.testing.assert_allclose(response_of_elements(again.json()["G"], w), response_of_elements(p["G"], w), rtol=1e-8)
    assert again.json()["family"] == p["family"] and again.json()["controller"] is None
    wrong = client.get("/api/problem", params={"version": vid, **ref, "spec": "paper"})
    assert wrong.status_code == 400
    # compared with another design: its check and bounds (no L0: the family file is not in the store)
    g2 = [dict(e) for e in p["G"]]
    g2[0]["k"] *= 0.5
    other = client.post("/api/designs", json={**ref, "G": {"elements": g2}, "F": {"elements": p["F"]}}).json()["id"]
    doc = client.get("/api/compare", params={"a": vid, "b": other})
    assert doc.status_code == 200, doc.text
    a = doc.json()["a"]
    assert a["id"] == vid and a["check"]["passed"] == saved.json()["passed"] and "L0" not in a
    assert a["bounds"]["omegas_rad_s"] == p["omegas_rad_s"] and len(a["bounds"]["regions"]) == len(p["omegas_rad_s"])


def test_the_server_opens_the_users_files_and_refuses_missing_ones(studio_store, user_files, tmp_path):
    from workbench.pipelines.cli import app
    from workbench.pipelines.errors import PipelineError
    from workbench.pipelines.studio.app import create_app

    root, _ = studio_store
    with TestClient(create_app(root, TOKEN, **user_files), headers={"X-Workbench-Token": TOKEN}) as c:
        p = c.get("/api/problem").json()  # the server's problem: no parameters
    assert (p["family"], p["spec"], p["controller"]) == tuple(user_files[k] for k in ("family", "spec", "controller"))
    for key, missing in (("family", "nosuch.toml"), ("spec", "nosuch_spec.toml"), ("controller", "nosuch_g.toml")):
        with pytest.raises(PipelineError, match="no such file"):
            create_app(root, TOKEN, **{**user_files, key: str(tmp_path / missing)})
    res = CliRunner().invoke(app, ["--store", str(root), "studio", "--no-browser", "--port", "0",
                                   "--family", str(tmp_path / "nosuch.csv")])
    assert res.exit_code == 1 and "no such file" in res.output


def test_a_measured_response_csv_family_checks_as_design_check_does(client, studio_store, tmp_path):
    """An FRF family (a CSV of measured responses, one experiment per plant) with the paper's spec
    and controller: the problem the studio opens draws P0 from the CSV and its check is `design check`'s."""
    from workbench.pipelines.cli import app

    root, _ = studio_store
    w = np.geomspace(0.002, 500.0, 120)
    cols = {"omega_rad_s": w}
    for name, (k, t1, t2) in {"a": (9000.0, 0.3, 17.0), "b": (6000.0, 0.2, 12.0), "c": (12000.0, 0.4, 22.0)}.items():
        p = k / ((t1 * 1j * w + 1) * (t2 * 1j * w + 1))
        cols[f"re_{name}"], cols[f"im_{name}"] = p.real, p.imag
    csv = tmp_path / "measured.csv"
    csv.write_text(",".join(cols) + "\n" + "\n".join(",".join(repr(float(c[i])) for c in cols.values())
                                                       for i in range(len(w))) + "\n")
    r = client.get("/api/problem", params={"family": str(csv), "spec": "paper", "controller": "paper"})
    assert r.status_code == 200, r.text
    p = r.json()
    assert p["family"] == str(csv) and p["family_info"]["kind"] == "frf"
    # the nominal plant the page draws is the CSV's first experiment (interpolated to the design frequencies)
    wd = np.array(p["omegas_rad_s"])
    p0 = np.array(p["nominal"]["design"]["re"]) + 1j * np.array(p["nominal"]["design"]["im"])
    want = 9000.0 / ((0.3j * wd + 1) * (17.0j * wd + 1))
    assert np.max(np.abs(p0 / want - 1)) < 1e-3
    res = CliRunner().invoke(app, ["--store", str(root), "design", "check", "--family", str(csv), "--spec", "paper",
                                   "--controller", "paper", "--json"])
    assert res.exit_code in (0, 3), res.output
    body = {"family": p["family"], "spec": "paper", "G": p["coefficients"]["G"], "F": p["coefficients"]["F"]}
    assert client.post("/api/check", json=body).json() == json.loads(res.stdout)
