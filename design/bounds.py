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
delta), 1 dB steps where some |L| is within 40 dB of 1 and 4 dB elsewhere, and each sign change
of spread - delta is refined by Illinois regula falsi to 1e-6 dB on the full template (the scan itself uses
a decimated template, falling back to the full one wherever the decimated answer is not certain). Phases are wrapped to [-360, 0) deg.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numba
import numpy as np
import pandas as pd
from scipy.spatial import ConvexHull, QhullError
from workbench.design.errors import DesignInfeasibleError, SpecError
from workbench.design.templates import Templates

log = logging.getLogger(__name__)

QUADRATIC_SPECS = ("robust_stability", "sensitivity", "input_disturbance", "control_effort")
MAX_INTERVALS = 12


@numba.njit(cache=True, inline="always")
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


@numba.njit(parallel=True, cache=True)
def _quad_kernel(A, beta, C, theta, phases_rad, max_k, merge_factor):  # pragma: no cover - numba
    n_ph = phases_rad.shape[0]
    n = A.shape[0]
    out = np.full((n_ph, max_k, 2), np.nan)
    count = np.zeros(n_ph, dtype=np.int64)
    for p in numba.prange(n_ph):
        lo = np.empty(2 * n)
        hi = np.empty(2 * n)
        m = 0
        for i in range(n):
            a = A[i]
            b = beta[i] * math.cos(phases_rad[p] + theta[i])
            c = C[i]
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
                continue
            disc = b * b - 4 * a * c
            if disc <= 0:
                if a < 0:
                    m = _push(lo, hi, m, 0.0, np.inf)
                continue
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
        if m == 0:
            continue
        order = np.argsort(lo[:m])
        k = 0
        cur_lo = lo[order[0]]
        cur_hi = hi[order[0]]
        for j in range(1, m):
            idx = order[j]
            if lo[idx] <= cur_hi * merge_factor:
                if hi[idx] > cur_hi:
                    cur_hi = hi[idx]
            else:
                k = _emit(out, p, k, max_k, cur_lo, cur_hi)
                cur_lo = lo[idx]
                cur_hi = hi[idx]
        k = _emit(out, p, k, max_k, cur_lo, cur_hi)
        count[p] = k
    return out, count


@numba.njit(cache=True, fastmath=True)
def _spread_db(rho, cth, gdb):  # pragma: no cover - numba
    # 1/|T|^2 = u^2 + 2 c u + 1 with u = 1/|L| = rho / g: no division per point
    ginv = 10.0 ** (-gdb / 20.0)
    vmax = 0.0
    vmin = np.inf
    for i in range(rho.shape[0]):
        u = rho[i] * ginv
        v = u * (u + 2.0 * cth[i]) + 1.0
        vmax = max(vmax, v)
        vmin = min(vmin, v)
    return 10.0 * math.log10(vmax / vmin)


@numba.njit(parallel=True, cache=True)
def _tracking_kernel(rho, theta, rhod, thd, phases_rad, gdb_grid, delta_db, max_k):  # pragma: no cover - numba
    # Scan with the decimated template (rd, thd); a decimated spread can only be smaller than the full one,
    # so a decimated "forbidden" is certain; a decimated "allowed" is accepted only with a margin
    # (1.5 x spread < delta), otherwise the full template decides. Every sign change is
    # then refined on the full template.
    n_ph = phases_rad.shape[0]
    n_g = gdb_grid.shape[0]
    n = rho.shape[0]
    out = np.full((n_ph, max_k, 2), np.nan)
    count = np.zeros(n_ph, dtype=np.int64)
    for p in numba.prange(n_ph):
        cth = np.empty(n)
        for i in range(n):
            cth[i] = math.cos(phases_rad[p] + theta[i])
        cthd = np.empty(rhod.shape[0])
        for i in range(rhod.shape[0]):
            cthd[i] = math.cos(phases_rad[p] + thd[i])
        f = np.empty(n_g)
        for j in range(n_g):
            sd = _spread_db(rhod, cthd, gdb_grid[j])
            if sd <= delta_db and 1.5 * sd >= delta_db:
                f[j] = _spread_db(rho, cth, gdb_grid[j]) - delta_db
            else:
                f[j] = sd - delta_db
        k = 0
        inside = f[0] > 0
        start = -np.inf
        for j in range(1, n_g):
            now = f[j] > 0
            if now != inside:
                # Illinois (modified regula falsi) on the full template, to 1e-6 dB
                a = gdb_grid[j - 1]
                b = gdb_grid[j]
                fa = f[j - 1]
                fb = f[j]
                if (fa > 0) == (fb > 0) or fa == fb:
                    fa = _spread_db(rho, cth, a) - delta_db
                    fb = _spread_db(rho, cth, b) - delta_db
                side = 0
                for _ in range(60):
                    if b - a < 1e-6 or fa == fb:
                        break
                    mid = b - fb * (b - a) / (fb - fa)
                    if not (a < mid < b):
                        mid = 0.5 * (a + b)
                    fm = _spread_db(rho, cth, mid) - delta_db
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


