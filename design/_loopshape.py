"""Automatic QFT loop shaping: a fixed controller structure, exact bounds, least cost of feedback.

The pieces: the controller structures and their shape vector
(:mod:`workbench.design.loopshape_structure`), the one batched objective -- exact gain per
shape from the bounds, cost of feedback, infeasibility penalty
(:mod:`workbench.design.loopshape_objective`) -- and the search strategies chosen by name
(:mod:`workbench.design.loopshape_search`: ``sobol_nm``, the default, ``fast`` and ``de``).

Cost of feedback: the RMS gain from white sensor noise to duty of the controller discretised by
Tustin at ``spec.ts_s`` on the ZOH-discretised nominal loop, sqrt(mean over (0, pi) of
|G_d S_d|^2) (duty per N); ``hf_gain`` = |G_d(z = -1)| (duty per N) is reported too.

The result then passes :func:`workbench.design.check` (dense grid, whole family, stability). If
it fails, the bound set is augmented at the failing frequencies and the search is repeated.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np

from workbench.design._bounds import Bounds, merge_bounds
from workbench.design._bounds import bounds as compute_bounds
from workbench.design._check import CheckGrid, CheckReport, check, tf_coeffs
from workbench.design._templates import templates as compute_templates
from workbench.design.errors import DesignError, SpecError
from workbench.design.family import PlantFamily
from workbench.design.loopshape_objective import INFEASIBLE, FeedbackCost, LoopProblem, evaluate
from workbench.design.loopshape_search import FAST_DEFAULTS, SEARCHES
from workbench.design.loopshape_structure import (
    ControllerStructure,
    ShapeParams,
    controller_structure,
    controller_tf,
    decode,
    encode,
)
from workbench.design.spec import Spec

log = logging.getLogger(__name__)

#: Default closed-loop decay rate times the spec's settling time (see :func:`loopshape`).
DECAY_PER_SETTLING = 4.95


@dataclass(frozen=True)
class LoopshapeResult:
    """The shaped controller and how it was found.

    ``G``: controller (duty per N); ``gain``, ``shape``: its structure parameters;
    ``cost`` (noise RMS gain, duty per N), ``hf_gain`` (duty per N); ``check``: the final
    :class:`CheckReport` (prefilter-free form); ``n_evals``, ``elapsed_s``, ``rounds``.
    """

    G: control.TransferFunction
    structure: str
    gain: float
    shape: ShapeParams
    cost: float
    hf_gain: float
    check: CheckReport | None
    bounds_omegas_rad_s: tuple[float, ...]
    n_evals: int
    elapsed_s: float
    rounds: int
    method: str = "sobol_nm"
    extra: dict[str, Any] = field(default_factory=dict)

    def structure_params(self) -> dict[str, Any]:
        return {"structure": self.structure, "gain": self.gain,
                "n_integrators": controller_structure(self.structure).n_integrators,
                "real_zeros_rad_s": list(self.shape.real_zeros),
                "complex_zeros": [{"wn_rad_s": w, "zeta": z} for w, z in self.shape.complex_zeros],
                "real_poles_rad_s": list(self.shape.real_poles),
                "complex_poles": [{"wn_rad_s": w, "zeta": z} for w, z in self.shape.complex_poles]}


def _check_fast_options(fast_options: dict[str, Any]) -> None:
    for key, val in fast_options.items():
        if key not in FAST_DEFAULTS:
            raise SpecError(f"fast_options.{key}", val, f"one of {', '.join(FAST_DEFAULTS)}")
        if key in ("prune_ratio", "shrink"):
            if not (isinstance(val, (int, float)) and (0 < val < 1 if key == "shrink" else val >= 1.0)):
                raise SpecError(f"fast_options.{key}", val, "a number >= 1")
        elif not (isinstance(val, int) and val >= (0 if key in ("prune_after", "nm_maxfev") else 1)):
            raise SpecError(f"fast_options.{key}", val, "a positive integer")


def loopshape(bounds: Bounds, family: PlantFamily, spec: Spec, *,
              structure: str | ControllerStructure = "paper", seed: int = 0,
              margin_db: float = 0.3, n_init: int = 1024, n_starts: int = 6, maxfev: int = 1500,
              n_extra_omega: int = 24, max_rounds: int = 4, method: str = "sobol_nm",
              de_options: dict[str, Any] | None = None, verify: bool = True,
              min_decay_rate_1_s: float | None = None,
              fast_options: dict[str, Any] | None = None,
              progress: Callable[[str, float], None] | None = None,
              start: ShapeParams | None = None, workers: int = 1) -> LoopshapeResult:
    """Find the least-cost controller of ``structure`` meeting every bound; verify it with
    :func:`check` (prefilter-free form of tracking) and repeat with added frequencies if needed.

    ``bounds``: the design bounds (from :func:`workbench.design.bounds`); ``n_extra_omega``
    log-spaced frequencies between the design frequencies get robust-stability and the other
    single-plant bounds as well (tracking only at the design frequencies, plus at any frequency
    where the check failed). ``method``: the search strategy
    (:data:`workbench.design.loopshape_search.SEARCHES`): ``"sobol_nm"`` (``n_init``,
    ``n_starts``, ``maxfev``), ``"fast"`` (settings
    :data:`~workbench.design.loopshape_search.FAST_DEFAULTS`, overridden by ``fast_options``) or
    ``"de"`` (``de_options`` go to scipy, plus ``target_cost`` and ``time_budget_s`` to stop
    early; the per-generation best is returned in ``extra["de_trace"]`` as (s, objective,
    evaluations)).
    ``min_decay_rate_1_s``: the closed-loop poles of the nominal plant and of the corners of the
    box must have Re s < -this (a settling-time intent the frequency-domain bounds do not capture).
    Default ``None``: ``DECAY_PER_SETTLING / tracking.settling_time_s`` when the spec states a
    settling time (4.95 / 1.5 s = 3.3 1/s for the paper: the smallest value found for which the
    prefilter then meets the step envelope, 1.5 s settling and 10 % overshoot over the box), else 0.
    Pass 0.0 for the pure frequency-domain QFT design.
    ``workers``: processes for the Nelder-Mead starts of ``sobol_nm`` (forked, see
    :mod:`workbench.design._starts`; the result is the same for any number).
    ``progress(step, fraction)``, if given, is called as the work goes: ``step`` is
    ``"extra bounds"``, ``"round N: search"`` (``fraction`` of that search done: the Sobol sample
    and each Nelder-Mead start of ``sobol_nm``, the generations of ``fast`` and ``de``) or
    ``"round N: check"``; it only reports, the result does not depend on it.
    Raises :class:`DesignError` when no feasible controller is found.
    """
    st = controller_structure(structure)
    if min_decay_rate_1_s is None:
        ts = spec.tracking.settling_time_s if spec.tracking is not None else None
        min_decay_rate_1_s = DECAY_PER_SETTLING / ts if ts else 0.0
    if not (min_decay_rate_1_s >= 0 and math.isfinite(min_decay_rate_1_s)):
        raise SpecError("min_decay_rate_1_s", min_decay_rate_1_s, "a decay rate >= 0 in 1/s")
    if method not in SEARCHES:
        raise SpecError("method", method, f"one of {', '.join(SEARCHES)}")
    fast_options = dict(fast_options or {})
    _check_fast_options(fast_options)
    options = {"sobol_nm": {"n_init": n_init, "n_starts": n_starts, "maxfev": maxfev, "workers": workers},
               "fast": fast_options, "de": dict(de_options or {})}[method]
    search = SEARCHES[method]
    t0 = time.perf_counter()
    phase_step_deg = float(bounds.phases_deg[1] - bounds.phases_deg[0])
    quad = tuple(s for s in spec.spec_names if s != "tracking")
    bnd = bounds

    def tell(step: str, fraction: float) -> None:
        if progress is not None:
            progress(step, fraction)

    if n_extra_omega and quad:
        tell("extra bounds", 0.0)
        w = np.asarray(bounds.omegas_rad_s)
        extra = np.geomspace(w.min(), w.max(), n_extra_omega + 2)[1:-1]
        extra = extra[np.min(np.abs(np.log(extra[:, None] / w[None, :])), axis=1) > 0.05]
        if len(extra):
            tpl = compute_templates(family, extra, n_edge=80, n_interior=50, max_refine=0)
            bnd = merge_bounds(bnd, compute_bounds(tpl, spec, specs=quad, phase_step_deg=phase_step_deg))
    grid = CheckGrid.of(family, spec) if verify else None   # the family on the check grid, once
    x_best: np.ndarray | None = None
    de_trace: list[tuple[float, float, int]] = []
    search_s = 0.0
    n_evals = 0
    report = None
    rounds = 0
    for rounds in range(1, max_rounds + 1):
        prob = LoopProblem(bnd, family, spec.ts_s, st, margin_db, min_decay_rate_1_s)
        if x_best is None and start is not None:
            x_best = np.clip(encode(st, start), prob.lo, prob.hi)
        t_s = time.perf_counter()
        step = f"round {rounds}: search"
        tell(step, 0.0)
        found = search(prob, seed, x_best, options, progress=None if progress is None else functools.partial(tell, step))
        x_best = found.x
        if method == "de":   # the gain is one of DE's variables
            f_best, k_db = found.objective, found.gain_db
            search_s += time.perf_counter() - t_s
            de_trace = de_trace + [(t + search_s - found.trace[-1][0], f, n) for t, f, n in found.trace]
        else:
            search_s += time.perf_counter() - t_s
            f_arr, k_arr = evaluate(prob, x_best)
            f_best, k_db = float(f_arr[0]), (None if np.isnan(k_arr[0]) else float(k_arr[0]))
        n_evals += prob.n_evals
        if k_db is None:
            violation = f_best - INFEASIBLE
            if violation > 0:
                why = f"least violation {violation:.3g} dB"
            else:   # a gain meets every bound, but no such gain passes the stability test
                decay = (f" and its poles (nominal and box corners) left of -{min_decay_rate_1_s:g} 1/s"
                         if min_decay_rate_1_s > 0 else "")
                why = (f"the bounds can be met, but not with a stable nominal closed loop{decay}; try "
                       + ("a smaller min_decay_rate_1_s or " if min_decay_rate_1_s > 0 else "") + "another structure")
            raise DesignError(f"no {st.name} controller meets the bounds ({why})", reason="no_feasible_controller")
        sp = decode(st, x_best)
        gain = 10 ** (k_db / 20)
        G = controller_tf(st, gain, sp)
        if grid is None:
            break
        tell(f"round {rounds}: check", 0.0)
        report = check(family, G, None, spec, grid=grid)
        if report.passed:
            break
        bad = sorted({r.omega_rad_s for r in report.failed() if r.omega_rad_s is not None})
        log.info("loopshape round %d: check failed at %s rad/s; adding bounds", rounds, bad)
        if not bad or rounds == max_rounds:
            break
        tpl = compute_templates(family, bad, n_edge=120, n_interior=50, max_refine=0)
        bnd = merge_bounds(bnd, compute_bounds(tpl, spec, phase_step_deg=phase_step_deg))
        margin_db += 0.2
    num, den = tf_coeffs(G)
    cost, hf = FeedbackCost(family, spec.ts_s)(num, den)
    return LoopshapeResult(G=G, structure=st.name, gain=float(gain), shape=sp, cost=cost, hf_gain=hf,
                           check=report, bounds_omegas_rad_s=tuple(float(v) for v in bnd.omegas_rad_s),
                           n_evals=n_evals, elapsed_s=time.perf_counter() - t0, rounds=rounds, method=method,
                           extra={"search_s": search_s, "min_decay_rate_1_s": min_decay_rate_1_s,
                                  **({"de_trace": de_trace} if method == "de" else {})})
