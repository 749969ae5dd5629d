"""The store view's endpoints on a store written with the store API: the lineage graph (ancestors
and descendants), the reports that cover a version, MCAP channels decimated without losing a peak
and read again at full rate when zoomed in, and two validations or two designs side by side (their
checks, nominal loops and bounds)."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from tests.pipelines.studio.conftest import TOKEN

N_SAMPLES = 50_000
T0_NS = 1_700_000_000_000_000_000
SPIKE_AT = 31_337


def _signal():
    t = np.arange(N_SAMPLES) * 0.001
    y = np.sin(2 * np.pi * 0.5 * t)
    y[SPIKE_AT] = 7.5  # one sample the decimation must keep
    return t, y


@pytest.fixture(scope="module")
def lineage_store(tmp_path_factory):
    from workbench.datasets import Store
    from workbench.pipelines.stages import STAGE_PREFIXES

    root = tmp_path_factory.mktemp("studio_lineage") / "store"
    store = Store(root, create=True, stage_prefixes=STAGE_PREFIXES)
    t, y = _signal()
    with store.draft("acquire", {"n": 1}, [], "test") as d:
        with d.recording("recording") as rec:
            rec.write_columns("/rig/load_cell/force", T0_NS + np.round(t * 1e9).astype(np.int64),
                              {"force_n": y, "twice_n": 2 * y}, units={"force_n": "N", "twice_n": "N"})
    acq = d.id
    with store.draft("identify", {"n": 2}, [acq], "test") as d:
        d.write_json("note", {"x": 1})
    idn = d.id
    vals = []
    for k in (1, 2):
        with store.draft("validate", {"n": 10 + k}, [idn], "test") as d:
            d.write_json("summary", [{"controller": "qft", "passed": k, "iae_n_s": 0.5 * k}])
        vals.append(d.id)
    with store.draft("report", {"n": 3}, [vals[0]], "test") as d:
        d.write_bytes("report.html", b"<html><body><h1>a report</h1></body></html>", "text/html")
    rep = d.id
    store.close()
    return root, {"acq": acq, "idn": idn, "val": vals, "rep": rep}


@pytest.fixture(scope="module")
def store_client(lineage_store):
    from workbench.pipelines.studio.app import create_app

    with TestClient(create_app(lineage_store[0], TOKEN), headers={"X-Workbench-Token": TOKEN}) as c:
        yield c


def test_lineage_graph_has_ancestors_and_descendants(store_client, lineage_store):
    _, ids = lineage_store
    g = store_client.get(f"/api/versions/{ids['idn']}/lineage").json()
    depth = {n["id"]: n["depth"] for n in g["nodes"]}
    assert depth == {ids["acq"]: 1, ids["idn"]: 0, ids["val"][0]: -1, ids["val"][1]: -1, ids["rep"]: -2}
    assert sorted(map(tuple, g["edges"])) == sorted([(ids["acq"], ids["idn"]), (ids["idn"], ids["val"][0]),
                                                     (ids["idn"], ids["val"][1]), (ids["val"][0], ids["rep"])])
    # the reports that cover a version: its descendants' reports
    assert store_client.get(f"/api/versions/{ids['acq']}/reports").json() == [ids["rep"]]
    assert store_client.get(f"/api/versions/{ids['val'][1]}/reports").json() == []
    html = store_client.get(f"/api/versions/{ids['rep']}/files/report.html")
    assert html.status_code == 200 and "<h1>a report</h1>" in html.text


def test_a_channel_is_decimated_keeping_its_peaks_and_zooms_to_full_rate(store_client, lineage_store):
    _, ids = lineage_store
    recs = store_client.get(f"/api/versions/{ids['acq']}/recordings").json()["recordings"]
    chan = recs[0]["channels"][0]
    assert recs[0]["name"] == "recording" and chan["topic"] == "/rig/load_cell/force"
    assert chan["n_messages"] == N_SAMPLES and chan["units"]["force_n"] == "N"
    t, y = _signal()
    q = {"recording": "recording", "topic": "/rig/load_cell/force", "max_points": 1000}
    whole = store_client.get(f"/api/versions/{ids['acq']}/channel", params=q).json()
    assert whole["n_total"] == N_SAMPLES and whole["decimated"]
    f = whole["fields"]["force_n"]
    assert len(f["y"]) <= 1000 and max(f["y"]) == 7.5 and min(f["y"]) == pytest.approx(y.min())
    assert f["t_s"] == sorted(f["t_s"]) and f["t_s"][f["y"].index(7.5)] == pytest.approx(t[SPIKE_AT], abs=1e-9)
    assert max(whole["fields"]["twice_n"]["y"]) == 15.0
    # zoomed in: every sample of the range, as recorded
    zoom = store_client.get(f"/api/versions/{ids['acq']}/channel",
                            params={**q, "t0_s": 31.0, "t1_s": 31.5}).json()
    inside = (t >= 31.0 - 1e-9) & (t <= 31.5 + 1e-9)
    assert not zoom["decimated"] and zoom["n_in_range"] == int(inside.sum())
    np.testing.assert_allclose(zoom["fields"]["force_n"]["y"], y[inside])
    np.testing.assert_allclose(zoom["fields"]["force_n"]["t_s"], t[inside], atol=1e-9)
    for bad in ({**q, "topic": "/nope"}, {**q, "recording": "nope"}):
        assert store_client.get(f"/api/versions/{ids['acq']}/channel", params=bad).status_code == 400
    assert store_client.get(f"/api/versions/{ids['idn']}/recordings").json()["recordings"] == []


def test_two_validations_side_by_side(store_client, lineage_store):
    _, ids = lineage_store
    r = store_client.get("/api/compare", params={"a": ids["val"][0], "b": ids["val"][1]}).json()
    assert r["stage"] == "validate"
    assert [r["a"]["id"], r["b"]["id"]] == ids["val"]
    assert r["a"]["summary"][0]["iae_n_s"] == 0.5 and r["b"]["summary"][0]["iae_n_s"] == 1.0
    mixed = store_client.get("/api/compare", params={"a": ids["val"][0], "b": ids["acq"]})
    assert mixed.status_code == 400 and "two designs or two validations" in mixed.json()["detail"]


def test_two_designs_side_by_side(client, paper_problem):
    """Two hand-made designs saved through the API, compared: their checks as stored, their
    nominal loops L0 = G P0 (independently: the paper family's nominal plant times G)."""
    from workbench.design.paper import paper_family

    ids = []
    for factor in (1.0, 0.8):
        g = [dict(e) for e in paper_problem["G"]]
        g[0]["k"] *= factor
        r = client.post("/api/designs", json={"family": "paper", "spec": "paper", "G": {"elements": g},
                                              "F": {"elements": paper_problem["F"]}})
        assert r.status_code == 200, r.text
        ids.append((r.json()["id"], g))
    doc = client.get("/api/compare", params={"a": ids[0][0], "b": ids[1][0]}).json()
    assert doc["stage"] == "design"
    fam = paper_family()
    for side, (vid, g) in zip((doc["a"], doc["b"]), ids, strict=True):
        assert side["id"] == vid
        check = client.post("/api/check", json={"family": "paper", "spec": "paper", "G": {"elements": g},
                                                "F": {"elements": paper_problem["F"]}}).json()
        assert side["check"] == check and side["passed"] == check["passed"]
        w = np.array(side["L0"]["omega_rad_s"])
        from workbench.pipelines.studio.problem import response_of_elements

        want = response_of_elements(g, w) * fam.nominal_response(w)
        np.testing.assert_allclose(side["L0"]["mag_db"], 20 * np.log10(np.abs(want)), atol=1e-9)
        # the phase is continuous and on the branch of the wrapped phase
        ph = np.array(side["L0"]["phase_deg"])
        assert np.max(np.abs(np.diff(ph))) < 20
        np.testing.assert_allclose(np.mod(ph - np.degrees(np.angle(want)) + 180, 360) - 180, 0, atol=1e-6)
    assert doc["a"]["L0"]["mag_db"][0] - doc["b"]["L0"]["mag_db"][0] == pytest.approx(-20 * np.log10(0.8))
    # each side's combined bound, read back from its stored bounds table, is the bound the shaping
    # view draws for the paper's problem (the same closed regions)
    for side in (doc["a"], doc["b"]):
        b = side["bounds"]
        assert b["omegas_rad_s"] == paper_problem["omegas_rad_s"]
        assert len(b["regions"]) == len(paper_problem["regions"]["combined"])
        for (xs, ys), (want_x, want_y) in zip(b["regions"], paper_problem["regions"]["combined"], strict=True):
            assert [x is None for x in xs] == [x is None for x in want_x]
            np.testing.assert_allclose(np.array(xs, dtype=float), np.array(want_x, dtype=float), atol=1e-9)
            np.testing.assert_allclose(np.array(ys, dtype=float), np.array(want_y, dtype=float), atol=1e-9)
