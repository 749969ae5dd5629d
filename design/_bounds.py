"""QFT bounds on the nominal loop L0 = g e^{j phi}, computed exactly per phase as dB intervals.

For a template point q = P/P0 = r e^{j theta} the loop is L = g r e^{j(phi + theta)}. The
single-plant specs are quadratic in the loop magnitude g (c = cos(phi + theta)):

* robust stability |L/(1+L)| <= M:  (M^2 - 1) r^2 g^2 + 2 M^2 r c g + M^2        >= 0
* sensitivity      |1/(1+L)| <= W:  W^2 r^2 g^2 + 2 W^2 r c g + W^2 - 1          >= 0
* input dist.      |P/(1+L)| <= W:  W^2 r^2 g^2 + 2 W^2 r c g + W^2 - |P|^2      >= 0
* control effort   |G/(1+L)| <= W:  (W^2 r^2 - 1/|P0|^2) g^2 + 2 W^2 r c g + W^2 >= 0

so each point forbids the g > 0 where the quadratic is negative: one or two exact intervals from
its roots. The bound at a phase is the union over the template (sorted and merged), and may
consist of several intervals. Tracking (max_q 20log|T| - min_q 20log|T| <= delta, T = L/(1+L)) is
not quadratic: it is scanned in g over a range that adapts to the template and to delta (from
60 dB below |L| = 1 for every point, to where 1/|L| is small enough for the spread to fall below
delta), ``FINE_STEP_DB`` (0.5 dB) steps where some |L| is within 40 dB of 1 and 4 dB elsewhere, and each sign change
of spread - delta is refined by Illinois regula falsi to 1e-6 dB. Phases are wrapped to
[-360, 0) deg.

Speed without approximation: the template is put in a k-d order in (phase, log magnitude),
leaves of ``LEAF_SIZE`` points in groups of ``GROUP_LEAVES`` leaves.

* Tracking: 1/|T| = |1 + 1/L| = |z + g e^{j phi}| / g with z = 1/q, so the spread is
  20 log10(dmax / dmin) for the extreme distances from -g e^{j phi} to the points z. On the scan
  grid the sign of spread - delta is first decided from bounding circles and representative
  points of the groups, then of the leaves (certain bounds on dmin and dmax); only undecided
  grid points, and every step of the refinement, take the exact extremes, by branch and bound
  over the circles (exact over the whole template).
* Quadratic specs: a leaf none of whose points can forbid anything at a phase is skipped (a
  per-point closed-form test); so is a leaf whose outer interval (a closed-form bound on all its
  points' intervals) lies inside the union of the intervals of the first point of every leaf;
  the rest are solved point by point. The union is the same as over every point.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numba
import numpy as np
import pandas as pd

from workbench.design._templates import Templates
from workbench.design.errors import DesignInfeasibleError, SpecError

log = logging.getLogger(__name__)

QUADRATIC_SPECS = ("robust_stability", "sensitivity", "input_disturbance", "control_effort")
MAX_INTERVALS = 12
#: tracking scan step (dB) where some |L| is within 40 dB of 1; a forbidden tracking region narrower
#: than this between two scan points can be missed
FINE_STEP_DB = 0.5


@numba.njit(cache=True)
def _push(lo, hi, m, a, b):
    # neighbouring template points usually forbid overlapping intervals: extend the last one
    # (exact, the union of overlapping intervals is an interval) so that few are left to sort
    if m > 0 and a <= hi[m - 1] and b >= lo[m - 1]:
        if a < lo[m - 1]:
            lo[m - 1] = a
        if b > hi[m - 1]:
            hi[m - 1] = b
        return m
    lo[m] = a
    hi[m] = b
    return m + 1


@numba.njit(cache=True)
def _emit(out, p, k, max_k, lo, hi):  # pragma: no cover - numba
    # store one more interval; past max_k, widen the last one (conservative: never drop a region)
    if k < max_k:
        out[p, k, 0] = lo
        out[p, k, 1] = hi
        return k + 1
    if hi > out[p, max_k - 1, 1]:
        out[p, max_k - 1, 1] = hi
    return k + 1


LEAF_SIZE = 16
GROUP_LEAVES = 16


def _kd_leaves(u: np.ndarray, v: np.ndarray, leaf_size: int) -> tuple[np.ndarray, np.ndarray]:
    """A k-d ordering of the points (u, v): median splits along the wider axis down to leaves
    of at most ``leaf_size`` points. Returns the permutation and the leaf starts (with n at the
    end); consecutive leaves are neighbours in the tree (depth-first order).

    Plain numpy (a few dozen sorts of a few hundred points per design frequency): compiled, it
    cost more to compile than every call of a design (numba's argsort)."""
    n = u.shape[0]
    perm = np.arange(n)
    starts: list[int] = []
    stack = [(0, n)]
    while stack:
        s, e = stack.pop()
        if e - s <= leaf_size:
            starts.append(s)
            continue
        seg = perm[s:e]
        us = u[seg]
        vs = v[seg]
        key = us if us.max() - us.min() >= vs.max() - vs.min() else vs
        perm[s:e] = seg[np.argsort(key, kind="stable")]
        mid = s + (e - s) // 2
        stack.append((mid, e))      # right half after the left one: depth-first, left to right
        stack.append((s, mid))
    starts.append(n)
    return perm, np.asarray(starts, dtype=np.int64)


@numba.njit(cache=True)
def _circles(x, y, starts):  # pragma: no cover - numba
    """Bounding circles (centre, radius) of the point ranges starts[k]:starts[k+1]; the radius is
    inflated by a relative 1e-9 so that pruning with it is safe under rounding."""
    m = starts.shape[0] - 1
    cx = np.empty(m)
    cy = np.empty(m)
    rr = np.empty(m)
    for k in range(m):
        a = starts[k]
        b = starts[k + 1]
        sx = 0.0
        sy = 0.0
        for i in range(a, b):
            sx += x[i]
            sy += y[i]
        cx[k] = sx / (b - a)
        cy[k] = sy / (b - a)
        r2 = 0.0
        for i in range(a, b):
            d2 = (x[i] - cx[k]) ** 2 + (y[i] - cy[k]) ** 2
            r2 = max(r2, d2)
        rr[k] = math.sqrt(r2) * (1 + 1e-9) + 1e-9 * (abs(cx[k]) + abs(cy[k])) + 1e-300
    return cx, cy, rr


@numba.njit(cache=True)
def _quad_leaf_data(A, beta, C, theta, starts):  # pragma: no cover - numba
    """Per point range starts[k]:starts[k+1] (a leaf or a group) of the per-point quadratics
    A g^2 - beta kappa g + C (kappa = -cos(phi + theta), beta > 0): the kind of its points, their
    angle range (unwrapped about the first point) and the extremes of e = 2C/beta, h = beta/(2A),
    t^2 = 4AC/beta^2 over them. With R(kappa) the forbidden g > 0 of one point are exactly

    * kind 0 (A > 0, C > 0): (e / R, h R), R = kappa + sqrt(kappa^2 - t^2), only if kappa > t;
    * kind 1 (A > 0, C <= 0): [0, h R), R = kappa + sqrt(kappa^2 - t^2) (t^2 <= 0);
    * kind 2 (A < 0, C > 0): (e / R, inf), R = kappa + sqrt(kappa^2 - t^2) (t^2 < 0),

    monotone in kappa, h, e and t^2, so the largest kappa over the angle range gives an outer
    interval for the whole range. A range mixing kinds, with any other point (A ~ 0, both < 0,
    beta <= 0) or spanning more than pi has kind -1 (solved point by point, always)."""
    m = starts.shape[0] - 1
    kind = np.full(m, -2, dtype=np.int64)
    th_lo = np.empty(m)
    th_hi = np.empty(m)
    t2_min = np.full(m, np.inf)
    t2_max = np.full(m, -np.inf)
    h_max = np.zeros(m)
    e_min = np.full(m, np.inf)
    for k in range(m):
        a = starts[k]
        ref = theta[a]
        lo = 0.0
        hi = 0.0
        for i in range(a, starts[k + 1]):
            d = (theta[i] - ref + math.pi) % (2 * math.pi) - math.pi
            lo = min(lo, d)
            hi = max(hi, d)
            scale = abs(A[i]) + abs(beta[i]) + abs(C[i])
            if beta[i] <= 0 or abs(A[i]) <= 1e-12 * scale:
                kd = -1
            elif A[i] > 0:
                kd = 0 if C[i] > 1e-12 * scale else 1
            else:
                kd = 2 if C[i] > 1e-12 * scale else -1
            if kind[k] == -2:
                kind[k] = kd
            elif kind[k] != kd:
                kind[k] = -1
            if kd >= 0:
                t2 = 4.0 * A[i] * C[i] / (beta[i] * beta[i])
                t2_min[k] = min(t2_min[k], t2)
                t2_max[k] = max(t2_max[k], t2)
                h_max[k] = max(h_max[k], beta[i] / (2.0 * A[i]))
                e_min[k] = min(e_min[k], 2.0 * C[i] / beta[i])
        th_lo[k] = ref + lo
        th_hi[k] = ref + hi
        if hi - lo > math.pi:
            kind[k] = -1
    return kind, th_lo, th_hi, t2_min, t2_max, h_max, e_min


@numba.njit(cache=True)
def _kappa_max(phi, lo, hi):  # pragma: no cover - numba
    # largest -cos over [phi + lo, phi + hi] (hi - lo <= pi): 1 if an odd multiple of pi is inside
    x = math.pi - phi - lo
    x -= 2 * math.pi * math.floor(x / (2 * math.pi))
    if x <= hi - lo:
        return 1.0
    return -min(math.cos(phi + lo), math.cos(phi + hi))


@numba.njit(cache=True)
def _solve_push(a, b, c, lo, hi, m):  # pragma: no cover - numba
    # push the g > 0 where a g^2 + b g + c < 0 (exact roots)
    scale = abs(a) + abs(b) + abs(c)
    if abs(a) <= 1e-14 * scale:
        if b > 0:
            r = -c / b
            if r > 0:
                m = _push(lo, hi, m, 0.0, r)
        elif b < 0:
            m = _push(lo, hi, m, max(0.0, -c / b), np.inf)
        elif c < 0:
            m = _push(lo, hi, m, 0.0, np.inf)
        return m
    disc = b * b - 4 * a * c
    if disc <= 0:
        if a < 0:
            m = _push(lo, hi, m, 0.0, np.inf)
        return m
    sq = math.sqrt(disc)
    qq = -0.5 * (b + sq) if b >= 0 else -0.5 * (b - sq)
    r1 = qq / a
    r2 = c / qq if qq != 0 else r1
    g1 = min(r1, r2)
    g2 = max(r1, r2)
    if a > 0:
        if g2 > 0:
            m = _push(lo, hi, m, max(g1, 0.0), g2)
    else:
        if g1 > 0:
            m = _push(lo, hi, m, 0.0, g1)
        m = _push(lo, hi, m, max(g2, 0.0), np.inf)
    return m


@numba.njit(cache=True)
def _sort_merge(lo, hi, m, out_lo, out_hi, factor):  # pragma: no cover - numba
    # union of the m intervals (lo, hi), gaps up to the relative ``factor`` closed; returns count
    order = np.argsort(lo[:m])
    k = 0
    cur_lo = lo[order[0]]
    cur_hi = hi[order[0]]
    for j in range(1, m):
        idx = order[j]
        if lo[idx] <= cur_hi * factor:
            if hi[idx] > cur_hi:
                cur_hi = hi[idx]
        else:
            out_lo[k] = cur_lo
            out_hi[k] = cur_hi
            k += 1
            cur_lo = lo[idx]
            cur_hi = hi[idx]
    out_lo[k] = cur_lo
    out_hi[k] = cur_hi
    return k + 1


@numba.njit(parallel=True, cache=True)
def _quad_kernel(A, beta, C, ct, st, starts, gstarts, leaf, group, phases_rad, max_k,
                 merge_factor):  # pragma: no cover - numba
    # Points in leaf order (see _quad_leaf_data). Per phase: skip the groups and leaves of kind
    # 0 none of whose points can forbid anything (kappa_max < t_min); solve the first point of
    # every other leaf (its "representative"); then skip every leaf whose outer interval lies
    # inside the union of the representatives' intervals -- its points cannot change the union
    # -- and solve the others point by point. The union of all that is the exact union over the
    # template.
    kind, th_lo, th_hi, t2_min, t2_max, h_max, e_min = leaf
    gkind, gth_lo, gth_hi, gt2_min, _, _, _ = group
    n_ph = phases_rad.shape[0]
    n = A.shape[0]
    n_leaves = starts.shape[0] - 1
    n_groups = gstarts.shape[0] - 1
    out = np.full((n_ph, max_k, 2), np.nan)
    count = np.zeros(n_ph, dtype=np.int64)
    for p in numba.prange(n_ph):
        phi = phases_rad[p]
        cphi = math.cos(phi)
        sphi = math.sin(phi)
        kap = np.empty(n_leaves)
        act = np.zeros(n_leaves, dtype=np.bool_)
        lo = np.empty(2 * n)
        hi = np.empty(2 * n)
        m = 0
        n_act = 0
        for gi in range(n_groups):
            if gkind[gi] == 0 and _kappa_max(phi, gth_lo[gi], gth_hi[gi]) ** 2 < gt2_min[gi] - 1e-12 \
                    and _kappa_max(phi, gth_lo[gi], gth_hi[gi]) < 1.0:
                continue
            for lf in range(gstarts[gi], gstarts[gi + 1]):
                if kind[lf] >= 0:
                    kap[lf] = _kappa_max(phi, th_lo[lf], th_hi[lf])
                    if kind[lf] == 0 and (kap[lf] <= 0 or kap[lf] ** 2 < t2_min[lf] - 1e-12):
                        continue
                act[lf] = True
                n_act += 1
                i = starts[lf]
                m = _solve_push(A[i], beta[i] * (cphi * ct[i] - sphi * st[i]), C[i], lo, hi, m)
        if n_act == 0:
            continue
        nu = 0
        u_lo = np.empty(max(m, 1))
        u_hi = np.empty(max(m, 1))
        if m > 0:
            nu = _sort_merge(lo, hi, m, u_lo, u_hi, 1.0)
        for lf in range(n_leaves):
            if not act[lf]:
                continue
            kd = kind[lf]
            if kd >= 0 and nu > 0:
                kp = min(kap[lf] + 1e-12, 1.0)
                if kd == 0:
                    root = kp + math.sqrt(max(kp * kp - t2_min[lf] + 1e-12, 0.0))
                    o_lo = e_min[lf] / root * (1 - 1e-9)
                    o_hi = h_max[lf] * root * (1 + 1e-9)
                elif kd == 1:
                    root = kp + math.sqrt(kp * kp - t2_min[lf] + 1e-12)
                    o_lo = 0.0
                    o_hi = h_max[lf] * root * (1 + 1e-9)
                else:
                    root = kp + math.sqrt(kp * kp - t2_min[lf] + 1e-12)
                    o_lo = e_min[lf] / root * (1 - 1e-9) if root > 0 else 0.0
                    o_hi = np.inf
                covered = False
                for j in range(nu):
                    if u_lo[j] <= o_lo and o_hi <= u_hi[j]:
                        covered = True
                        break
                if covered:
                    continue
            for i in range(starts[lf] + 1, starts[lf + 1]):
                m = _solve_push(A[i], beta[i] * (cphi * ct[i] - sphi * st[i]), C[i], lo, hi, m)
        if m == 0:
            continue
        k_lo = np.empty(m)
        k_hi = np.empty(m)
        k = _sort_merge(lo, hi, m, k_lo, k_hi, merge_factor)
        kk = 0
        for j in range(k):
            kk = _emit(out, p, kk, max_k, k_lo[j], k_hi[j])
        count[p] = kk
    return out, count


@numba.njit(cache=True)
def _extreme_distances(px, py, x, y, lcx, lcy, lr, gcx, gcy, gr, starts, gstarts, glo, ghi):  # pragma: no cover - numba
    """Exact (min, max) distance from (px, py) to the points (x, y), by branch and bound over
    groups of leaves and leaves (bounding circles); ``glo``, ``ghi``: scratch of n_groups."""
    n_g = gcx.shape[0]
    best_g_lo = 0
    best_g_hi = 0
    for g in range(n_g):
        d = math.sqrt((px - gcx[g]) ** 2 + (py - gcy[g]) ** 2)
        glo[g] = d - gr[g]
        ghi[g] = d + gr[g]
        if glo[g] < glo[best_g_lo]:
            best_g_lo = g
        if ghi[g] > ghi[best_g_hi]:
            best_g_hi = g
    dmin2 = np.inf
    dmax2 = 0.0
    dmin = np.inf
    dmax = 0.0
    for pass_ in range(n_g + 2):
        if pass_ == 0:
            g = best_g_lo
        elif pass_ == 1:
            g = best_g_hi
            if g == best_g_lo:
                continue
        else:
            g = pass_ - 2
            if g == best_g_lo or g == best_g_hi:
                continue
        if glo[g] >= dmin and ghi[g] <= dmax:
            continue
        for lf in range(gstarts[g], gstarts[g + 1]):
            d = math.sqrt((px - lcx[lf]) ** 2 + (py - lcy[lf]) ** 2)
            if d - lr[lf] >= dmin and d + lr[lf] <= dmax:
                continue
            for i in range(starts[lf], starts[lf + 1]):
                d2 = (px - x[i]) ** 2 + (py - y[i]) ** 2
                if d2 < dmin2:
                    dmin2 = d2
                if d2 > dmax2:
                    dmax2 = d2
            dmin = math.sqrt(dmin2)
            dmax = math.sqrt(dmax2)
    return dmin, dmax


@numba.njit(cache=True)
def _spread_at(gdb, cphi, sphi, x, y, lcx, lcy, lr, gcx, gcy, gr, starts, gstarts, glo, ghi):  # pragma: no cover - numba
    # 1/|T| = |1 + 1/L| = |z + g e^{j phi}| / g with z = 1/q: the spread of 20 log|T| over the
    # template is 20 log10(dmax / dmin), the extreme distances from -g e^{j phi} to the z's
    g = 10.0 ** (gdb / 20.0)
    dmin, dmax = _extreme_distances(-g * cphi, -g * sphi, x, y, lcx, lcy, lr, gcx, gcy, gr, starts, gstarts,
                                    glo, ghi)
    if dmin <= 0.0:
        return np.inf
    return 20.0 * math.log10(dmax / dmin)


@numba.njit(cache=True)
def _scan_sign(gdb, cphi, sphi, thr, x, y, lcx, lcy, lr, gcx, gcy, gr, gpts, starts, gstarts):  # pragma: no cover - numba
    # +1 / -1 when the sign of spread - delta (thr = 10^(delta/20) on dmax/dmin) is certain
    # from bounding circles (dmin >= min(d - r), dmax <= max(d + r)) and representative points
    # (dmin <= min d_rep, dmax >= max d_rep) of the groups, then of the leaves; 0 when not
    g = 10.0 ** (gdb / 20.0)
    px = -g * cphi
    py = -g * sphi
    rep_min = np.inf
    rep_max = 0.0
    # groups first (few, coarse circles), then the leaves (more, tighter); the representative
    # points' extremes accumulate over both levels
    for level in range(2):
        cx, cy, r, reps = (gcx, gcy, gr, gpts) if level == 0 else (lcx, lcy, lr, starts)
        lo_min = np.inf
        hi_max = 0.0
        for k in range(cx.shape[0]):
            d = math.sqrt((px - cx[k]) ** 2 + (py - cy[k]) ** 2)
            lo_min = min(lo_min, d - r[k])
            hi_max = max(hi_max, d + r[k])
            i = reps[k]
            dr = math.sqrt((px - x[i]) ** 2 + (py - y[i]) ** 2)
            rep_min = min(rep_min, dr)
            rep_max = max(rep_max, dr)
        if lo_min > 0 and hi_max < thr * lo_min * (1 - 1e-12):
            return -1
        if rep_max > thr * rep_min * (1 + 1e-12):
            return 1
    return 0


@numba.njit(parallel=True, cache=True)
def _tracking_kernel(x, y, starts, gstarts, phases_rad, gdb_grid, delta_db, max_k):  # pragma: no cover - numba
    # Scan spread - delta on the grid (exact on the whole template: extreme distances by branch
    # and bound), then refine every sign change by Illinois (modified regula falsi) to 1e-6 dB.
    n_ph = phases_rad.shape[0]
    n_g = gdb_grid.shape[0]
    lcx, lcy, lr = _circles(x, y, starts)
    gpts = starts[gstarts]
    gcx, gcy, gr = _circles(x, y, gpts)
    thr = 10.0 ** (delta_db / 20.0)
    out = np.full((n_ph, max_k, 2), np.nan)
    count = np.zeros(n_ph, dtype=np.int64)
    for p in numba.prange(n_ph):
        cphi = math.cos(phases_rad[p])
        sphi = math.sin(phases_rad[p])
        glo = np.empty(gcx.shape[0])
        ghi = np.empty(gcx.shape[0])
        f = np.empty(n_g)
        exact = np.zeros(n_g, dtype=np.bool_)
        for j in range(n_g):
            sgn = _scan_sign(gdb_grid[j], cphi, sphi, thr, x, y, lcx, lcy, lr, gcx, gcy, gr, gpts, starts, gstarts)
            if sgn != 0:
                f[j] = sgn
            else:
                f[j] = _spread_at(gdb_grid[j], cphi, sphi, x, y, lcx, lcy, lr, gcx, gcy, gr, starts, gstarts,
                                  glo, ghi) - delta_db
                exact[j] = True
        k = 0
        inside = f[0] > 0
        start = -np.inf
        for j in range(1, n_g):
            now = f[j] > 0
            if now != inside:
                a = gdb_grid[j - 1]
                b = gdb_grid[j]
                fa = f[j - 1]
                fb = f[j]
                if not exact[j - 1]:
                    fa = _spread_at(a, cphi, sphi, x, y, lcx, lcy, lr, gcx, gcy, gr, starts, gstarts, glo, ghi) - delta_db
                if not exact[j]:
                    fb = _spread_at(b, cphi, sphi, x, y, lcx, lcy, lr, gcx, gcy, gr, starts, gstarts, glo, ghi) - delta_db
                fm = fb
                mid = b
                side = 0
                for _ in range(60):
                    if b - a < 1e-6 or fa == fb:
                        break
                    mid = b - fb * (b - a) / (fb - fa)
                    if not (a < mid < b):
                        mid = 0.5 * (a + b)
                    fm = _spread_at(mid, cphi, sphi, x, y, lcx, lcy, lr, gcx, gcy, gr, starts, gstarts,
                                    glo, ghi) - delta_db
                    if (fm > 0) == (fb > 0):
                        b = mid
                        fb = fm
                        if side == -1:
                            fa *= 0.5
                        side = -1
                    else:
                        a = mid
                        fa = fm
                        if side == 1:
                            fb *= 0.5
                        side = 1
                    if abs(fm) < 1e-12:
                        break
                edge = mid if abs(fm) < 1e-12 else 0.5 * (a + b)
                if now:
                    start = edge
                else:
                    k = _emit(out, p, k, max_k, start, edge)
                inside = now
        if inside:
            k = _emit(out, p, k, max_k, start, np.inf)
        count[p] = k
    return out, count


def quadratic_coefficients(spec_name: str, w_mag: float, q: np.ndarray, p_abs: np.ndarray,
                           p0_abs: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, beta, C) of the per-point quadratic A g^2 + beta cos(phi + theta) g + C >= 0."""
    r = np.abs(q)
    w2 = w_mag * w_mag
    if spec_name == "robust_stability":
        return (w2 - 1.0) * r * r, 2 * w2 * r, np.full_like(r, w2)
    if spec_name == "sensitivity":
        return w2 * r * r, 2 * w2 * r, np.full_like(r, w2 - 1.0)
    if spec_name == "input_disturbance":
        return w2 * r * r, 2 * w2 * r, w2 - p_abs * p_abs
    if spec_name == "control_effort":
        return w2 * r * r - 1.0 / p0_abs**2, 2 * w2 * r, np.full_like(r, w2)
    raise SpecError("spec", spec_name, f"one of {', '.join(QUADRATIC_SPECS + ('tracking',))}")


def _to_db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20 * np.log10(x)


def _leaf_order(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A k-d ordering of the template in (phase rad, ln magnitude) (so leaves are compact in the
    Nichols plane and in the 1/q plane): permutation, leaf starts, and the leaf indices at which
    groups of ``GROUP_LEAVES`` leaves start (with the leaf count at the end)."""
    perm, starts = _kd_leaves(np.angle(q), np.log(np.abs(q)), LEAF_SIZE)
    n_leaves = len(starts) - 1
    gstarts = np.r_[np.arange(0, n_leaves, GROUP_LEAVES), n_leaves]
    return perm, starts, gstarts


def _tracking_grid(r_db: np.ndarray, delta_db: float) -> np.ndarray:
    lo = -r_db.max() - 60.0
    hi = -r_db.min() + 20 * math.log10(17.4 / max(delta_db, 1e-12)) + 6.0
    hi = max(hi, -r_db.min() + 40.0)
    fine_lo, fine_hi = -r_db.max() - 40.0, -r_db.min() + 40.0
    parts = [np.arange(lo, fine_lo, 4.0), np.arange(fine_lo, fine_hi, FINE_STEP_DB), np.arange(fine_hi, hi + 4.0, 4.0)]
    return np.unique(np.concatenate(parts))


@dataclass(frozen=True)
class Bounds:
    """QFT bounds: forbidden dB intervals of the nominal loop per (spec, frequency, phase).

    ``intervals[spec]``: array (n_omega, n_phase, MAX_INTERVALS, 2) of (lo_db, hi_db), NaN
    padded, -inf/inf for open intervals; ``"combined"`` is the union of all specs. The nominal
    plant (its parameters and response P0 at each frequency) is recorded with it.
    """

    omegas_rad_s: np.ndarray
    phases_deg: np.ndarray
    specs: tuple[str, ...]
    intervals: dict[str, np.ndarray]
    nominal_params: dict[str, float]
    nominal_response: np.ndarray
    nominal_phase_deg: np.ndarray
    n_template_points: int

    def at(self, spec: str, i_omega: int, i_phase: int) -> list[tuple[float, float]]:
        arr = self.intervals[spec][i_omega, i_phase]
        return [(float(a), float(b)) for a, b in arr if not np.isnan(a)]

    def to_frame(self) -> pd.DataFrame:
        """One row per forbidden interval: omega_rad_s, phase_deg, spec, lo_db, hi_db."""
        frames = []
        for name, arr in self.intervals.items():
            n_w, n_ph, k, _ = arr.shape
            om = np.broadcast_to(self.omegas_rad_s[:, None, None], (n_w, n_ph, k))
            ph = np.broadcast_to(self.phases_deg[None, :, None], (n_w, n_ph, k))
            keep = ~np.isnan(arr[..., 0])
            frames.append(pd.DataFrame({"omega_rad_s": om[keep], "phase_deg": ph[keep], "spec": name,
                                        "lo_db": arr[..., 0][keep], "hi_db": arr[..., 1][keep]}))
        return pd.concat(frames, ignore_index=True).sort_values(
            ["spec", "omega_rad_s", "phase_deg", "lo_db"], kind="stable").reset_index(drop=True)

    def nominal_frame(self) -> pd.DataFrame:
        """The nominal plant recorded with the bounds: its parameters and P0 per frequency."""
        d = {"omega_rad_s": self.omegas_rad_s, "p0_mag_db": 20 * np.log10(np.abs(self.nominal_response)),
             "p0_phase_deg": self.nominal_phase_deg}
        for k, v in self.nominal_params.items():
            d[k] = np.full(len(self.omegas_rad_s), v)
        return pd.DataFrame(d)

    def violation_db(self, loop: np.ndarray, spec: str = "combined") -> np.ndarray:
        """Depth (dB, > 0 = inside a forbidden interval) of nominal loop values ``loop``
        (complex, one per design frequency), taking both neighbouring grid phases (conservative)."""
        loop = np.asarray(loop, dtype=complex)
        phase = np.degrees(np.angle(loop))  # (-180, 180]
        phase = np.where(phase >= 0, phase - 360.0, phase)
        gdb = 20 * np.log10(np.abs(loop))
        step = self.phases_deg[1] - self.phases_deg[0]
        j = np.clip(np.floor((phase - self.phases_deg[0]) / step).astype(int), 0, len(self.phases_deg) - 2)
        arr = self.intervals[spec]
        idx = np.arange(len(loop))
        out = np.full(len(loop), -np.inf)
        for jj in (j, j + 1):
            iv = arr[idx, jj]  # (n, K, 2)
            with np.errstate(invalid="ignore"):
                depth = np.minimum(gdb[:, None] - iv[..., 0], iv[..., 1] - gdb[:, None])
            depth = np.where(np.isnan(depth), -np.inf, depth)
            out = np.maximum(out, depth.max(axis=1))
        return out


def bounds(templates: Templates, spec, *, phase_step_deg: float = 0.5, specs: tuple[str, ...] | None = None,
           check_feasible: bool = True, merge_gap_db: float = 0.01) -> Bounds:
    """All bounds of ``spec`` at the template frequencies (see the module docstring).

    ``specs`` restricts to some spec names (default: every spec set in ``spec``). A spec with its
    own design frequencies is bounded only at the template frequencies inside their range
    (:meth:`Spec.applies`); elsewhere its rows have no forbidden interval.
    ``merge_gap_db``: forbidden intervals of single-plant specs closer than this are merged (the
    gaps between the intervals of neighbouring template points are sampling artefacts; merging
    errs on the safe side). At most ``MAX_INTERVALS`` intervals are kept per phase; beyond that
    the last one is widened to cover the rest (safe side). Raises
    :class:`DesignInfeasibleError` when no loop can meet a bound (tracking with
    |Tl| > |Tu|, or a bound that forbids every magnitude at every phase).
    """
    if not (0 < phase_step_deg <= 10):
        raise SpecError("phase_step_deg", phase_step_deg, "a step in (0, 10] deg")
    names = tuple(specs) if specs is not None else tuple(spec.spec_names)
    for name in names:
        if name not in spec.spec_names:
            raise SpecError("specs", name, f"one of the specs set: {', '.join(spec.spec_names)}")
    merge_factor = 10 ** (merge_gap_db / 20)
    n_ph = int(round(360.0 / phase_step_deg))
    phases = -360.0 + phase_step_deg * np.arange(n_ph + 1)
    ph_rad = np.radians(phases)
    w = templates.omegas_rad_s
    q_all = templates.ratio()
    order = [_leaf_order(q_all[i]) for i in range(len(w))]
    out: dict[str, np.ndarray] = {}
    for name in names:
        arr = np.full((len(w), len(phases), MAX_INTERVALS, 2), np.nan)
        applies = spec.applies(name, w)
        for i, om in enumerate(w):
            if not applies[i]:
                continue   # outside the spec's own frequencies: nothing forbidden here
            perm, starts, gstarts = order[i]
            q = q_all[i][perm]
            if name == "tracking":
                delta = float(spec.tracking.delta_db(np.array([om]))[0])
                if delta < 0:
                    raise DesignInfeasibleError(
                        f"|Tl| exceeds |Tu| by {-delta:.3g} dB (tracking width negative)",
                        spec="tracking", omega_rad_s=om)
                r_db = 20 * np.log10(np.abs(q))
                grid = _tracking_grid(r_db, delta)
                z = 1.0 / q
                iv, cnt = _tracking_kernel(np.ascontiguousarray(z.real), np.ascontiguousarray(z.imag), starts, gstarts,
                                           ph_rad, grid, delta, MAX_INTERVALS)
                arr[i] = iv
            else:
                wm = float(spec.weight_mag(name, np.array([om]))[0])
                A, beta, C = quadratic_coefficients(name, wm, q, np.abs(templates.response[i][perm]),
                                                    float(np.abs(templates.nominal_response[i])))
                theta = np.angle(q)
                iv, cnt = _quad_kernel(A, beta, C, np.cos(theta), np.sin(theta), starts, gstarts,
                                       _quad_leaf_data(A, beta, C, theta, starts),
                                       _quad_leaf_data(A, beta, C, theta, starts[gstarts]),
                                       ph_rad, MAX_INTERVALS, merge_factor)
                arr[i] = _to_db(iv)
            if np.any(cnt > MAX_INTERVALS):
                log.info("%s at %g rad/s: more than %d intervals at some phase; the last one was widened "
                         "to cover the rest (conservative)", name, om, MAX_INTERVALS)
            if check_feasible:
                full = (arr[i, :, 0, 0] == -np.inf) & (arr[i, :, 0, 1] == np.inf)
                if np.all(full):
                    raise DesignInfeasibleError("every loop magnitude at every phase is forbidden",
                                                spec=name, omega_rad_s=om)
        out[name] = arr
    out["combined"] = _combine([out[n] for n in names])
    for a in out.values():
        a.setflags(write=False)
    return Bounds(omegas_rad_s=w, phases_deg=phases, specs=names, intervals=out,
                  nominal_params=dict(templates.nominal_params), nominal_response=templates.nominal_response,
                  nominal_phase_deg=templates.nominal_phase_deg, n_template_points=templates.n_points)


def _combine(arrays: list[np.ndarray]) -> np.ndarray:
    stacked = np.concatenate(arrays, axis=2)  # (n_w, n_ph, n_specs * K, 2)
    return _combine_kernel(stacked, MAX_INTERVALS)


@numba.njit(cache=True)
def _combine_kernel(stacked, max_k):  # pragma: no cover - numba
    n_w, n_ph, n_in, _ = stacked.shape
    out = np.full((n_w, n_ph, max_k, 2), np.nan)
    for i in range(n_w):
        for p in range(n_ph):
            lo = stacked[i, p, :, 0]
            hi = stacked[i, p, :, 1]
            ok = np.nonzero(~np.isnan(lo))[0]
            if len(ok) == 0:
                continue
            lo_ok = lo[ok]
            hi_ok = hi[ok]
            order = np.argsort(lo_ok)
            k = 0
            cur_lo = lo_ok[order[0]]
            cur_hi = hi_ok[order[0]]
            for j in range(1, len(order)):
                a = lo_ok[order[j]]
                b = hi_ok[order[j]]
                if a <= cur_hi:
                    if b > cur_hi:
                        cur_hi = b
                else:
                    k = _emit(out[i], p, k, max_k, cur_lo, cur_hi)
                    cur_lo = a
                    cur_hi = b
            k = _emit(out[i], p, k, max_k, cur_lo, cur_hi)
    return out


def merge_bounds(a: Bounds, b: Bounds) -> Bounds:
    """Bounds of ``a`` and ``b`` (same phase grid) together, sorted by frequency. A spec missing at
    some frequencies is stored as "no forbidden interval" there; "combined" is kept per source."""
    if a.phases_deg.shape != b.phases_deg.shape or not np.allclose(a.phases_deg, b.phases_deg):
        raise SpecError("phases_deg", "different grids", "bounds on the same phase grid")
    w = np.concatenate([a.omegas_rad_s, b.omegas_rad_s])
    order = np.argsort(w, kind="stable")
    specs = tuple(dict.fromkeys(a.specs + b.specs))
    out = {}
    for name in specs + ("combined",):
        parts = []
        for src in (a, b):
            if name in src.intervals:
                parts.append(src.intervals[name])
            else:
                parts.append(np.full((len(src.omegas_rad_s),) + src.intervals["combined"].shape[1:], np.nan))
        arr = np.concatenate(parts, axis=0)[order]
        arr.setflags(write=False)
        out[name] = arr
    return Bounds(omegas_rad_s=w[order], phases_deg=a.phases_deg, specs=specs, intervals=out,
                  nominal_params=a.nominal_params,
                  nominal_response=np.concatenate([a.nominal_response, b.nominal_response])[order],
                  nominal_phase_deg=np.concatenate([a.nominal_phase_deg, b.nominal_phase_deg])[order],
                  n_template_points=min(a.n_template_points, b.n_template_points))
