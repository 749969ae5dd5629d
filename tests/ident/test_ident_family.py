"""Merging experiments (chi-square test) and the plant family."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from workbench.ident import Family, IdentDataError, fit_p2, frf_prbs, merge_models

TS = 0.01


@pytest.fixture(scope="module")
def u(prbs):
    return prbs(7, 30, 2)


@pytest.fixture(scope="module")
def three_stiffnesses(u, ref_sim, steady_x0):
    out = []
    for i, t2 in enumerate((9.0, 6.0, 4.0)):
        y = ref_sim(1.1e4, 0.13, t2, u, TS, x0=steady_x0(1.1e4, 0.13, t2, 0.45))
        y = y + 2.0 * np.random.default_rng(40 + i).standard_normal(u.size)
        out.append((fit_p2(u, y, TS, label=f"k{i}"), frf_prbs(u, y, TS, 127 * 30)))
    return out


def test_merge_same_plant_is_estimation_noise(u, ref_sim):
    ms = []
    for s in range(4):
        y = ref_sim(2.0, 0.1, 1.5, u, TS) + 0.05 * np.random.default_rng(s).standard_normal(u.size)
        ms.append(fit_p2(u, y, TS))
    r = merge_models(ms)
    assert r.dof == 9 and r.verdict == "estimation_noise"
    assert r.p_value == pytest.approx(stats.chi2.sf(r.chi2, 9))
    # the merged estimate is inside the spread and more precise than any single one
    assert r.std["t2_s"] < min(m.std["t2_s"] for m in ms)
    # the weighted mean of one parameter with independent estimates (analytic check of the formula)
    w = np.array([1 / m.std["k"] ** 2 for m in ms])
    assert abs(r.mean[0] - np.sum(w * [m.k for m in ms]) / w.sum()) < 3 * r.std["k"]


def test_merge_different_plants_is_plant_variation(three_stiffnesses):
    r = merge_models([m for m, _ in three_stiffnesses])
    assert r.verdict == "plant_variation" and r.p_value < 1e-6


def test_family_envelope_samples_roundtrip(three_stiffnesses):
    models = [m for m, _ in three_stiffnesses]
    frfs = [f for _, f in three_stiffnesses]
    fam = Family.from_models(models, stiffness_n_per_m=[30e3, 50e3, 75e3], frfs=frfs, confidence=0.95)
    env = fam.envelope()
    z = stats.norm.ppf(0.975)
    assert env["t2_s"][0] == pytest.approx(min(m.t2_s - z * m.std["t2_s"] for m in models))
    assert env["t2_s"][1] == pytest.approx(max(m.t2_s + z * m.std["t2_s"] for m in models))
    for m in models:
        for n in ("k", "t1_s", "t2_s"):
            assert env[n][0] < m.params[n] < env[n][1]
    # nominal choices
    assert fam.nominal_params() == (models[2].k, models[2].t1_s, models[2].t2_s)  # stiffest
    soft = Family.from_models(models, stiffness_n_per_m=[30e3, 50e3, 75e3], nominal="softest")
    assert soft.nominal_params()[2] == models[0].t2_s
    ctr = Family.from_models(models, nominal="box_center").nominal_params()
    assert ctr[2] == pytest.approx(0.5 * (env["t2_s"][0] + env["t2_s"][1]))
    # samples: 8 corners, 12 edge midpoints (n_edge=3), 3 experiments
    s = fam.samples()
    kinds = [p["kind"] for p in s]
    assert kinds.count("corner") == 8 and kinds.count("edge") == 12 and kinds.count("experiment") == 3
    assert len(fam.sample_tfs()) == len(s)
    d = json.loads(json.dumps(fam.to_dict(), allow_nan=False))
    fam2 = Family.from_dict(d)
    assert fam2.envelope() == env and fam2.nominal_params() == fam.nominal_params()
    np.testing.assert_array_equal(fam2.members[0].frf.g, frfs[0].g)
    assert d["merge"]["verdict"] == "plant_variation"


def test_tables(three_stiffnesses):
    models = [m for m, _ in three_stiffnesses]
    fam = Family.from_models(models, labels=["a", "b", "c"], stiffness_n_per_m=[30e3, 50e3, 75e3],
                             frfs=[f for _, f in three_stiffnesses])
    mt = fam.models_table()
    assert list(mt["label"]) == ["a", "b", "c"] and len(mt) == 3
    for col in ("k", "k_std", "t1_s", "t1_s_std", "t2_s", "t2_s_std", "fit_percent", "resid_auto_passed",
                "stiffness_n_per_m", "initial"):
        assert col in mt.columns
    ft = fam.frf_table()
    for col in ("label", "omega_rad_s", "re", "im", "mag_db", "phase_deg", "coherence", "variance"):
        assert col in ft.columns
    assert set(ft["label"]) == {"a", "b", "c"}
    np.testing.assert_allclose(ft["mag_db"], 20 * np.log10(np.hypot(ft["re"], ft["im"])))


def test_family_validation(three_stiffnesses):
    models = [m for m, _ in three_stiffnesses]
    with pytest.raises(IdentDataError, match="nominal"):
        Family.from_models(models, nominal="median")
    with pytest.raises(IdentDataError, match="confidence"):
        Family.from_models(models, confidence=1.5)
    with pytest.raises(IdentDataError, match="at least one"):
        Family(members=())


def test_robust_envelope_is_wider_with_coloured_residuals(u, ref_sim):
    """Residuals coloured by an unmodelled slow ripple: the Newey–West sd exceeds the white-noise sd
    and the robust box contains the white one."""
    t = np.arange(u.size) * TS
    ms = []
    for i, t2 in enumerate((6.0, 4.0)):
        y = ref_sim(2.0, 0.1, t2, u, TS) + 0.01 * np.sin(2 * np.pi * t / 7.3 + i)
        y = y + 1e-3 * np.random.default_rng(i).standard_normal(u.size)
        ms.append(fit_p2(u, y, TS))
    assert all(m.std_robust["t2_s"] > 2 * m.std["t2_s"] for m in ms)
    white = Family.from_models(ms).envelope()
    robust = Family.from_models(ms, std_kind="robust").envelope()
    for n in ("k", "t1_s", "t2_s"):
        assert robust[n][0] <= white[n][0] and robust[n][1] >= white[n][1]


def test_robust_sd_equals_white_sd_for_white_residuals(u, ref_sim):
    y = ref_sim(2.0, 0.1, 3.0, u, TS) + 0.01 * np.random.default_rng(7).standard_normal(u.size)
    m = fit_p2(u, y, TS)
    for n in ("k", "t1_s", "t2_s"):
        assert m.std_robust[n] == pytest.approx(m.std[n], rel=0.2)
