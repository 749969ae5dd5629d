"""Automatic loop shaping, prefilter and the full check on the paper's problem."""

import functools

import control
import numpy as np
import pytest
from scipy import signal

from workbench.design import (
    CONTROLLER_STRUCTURES,
    FeedbackCost,
    ShapeParams,
    SpecError,
    bounds,
    check,
    controller_tf,
    loopshape,
    prefilter,
    templates,
)
from workbench.design.loopshape_objective import INFEASIBLE, LoopProblem, evaluate
from workbench.design.loopshape_structure import decode, shape_polys
from workbench.design.paper import paper_family, paper_g, paper_spec


@functools.lru_cache(maxsize=1)
def design_bounds():
    fam, spec = paper_family(), paper_spec()
    tpl = templates(fam, spec.omegas_rad_s, n_edge=200, n_interior=100, max_refine=0)
    return bounds(tpl, spec)


@functools.cache
def shaped(decay):
    return loopshape(design_bounds(), paper_family(), paper_spec(), structure="paper", seed=0,
                     min_decay_rate_1_s=decay)


def test_shaped_controller_meets_every_feedback_spec():
    res = shaped(0.0)
    assert res.check is not None and res.check.passed, res.check.to_json()
    rows = {r.spec: r for r in res.check.rows}
    assert rows["closed_loop_stability"].passed and rows["closed_loop_stability"].value < 0
    assert res.check.n_omega >= 500 and res.check.n_plants > 300
    # the nominal loop satisfies every design bound exactly at the design frequencies
    b = design_bounds()
    w = np.asarray(b.omegas_rad_s)
    loop = control.frequency_response(res.G, w).complex.ravel() * b.nominal_response
    assert np.all(b.violation_db(loop) <= 0)
    # cost of feedback next to the paper's G (the paper's G fails its specs between frequencies)
    cost = FeedbackCost(paper_family(), 0.01)
    g_cost, g_hf = cost(np.asarray(paper_g().num[0][0]), np.asarray(paper_g().den[0][0]))
    assert res.cost > 0 and g_cost > 0
    assert res.cost < 3 * g_cost
    paper_report = check(paper_family(), paper_g(), None, paper_spec())
    assert not paper_report.passed


def test_deterministic_for_a_seed():
    kw = {"structure": "pid_lead", "seed": 3, "n_init": 128, "n_starts": 2, "maxfev": 300, "verify": False,
          "n_extra_omega": 4, "min_decay_rate_1_s": 0.0}
    a = loopshape(design_bounds(), paper_family(), paper_spec(), **kw)
    calls = []
    b = loopshape(design_bounds(), paper_family(), paper_spec(), progress=lambda s, f: calls.append((s, f)), **kw)
    assert a.gain == b.gain and a.shape == b.shape  # reporting progress changes nothing
    # the Nelder-Mead starts in two forked processes: the same controller, every evaluation counted
    c = loopshape(design_bounds(), paper_family(), paper_spec(), workers=2, **kw)
    assert (c.gain, c.shape, c.cost, c.n_evals) == (a.gain, a.shape, a.cost, a.n_evals)
    # the steps in order; the search reports the Sobol sample and then each of its 2 starts
    assert list(dict.fromkeys(s for s, _ in calls)) == ["extra bounds", "round 1: search"]
    search = [f for s, f in calls if s == "round 1: search"]
    assert search[0] == 0.0 and search[-1] == 1.0 and search == sorted(search) and len(search) == 4


def test_full_design_with_prefilter_meets_time_domain_intent():
    res = shaped(None)   # default: a closed-loop decay-rate intent from the spec's settling time
    assert res.extra["min_decay_rate_1_s"] == pytest.approx(4.95 / paper_spec().tracking.settling_time_s)
    assert res.check.passed
    pf = prefilter(paper_family(), res.G, paper_spec())
    assert abs(control.dcgain(pf.F) - 1) < 1e-12
    report = pf.check
    for name in ("step_envelope", "overshoot", "settling_time", "closed_loop_stability"):
        assert report.row(name).passed, report.to_json()


def test_feedback_cost_is_the_rms_gain_of_the_discrete_loop():
    # Parseval: sqrt(mean |H(e^jw)|^2) over (0, pi) = sqrt(sum h_k^2) of the impulse response
    fam = paper_family()
    G = controller_tf("pid_lead", 0.02, ShapeParams(real_zeros=(0.5, 5.0), real_poles=(50.0, 80.0)))
    cost, hf = FeedbackCost(fam, 0.01, n_theta=8192)(np.asarray(G.num[0][0]), np.asarray(G.den[0][0]))
    gd = control.sample_system(G, 0.01, method="tustin")
    pd_ = control.sample_system(fam.nominal_tf(), 0.01, method="zoh")
    h = control.feedback(gd, pd_)
    num, den = np.asarray(h.num[0][0]), np.asarray(h.den[0][0])
    imp = signal.dimpulse((num, den, 0.01), n=20000)[1][0].ravel()
    assert cost == pytest.approx(np.sqrt(np.sum(imp**2)), rel=1e-3)
    assert hf == 0.0   # strictly proper: no gain at the Nyquist frequency


