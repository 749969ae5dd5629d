"""The objective of the automatic loop shaping: one batched evaluator of controller shapes.

For fixed zeros and poles (the *shape*, :mod:`workbench.design.loopshape_structure`) the phase
of the nominal loop L0 = G P0 at each bound frequency does not depend on the gain k, so the
admissible gains are exactly the complement of the bound intervals shifted by the shape's
magnitude: the union over frequencies is sorted, and the lowest admissible gap whose gain (its
lower edge plus ``margin_db``, or its middle if narrower than twice that) gives a stable nominal
closed loop (and, with a decay-rate intent, the box corners too) is taken -- the cost grows
with k. The objective is then :func:`cost_objective` of the cost of feedback
(:class:`FeedbackCost`) of that controller: the cost itself up to ``COST_KNEE`` (400 duty per N),
bent below 2 ``COST_KNEE`` above.

A shape with no such gain is infeasible and scores ``INFEASIBLE`` (1e3) plus its least total
violation (dB summed over the forbidden intervals) over up to 64 candidate gains: evenly picked
among the distinct edges of its intervals, clipped to +-400 dB. Both parts are scale-free: the
violation is in dB relative to the bounds, and every feasible objective is below 800 < 1e3
whatever the cost, so the ranking is feasibility first, then cost, for a plant of any gain (a
plant of gain 1 N per duty needs costs of 1e2 to 1e4 duty per N; the paper's, of about 1e4 N per
duty, below 1).

:func:`evaluate` takes a batch of shapes (B, d); a single shape is a batch of one, and a row
gives the same objective to the last bit in any batch (the coefficients are built row by row
and every vectorised step is elementwise).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from workbench.design._bounds import Bounds
from workbench.design._check import tf_coeffs
from workbench.design.family import PlantFamily, is_parametric
from workbench.design.loopshape_structure import ControllerStructure, batch_shape_polys, shape_box

#: Objective offset of an infeasible shape (plus its least violation in dB): above the objective
#: of every feasible shape, whatever its cost (see :func:`cost_objective`).
INFEASIBLE = 1e3
#: Cost of feedback (duty per N) up to which the objective of a feasible shape is its cost; above
#: it the objective bends below 2 ``COST_KNEE`` < ``INFEASIBLE`` (:func:`cost_objective`).
COST_KNEE = 400.0
#: Gain (dB) taken when no bound forbids any loop gain at all.
_FREE_GAIN_DB = -60.0


def cost_objective(cost: np.ndarray) -> np.ndarray:
    """The objective of feasible shapes of cost of feedback ``cost`` (duty per N): the cost itself
    up to ``COST_KNEE`` = c0, 2 c0 - c0^2 / cost above -- increasing, continuous with its slope
    at c0, and below 2 c0 < ``INFEASIBLE`` for every cost. Above c0 a step of the objective is a
    relative step of the cost times c0 / cost (1e-9 of the objective, the searches' tolerance,
    resolves 1e-13 of a cost of 1e4 duty per N, 4e-9 of one of 1e6)."""
    c = np.asarray(cost, dtype=float)
    return np.where(c <= COST_KNEE, c, 2 * COST_KNEE - COST_KNEE ** 2 / np.maximum(c, COST_KNEE))


def objective_cost(objective: np.ndarray) -> np.ndarray:
    """The inverse of :func:`cost_objective` on feasible objectives (< 2 ``COST_KNEE``); an
    infeasible objective (>= ``INFEASIBLE``) is returned unchanged."""
    f = np.asarray(objective, dtype=float)
    bent = (f > COST_KNEE) & (f < INFEASIBLE)
    return np.where(bent, COST_KNEE ** 2 / np.maximum(2 * COST_KNEE - np.where(bent, f, 0.0), 1e-300), f)


def horner(coeffs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Row-wise ``np.polyval``: polynomials (B, m), highest power first, at points s (n,) -> (B, n)."""
    y = np.zeros((coeffs.shape[0], len(s)), dtype=complex)
    for i in range(coeffs.shape[1]):
        y = y * s + coeffs[:, i:i + 1]
    return y


