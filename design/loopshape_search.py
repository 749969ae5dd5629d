"""Search strategies of the automatic loop shaping, chosen by name (:data:`SEARCHES`).

Each strategy minimises the objective of :mod:`workbench.design.loopshape_objective` over the
shape box of a :class:`LoopProblem` and returns a :class:`SearchOutcome`; an optional
``progress(fraction)`` is called as it goes (fraction of the search done, 0 to 1):

* ``sobol_nm`` (the default): a scrambled Sobol sample (seeded) of the box, then Nelder-Mead
  (restarted from its result with a fresh simplex) from the best few distinct points, the starts
  side by side in ``workers`` processes (option ``workers``; the same result for any number).
* ``fast``: the Sobol sample, then many (1, lambda) evolution strategies side by side, every
  generation of all of them one batched evaluation with the cost on a coarse Tustin grid, then
  Nelder-Mead on the exact objective from the best (settings :data:`FAST_DEFAULTS`).
* ``de``: ``scipy.optimize.differential_evolution`` over (shape, log gain) -- the gain is a
  decision variable here, so its objective is the cost where every bound is met with
  ``margin_db`` to spare and the nominal loop is stable (as
  :func:`~workbench.design.loopshape_objective.cost_objective`), else 1e3 plus the summed bound
  violation (+ 50 when only stability fails); for comparison with the exact-gain search.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy import optimize
from scipy.stats import qmc

from workbench.design._starts import run_starts
from workbench.design.loopshape_objective import (
    INFEASIBLE,
    FeedbackCost,
    LoopProblem,
    cost_objective,
    evaluate,
    objective_cost,
    stable,
)
from workbench.design.loopshape_structure import batch_shape_polys

#: Settings of ``method="sobol_nm"``: ``n_init`` Sobol points, Nelder-Mead from the best
#: ``n_starts`` distinct ones with ``maxfev`` evaluations, restarted up to ``n_restarts`` times.
SOBOL_NM_DEFAULTS: dict[str, int] = {"n_init": 1024, "n_starts": 6, "maxfev": 1500, "n_restarts": 2}

#: Settings of ``method="fast"``: ``n_init`` Sobol points, ``n_starts`` side-by-side
#: (1, ``batch``) evolution strategies for ``n_iter`` generations (step multiplied by 1.5 on
#: success, by ``shrink`` otherwise; after ``prune_after`` generations a start worse than
#: ``prune_ratio`` times the best's cost is dropped), the cost on an ``n_theta``-point Tustin grid, up
#: to ``max_gaps`` admissible gain gaps tried per shape, then Nelder-Mead on the exact objective
#: (``nm_maxfev`` evaluations) from the best ``n_polish``.
FAST_DEFAULTS: dict[str, int | float] = {
    "n_init": 2048, "n_starts": 24, "batch": 6, "n_iter": 80, "shrink": 0.8, "prune_after": 30,
    "prune_ratio": 1.3, "n_theta": 128, "max_gaps": 12, "nm_maxfev": 300, "n_polish": 1}


@dataclass(frozen=True)
class SearchOutcome:
    """The best shape found, its objective and, when the strategy fixed it, the gain (dB)."""

    x: np.ndarray
    objective: float
    gain_db: float | None = None
    trace: list[tuple[float, float, int]] = field(default_factory=list)


def _distinct_starts(xs: np.ndarray, f: np.ndarray, span: np.ndarray, n: int) -> list[int]:
    """Indices of up to ``n`` best points, each more than 10 % of the box from the others."""
    starts: list[int] = []
    for i in np.argsort(f):
        if all(np.max(np.abs(xs[i] - xs[j]) / span) > 0.1 for j in starts):
            starts.append(int(i))
        if len(starts) >= n:
            break
    return starts


def _sobol(prob: LoopProblem, seed: int, n: int, x_warm: np.ndarray | None) -> np.ndarray:
    xs = prob.lo + (prob.hi - prob.lo) * qmc.Sobol(len(prob.lo), scramble=True, seed=seed).random(n)
    return xs if x_warm is None else np.vstack([x_warm, xs])


def nelder_mead(prob: LoopProblem, x0: np.ndarray, maxfev: int) -> tuple[np.ndarray, float]:
    """Nelder-Mead on the exact objective from ``x0`` (initial simplex 8 % of the box)."""
    span = prob.hi - prob.lo
    res = optimize.minimize(lambda x: evaluate(prob, x)[0][0], x0, method="Nelder-Mead",
                            options={"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-9,
                                     "initial_simplex": np.vstack([x0] + [x0 + 0.08 * span * e for e in np.eye(len(x0))])})
    return np.clip(res.x, prob.lo, prob.hi), float(res.fun)


ProgressFn = Callable[[float], None]


def _report(progress: ProgressFn | None, fraction: float) -> None:
    if progress is not None:
        progress(min(max(float(fraction), 0.0), 1.0))


def _polish(prob: LoopProblem, x0: np.ndarray, maxfev: int, n_restarts: int) -> tuple[np.ndarray, float, int]:
    """One start of ``sobol_nm``: Nelder-Mead from ``x0``, restarted from its result with a fresh
    simplex while that improves; returns (x, objective, evaluations made)."""
    n0 = prob.n_evals
    x, fx = nelder_mead(prob, x0, maxfev)
    for _ in range(n_restarts):
        x2, f2 = nelder_mead(prob, x, maxfev // 2)
        if f2 >= fx - 1e-12 * abs(fx):
            break
        x, fx = x2, f2
    return x, fx, prob.n_evals - n0


def sobol_nm(prob: LoopProblem, seed: int, x_warm: np.ndarray | None, options: dict, *,
             progress: ProgressFn | None = None) -> SearchOutcome:
    """``options``: :data:`SOBOL_NM_DEFAULTS` and ``workers`` (processes for the Nelder-Mead
    starts, :func:`workbench.design._starts.run_starts`; the result does not depend on it)."""
    o = {**SOBOL_NM_DEFAULTS, "workers": 1, **options}
    xs = _sobol(prob, seed, o["n_init"], x_warm)
    f, _ = evaluate(prob, xs)
    order = np.argsort(f)
    best_x, best_f = xs[order[0]], float(f[order[0]])
    starts = _distinct_starts(xs, f, prob.hi - prob.lo, o["n_starts"])
    _report(progress, 1 / (len(starts) + 1))   # the Sobol sample, then one share per start
    n0 = prob.n_evals
    polished = run_starts(_polish, prob, [(xs[i], o["maxfev"], o["n_restarts"]) for i in starts],
                          workers=o["workers"], done=lambda k: _report(progress, (k + 1) / (len(starts) + 1)))
    prob.n_evals = n0 + sum(n for _, _, n in polished)   # the evaluations made in other processes too
    for x, fx, _ in polished:   # in the order of the starts: the same result for any number of workers
        if fx < best_f:
            best_x, best_f = x, fx
    return SearchOutcome(best_x, best_f)


def fast(prob: LoopProblem, seed: int, x_warm: np.ndarray | None, options: dict, *,
         progress: ProgressFn | None = None) -> SearchOutcome:
    o = {**FAST_DEFAULTS, **options}
    coarse = FeedbackCost(prob.family, prob.cost.ts_s, n_theta=int(o["n_theta"]))
    max_gaps = int(o["max_gaps"])
    d = len(prob.lo)
    span = prob.hi - prob.lo
    xs = _sobol(prob, seed, int(o["n_init"]), x_warm)
    f, _ = evaluate(prob, xs, coarse, max_gaps)
    starts = _distinct_starts(xs, f, span, int(o["n_starts"]))
    rng = np.random.default_rng(seed)
    x, fx = xs[starts].copy(), f[starts].copy()
    step = np.full(len(starts), 0.1)
    active = np.ones(len(starts), dtype=bool)
    lam = int(o["batch"])
    for it in range(int(o["n_iter"])):
        a = np.nonzero(active)[0]
        if not len(a):
            break
        cand = np.clip(x[a, None, :] + step[a, None, None] * span * rng.standard_normal((len(a), lam, d)),
                       prob.lo, prob.hi)
        fc = evaluate(prob, cand.reshape(-1, d), coarse, max_gaps)[0].reshape(len(a), lam)
        k = np.argmin(fc, axis=1)
        fb = fc[np.arange(len(a)), k]
        imp = fb < fx[a]
        x[a[imp]] = cand[np.nonzero(imp)[0], k[imp]]
        fx[a[imp]] = fb[imp]
        step[a] = np.where(imp, np.minimum(step[a] * 1.5, 0.5), step[a] * o["shrink"])
        active &= step >= 1e-4
        if it >= o["prune_after"]:   # a ratio of costs (of objectives where infeasible)
            fr = objective_cost(fx)
            active &= fr <= o["prune_ratio"] * fr.min()
        _report(progress, 0.9 * (it + 1) / int(o["n_iter"]))
    if not o["nm_maxfev"]:
        i = int(np.argmin(fx))
        return SearchOutcome(x[i], float(fx[i]))
    best_x, best_f = x[int(np.argmin(fx))], np.inf
    for i in np.argsort(fx)[:int(o["n_polish"])]:
        xi, fi = nelder_mead(prob, x[i], int(o["nm_maxfev"]))
        if fi < best_f:
            best_x, best_f = xi, fi
    _report(progress, 1.0)
    return SearchOutcome(best_x, best_f)


def de(prob: LoopProblem, seed: int, x_warm: np.ndarray | None, options: dict, *,
       progress: ProgressFn | None = None) -> SearchOutcome:
    """Differential evolution over (shape, log gain) (see the module docstring).

    ``options`` go to ``scipy.optimize.differential_evolution`` (scipy's defaults otherwise:
    popsize 15, maxiter 1000, tol 0.01, polish), except ``target_cost`` (stop at the first
    generation whose best cost is <= it) and ``time_budget_s`` (stop at the first generation
    after that much time). ``trace``: (seconds since the start, best objective, evaluations so
    far) per generation. ``x_warm`` is not used (scipy seeds its own population)."""
    k_lo, k_hi = -120.0, 60.0

    def obj(z: np.ndarray) -> float:
        prob.n_evals += 1
        x, k_db = z[:-1], z[-1]
        num, den = batch_shape_polys(prob.st, x)
        num = num * 10 ** (k_db / 20)
        s = 1j * prob.w
        loop = np.polyval(num[0], s) / np.polyval(den[0], s) * prob.p0
        viol = np.sum(np.clip(prob.b.violation_db(loop) + prob.margin_db, 0, None))
        if viol > 0:
            return INFEASIBLE + float(viol)
        if not stable(prob, num, den)[0]:
            return INFEASIBLE + 50.0
        return float(cost_objective(prob.cost.batch(num, den))[0])

    bnds = list(zip(np.r_[prob.lo, k_lo], np.r_[prob.hi, k_hi], strict=True))
    opts = {"seed": seed, **options}
    target = opts.pop("target_cost", None)
    budget = opts.pop("time_budget_s", None)
    user_cb = opts.pop("callback", None)
    trace: list[tuple[float, float, int]] = []
    t0 = time.perf_counter()

    max_gen = int(opts.get("maxiter", 1000))

    def callback(intermediate_result: optimize.OptimizeResult) -> bool:
        t = time.perf_counter() - t0
        trace.append((t, float(intermediate_result.fun), prob.n_evals))
        _report(progress, len(trace) / max_gen)
        if user_cb is not None and user_cb(intermediate_result):
            return True
        return bool((target is not None and intermediate_result.fun <= target)
                    or (budget is not None and t >= budget))

    res = optimize.differential_evolution(obj, bnds, callback=callback, **opts)
    trace.append((time.perf_counter() - t0, float(res.fun), prob.n_evals))
    z = res.x
    gain = None if res.fun >= INFEASIBLE else float(z[-1])
    return SearchOutcome(z[:-1], float(res.fun), gain, trace)


class Search(Protocol):
    """A search strategy: ``search(prob, seed, x_warm, options, progress=None) -> SearchOutcome``."""

    def __call__(self, prob: LoopProblem, seed: int, x_warm: np.ndarray | None, options: dict, *,
                 progress: ProgressFn | None = None) -> SearchOutcome: ...


#: The search strategies by name (``loopshape(..., method=name)``).
SEARCHES: dict[str, Search] = {"sobol_nm": sobol_nm, "fast": fast, "de": de}