def test_unknown_structure_lists_valid_ones():
    with pytest.raises(SpecError) as exc:
        loopshape(design_bounds(), paper_family(), paper_spec(), structure="pidd")
    for name in CONTROLLER_STRUCTURES:
        assert name in str(exc.value)


def test_one_evaluator_a_batch_row_equals_the_batch_of_one():
    # the objective of a shape does not depend on the batch it is evaluated in (to the last bit),
    # and the coarse cost grid of method="fast" agrees on feasibility and gain
    fam, spec = paper_family(), paper_spec()
    prob = LoopProblem(design_bounds(), fam, spec.ts_s, CONTROLLER_STRUCTURES["paper"], 0.3, 3.3)
    rng = np.random.default_rng(7)
    X = prob.lo + (prob.hi - prob.lo) * rng.random((300, len(prob.lo)))
    f, k = evaluate(prob, X)
    assert prob.n_evals == 300
    coarse = FeedbackCost(fam, spec.ts_s, n_theta=128)
    f_c, k_c = evaluate(prob, X, coarse)
    n_feasible = 0
    for x, fi, ki, fci, kci in zip(X, f, k, f_c, k_c, strict=True):
        fs, ks = evaluate(prob, x)
        assert fs[0] == fi and (np.isnan(ks[0]) and np.isnan(ki) or ks[0] == ki)
        assert (fi < INFEASIBLE) == np.isfinite(ki) == (fci < INFEASIBLE)
        if np.isfinite(ki):
            n_feasible += 1
            assert kci == ki
            num, den = shape_polys(prob.st, decode(prob.st, np.clip(x, prob.lo, prob.hi)))
            assert fi == FeedbackCost(fam, spec.ts_s)(num * 10 ** (ki / 20), den)[0]
            assert fci == pytest.approx(fi, rel=0.05)
    assert 0 < n_feasible < len(X)
    # a shape whose lowest admissible gain is unstable takes a higher gap: the same gain as
    # trying the gaps one by one, never a lower one
    f12, k12 = evaluate(prob, X, max_gaps=1)
    assert np.all(np.isnan(k12) | (k12 == k)) and np.sum(np.isfinite(k12)) <= n_feasible


def test_fast_method_is_deterministic_meets_the_bounds_and_passes_check():
    fam, spec = paper_family(), paper_spec()
    kw = {"structure": "paper", "seed": 1, "method": "fast", "min_decay_rate_1_s": 0.0}
    a = loopshape(design_bounds(), fam, spec, verify=False, **kw)
    b = loopshape(design_bounds(), fam, spec, verify=False, **kw)
    assert a.method == "fast" and a.gain == b.gain and a.shape == b.shape and a.cost == b.cost
    bnd = design_bounds()
    w = np.asarray(bnd.omegas_rad_s)
    loop = control.frequency_response(a.G, w).complex.ravel() * bnd.nominal_response
    assert np.all(bnd.violation_db(loop) <= 0)
    res = loopshape(design_bounds(), fam, spec, **kw)
    assert res.check is not None and res.check.passed, res.check.to_json()
    # the reported cost is the exact cost of the returned controller
    num, den = np.asarray(res.G.num[0][0]), np.asarray(res.G.den[0][0])
    assert res.cost == pytest.approx(FeedbackCost(fam, spec.ts_s)(num, den)[0], rel=1e-12)


def test_fast_options_reject_unknown_keys():
    with pytest.raises(SpecError) as exc:
        loopshape(design_bounds(), paper_family(), paper_spec(), method="fast", fast_options={"n_inti": 8})
    assert "n_inti" in str(exc.value) and "n_init" in str(exc.value)


