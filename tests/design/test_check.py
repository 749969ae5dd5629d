"""The verification report on the paper's own design (Eqs. 8 and 9): computed and consistent."""

import functools
import json

import numpy as np
import pytest

from workbench.design import check
from workbench.design.paper import paper_f, paper_family, paper_g, paper_spec


@functools.lru_cache(maxsize=1)
def paper_report():
    return check(paper_family(), paper_g(), paper_f(), paper_spec())


def test_report_is_internally_consistent():
    rep = paper_report()
    assert rep.n_omega >= 500
    names = [r.spec for r in rep.rows]
    for n in ("robust_stability", "sensitivity", "tracking", "closed_loop_stability", "step_envelope",
              "overshoot", "settling_time"):
        assert n in names
    assert rep.passed == all(r.passed for r in rep.rows if r.checked)
    for r in rep.rows:
        if r.checked and np.isfinite(r.margin):
            assert r.passed == (r.margin >= 0), r
    d = json.loads(rep.to_json())
    assert d["passed"] == rep.passed and len(d["rows"]) == len(rep.rows)


def test_worst_cases_reproduce_where_reported():
    rep = paper_report()
    spec = paper_spec()
    fam = paper_family()
    g = paper_g()
    for name in ("robust_stability", "sensitivity"):
        row = rep.row(name)
        w = np.array([row.omega_rad_s])
        p = fam.response(w, {k: np.array([v]) for k, v in row.params.items()})[0, 0]
        gw = np.polyval(g.num[0][0], 1j * w[0]) / np.polyval(g.den[0][0], 1j * w[0])
        L = gw * p
        value = 20 * np.log10(abs(L / (1 + L)) if name == "robust_stability" else abs(1 / (1 + L)))
        assert abs(value - row.value) < 1e-9
        limit = spec.robust_stability_m if name == "robust_stability" else spec.sensitivity.value
        assert abs(row.limit - 20 * np.log10(limit)) < 1e-12
    # the published design is stable over the box but, checked densely, misses some of its specs
    assert rep.row("closed_loop_stability").passed
    assert not rep.passed
    per_f = rep.per_frequency
    assert len(per_f) == rep.n_omega
    assert np.isclose(per_f.t_max_db.max(), rep.row("robust_stability").value)


def test_batched_closed_loop_poles_are_np_roots_per_plant():
    from workbench.design._check import closed_loop_poles_max_real

    rng = np.random.default_rng(3)
    num_g, den_g = np.array([2.0, 3.0, 1.0]), np.array([1.0, 4.0, 2.0, 0.0])
    num_p = rng.uniform(0.5, 3.0, (50, 1))
    den_p = np.c_[rng.uniform(0.1, 2.0, (50, 2)), np.ones(50)]
    den_p[7, 0] = 0.0   # a lower-order plant: leading zero, the np.roots path
    got = closed_loop_poles_max_real(num_g, den_g, num_p, den_p)
    for i in range(50):
        char = np.trim_zeros(np.polyadd(np.polymul(den_g, den_p[i]), np.polymul(num_g, num_p[i])), "f")
        assert got[i] == np.max(np.real(np.roots(char)))


def test_a_precomputed_grid_gives_the_same_report():
    from workbench.design import CheckGrid
    from workbench.design.errors import SpecError

    fam, spec = paper_family(), paper_spec()
    grid = CheckGrid.of(fam, spec)
    a = check(fam, paper_g(), None, spec, grid=grid)
    b = check(fam, paper_g(), None, spec)
    assert a.to_dict() == b.to_dict()
    assert a.per_frequency.equals(b.per_frequency)
    with pytest.raises(SpecError):
        check(paper_family(), paper_g(), None, spec, grid=grid)   # another family object


# --- the batched check against the straightforward per-plant computation it replaced ---------

