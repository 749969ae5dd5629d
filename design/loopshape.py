"""Automatic QFT loop shaping: a fixed controller structure, exact bounds, least cost of feedback.

Structure: ``G(s) = k prod(s/z + 1) prod(s^2/wz^2 + 2 zz s/wz + 1) /
(s^n_int prod(s/p + 1) prod(s^2/wp^2 + 2 zp s/wp + 1))``. For fixed zeros and poles (the
*shape*) the phase of the nominal loop L0 = G P0 at each bound frequency does not depend on the
gain k, so the admissible gains are exactly the complement of the bound intervals shifted by the
shape's magnitude: the union over frequencies is merged and the lowest admissible gain (plus
``margin_db``) whose nominal closed loop is stable is taken (the cost grows with k). The search
is over the shape only: a scrambled Sobol sample (seeded) of the parameter box, then Nelder-Mead
(restarted from its result) from the best few distinct points. Infeasible shapes score 1e3 plus the least total violation (dB) over k.
``method="fast"`` (opt-in) does the same search fully vectorised: every candidate batch is
tested against a compact copy of the bound tables at once, the cost is taken on a coarse grid,
many evolution strategies run side by side, and Nelder-Mead on the exact objective polishes the
best (see :data:`FAST_DEFAULTS`).

Cost of feedback: the RMS gain from white sensor noise to duty of the controller discretised by
Tustin at ``spec.ts_s`` on the ZOH-discretised nominal loop, sqrt(mean over (0, pi) of
|G_d S_d|^2) (duty per N); ``hf_gain`` = |G_d(z = -1)| (duty per N) is reported too.

The result then passes :func:`workbench.design.check` (dense grid, whole family, stability). If
it fails, the bound set is augmented at the failing frequencies and the search is repeated.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import control
import numpy as np
from scipy import optimize
from scipy.stats import qmc

from workbench.design.bounds import Bounds, merge_bounds
from workbench.design.bounds import bounds as compute_bounds
from workbench.design.check import CheckReport, check, tf_coeffs
from workbench.design.errors import DesignError, SpecError
from workbench.design.templates import templates as compute_templates

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Structure:
    """Counts of the controller's factors (see the module docstring)."""

    name: str
    n_integrators: int = 1
    n_real_zeros: int = 0
    n_complex_zeros: int = 0
    n_real_poles: int = 0
    n_complex_poles: int = 0

    @property
    def n_shape(self) -> int:
        return self.n_real_zeros + 2 * self.n_complex_zeros + self.n_real_poles + 2 * self.n_complex_poles


#: Default closed-loop decay rate times the spec's settling time (see :func:`loopshape`).
DECAY_PER_SETTLING = 4.95

STRUCTURES: dict[str, Structure] = {
    "pi": Structure("pi", 1, 1, 0, 0, 0),
    "pi_lead": Structure("pi_lead", 1, 2, 0, 1, 0),
    "pid_lead": Structure("pid_lead", 1, 2, 0, 2, 0),
    # the seed paper's Eq. (8): integrator, complex zero pair, real zero, two real poles
    "paper": Structure("paper", 1, 1, 1, 2, 0),
}


def get_structure(structure: str | Structure) -> Structure:
    if isinstance(structure, Structure):
        return structure
    if structure not in STRUCTURES:
        raise SpecError("structure", structure, f"one of {', '.join(STRUCTURES)}")
    return STRUCTURES[structure]


@dataclass(frozen=True)
class ShapeParams:
    """Zeros and poles in rad/s, damping ratios unit-free."""

    real_zeros: tuple[float, ...] = ()
    complex_zeros: tuple[tuple[float, float], ...] = ()  # (wn_rad_s, zeta)
    real_poles: tuple[float, ...] = ()
    complex_poles: tuple[tuple[float, float], ...] = ()


def decode(structure: Structure, x: np.ndarray) -> ShapeParams:
    """Shape vector -> zeros and poles (log10 frequencies, then damping ratios)."""
    x = np.asarray(x, dtype=float)
    i = 0
    rz = tuple(float(10 ** v) for v in x[i:i + structure.n_real_zeros])
    i += structure.n_real_zeros
    cz = tuple((float(10 ** x[i + 2 * j]), float(x[i + 2 * j + 1])) for j in range(structure.n_complex_zeros))
    i += 2 * structure.n_complex_zeros
    rp = tuple(float(10 ** v) for v in x[i:i + structure.n_real_poles])
    i += structure.n_real_poles
    cp = tuple((float(10 ** x[i + 2 * j]), float(x[i + 2 * j + 1])) for j in range(structure.n_complex_poles))
    return ShapeParams(rz, cz, rp, cp)