def test_a_start_shape_joins_the_search_and_is_never_lost():
    """``start``: the search begins from a given shape (the studio's "shape automatically from
    here"): with a tiny sample and no polish, the result is at least as good as the start itself."""
    from workbench.design.loopshape_structure import encode

    fam, spec = paper_family(), paper_spec()
    st = CONTROLLER_STRUCTURES["paper"]
    quick = {"n_init": 256, "n_starts": 1, "maxfev": 100, "n_extra_omega": 0, "max_rounds": 1, "verify": False}
    start = loopshape(design_bounds(), fam, spec, structure=st, seed=0, **quick).shape  # a feasible shape
    x0 = encode(st, start)
    np.testing.assert_allclose(decode(st, x0).real_poles, start.real_poles, rtol=1e-12)
    prob = LoopProblem(design_bounds(), fam, spec.ts_s, st, 0.3, 3.3)
    f_start = evaluate(prob, np.clip(x0, prob.lo, prob.hi))[0][0]
    assert f_start < INFEASIBLE
    tiny = {**quick, "n_init": 4, "maxfev": 1}
    res = loopshape(design_bounds(), fam, spec, structure=st, seed=1, start=start, **tiny)
    assert evaluate(prob, encode(st, res.shape))[0][0] <= f_start
    with pytest.raises(SpecError):
        encode(st, ShapeParams(real_zeros=(1.0, 2.0)))


def test_prefilter_starts_in_processes_give_the_same_prefilter():
    fam, spec = paper_family(), paper_spec()
    G = shaped(0.0).G
    kw = {"n_init": 32, "n_starts": 3, "maxfev": 60, "verify": False}
    one = prefilter(fam, G, spec, **kw)
    two = prefilter(fam, G, spec, workers=2, **kw)
    assert one.objective == two.objective
    assert [list(map(float, x)) for x in (one.F.num[0][0], one.F.den[0][0])] == \
        [list(map(float, x)) for x in (two.F.num[0][0], two.F.den[0][0])]


def test_the_objective_is_scale_free_in_the_plant_gain():
    """The paper's family with its gains divided by 1000 (a plant of the textbooks' gain): the
    same bounds on the loop, so the same shapes are feasible, each 60 dB more controller gain and
    1000 times the cost of feedback -- far above the infeasibility offset, and still ranked
    feasible first and by cost, as on the paper's scale."""
    from workbench.design import p2_family
    from workbench.design.loopshape_objective import COST_KNEE, cost_objective, objective_cost
    from workbench.design.paper import PAPER_TP1_RANGE_S, PAPER_TP2_RANGE_S

    fam, spec = paper_family(), paper_spec()
    lo_k, hi_k = fam.param_ranges["k"]
    small = p2_family((float(lo_k) / 1000, float(hi_k) / 1000), PAPER_TP1_RANGE_S, PAPER_TP2_RANGE_S)
    st = CONTROLLER_STRUCTURES["paper"]
    probs = []
    for f in (fam, small):
        tpl = templates(f, spec.omegas_rad_s, n_edge=40, n_interior=20, max_refine=0)
        probs.append(LoopProblem(bounds(tpl, spec), f, spec.ts_s, st, 0.3, 3.3))
    rng = np.random.default_rng(3)
    X = probs[0].lo + (probs[0].hi - probs[0].lo) * rng.random((400, len(probs[0].lo)))
    (f_big, k_big), (f_small, k_small) = (evaluate(p, X) for p in probs)
    ok = np.isfinite(k_big)
    assert np.array_equal(ok, np.isfinite(k_small)) and 10 < ok.sum() < len(X)
    np.testing.assert_allclose(k_small[ok] - k_big[ok], 60.0, atol=1e-6)
    cost_big, cost_small = objective_cost(f_big[ok]), objective_cost(f_small[ok])
    np.testing.assert_allclose(cost_small, 1000 * cost_big, rtol=1e-6)
    assert cost_small.max() > INFEASIBLE                  # feasible costs beyond the offset ...
    assert f_small[ok].max() < 2 * COST_KNEE < INFEASIBLE <= f_small[~ok].min()   # ... rank first
    assert np.array_equal(np.argsort(f_small[ok], kind="stable"), np.argsort(cost_big, kind="stable"))
    np.testing.assert_allclose(f_small[~ok], f_big[~ok], atol=1e-6)   # the violations are in dB
    # the objective: the cost itself up to the knee (the paper's values unchanged), increasing,
    # bounded below 2 * COST_KNEE, and inverted by objective_cost
    c = np.array([0.0, 0.5, COST_KNEE, 1e3, 1e6, 1e300])
    f = cost_objective(c)
    assert np.array_equal(f[:3], c[:3]) and np.all(np.diff(f) > 0) and f[-1] <= 2 * COST_KNEE
    np.testing.assert_allclose(objective_cost(f[:5]), c[:5], rtol=1e-9)


def test_a_decay_rate_no_loop_reaches_says_so():
    from workbench.design import DesignError

    with pytest.raises(DesignError, match="can be met, but not with a stable nominal closed loop and its poles") as e:
        loopshape(design_bounds(), paper_family(), paper_spec(), structure="pi", min_decay_rate_1_s=1e4,
                  n_init=64, n_starts=1, maxfev=40, verify=False, n_extra_omega=0)
    assert "min_decay_rate_1_s" in str(e.value) and "-10000 1/s" in str(e.value)
