"""The shaping view's server side beyond the readouts: lead and lag blocks, the closed-loop bands
of /api/responses (the dense check's own curves), and "shape automatically from here" as a
background job (progress, result, cancel, one at a time)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from workbench.pipelines.studio.problem import (
    ElementError,
    lead_corners,
    polys_from_elements,
    response_of_elements,
    shape_start,
)


@pytest.mark.parametrize("kind,sign", [("lead", 1), ("lag", -1)])
def test_lead_and_lag_blocks_have_their_phase_at_their_frequency(kind, sign):
    w, phi = 7.0, 40.0
    el = [{"kind": kind, "w": w, "phi_deg": phi}]
    g = response_of_elements(el, np.array([w, 1e-9, 1e9]))
    assert math.degrees(np.angle(g[0])) == pytest.approx(sign * phi, abs=1e-9)
    assert abs(g[1]) == pytest.approx(1.0)  # 1 at s = 0 (Bode form)
    a = (1 + math.sin(math.radians(phi))) / (1 - math.sin(math.radians(phi)))
    assert 20 * math.log10(abs(g[2])) == pytest.approx(sign * 20 * math.log10(a), abs=1e-6)
    # the largest phase is at w: a little either side is less
    side = response_of_elements(el, np.array([w * 0.9, w * 1.1]))
    assert np.all(sign * np.degrees(np.angle(side)) < phi)
    wz, wp = lead_corners(w, phi)
    num, den = polys_from_elements(el)
    zero, pole = (wz, wp) if kind == "lead" else (wp, wz)
    np.testing.assert_allclose(np.roots(num), [-zero])
    np.testing.assert_allclose(np.roots(den), [-pole])


@pytest.mark.parametrize("bad", [{"kind": "lead", "w": 1.0, "phi_deg": 0.0}, {"kind": "lag", "w": 1.0, "phi_deg": 90.0},
                                 {"kind": "lead", "w": -1.0, "phi_deg": 30.0}, {"kind": "lead", "w": 1.0}])
def test_bad_lead_blocks_are_refused(bad):
    with pytest.raises(ElementError):
        polys_from_elements([{"kind": "gain", "k": 1.0}, bad])


def test_shape_start_turns_elements_into_the_search_structure():
    from workbench.design.loopshape_structure import controller_tf, decode, encode

    el = [{"kind": "gain", "k": 2.0}, {"kind": "integrator", "n": 1}, {"kind": "real_zero", "w": 3.0},
          {"kind": "lead", "w": 20.0, "phi_deg": 30.0}, {"kind": "complex_pole", "wn": 80.0, "zeta": 0.5}]
    st, sp = shape_start(el)
    assert (st.n_integrators, st.n_real_zeros, st.n_complex_zeros, st.n_real_poles, st.n_complex_poles) == (1, 2, 0, 1, 1)
    # the structure with the elements' own gain is the same controller
    w = np.geomspace(0.1, 1000, 50)
    G = controller_tf(st, 2.0, sp)
    got = np.polyval(G.num[0][0], 1j * w) / np.polyval(G.den[0][0], 1j * w)
    np.testing.assert_allclose(got, response_of_elements(el, w), rtol=1e-10)
    back = decode(st, encode(st, sp))
    np.testing.assert_allclose(back.real_zeros, sp.real_zeros, rtol=1e-12)
    np.testing.assert_allclose(np.ravel(back.complex_poles), np.ravel(sp.complex_poles), rtol=1e-12)
    with pytest.raises(ElementError):
        shape_start([{"kind": "gain", "k": 1.0}, {"kind": "integrator", "n": -1}])


def test_responses_carry_the_dense_check_and_its_curves(client, paper_problem):
    body = {"family": "paper", "spec": "paper", "G": {"elements": paper_problem["G"]},
            "F": {"elements": paper_problem["F"]}}
    r = client.post("/api/responses", json=body)
    assert r.status_code == 200, r.text
    doc = r.json()
    assert doc["check"] == client.post("/api/check", json=body).json()
    c = doc["curves"]
    n = doc["check"]["n_omega"]
    assert len(c["omega_rad_s"]) == n and len(c["t_db_max"]) == n
    assert np.all(np.array(c["t_db_max"]) >= np.array(c["t_db_min"]))
    assert np.all(np.array(c["tu_db"]) >= np.array(c["tl_db"]) - 1e-9)
    # the step band holds every simulated plant: the step_envelope row's excess is the band's
    t = np.array(c["step_t_s"])
    lo, hi = np.array(c["step_y_min"]), np.array(c["step_y_max"])
    excess = np.max(np.maximum(np.array(c["step_tl"]) - lo, hi - np.array(c["step_tu"])))
    row = next(r for r in doc["check"]["rows"] if r["spec"] == "step_envelope")
    assert excess == pytest.approx(row["value"], abs=1e-12) and len(t) == len(lo)
    # without F: no step responses, tracking in its prefilter-free form
    no_f = client.post("/api/responses", json={**body, "F": None}).json()
    assert "step_t_s" not in no_f["curves"] and "ft_db_max" not in no_f["curves"]


def _wait(client, job_id, limit=1200):
    for _ in range(limit):
        j = client.get(f"/api/jobs/{job_id}").json()
        if j["state"] != "running":
            return j
        time.sleep(0.25)
    raise AssertionError(f"job {job_id} still running: {j}")


def test_shape_automatically_from_here_quick(client, paper_problem):
    g = paper_problem["G"]
    r = client.post("/api/shape", json={"family": "paper", "spec": "paper", "G": {"elements": g}, "budget": "quick"})
    assert r.status_code == 202, r.text
    job = _wait(client, r.json()["id"])
    assert job["state"] == "done", job
    res = job["result"]
    kinds = [e["kind"] for e in res["G"]]
    assert kinds.count("real_zero") == sum(e["kind"] == "real_zero" for e in g)  # the structure of the start
    assert kinds.count("real_pole") == sum(e["kind"] == "real_pole" for e in g)
    # the search's own check is the dense check of the found G (prefilter-free form)
    check = client.post("/api/check", json={"family": "paper", "spec": "paper", "G": {"elements": res["G"]}}).json()
    assert res["passed"] == check["passed"]
    assert res["failed_specs"] == [row["spec"] for row in check["rows"] if row["checked"] and not row["passed"]]
    cost = client.post("/api/cost", json={"family": "paper", "spec": "paper", "G": {"elements": res["G"]}}).json()
    assert cost["noise_rms_gain_duty_per_n"] == pytest.approx(res["noise_rms_gain_duty_per_n"], rel=1e-9)


def test_a_full_search_shows_progress_and_cancels(client, paper_problem):
    body = {"family": "paper", "spec": "paper", "G": {"elements": paper_problem["G"]}, "budget": "full"}
    job = client.post("/api/shape", json=body).json()
    assert job["state"] == "running"
    busy = client.post("/api/shape", json={**body, "budget": "quick"})
    assert busy.status_code == 409 and job["id"] in busy.json()["detail"]
    for _ in range(2400):  # until the search reports some progress
        j = client.get(f"/api/jobs/{job['id']}").json()
        if j["fraction"] > 0 or j["state"] != "running":
            break
        time.sleep(0.05)
    assert j["state"] == "running" and j["step"].startswith("round 1")
    assert client.delete(f"/api/jobs/{job['id']}").status_code == 200
    done = _wait(client, job["id"])
    assert done["state"] == "cancelled" and done["result"] is None
    assert client.get("/api/jobs/nosuchjob").status_code == 404
    bad = client.post("/api/shape", json={**body, "G": {"elements": [{"kind": "gain", "k": 1.0},
                                                                     {"kind": "integrator", "n": -1}]}})
    assert bad.status_code == 400