def shape_polys(structure: Structure, sp: ShapeParams) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator (k = 1) with unit-DC-gain factors."""
    num = np.array([1.0])
    den = np.array([1.0])
    for z in sp.real_zeros:
        num = np.convolve(num, [1.0 / z, 1.0])
    for wn, zeta in sp.complex_zeros:
        num = np.convolve(num, [1.0 / wn**2, 2 * zeta / wn, 1.0])
    for p in sp.real_poles:
        den = np.convolve(den, [1.0 / p, 1.0])
    for wn, zeta in sp.complex_poles:
        den = np.convolve(den, [1.0 / wn**2, 2 * zeta / wn, 1.0])
    den = np.convolve(den, np.r_[1.0, np.zeros(structure.n_integrators)])
    return num, den


def controller_tf(structure: str | Structure, gain: float, sp: ShapeParams) -> control.TransferFunction:
    """The controller as a transfer function (duty per N)."""
    st = get_structure(structure)
    num, den = shape_polys(st, sp)
    return control.tf(list(gain * num), list(den))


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
    extra: dict = field(default_factory=dict)

    def structure_params(self) -> dict:
        return {"structure": self.structure, "gain": self.gain, "n_integrators": get_structure(self.structure).n_integrators,
                "real_zeros_rad_s": list(self.shape.real_zeros),
                "complex_zeros": [{"wn_rad_s": w, "zeta": z} for w, z in self.shape.complex_zeros],
                "real_poles_rad_s": list(self.shape.real_poles),
                "complex_poles": [{"wn_rad_s": w, "zeta": z} for w, z in self.shape.complex_poles]}


class FeedbackCost:
    """Cost of feedback of a controller on the nominal loop, discretised at ``ts_s``."""

    def __init__(self, family, ts_s: float, n_theta: int = 512) -> None:
        self.ts_s = ts_s
        theta = (np.arange(n_theta) + 0.5) * math.pi / n_theta
        self.nu = (2.0 / ts_s) * np.tan(theta / 2)  # Tustin: G_d(e^{j theta}) = G(j nu)
        z = np.exp(1j * theta)
        if family.has_tf:
            pd_ = control.sample_system(family.nominal_tf(), ts_s, method="zoh")
            num, den = tf_coeffs(pd_)
            self.p_d = np.polyval(num, z) / np.polyval(den, z)
        else:  # measured responses: the continuous response, clipped to the measured grid
            grid = family.omega_rad_s
            self.p_d = family.nominal_response(np.clip(theta / ts_s, grid[0], grid[-1]))

    def __call__(self, num: np.ndarray, den: np.ndarray) -> tuple[float, float]:
        s = 1j * self.nu
        g = np.polyval(num, s) / np.polyval(den, s)
        h = g / (1.0 + g * self.p_d)
        hf = abs(num[0] / den[0]) if len(num) == len(den) else 0.0
        return float(np.sqrt(np.mean(np.abs(h) ** 2))), float(hf)


def _nominal_nichols(prob, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phase (deg, in [-360, 0)) and magnitude (dB) of the unit-gain shape times P0 at ``prob.w``."""
    c = _factor_response(prob.st, X, 1j * prob.w) * prob.p0[None, :]
    phase = np.degrees(np.angle(c))
    return np.where(phase >= 0, phase - 360.0, phase), 20 * np.log10(np.abs(c))