def _reference_check(family, G, F, spec, *, n_step_plants=60, n_t=1500):
    """What the check computed plant by plant before it was batched: the frequency functions of
    each plant from its own coefficients (np.polyval, the exact delay), the closed-loop poles of
    each by np.roots, the step response of F T for each by scipy.signal.step (np.polymul /
    np.polyadd for the polynomials) and its metrics by timeresp, one plant at a time."""
    from scipy import signal

    from workbench.design import timeresp

    grid_w = np.geomspace(min(spec.omegas_rad_s) / 10, max(spec.omegas_rad_s) * 10, 600)   # a model family
    samples = family.samples(n_edge=30, n_interior=100, rng=np.random.default_rng(1))
    n = len(next(iter(samples.values())))
    num_g, den_g = (np.asarray(c, dtype=float) for c in (G.num[0][0], G.den[0][0]))
    rat_num, rat_den = family.rational_polys(samples)
    num_p, den_p = family.polys(samples)
    tau = family.delays_s(samples)
    gw = np.polyval(num_g, 1j * grid_w) / np.polyval(den_g, 1j * grid_w)
    t_db = np.empty((len(grid_w), n))
    s_db = np.empty((len(grid_w), n))
    re = np.empty(n)
    for j in range(n):
        p = np.polyval(rat_num[j], 1j * grid_w) / np.polyval(rat_den[j], 1j * grid_w) * np.exp(-1j * grid_w * tau[j])
        loop = gw * p
        t_db[:, j] = 20 * np.log10(np.abs(loop / (1 + loop)))
        s_db[:, j] = 20 * np.log10(np.abs(1 / (1 + loop)))
        char = np.trim_zeros(np.polyadd(np.polymul(den_g, den_p[j]), np.polymul(num_g, num_p[j])), "f")
        re[j] = np.max(np.real(np.roots(char)))
    out = {"grid_w": grid_w, "t_max_db": t_db.max(axis=1), "sensitivity_max_db": s_db.max(axis=1), "re": re}
    if F is None or spec.tracking is None:
        return out
    tr = spec.tracking
    tu_num, tu_den, tl_num, tl_den = tr.models()
    t_ref = np.linspace(0, 100, 20001)
    tl_s = timeresp.settling_time(t_ref, signal.step((tl_num, tl_den), T=t_ref)[1], 0, 1)
    t = np.linspace(0, 3 * max(tl_s, tr.settling_time_s or 0.0), n_t)
    y_l, y_u = signal.step((tl_num, tl_den), T=t)[1], signal.step((tu_num, tu_den), T=t)[1]
    n_corner = 2 ** len(samples)
    is_corner = family.corner_mask(samples)
    order = np.concatenate([np.nonzero(is_corner)[0][:n_corner], np.nonzero(~is_corner)[0]])
    rest = order[n_corner:]
    order = np.concatenate([order[:n_corner],
                            rest[np.linspace(0, len(rest) - 1, max(0, n_step_plants - n_corner)).astype(int)]])
    order = order[re[order] < -1e-9]
    num_f, den_f = (np.asarray(c, dtype=float) for c in (F.num[0][0], F.den[0][0]))
    worst = {k: (-np.inf, None, None) for k in ("step_envelope", "overshoot", "settling_time", "steady_state_error")}
    ys = []
    for j in order:
        num = np.polymul(num_f, np.polymul(num_g, num_p[j]))
        den = np.polymul(den_f, np.polyadd(np.polymul(den_g, den_p[j]), np.polymul(num_g, num_p[j])))
        y = signal.step((num, den), T=t)[1]
        ys.append(y)
        _, exc, t_w = timeresp.inside_envelope(t, y, y_l, y_u, 0.0)
        m = timeresp.step_metrics(t, y, 0.0, 1.0)
        for key, val, tt in (("step_envelope", exc, t_w), ("overshoot", m.overshoot, None),
                             ("settling_time", m.settling_time_s, None),
                             ("steady_state_error", m.steady_state_error, None)):
            if val > worst[key][0]:
                worst[key] = (val, {k: float(v[j]) for k, v in samples.items()}, tt)
    out.update(worst=worst, t=t, y_l=y_l, y_u=y_u, y_min=np.min(ys, axis=0), y_max=np.max(ys, axis=0), n_sim=len(ys))
    return out