class FeedbackCost:
    """Cost of feedback of a controller on the nominal loop, discretised at ``ts_s``.

    The RMS gain from white sensor noise to duty of the controller discretised by Tustin on the
    ZOH-discretised nominal plant, sqrt(mean over theta in (0, pi) of |G_d S_d|^2) on ``n_theta``
    midpoints (duty per N); ``hf_gain`` = |G_d(z = -1)| (duty per N)."""

    def __init__(self, family: PlantFamily, ts_s: float, n_theta: int = 512) -> None:
        import control

        self.ts_s = ts_s
        theta = (np.arange(n_theta) + 0.5) * math.pi / n_theta
        self.nu = (2.0 / ts_s) * np.tan(theta / 2)  # Tustin: G_d(e^{j theta}) = G(j nu)
        z = np.exp(1j * theta)
        if family.has_tf:
            pd_ = control.sample_system(family.nominal_tf(), ts_s, method="zoh")
            num, den = tf_coeffs(pd_)
            self.p_d = np.polyval(num, z) / np.polyval(den, z)
        else:  # measured responses: the continuous response, clipped to the measured grid
            lo, hi = family.response_range_rad_s()
            self.p_d = family.nominal_response(np.clip(theta / ts_s, lo, hi))

    def batch(self, num: np.ndarray, den: np.ndarray) -> np.ndarray:
        """Costs (B,) of controllers num (B, m) / den (B, n), duty per N."""
        g = horner(num, 1j * self.nu) / horner(den, 1j * self.nu)
        h = g / (1.0 + g * self.p_d)
        return np.sqrt(np.mean(np.abs(h) ** 2, axis=1))

    def __call__(self, num: np.ndarray, den: np.ndarray) -> tuple[float, float]:
        """(cost, hf_gain) of one controller num / den (1-D coefficient arrays)."""
        num, den = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
        hf = abs(num[0] / den[0]) if len(num) == len(den) else 0.0
        return float(self.batch(num[None, :], den[None, :])[0]), float(hf)


class LoopProblem:
    """What the search evaluates, precomputed once per bound set: the bound table read at the
    nominal loop's phase, the shape box, the decay plants and the exact cost of feedback."""

    def __init__(self, bnd: Bounds, family: PlantFamily, ts_s: float, structure: ControllerStructure,
                 margin_db: float, min_decay_rate_1_s: float = 0.0) -> None:
        self.b = bnd
        self.family = family
        self.sigma = float(min_decay_rate_1_s)
        self.st = structure
        self.margin_db = margin_db
        self.w = np.asarray(bnd.omegas_rad_s)
        self.p0 = np.asarray(bnd.nominal_response)
        self.cost = FeedbackCost(family, ts_s)
        self.has_tf = family.has_tf
        self.decay_plants: list[tuple[np.ndarray, np.ndarray]] = []
        if family.has_tf:
            n0, d0 = family.polys({k: np.array([v]) for k, v in family.nominal_params.items()})
            self.decay_plants = [(np.trim_zeros(n0[0], "f"), np.trim_zeros(d0[0], "f"))]
            if self.sigma > 0 and is_parametric(family):
                nc, dc = family.polys(family.corners())
                self.decay_plants += [(np.trim_zeros(a, "f"), np.trim_zeros(b, "f"))
                                      for a, b in zip(nc, dc, strict=True)]
        # the decay plants as arrays for the compiled test: numerators left-padded with zeros
        # to one length; denominators only when all have one length (else the roots path)
        lp = max((len(n_p) for n_p, _ in self.decay_plants), default=1)
        self.decay_num = np.array([np.r_[np.zeros(lp - len(n_p)), n_p] for n_p, _ in self.decay_plants]
                                  ).reshape(-1, lp)
        d_lens = {len(d_p) for _, d_p in self.decay_plants}
        self.decay_den = (np.array([d_p for _, d_p in self.decay_plants]) if len(d_lens) == 1
                          else np.zeros((0, 1)))
        self.lo, self.hi = shape_box(structure, float(self.w.min()), float(self.w.max()))
        self.n_evals = 0
        ph = bnd.phases_deg
        self.ph0, self.dph = ph[0], ph[1] - ph[0]
        self.arr = bnd.intervals["combined"]
        self.idx = np.arange(len(self.w))
        self.table = pair_table(self.arr)