def _gain_gaps(iv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The forbidden loop-gain intervals ``iv`` (B, n, 2; NaN rows unused), sorted by their lower
    edge, and the admissible gaps between them: gap after position i is (reach[i], nxt[i]) with
    reach the running maximum of the upper edges; the last gap is (reach, inf).
    Returns (lo, hi, reach, nxt, gap) with ``gap`` the mask of real gaps (wider than 1e-3 dB)."""
    B = iv.shape[0]
    lo = np.where(np.isnan(iv[..., 0]), np.inf, iv[..., 0])
    hi = np.where(np.isnan(iv[..., 1]), -np.inf, iv[..., 1])
    order = np.argsort(lo, axis=1, kind="stable")
    lo = np.take_along_axis(lo, order, axis=1)
    hi = np.take_along_axis(hi, order, axis=1)
    reach = np.maximum.accumulate(hi, axis=1)
    nxt = np.concatenate([lo[:, 1:], np.full((B, 1), np.inf)], axis=1)
    gap = (nxt > reach) & np.isfinite(reach) & (nxt - reach > 1e-3)
    return lo, hi, reach, nxt, gap


class _Problem:
    """Everything the search evaluates, precomputed once."""

    def __init__(self, bnd: Bounds, family, spec, structure: Structure, margin_db: float,
                 min_decay_rate_1_s: float = 0.0) -> None:
        self.b = bnd
        self.sigma = float(min_decay_rate_1_s)
        self.st = structure
        self.margin_db = margin_db
        self.w = np.asarray(bnd.omegas_rad_s)
        self.p0 = np.asarray(bnd.nominal_response)
        self.cost = FeedbackCost(family, spec.ts_s)
        self.has_tf = family.has_tf
        if family.has_tf:
            n0, d0 = family.polys({k: np.array([v]) for k, v in family.nominal_params.items()})
            self.num_p0, self.den_p0 = np.trim_zeros(n0[0], "f"), np.trim_zeros(d0[0], "f")
            self.decay_plants = [(self.num_p0, self.den_p0)]
            if self.sigma > 0 and hasattr(family, "param_ranges"):
                corners = family.samples(n_edge=2, n_interior=0)
                nc, dc = family.polys(corners)
                self.decay_plants += [(np.trim_zeros(a, "f"), np.trim_zeros(b, "f")) for a, b in zip(nc, dc, strict=True)]
        w_lo, w_hi = self.w.min(), self.w.max()
        lo_f, hi_f = math.log10(w_lo) - 0.5, math.log10(w_hi) + 1.5
        lows, highs = [], []
        for _ in range(structure.n_real_zeros):
            lows.append(lo_f), highs.append(hi_f)
        for _ in range(structure.n_complex_zeros):
            lows += [lo_f, 0.2]
            highs += [hi_f, 2.0]
        for _ in range(structure.n_real_poles):
            lows.append(lo_f), highs.append(hi_f + 0.5)
        for _ in range(structure.n_complex_poles):
            lows += [lo_f, 0.3]
            highs += [hi_f + 0.5, 1.0]
        self.lo = np.array(lows)
        self.hi = np.array(highs)
        self.n_evals = 0
        ph = bnd.phases_deg
        self.ph0, self.dph = ph[0], ph[1] - ph[0]
        self.arr = bnd.intervals["combined"]
        self.idx = np.arange(len(self.w))

    def forbidden_k(self, num, den) -> np.ndarray:
        """Forbidden gain intervals (dB) over all bound frequencies, sorted by lower edge, (n, 2)."""
        s = 1j * self.w
        c = np.polyval(num, s) / np.polyval(den, s) * self.p0
        phase = np.degrees(np.angle(c))
        phase = np.where(phase >= 0, phase - 360.0, phase)
        mag = 20 * np.log10(np.abs(c))
        j = np.clip(np.floor((phase - self.ph0) / self.dph).astype(int), 0, self.arr.shape[1] - 2)
        iv = np.concatenate([self.arr[self.idx, j], self.arr[self.idx, j + 1]], axis=1) - mag[:, None, None]
        iv = iv.reshape(-1, 2)
        iv = iv[~np.isnan(iv[:, 0])]
        return iv[np.argsort(iv[:, 0], kind="stable")]

    def stable(self, num, den) -> bool:
        """Nominal closed loop stable; with a decay-rate intent, every decay plant (the nominal
        and the box corners) has its closed-loop poles in Re s < -sigma."""
        if not self.has_tf:
            return True
        sigma = max(self.sigma, 1e-9)
        chars = []
        for n_p, d_p in self.decay_plants:
            dd = np.convolve(den, d_p)
            nn = np.convolve(num, n_p)
            dd[len(dd) - len(nn):] += nn
            chars.append(dd)
        if len({len(c) for c in chars}) != 1:
            return all(np.max(np.real(np.roots(c))) < -sigma for c in chars)
        c = np.array(chars)
        c = c[:, 1:] / c[:, :1]
        n = c.shape[1]
        comp = np.zeros((len(chars), n, n))
        comp[:, 0, :] = -c
        comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
        return bool(np.max(np.real(np.linalg.eigvals(comp))) < -sigma)

    def evaluate(self, x: np.ndarray) -> tuple[float, float | None]:
        """(objective, gain_db or None)."""
        self.n_evals += 1
        x = np.clip(x, self.lo, self.hi)
        num, den = shape_polys(self.st, decode(self.st, x))
        iv = self.forbidden_k(num, den)
        if len(iv) == 0:
            return self._score(num, den, -60.0)
        reach = np.maximum.accumulate(iv[:, 1])
        # admissible gaps: (reach[i], lo[i+1]) where the next interval starts beyond the reach
        starts = np.r_[reach[:-1][iv[1:, 0] > reach[:-1]], reach[-1]]
        ends = np.r_[iv[1:, 0][iv[1:, 0] > reach[:-1]], np.inf]
        if iv[0, 0] > -np.inf:
            starts = np.r_[-np.inf, starts]
            ends = np.r_[iv[0, 0], ends]
        m = self.margin_db
        for lo, hi in zip(starts, ends, strict=True):
            if not np.isfinite(lo) or hi - lo <= 1e-3:
                continue  # no lower edge: k -> 0 is never a useful controller here
            k_db = 0.5 * (lo + hi) if hi - lo <= 2 * m else lo + m
            if self.stable(num * 10 ** (k_db / 20), den):
                return self._score(num, den, k_db)
        # infeasible: least total violation over candidate gains (a subsample of interval edges)
        edges = np.unique(np.clip(iv[np.isfinite(iv)], -400, 400))
        cand = edges[np.linspace(0, len(edges) - 1, min(64, len(edges))).astype(int)]
        lo_c = np.clip(iv[:, 0], -400, 400)
        hi_c = np.clip(iv[:, 1], -400, 400)
        depth = np.minimum(cand[:, None] - lo_c[None, :], hi_c[None, :] - cand[:, None])
        total = np.sum(np.clip(depth, 0, None), axis=1)
        return 1e3 + float(total.min()), None

    def _score(self, num, den, k_db):
        cost, _ = self.cost(num * 10 ** (k_db / 20), den)
        return cost, k_db


def _factor_response(st: Structure, X: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Shape responses (k = 1) of a batch of shape vectors X (B, d) at points s (n,) -> (B, n)."""
    out = np.ones((X.shape[0], len(s)), dtype=complex)
    i = 0
    for _ in range(st.n_real_zeros):
        out *= s[None, :] / 10 ** X[:, i:i + 1] + 1
        i += 1
    for _ in range(st.n_complex_zeros):
        wn, z = 10 ** X[:, i:i + 1], X[:, i + 1:i + 2]
        out *= (s[None, :] / wn) ** 2 + 2 * z * s[None, :] / wn + 1
        i += 2
    for _ in range(st.n_real_poles):
        out /= s[None, :] / 10 ** X[:, i:i + 1] + 1
        i += 1
    for _ in range(st.n_complex_poles):
        wn, z = 10 ** X[:, i:i + 1], X[:, i + 1:i + 2]
        out /= (s[None, :] / wn) ** 2 + 2 * z * s[None, :] / wn + 1
        i += 2
    return out / s[None, :] ** st.n_integrators


def _batch_polys(st: Structure, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Numerators and denominators (B, m) of a batch of shapes (k = 1)."""
    B = X.shape[0]

    def mul(p, q):
        out = np.zeros((B, p.shape[1] + q.shape[1] - 1))
        for j in range(q.shape[1]):
            out[:, j:j + p.shape[1]] += p * q[:, j:j + 1]
        return out

    num = np.ones((B, 1))
    den = np.ones((B, 1))
    i = 0
    for _ in range(st.n_real_zeros):
        num = mul(num, np.stack([10.0 ** -X[:, i], np.ones(B)], axis=1))
        i += 1
    for _ in range(st.n_complex_zeros):
        wn, z = 10 ** X[:, i], X[:, i + 1]
        num = mul(num, np.stack([1 / wn**2, 2 * z / wn, np.ones(B)], axis=1))
        i += 2
    for _ in range(st.n_real_poles):
        den = mul(den, np.stack([10.0 ** -X[:, i], np.ones(B)], axis=1))
        i += 1
    for _ in range(st.n_complex_poles):
        wn, z = 10 ** X[:, i], X[:, i + 1]
        den = mul(den, np.stack([1 / wn**2, 2 * z / wn, np.ones(B)], axis=1))
        i += 2
    den = np.concatenate([den, np.zeros((B, st.n_integrators))], axis=1)
    return num, den


def evaluate_batch(prob: _Problem, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :meth:`_Problem.evaluate` over a batch X (B, d): (objective, gain_db or nan).

    Candidates whose lowest admissible gain fails the stability test are re-evaluated one by one
    (they may have a stable gain in a higher gap)."""
    X = np.clip(np.atleast_2d(X), prob.lo, prob.hi)
    B = X.shape[0]
    prob.n_evals += B
    phase, mag = _nominal_nichols(prob, X)
    j = np.clip(np.floor((phase - prob.ph0) / prob.dph).astype(int), 0, prob.arr.shape[1] - 2)
    idx = np.broadcast_to(prob.idx[None, :], j.shape)
    iv = np.concatenate([prob.arr[idx, j], prob.arr[idx, j + 1]], axis=2) - mag[:, :, None, None]
    lo, hi, reach, nxt, gap = _gain_gaps(iv.reshape(B, -1, 2))
    first = np.argmax(gap, axis=1)
    has = gap[np.arange(B), first]
    g_lo = reach[np.arange(B), first]
    g_hi = nxt[np.arange(B), first]
    m = prob.margin_db
    k_db = np.where(g_hi - g_lo <= 2 * m, 0.5 * (g_lo + g_hi), g_lo + m)
    f = np.full(B, np.nan)
    k_out = np.full(B, np.nan)
    ok = np.nonzero(has)[0]
    if len(ok):
        num, den = _batch_polys(prob.st, X[ok])
        num = num * 10 ** (k_db[ok, None] / 20)
        stable = _batch_stable(prob, num, den)
        # cost of the stable ones, vectorised: G_d(e^{j theta}) = G(j nu) (Tustin)
        gnu = _factor_response(prob.st, X[ok], 1j * prob.cost.nu) * 10 ** (k_db[ok, None] / 20)
        h = gnu / (1.0 + gnu * prob.cost.p_d[None, :])
        cost = np.sqrt(np.mean(np.abs(h) ** 2, axis=1))
        f[ok[stable]] = cost[stable]
        k_out[ok[stable]] = k_db[ok[stable]]
    redo = np.nonzero(np.isnan(f) & has)[0]
    for i in redo:   # a higher gap may hold a stable gain: the sequential path tries them all
        prob.n_evals -= 1
        fi, ki = prob.evaluate(X[i])
        f[i], k_out[i] = fi, np.nan if ki is None else ki
    bad = np.nonzero(~has)[0]
    if len(bad):
        # infeasible: least total violation over candidate gains (quantiles of the interval edges)
        lo_b, hi_b = lo[bad], hi[bad]
        fin = np.isfinite(lo_b)
        lo_c = np.where(fin, np.clip(lo_b, -400, 400), np.nan)
        hi_c = np.where(fin, np.clip(hi_b, -400, 400), np.nan)
        cand = np.nanquantile(np.concatenate([lo_c, hi_c], axis=1), np.linspace(0, 1, 64), axis=1).T
        depth = np.minimum(cand[:, :, None] - lo_c[:, None, :], hi_c[:, None, :] - cand[:, :, None])
        total = np.nansum(np.clip(depth, 0, None), axis=2)
        f[bad] = 1e3 + total.min(axis=1)
    return f, k_out


def _mul_fixed(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Batch of polynomials p (B, m) times one polynomial q (k,) -> (B, m + k - 1)."""
    out = np.zeros((p.shape[0], p.shape[1] + len(q) - 1))
    for j, qj in enumerate(q):
        out[:, j:j + p.shape[1]] += p * qj
    return out


def _batch_stable(prob: _Problem, num: np.ndarray, den: np.ndarray) -> np.ndarray:
    if not prob.has_tf:
        return np.ones(num.shape[0], dtype=bool)
    sigma = max(prob.sigma, 1e-9)
    ok = np.ones(num.shape[0], dtype=bool)
    for n_p, d_p in prob.decay_plants:
        dd = _mul_fixed(den, d_p)
        nn = _mul_fixed(num, n_p)
        dd[:, dd.shape[1] - nn.shape[1]:] += nn
        c = dd[:, 1:] / dd[:, :1]
        n = c.shape[1]
        comp = np.zeros((len(dd), n, n))
        comp[:, 0, :] = -c
        comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
        ok &= np.max(np.real(np.linalg.eigvals(comp)), axis=1) < -sigma
    return ok


def _es_search(prob: _Problem, seed: int, n_init: int, n_starts: int, n_iter: int, batch: int,
               x_warm=None) -> tuple[np.ndarray, float]:
    """Sobol sample, then a batched (1, lambda) evolution strategy with step-size adaptation from
    each of the best ``n_starts`` distinct points; every batch is evaluated vectorised."""
    d = len(prob.lo)
    span = prob.hi - prob.lo
    xs = prob.lo + span * qmc.Sobol(d, scramble=True, seed=seed).random(n_init)
    if x_warm is not None:
        xs = np.vstack([x_warm, xs])
    f, _ = evaluate_batch(prob, xs)
    order = np.argsort(f)
    starts = []
    for i in order:
        if all(np.max(np.abs(xs[i] - xs[j]) / span) > 0.1 for j in starts):
            starts.append(i)
        if len(starts) >= n_starts:
            break
    rng = np.random.default_rng(seed)
    best_x, best_f = xs[order[0]].copy(), float(f[order[0]])
    for i in starts:
        x, fx, step = xs[i].copy(), float(f[i]), 0.1
        for _ in range(n_iter):
            cand = np.clip(x + step * span * rng.standard_normal((batch, d)), prob.lo, prob.hi)
            fc, _ = evaluate_batch(prob, cand)
            k = int(np.argmin(fc))
            if fc[k] < fx:
                x, fx = cand[k], float(fc[k])
                step = min(step * 1.5, 0.5)
            else:
                step *= 0.6
            if step < 1e-4:
                break
        if fx < best_f:
            best_x, best_f = x, fx
    return best_x, best_f


#: Settings of ``method="fast"`` (override any of them with ``fast_options``): ``n_init`` Sobol
#: points, ``n_starts`` side-by-side (1, ``batch``) evolution strategies for ``n_iter``
#: generations (step multiplied by 1.5 on success, by ``shrink`` otherwise; after ``prune_after``
#: generations a start worse than ``prune_ratio`` times the best is dropped), the cost on an
#: ``n_theta``-point Tustin grid, up to ``max_gaps`` admissible gain gaps tried per shape, then
#: Nelder-Mead on the exact objective (``nm_maxfev`` evaluations) from the best ``n_polish``.
FAST_DEFAULTS = {"n_init": 2048, "n_starts": 24, "batch": 6, "n_iter": 80, "shrink": 0.8,
                 "prune_after": 30, "prune_ratio": 1.3, "n_theta": 128, "max_gaps": 12,
                 "nm_maxfev": 300, "n_polish": 1}


def _pair_table(arr: np.ndarray) -> np.ndarray:
    """The bound intervals of phase cells j and j + 1 together (what the gain test reads at cell
    j), without the slots that are empty in every cell: (n_omega, n_phase - 1, K, 2)."""
    used = np.nonzero(np.any(~np.isnan(arr[..., 0]), axis=(0, 1)))[0]
    if not len(used):
        used = np.array([0])
    return np.concatenate([arr[:, :-1, used], arr[:, 1:, used]], axis=2)


def _evaluate_batch_fast(prob: _Problem, X: np.ndarray, tab: np.ndarray, nu: np.ndarray, p_d: np.ndarray,
                         max_gaps: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Fully vectorised :meth:`_Problem.evaluate` over X (B, d), reading the compact interval
    table ``tab`` (:func:`_pair_table`; the same forbidden gains) and taking the cost on the
    Tustin grid ``nu`` (nominal discrete response ``p_d``). The admissible gain gaps are tried in
    increasing order for the whole batch at once (up to ``max_gaps``; candidates with no stable
    gain among them score as infeasible). Infeasible candidates score 1e3 plus the least total
    violation over 16 of their (sorted) lower interval edges. Returns (objective, gain_db or nan)."""
    X = np.clip(np.atleast_2d(X), prob.lo, prob.hi)
    B = X.shape[0]
    prob.n_evals += B
    phase, mag = _nominal_nichols(prob, X)
    j = np.clip(np.floor((phase - prob.ph0) / prob.dph).astype(int), 0, tab.shape[1] - 1)
    iv = (tab[prob.idx[None, :], j] - mag[:, :, None, None]).reshape(B, -1, 2)
    lo, hi, reach, nxt, gap = _gain_gaps(iv)
    rank = np.cumsum(gap, axis=1) - 1
    m = prob.margin_db
    k_out = np.full(B, np.nan)
    todo = np.nonzero(gap.any(axis=1))[0]
    num_all, den_all = _batch_polys(prob.st, X)
    # the lowest gap of every candidate first, then all the other gaps (up to max_gaps) of those
    # still without a stable gain in one call, keeping the first stable one of each
    for first in (True, False):
        sel = gap[todo] & ((rank[todo] == 0) if first else ((rank[todo] >= 1) & (rank[todo] < max_gaps)))
        row, pos = np.nonzero(sel)
        if not len(row):
            break
        cand = todo[row]
        g_lo, g_hi = reach[cand, pos], nxt[cand, pos]
        k_db = np.where(g_hi - g_lo <= 2 * m, 0.5 * (g_lo + g_hi), g_lo + m)
        stable = _batch_stable(prob, num_all[cand] * 10 ** (k_db[:, None] / 20), den_all[cand])
        hit, at = np.unique(cand[stable], return_index=True)   # row-major: the lowest stable gap
        k_out[hit] = k_db[stable][at]
        todo = todo[~np.isin(todo, hit)]
    f = np.full(B, np.nan)
    ok = np.nonzero(np.isfinite(k_out))[0]
    if len(ok):
        g = _factor_response(prob.st, X[ok], 1j * nu) * 10 ** (k_out[ok, None] / 20)
        f[ok] = np.sqrt(np.mean(np.abs(g / (1.0 + g * p_d[None, :])) ** 2, axis=1))
    bad = np.nonzero(np.isnan(f))[0]
    if len(bad):
        lo_b = np.clip(lo[bad], -400, 400)   # +inf (empty slots) -> 400, sorted last
        hi_b = np.clip(hi[bad], -400, 400)
        n_fin = np.maximum(np.sum(np.isfinite(lo[bad]), axis=1), 1)
        pick = (np.linspace(0, 1, 16)[None, :] * (n_fin[:, None] - 1)).astype(int)
        cand = np.take_along_axis(lo_b, pick, axis=1)
        depth = np.minimum(cand[:, :, None] - lo_b[:, None, :], hi_b[:, None, :] - cand[:, :, None])
        f[bad] = 1e3 + np.sum(np.clip(depth, 0, None), axis=2).min(axis=1)
    return f, k_out


def _fast_search(prob: _Problem, seed: int, options: dict, coarse: FeedbackCost,
                 x_warm=None) -> tuple[np.ndarray, float]:
    """``method="fast"`` (settings: :data:`FAST_DEFAULTS`): a scrambled Sobol sample, then
    ``n_starts`` (1, ``batch``) evolution strategies run side by side from the best distinct
    points, all of them evaluated in one vectorised call per generation (:func:`_evaluate_batch_fast`,
    the gain solved exactly per shape as in :meth:`_Problem.evaluate`, the cost on the coarse
    Tustin grid of ``coarse``), then Nelder-Mead on the exact objective from the best. Returns
    (shape vector, objective); the caller re-evaluates the shape exactly."""
    o = {**FAST_DEFAULTS, **options}
    nu, p_d = coarse.nu, coarse.p_d
    tab = _pair_table(prob.arr)
    d = len(prob.lo)
    span = prob.hi - prob.lo
    xs = prob.lo + span * qmc.Sobol(d, scramble=True, seed=seed).random(o["n_init"])
    if x_warm is not None:
        xs = np.vstack([x_warm, xs])
    f, _ = _evaluate_batch_fast(prob, xs, tab, nu, p_d, o["max_gaps"])
    starts: list[int] = []
    for i in np.argsort(f):
        if all(np.max(np.abs(xs[i] - xs[j]) / span) > 0.1 for j in starts):
            starts.append(int(i))
        if len(starts) >= o["n_starts"]:
            break
    rng = np.random.default_rng(seed)
    x, fx = xs[starts].copy(), f[starts].copy()
    step = np.full(len(starts), 0.1)
    active = np.ones(len(starts), dtype=bool)
    lam = o["batch"]
    for it in range(o["n_iter"]):
        a = np.nonzero(active)[0]
        if not len(a):
            break
        cand = np.clip(x[a, None, :] + step[a, None, None] * span * rng.standard_normal((len(a), lam, d)),
                       prob.lo, prob.hi)
        fc, _ = _evaluate_batch_fast(prob, cand.reshape(-1, d), tab, nu, p_d, o["max_gaps"])
        fc = fc.reshape(len(a), lam)
        k = np.argmin(fc, axis=1)
        fb = fc[np.arange(len(a)), k]
        imp = fb < fx[a]
        x[a[imp]] = cand[np.nonzero(imp)[0], k[imp]]
        fx[a[imp]] = fb[imp]
        step[a] = np.where(imp, np.minimum(step[a] * 1.5, 0.5), step[a] * o["shrink"])
        active &= step >= 1e-4
        if it >= o["prune_after"]:
            active &= fx <= o["prune_ratio"] * fx.min()
    if not o["nm_maxfev"]:
        i = int(np.argmin(fx))
        return x[i], float(fx[i])
    best_x, best_f = None, np.inf
    for i in np.argsort(fx)[:o["n_polish"]]:
        xi, fi = _nelder_mead(prob, x[i], o["nm_maxfev"])
        if fi < best_f:
            best_x, best_f = xi, fi
    return best_x, best_f


def _nelder_mead(prob: _Problem, x0: np.ndarray, maxfev: int) -> tuple[np.ndarray, float]:
    span = prob.hi - prob.lo
    res = optimize.minimize(lambda x: prob.evaluate(x)[0], x0, method="Nelder-Mead",
                            options={"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-9,
                                     "initial_simplex": np.vstack([x0] + [x0 + 0.08 * span * e for e in np.eye(len(x0))])})
    return np.clip(res.x, prob.lo, prob.hi), float(res.fun)


def _search(prob: _Problem, seed: int, n_init: int, n_starts: int, maxfev: int, x_warm=None, n_restarts: int = 2) -> tuple[np.ndarray, float]:
    d = len(prob.lo)
    sob = qmc.Sobol(d, scramble=True, seed=seed)
    xs = prob.lo + (prob.hi - prob.lo) * sob.random(n_init)
    if x_warm is not None:
        xs = np.vstack([x_warm, xs])
    f = np.array([prob.evaluate(x)[0] for x in xs])
    order = np.argsort(f)
    starts = []
    for i in order:
        if all(np.max(np.abs(xs[i] - xs[j]) / (prob.hi - prob.lo)) > 0.1 for j in starts):
            starts.append(i)
        if len(starts) >= n_starts:
            break
    best_x, best_f = xs[order[0]], f[order[0]]
    for i in starts:
        x, fx = _nelder_mead(prob, xs[i], maxfev)
        for _ in range(n_restarts):   # restart from the result with a fresh simplex
            x2, f2 = _nelder_mead(prob, x, maxfev // 2)
            if f2 >= fx - 1e-12 * abs(fx):
                break
            x, fx = x2, f2
        if fx < best_f:
            best_x, best_f = x, fx
    return best_x, best_f


def loopshape(bounds: Bounds, family, spec, *, structure: str | Structure = "paper", seed: int = 0,
              margin_db: float = 0.3, n_init: int = 1024, n_starts: int = 6, maxfev: int = 1500,
              n_extra_omega: int = 24, max_rounds: int = 4, method: str = "sobol_nm",
              es_iterations: int = 120, es_batch: int = 48,
              de_options: dict | None = None, verify: bool = True,
              min_decay_rate_1_s: float | None = None, fast_options: dict | None = None) -> LoopshapeResult:
    """Find the least-cost controller of ``structure`` meeting every bound; verify it with
    :func:`check` (prefilter-free form of tracking) and repeat with added frequencies if needed.

    ``bounds``: the design bounds (from :func:`workbench.design.bounds`); ``n_extra_omega``
    log-spaced frequencies between the design frequencies get robust-stability and the other
    single-plant bounds as well (tracking only at the design frequencies, plus at any frequency
    where the check failed). ``method="de"`` runs ``scipy.optimize.differential_evolution`` on the
    same structure and cost, with the gain as one more variable (for comparison; ``de_options``
    go to scipy, plus ``target_cost`` and ``time_budget_s`` to stop early, and the per-generation
    best is returned in ``extra["de_trace"]`` as (s, objective, evaluations)); ``method="es"``
    replaces Nelder-Mead by a batched (vectorised) evolution strategy (faster, a little costlier);
    ``method="fast"`` screens and refines many shapes at once, fully vectorised over the bound
    tables with the cost on a coarse grid, then polishes the best with Nelder-Mead on the exact
    objective (settings :data:`FAST_DEFAULTS`, overridden by ``fast_options``).
    ``min_decay_rate_1_s``: the closed-loop poles of the nominal plant and of the corners of the
    box must have Re s < -this (a settling-time intent the frequency-domain bounds do not capture).
    Default ``None``: ``DECAY_PER_SETTLING / tracking.settling_time_s`` when the spec states a
    settling time (4.95 / 1.5 s = 3.3 1/s for the paper: the smallest value found for which the
    prefilter then meets the step envelope, 1.5 s settling and 10 % overshoot over the box), else 0.
    Pass 0.0 for the pure frequency-domain QFT design.
    Raises :class:`DesignError` when no feasible controller is found.
    """
    st = get_structure(structure)
    if min_decay_rate_1_s is None:
        ts = spec.tracking.settling_time_s if spec.tracking is not None else None
        min_decay_rate_1_s = DECAY_PER_SETTLING / ts if ts else 0.0
    if not (min_decay_rate_1_s >= 0 and math.isfinite(min_decay_rate_1_s)):
        raise SpecError("min_decay_rate_1_s", min_decay_rate_1_s, "a decay rate >= 0 in 1/s")
    if method not in ("es", "sobol_nm", "de", "fast"):
        raise SpecError("method", method, "one of es, sobol_nm, de, fast")
    fast_options = dict(fast_options or {})
    for key, val in fast_options.items():
        if key not in FAST_DEFAULTS:
            raise SpecError(f"fast_options.{key}", val, f"one of {', '.join(FAST_DEFAULTS)}")
        if key in ("prune_ratio", "shrink"):
            if not (isinstance(val, (int, float)) and (0 < val < 1 if key == "shrink" else val >= 1.0)):
                raise SpecError(f"fast_options.{key}", val, "a number >= 1")
        elif not (isinstance(val, int) and val >= (0 if key in ("prune_after", "nm_maxfev") else 1)):
            raise SpecError(f"fast_options.{key}", val, "a positive integer")
    t0 = time.perf_counter()
    quad = tuple(s for s in spec.spec_names if s != "tracking")
    bnd = bounds
    if n_extra_omega and quad:
        w = np.asarray(bounds.omegas_rad_s)
        extra = np.geomspace(w.min(), w.max(), n_extra_omega + 2)[1:-1]
        extra = extra[np.min(np.abs(np.log(extra[:, None] / w[None, :])), axis=1) > 0.05]
        if len(extra):
            tpl = compute_templates(family, extra, n_edge=80, n_interior=50, max_refine=0)
            bnd = merge_bounds(bnd, compute_bounds(tpl, spec, specs=quad, phase_step_deg=float(bounds.phases_deg[1] - bounds.phases_deg[0])))
    x_best = None
    de_trace: list = []
    search_s = 0.0
    n_evals = 0
    report = None
    rounds = 0
    for rounds in range(1, max_rounds + 1):
        prob = _Problem(bnd, family, spec, st, margin_db, min_decay_rate_1_s)
        if method == "es":
            t_s = time.perf_counter()
            x_best, f_best = _es_search(prob, seed, n_init, n_starts, es_iterations, es_batch, x_best)
            search_s += time.perf_counter() - t_s
            f_best, k_db = prob.evaluate(x_best)
        elif method == "fast":
            t_s = time.perf_counter()
            coarse = FeedbackCost(family, spec.ts_s, n_theta={**FAST_DEFAULTS, **fast_options}["n_theta"])
            x_best, f_best = _fast_search(prob, seed, fast_options, coarse, x_best)
            f_best, k_db = prob.evaluate(x_best)
            search_s += time.perf_counter() - t_s
        elif method == "de":
            t_s = time.perf_counter()
            x_best, f_best, k_db, trace = _de(prob, seed, de_options or {})
            search_s += time.perf_counter() - t_s
            de_trace = de_trace + [(t + search_s - trace[-1][0], f, n) for t, f, n in trace]
        else:
            t_s = time.perf_counter()
            x_best, f_best = _search(prob, seed, n_init, n_starts, maxfev, x_best)
            search_s += time.perf_counter() - t_s
            f_best, k_db = prob.evaluate(x_best)
        n_evals += prob.n_evals
        if k_db is None:
            raise DesignError(f"no {st.name} controller meets the bounds (least violation "
                              f"{f_best - 1e3:.3g} dB)", reason="no_feasible_controller")
        sp = decode(st, x_best)
        G = controller_tf(st, 10 ** (k_db / 20), sp)
        if not verify:
            break
        report = check(family, G, None, spec)
        if report.passed:
            break
        bad = sorted({r.omega_rad_s for r in report.failed() if r.omega_rad_s is not None})
        log.info("loopshape round %d: check failed at %s rad/s; adding bounds", rounds, bad)
        if not bad or rounds == max_rounds:
            break
        tpl = compute_templates(family, bad, n_edge=120, n_interior=50, max_refine=0)
        bnd = merge_bounds(bnd, compute_bounds(tpl, spec, phase_step_deg=float(bounds.phases_deg[1] - bounds.phases_deg[0])))
        margin_db += 0.2
    num, den = tf_coeffs(G)
    cost, hf = FeedbackCost(family, spec.ts_s)(num, den)
    return LoopshapeResult(G=G, structure=st.name, gain=float(10 ** (k_db / 20)), shape=sp, cost=cost, hf_gain=hf,
                           check=report, bounds_omegas_rad_s=tuple(float(v) for v in bnd.omegas_rad_s),
                           n_evals=n_evals, elapsed_s=time.perf_counter() - t0, rounds=rounds, method=method,
                           extra={"search_s": search_s, "min_decay_rate_1_s": min_decay_rate_1_s,
                                  **({"de_trace": de_trace} if method == "de" else {})})


def _de(prob: _Problem, seed: int, options: dict):
    """Differential evolution over (shape, log gain) with the same bounds test and cost.

    ``options`` go to ``scipy.optimize.differential_evolution`` (scipy's defaults otherwise:
    popsize 15, maxiter 1000, tol 0.01, polish), except ``target_cost`` (stop at the first
    generation whose best cost is <= it) and ``time_budget_s`` (stop at the first generation
    after that much time). Returns (x, objective, gain_db or None, trace) with ``trace`` a list of
    (seconds since the start, best objective, evaluations so far) per generation."""
    k_lo, k_hi = -120.0, 60.0

    def obj(z):
        prob.n_evals += 1
        x, k_db = z[:-1], z[-1]
        num, den = shape_polys(prob.st, decode(prob.st, x))
        num = num * 10 ** (k_db / 20)
        s = 1j * prob.w
        loop = np.polyval(num, s) / np.polyval(den, s) * prob.p0
        depth = prob.b.violation_db(loop)
        viol = np.sum(np.clip(depth + prob.margin_db, 0, None))
        if viol > 0:
            return 1e3 + viol
        if not prob.stable(num, den):
            return 1e3 + 50.0
        return prob.cost(num, den)[0]

    bnds = list(zip(np.r_[prob.lo, k_lo], np.r_[prob.hi, k_hi], strict=True))
    opts = {"seed": seed}
    opts.update(options)
    target = opts.pop("target_cost", None)
    budget = opts.pop("time_budget_s", None)
    user_cb = opts.pop("callback", None)
    trace: list[tuple[float, float, int]] = []
    t0 = time.perf_counter()

    def callback(intermediate_result):
        t = time.perf_counter() - t0
        trace.append((t, float(intermediate_result.fun), prob.n_evals))
        if user_cb is not None and user_cb(intermediate_result):
            return True
        return bool((target is not None and intermediate_result.fun <= target)
                    or (budget is not None and t >= budget))

    res = optimize.differential_evolution(obj, bnds, callback=callback, **opts)
    trace.append((time.perf_counter() - t0, float(res.fun), prob.n_evals))
    z = res.x
    if res.fun >= 1e3:
        return z[:-1], float(res.fun), None, trace
    return z[:-1], float(res.fun), float(z[-1]), trace