def _close(a, b):
    """Equal to 1e-9 (relative, absolute near zero); infinities and nans must match exactly."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12, equal_nan=True)


def _families():
    from pathlib import Path

    import control

    from workbench.design import Spec
    from workbench.design.family import ParametricFamily, integrator_lag_family

    s = control.tf("s")
    examples = Path(__file__).resolve().parents[2] / "examples"
    integ = integrator_lag_family(k=(1000.0, 10000.0), a_rad_s=(1.0, 10.0))   # examples/integrator_tracking
    integ_spec = Spec.from_toml(examples / "integrator_tracking" / "spec.toml")

    def build(p):   # k / (T s + 1), with a dead time from 0 (the Pade factor 1/1: lower-order plants) to 0.2 s
        return p["k"][:, None], np.stack([p["T"], np.ones_like(p["T"])], axis=1)

    fopdt = ParametricFamily("fopdt0", {"k": (1000.0, 3000.0), "T": (1.0, 3.0), "tau": (0.0, 0.2)}, build=build,
                             delay=lambda p: p["tau"], nominal={"k": 1000.0, "T": 3.0, "tau": 0.2})
    second_spec = Spec.from_toml(examples / "parametric_second_order" / "spec.toml")
    return {
        "paper": (paper_family(), paper_g(), paper_f(), paper_spec()),
        "integrator_tracking": (integ, 2e-4 * (s + 1) / (s / 20 + 1), 1 / (s / 2 + 1), integ_spec),
        "delay_from_zero": (fopdt, 3e-4 * (s + 0.5) / s, 1 / (s + 1), second_spec),
    }


@pytest.mark.parametrize("name", ["paper", "integrator_tracking", "delay_from_zero"])
def test_check_equals_the_per_plant_computation(name):
    family, G, F, spec = _families()[name]
    rep = check(family, G, F, spec)
    ref = _reference_check(family, G, F, spec)
    _close(rep.per_frequency.omega_rad_s, ref["grid_w"])
    _close(rep.per_frequency.t_max_db, ref["t_max_db"])
    _close(rep.per_frequency.sensitivity_max_db, ref["sensitivity_max_db"])
    stab = rep.row("closed_loop_stability")
    j = int(np.argmax(ref["re"]))
    _close(stab.value, ref["re"][j])
    assert stab.note.startswith(f"{int(np.sum(ref['re'] >= -1e-9))} of {len(ref['re'])} ")
    worst = ref["worst"]
    for row_name, (value, params, t_s) in worst.items():
        row = rep.row(row_name)
        _close(row.value, value)
        assert row.params == params, row_name
        if t_s is not None:
            _close(row.t_s, t_s)
    assert f"over {ref['n_sim']} plants" in rep.row("step_envelope").note
    for key, rkey in (("step_t_s", "t"), ("step_tl", "y_l"), ("step_tu", "y_u"), ("step_y_min", "y_min"),
                      ("step_y_max", "y_max")):
        _close(rep.curves[key], ref[rkey])
    if name == "delay_from_zero":   # the Pade-free corners (tau = 0) are simulated at a lower order
        assert np.any(family.delays_s(family.samples(n_edge=30, n_interior=100, rng=np.random.default_rng(1))) == 0)


@pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")   # the leading zeros, on purpose
def test_step_responses_are_scipy_step_per_system():
    from scipy import signal

    from workbench.design._check import step_response, step_responses

    rng = np.random.default_rng(5)
    nums, dens = [], []
    for _ in range(12):   # stable systems of orders 1 to 4, strictly proper or biproper
        order = int(rng.integers(1, 5))
        dens.append(np.real(np.poly(-rng.uniform(0.5, 20.0, order))) * rng.uniform(0.5, 2.0))
        nums.append(rng.uniform(-1.0, 3.0, int(rng.integers(1, order + 2))))
    nums += [np.array([3.0]), np.array([0.0, 0.0, 2.0])]      # a static gain; leading zeros in num
    dens += [np.array([2.0]), np.array([0.0, 1.0, 4.0])]      # (and in den)
    t = np.linspace(0, 5, 801)
    ys = step_responses(nums, dens, t)
    assert ys.shape == (len(nums), len(t))
    for k, (num, den) in enumerate(zip(nums, dens, strict=True)):
        ref = signal.step((num, den), T=t)[1]
        np.testing.assert_allclose(ys[k], ref, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(step_response(num, den, t), ref, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError):
        step_responses(nums[:1], dens[:1], np.geomspace(0.1, 5, 50))   # not uniform from 0


def test_robust_stability_with_its_own_frequencies_is_checked_only_there():
    """The paper's G/F violate robust stability (|T| peaks above M); limited to a band below the
    peak the same controller passes it, and the per-frequency limit is infinite outside."""
    import dataclasses

    fam, spec = paper_family(), paper_spec()
    everywhere = check(fam, paper_g(), paper_f(), spec)
    row = {r.spec: r for r in everywhere.rows}["robust_stability"]
    assert not row.passed and row.omega_rad_s is not None
    band = (min(spec.omegas_rad_s), row.omega_rad_s / 3)
    limited = dataclasses.replace(spec, robust_stability_omegas_rad_s=band)
    rep = check(fam, paper_g(), paper_f(), limited)
    r2 = {r.spec: r for r in rep.rows}["robust_stability"]
    assert r2.passed and r2.value < row.value and band[0] <= r2.omega_rad_s <= band[1]
    lim = rep.per_frequency["robust_stability_limit_db"].to_numpy()
    inside = limited.applies("robust_stability", rep.per_frequency["omega_rad_s"].to_numpy())
    assert np.all(np.isinf(lim[~inside])) and np.all(np.isfinite(lim[inside])) and inside.any() and (~inside).any()
    # the other rows are the same computation
    others = {r.spec: r.value for r in everywhere.rows if r.spec != "robust_stability"}
    assert others == {r.spec: r.value for r in rep.rows if r.spec != "robust_stability"}