def pair_table(arr: np.ndarray) -> np.ndarray:
    """The bound intervals of phase cells j and j + 1 together (what the gain test reads at cell
    j), without the slots that are empty in every cell: (n_omega, n_phase - 1, K', 2)."""
    used = np.nonzero(np.any(~np.isnan(arr[..., 0]), axis=(0, 1)))[0]
    if not len(used):
        used = np.array([0])
    return np.concatenate([arr[:, :-1, used], arr[:, 1:, used]], axis=2)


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


def stable(prob: LoopProblem, num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """Closed loops of controllers num (B, m) / den (B, n) with every decay plant (the nominal,
    and the box corners with a decay-rate intent) have their poles in Re s < -sigma: mask (B,).
    A family without transfer functions passes (nothing to test)."""
    B = num.shape[0]
    if not prob.has_tf or B == 0:
        return np.ones(B, dtype=bool)
    sigma = max(prob.sigma, 1e-9)
    if not _routh_applies(prob, num.shape[1], den.shape[1]):   # polynomials of unequal degree: roots
        return np.array([all(np.max(np.real(np.roots(np.polyadd(np.convolve(den[b], d_p),
                                                                 np.convolve(num[b], n_p))))) < -sigma
                             for n_p, d_p in prob.decay_plants) for b in range(B)], dtype=bool)
    return _stable_rows(np.ascontiguousarray(num, dtype=float), np.ascontiguousarray(den, dtype=float),
                        prob.decay_num, prob.decay_den, sigma)


def _routh_applies(prob: LoopProblem, m: int, n: int) -> bool:
    """Whether the compiled Routh test takes controllers of ``m`` numerator and ``n`` denominator
    coefficients on the problem's decay plants: every characteristic polynomial of one degree."""
    return (len(prob.decay_den) == len(prob.decay_plants)
            and m + prob.decay_num.shape[1] <= n + prob.decay_den.shape[1])


@nb.njit(cache=True)
def _stable_rows(num: np.ndarray, den: np.ndarray, plant_num: np.ndarray, plant_den: np.ndarray,
                 sigma: float) -> np.ndarray:   # pragma: no cover  (compiled)
    """For each controller row: den d_p + num n_p Hurwitz-shifted by sigma for every plant
    (rows of plant_num / plant_den, equal lengths, numerators left-padded with zeros)."""
    B = num.shape[0]
    out = np.ones(B, dtype=np.bool_)
    c = np.empty(den.shape[1] + plant_den.shape[1] - 1)
    for b in range(B):
        out[b] = _stable_row(num[b], den[b], plant_num, plant_den, sigma, c)
    return out


@nb.njit(cache=True)
def _first_stable(num: np.ndarray, den: np.ndarray, factors: np.ndarray, plant_num: np.ndarray,
                  plant_den: np.ndarray, sigma: float) -> int:   # pragma: no cover  (compiled)
    """The first g for which the controller ``num * factors[g] / den`` passes :func:`_stable_rows`'
    test, -1 if none: the rows of ``_stable_rows(num * factors[:, None], den, ...)`` in order,
    stopping at the first stable one (the same products, the same test)."""
    c = np.empty(den.shape[0] + plant_den.shape[1] - 1)
    row = np.empty(num.shape[0])
    for g in range(factors.shape[0]):
        for i in range(num.shape[0]):
            row[i] = num[i] * factors[g]
        if _stable_row(row, den, plant_num, plant_den, sigma, c):
            return g
    return -1


@nb.njit(cache=True)
def _stable_row(num: np.ndarray, den: np.ndarray, plant_num: np.ndarray, plant_den: np.ndarray, sigma: float,
                c: np.ndarray) -> bool:   # pragma: no cover  (compiled)
    """den d_p + num n_p Hurwitz-shifted by sigma for every plant (``c``: scratch of the degree + 1)."""
    m = num.shape[0]
    n = den.shape[0]
    P, lp = plant_num.shape
    ld = plant_den.shape[1]
    deg = n + ld - 2
    for p in range(P):
        c[:] = 0.0
        for i in range(n):
            for k in range(ld):
                c[i + k] += den[i] * plant_den[p, k]
        off = deg + 1 - (m + lp - 1)
        for i in range(m):
            for k in range(lp):
                c[off + i + k] += num[i] * plant_num[p, k]
        if not _hurwitz_shifted(c, sigma):
            return False
    return True


@nb.njit(cache=True)
def _hurwitz_shifted(c: np.ndarray, sigma: float) -> bool:   # pragma: no cover  (compiled)
    """Every root of the polynomial c (highest power first) in Re s < -sigma.

    Routh's criterion on q(z) = p(z - sigma) (coefficients by Horner's Taylor shift): q is
    Hurwitz exactly when every coefficient and every first-column entry of its Routh array is
    positive (a zero entry means a root on or beyond the line: not stable)."""
    n = len(c) - 1
    q = c.copy()
    for i in range(n):
        for j in range(1, n + 1 - i):
            q[j] -= sigma * q[j - 1]
    if q[0] == 0.0:
        return False
    lead = q[0]
    for j in range(n + 1):
        q[j] /= lead
        if not q[j] > 0.0:
            return False
    w = n // 2 + 1
    r0 = np.zeros(w + 1)
    r1 = np.zeros(w + 1)
    for j in range(0, n + 1, 2):
        r0[j // 2] = q[j]
    for j in range(1, n + 1, 2):
        r1[j // 2] = q[j]
    r2 = np.zeros(w + 1)
    for _ in range(n - 1):
        for j in range(w):
            r2[j] = (r1[0] * r0[j + 1] - r0[0] * r1[j + 1]) / r1[0]
        r2[w] = 0.0
        if not r2[0] > 0.0:
            return False
        r0, r1, r2 = r1, r2, r0
    return True


def _gain_factor(k_db: np.ndarray) -> np.ndarray:
    # scalar powers: numpy's vectorised power can differ from the scalar one in the last bit; on
    # Python floats (the same C pow as numpy's scalars, a third faster)
    return np.array([10 ** (k / 20) for k in k_db.tolist()])


def _least_violation(lo: np.ndarray, hi: np.ndarray, n_valid: int) -> float:
    """Least total violation (dB) over candidate gains of one shape's sorted intervals."""
    iv = np.stack([lo[:n_valid], hi[:n_valid]], axis=1)
    edges = np.unique(np.clip(iv[np.isfinite(iv)], -400, 400))
    cand = edges[np.linspace(0, len(edges) - 1, min(64, len(edges))).astype(int)]
    lo_c = np.clip(iv[:, 0], -400, 400)
    hi_c = np.clip(iv[:, 1], -400, 400)
    depth = np.minimum(cand[:, None] - lo_c[None, :], hi_c[None, :] - cand[:, None])
    return float(np.sum(np.clip(depth, 0, None), axis=1).min())


def evaluate(prob: LoopProblem, X: np.ndarray, cost: FeedbackCost | None = None,
             max_gaps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Objective and gain (dB, NaN where infeasible) of each shape in X (B, d), clipped to the box.

    ``cost``: the cost of feedback to score with (default the problem's exact one; a coarser
    grid for a quick screen); ``max_gaps``: try at most that many admissible gaps per shape
    (default all of them; a shape with no stable gain among them scores as infeasible)."""
    cost = prob.cost if cost is None else cost
    X = np.clip(np.atleast_2d(np.asarray(X, dtype=float)), prob.lo, prob.hi)
    B = X.shape[0]
    prob.n_evals += B
    num, den = batch_shape_polys(prob.st, X)
    s = 1j * prob.w
    c = horner(num, s) / horner(den, s) * prob.p0
    phase = np.degrees(np.angle(c))
    phase = np.where(phase >= 0, phase - 360.0, phase)
    mag = 20 * np.log10(np.abs(c))
    tab = prob.table
    j = np.clip(np.floor((phase - prob.ph0) / prob.dph).astype(int), 0, tab.shape[1] - 1)
    iv = (tab[prob.idx[None, :], j] - mag[:, :, None, None]).reshape(B, -1, 2)
    n_valid = np.sum(~np.isnan(iv[..., 0]), axis=1)
    lo, hi, reach, nxt, gap = _gain_gaps(iv)
    limit: float = math.inf if max_gaps is None else float(max_gaps)
    m = prob.margin_db
    if B == 1:   # one shape (every Nelder-Mead step): all its gaps in one call, no batch bookkeeping
        k_one = _FREE_GAIN_DB if n_valid[0] == 0 else _lowest_stable_gain(prob, num, den, reach[0], nxt[0],
                                                                          gap[0], m, limit)
        return _score(prob, cost, num, den, np.array([k_one]), lo, hi, n_valid)
    rank = np.cumsum(gap, axis=1) - 1
    k_out = np.full(B, np.nan)
    free = np.nonzero(n_valid == 0)[0]
    k_out[free] = _FREE_GAIN_DB
    todo = np.nonzero(gap.any(axis=1))[0]
    # the gaps in increasing order, in rounds of ranks [0], [1], [2, 3], [4, 7], ... for the
    # shapes still without a stable gain, keeping the lowest stable gap of each (a shape's
    # first stable gap is found trying at most twice as many gaps as one by one)
    first: float = 0
    width = 1
    while len(todo) and first < limit:
        todo = todo[rank[todo, -1] >= first]   # shapes with gaps left to try
        last = min(first + width, limit)
        row, pos = np.nonzero(gap[todo] & (rank[todo] >= first) & (rank[todo] < last))
        first, width = last, 2 * width
        cand = todo[row]
        k_db = _gap_gain_db(reach[cand, pos], nxt[cand, pos], m)
        ok = stable(prob, num[cand] * _gain_factor(k_db)[:, None], den[cand])
        hit, at = np.unique(cand[ok], return_index=True)   # row-major: the lowest stable gap
        k_out[hit] = k_db[ok][at]
        todo = todo[~np.isin(todo, hit)]
    return _score(prob, cost, num, den, k_out, lo, hi, n_valid)


def _gap_gain_db(g_lo: np.ndarray, g_hi: np.ndarray, margin_db: float) -> np.ndarray:
    """The gain (dB) taken in each admissible gap (g_lo, g_hi): its lower edge plus ``margin_db``,
    or its middle when it is narrower than twice that."""
    return np.where(g_hi - g_lo <= 2 * margin_db, 0.5 * (g_lo + g_hi), g_lo + margin_db)


def _lowest_stable_gain(prob: LoopProblem, num: np.ndarray, den: np.ndarray, reach: np.ndarray, nxt: np.ndarray,
                        gap: np.ndarray, margin_db: float, limit: float) -> float:
    """The gain (dB) of one shape's lowest admissible gap (of the first ``limit``) whose loop is
    stable, NaN if none: what the batched rounds of :func:`evaluate` find for that row (the same
    arithmetic on the same numbers), the gaps tested in one compiled call that stops at the first
    stable one."""
    pos = np.nonzero(gap)[0]
    if limit < len(pos):
        pos = pos[:int(limit)]
    if not len(pos):
        return math.nan
    k_db = _gap_gain_db(reach[pos], nxt[pos], margin_db)
    if not prob.has_tf:
        return float(k_db[0])
    if _routh_applies(prob, num.shape[1], den.shape[1]):   # the gaps in order, up to the first stable one
        g = _first_stable(np.ascontiguousarray(num[0], dtype=float), np.ascontiguousarray(den[0], dtype=float),
                          _gain_factor(k_db), prob.decay_num, prob.decay_den, max(prob.sigma, 1e-9))
        return float(k_db[g]) if g >= 0 else math.nan
    ok = np.nonzero(stable(prob, num * _gain_factor(k_db)[:, None], np.repeat(den, len(pos), axis=0)))[0]
    return float(k_db[ok[0]]) if len(ok) else math.nan


def _score(prob: LoopProblem, cost: FeedbackCost, num: np.ndarray, den: np.ndarray, k_out: np.ndarray,
           lo: np.ndarray, hi: np.ndarray, n_valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Objectives of the shapes with gains ``k_out`` (dB, NaN: no stable admissible gain):
    :func:`cost_objective` of the cost of feedback, or ``INFEASIBLE`` plus the least violation."""
    f = np.full(len(k_out), np.nan)
    good = np.nonzero(np.isfinite(k_out))[0]
    if len(good):
        f[good] = cost_objective(cost.batch(num[good] * _gain_factor(k_out[good])[:, None], den[good]))
    for b in np.nonzero(np.isnan(f))[0]:
        f[b] = INFEASIBLE + _least_violation(lo[b], hi[b], int(n_valid[b]))
    return f, k_out