def _decimated(q: np.ndarray, n_target: int) -> np.ndarray:
    """Indices of a decimated template: the hull vertices in (phase, log magnitude), the points of
    extreme phase and magnitude, and an even subsample of the rest."""
    x = np.stack([np.angle(q), np.log(np.abs(q))], axis=1)
    keep = [np.argmin(x[:, 0]), np.argmax(x[:, 0]), np.argmin(x[:, 1]), np.argmax(x[:, 1])]
    span = np.ptp(x, axis=0)
    if len(q) > 3 and np.all(span > 1e-12):
        try:
            keep.extend(ConvexHull(x / span).vertices)
        except QhullError:
            pass
    step = max(1, len(q) // n_target)
    return np.unique(np.concatenate([np.asarray(keep, dtype=int), np.arange(0, len(q), step)]))


def _tracking_grid(r_db: np.ndarray, delta_db: float) -> np.ndarray:
    lo = -r_db.max() - 60.0
    hi = -r_db.min() + 20 * math.log10(17.4 / max(delta_db, 1e-12)) + 6.0
    hi = max(hi, -r_db.min() + 40.0)
    fine_lo, fine_hi = -r_db.max() - 40.0, -r_db.min() + 40.0
    parts = [np.arange(lo, fine_lo, 4.0), np.arange(fine_lo, fine_hi, 1.0), np.arange(fine_hi, hi + 4.0, 4.0)]
    return np.unique(np.concatenate(parts))


def _merge_rows(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    if not intervals:
        return []
    intervals = sorted(intervals)
    out = [list(intervals[0])]
    for lo, hi in intervals[1:]:
        if lo <= out[-1][1]:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return [(a, b) for a, b in out]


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

    ``specs`` restricts to some spec names (default: every spec set in ``spec``).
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
    theta_all = np.angle(q_all)
    out: dict[str, np.ndarray] = {}
    for name in names:
        arr = np.full((len(w), len(phases), MAX_INTERVALS, 2), np.nan)
        for i, om in enumerate(w):
            q = q_all[i]
            if name == "tracking":
                delta = float(spec.tracking.delta_db(np.array([om]))[0])
                if delta < 0:
                    raise DesignInfeasibleError(
                        f"|Tl| exceeds |Tu| by {-delta:.3g} dB (tracking width negative)",
                        spec="tracking", omega_rad_s=om)
                r_db = 20 * np.log10(np.abs(q))
                grid = _tracking_grid(r_db, delta)
                sub = _decimated(q, 400)
                iv, cnt = _tracking_kernel(1.0 / np.abs(q), theta_all[i], 1.0 / np.abs(q[sub]), theta_all[i][sub], ph_rad,
                                           grid, delta, MAX_INTERVALS)
                arr[i] = iv
            else:
                wm = float(spec.weight_mag(name, np.array([om]))[0])
                A, beta, C = quadratic_coefficients(name, wm, q, np.abs(templates.response[i]),
                                                    float(np.abs(templates.nominal_response[i])))
                iv, cnt = _quad_kernel(A, beta, C, theta_all[i], ph_rad, MAX_INTERVALS, merge_factor)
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
