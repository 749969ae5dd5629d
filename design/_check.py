"""Verification of a design over the whole family: the final word on a QFT design.

:func:`check` evaluates every spec on a dense log-spaced frequency grid over a dense sample of
the family (not only at the design frequencies), checks closed-loop stability of every sampled
plant from the roots of its characteristic polynomial, and simulates the step responses of F T
over (a subset of) the family against the Tl/Tu step envelope. Each row reports the worst case
and where it occurs (frequency, plant parameters).

The work is done for all plants at once, with the numbers of the plant-by-plant computation: the
frequency functions as (frequency, plant) arrays, the closed-loop poles as one batched eigenvalue
call, the step responses as ``scipy.signal.step`` computes them, with the recurrence of all
plants of one order stepped together (:func:`step_responses`); the tracking models' step
responses depend on the spec alone and are kept.
"""

from __future__ import annotations

import functools
import json
import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import control
import numpy as np
import pandas as pd
from scipy import linalg, signal

from workbench.design import timeresp
from workbench.design.errors import SpecError
from workbench.design.family import PlantFamily, roots_max_real
from workbench.design.spec import Spec, Tracking

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CheckRow:
    """The worst case of one spec: ``value`` against ``limit`` (``unit``), ``margin`` =
    limit - value for upper limits (> 0 is good), where it occurs, and whether it was checked."""

    spec: str
    passed: bool
    value: float
    limit: float
    margin: float
    unit: str
    omega_rad_s: float | None = None
    t_s: float | None = None
    params: dict = field(default_factory=dict)
    checked: bool = True
    note: str = ""


@dataclass(frozen=True)
class CheckReport:
    """Result of :func:`check`. ``passed``: every checked row passed. ``per_frequency``: worst
    case per frequency over the family (the ``analysis.parquet`` table). ``curves``: arrays for
    pictures (closed-loop magnitude envelopes, step envelopes)."""

    passed: bool
    rows: tuple[CheckRow, ...]
    n_plants: int
    n_omega: int
    omega_range_rad_s: tuple[float, float]
    per_frequency: pd.DataFrame = field(repr=False)
    curves: dict = field(repr=False, default_factory=dict)

    def row(self, spec: str) -> CheckRow:
        for r in self.rows:
            if r.spec == spec:
                return r
        raise KeyError(f"no row {spec!r}; rows: {[r.spec for r in self.rows]}")

    def failed(self) -> list[CheckRow]:
        return [r for r in self.rows if r.checked and not r.passed]

    def to_dict(self) -> dict:
        def clean(v):  # strict JSON: a non-finite number is null
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v
        rows = [{k: clean(v) for k, v in asdict(r).items()} for r in self.rows]
        return {"passed": self.passed, "n_plants": self.n_plants, "n_omega": self.n_omega,
                "omega_range_rad_s": list(self.omega_range_rad_s), "rows": rows}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame([asdict(r) for r in self.rows])


def tf_coeffs(sys: control.TransferFunction) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of a SISO transfer function as 1-D arrays."""
    return np.asarray(sys.num[0][0], dtype=float), np.asarray(sys.den[0][0], dtype=float)


def _freq(sys: control.TransferFunction, w: np.ndarray) -> np.ndarray:
    num, den = tf_coeffs(sys)
    s = 1j * w
    return np.polyval(num, s) / np.polyval(den, s)


def _db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.abs(x))


def _params_at(samples: dict[str, np.ndarray], j: int | np.integer | None) -> dict[str, float]:
    if j is None:
        return {}
    return {k: float(v[j]) for k, v in samples.items()}


def _trim_lead(a: np.ndarray) -> np.ndarray:
    """``a`` without its leading zeros (``[0.]`` if all are zero): what ``np.poly1d`` keeps."""
    nz = np.flatnonzero(a)
    return a[nz[0]:] if len(nz) else np.zeros(1, dtype=np.asarray(a).dtype)


def _polymul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.polymul(a, b)`` of 1-D arrays (the same ``np.convolve`` of the trimmed coefficients)
    without its two ``np.poly1d`` round trips, the bulk of its cost for short polynomials."""
    return np.convolve(_trim_lead(a), _trim_lead(b))


@functools.lru_cache(maxsize=64)
def _model_step(num: tuple[float, ...], den: tuple[float, ...], t_end_s: float, n_t: int) -> np.ndarray:
    """The step response of ``num/den`` on ``np.linspace(0, t_end_s, n_t)`` (read-only), kept: the
    tracking models' responses depend on the spec alone, not on the controller being checked."""
    y = step_responses([np.asarray(num)], [np.asarray(den)], np.linspace(0, t_end_s, n_t))[0]
    y.setflags(write=False)
    return y


def tracking_steps(tr: Tracking, n_t: int, t_end_s: float | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, y_l, y_u)``: the step responses of the tracking models Tl and Tu on ``n_t`` points
    from 0 to ``t_end_s`` (default three times the larger of Tl's 2 % settling time and the
    spec's), read-only and kept (:func:`_model_step`): the window in which the check and the
    prefilter judge a step of F T."""
    tu_num, tu_den, tl_num, tl_den = tr.models()
    tl_key = (tuple(map(float, tl_num)), tuple(map(float, tl_den)))
    tl_s = timeresp.settling_time(np.linspace(0, 100, 20001), _model_step(*tl_key, 100.0, 20001), 0, 1)
    t_end = t_end_s if t_end_s is not None else 3 * max(tl_s, tr.settling_time_s or 0.0)
    return (np.linspace(0, t_end, n_t), _model_step(*tl_key, float(t_end), n_t),
            _model_step(tuple(map(float, tu_num)), tuple(map(float, tu_den)), float(t_end), n_t))


def step_responses(nums: Sequence[np.ndarray], dens: Sequence[np.ndarray], t: np.ndarray) -> np.ndarray:
    """Step responses (len(nums), len(t)) of the systems ``nums[k]/dens[k]`` on the uniform grid
    ``t`` starting at 0: for each, the numbers of ``scipy.signal.step((num, den), T=t)``, computed
    as it does -- the realisation of ``signal.tf2ss``, the zero-order-hold transition matrices
    from ``expm`` of the same augmented matrix, the recurrence x[i] = x[i-1] Ad + Bd -- but
    with the recurrence stepped for all systems of one order at once (per system the same
    matrix-vector products, so the same results), not once per system in Python."""
    t = np.asarray(t, dtype=float)
    dt = t[1] - t[0] if t.ndim == 1 and len(t) > 1 else 0.0
    if t.ndim != 1 or len(t) < 1 or t[0] != 0 or not np.allclose(np.diff(t), dt):
        raise ValueError("t must be a 1-D grid of equally spaced times starting at 0 s")
    out = np.empty((len(nums), len(t)))
    ss = [signal.tf2ss(num, den) for num, den in zip(nums, dens, strict=True)]
    groups: dict[int, list[int]] = {}
    for k, (a, *_rest) in enumerate(ss):
        groups.setdefault(a.shape[0], []).append(k)
    for n, idx in groups.items():
        a, b, c, d = (np.stack([ss[k][i] for k in idx]) for i in range(4))
        x = np.zeros((len(idx), len(t), n))
        if len(t) > 1:
            m = np.zeros((len(idx), n + 1, n + 1))   # [[A dt, B dt], [0, 0]] (one input)
            m[:, :n, :n] = a * dt
            m[:, :n, n:] = b * dt
            exp_mt = linalg.expm(m.transpose(0, 2, 1))   # row-vector states: the transpose, as lsim
            ad, bd = exp_mt[:, :n, :n], exp_mt[:, n, :n]
            for i in range(1, len(t)):
                x[:, i] = (x[:, i - 1:i] @ ad)[:, 0] + bd
        out[idx] = (x @ c.transpose(0, 2, 1))[:, :, 0] + d[:, :, 0]
    return out


def closed_loop_poles_max_real(num_g: np.ndarray, den_g: np.ndarray, num_p: np.ndarray,
                               den_p: np.ndarray) -> np.ndarray:
    """Largest real part of the closed-loop poles for each plant (rows of num_p / den_p).

    The characteristic polynomials den_g den_p + num_g num_p of all plants at once; their roots
    by :func:`~workbench.design.family.roots_max_real` (one batched eigenvalue call, the numbers of
    ``np.roots``)."""
    m = num_p.shape[0]
    if m == 0:
        return np.full(0, -np.inf)
    num_g, den_g = _trim_lead(num_g), _trim_lead(den_g)
    rows = [np.polyadd(_polymul(den_g, den_p[i]), _polymul(num_g, num_p[i])) for i in range(m)]
    width = max(len(r) for r in rows)   # the products drop leading zeros: pad back (np.roots path)
    chars = np.zeros((m, width))
    for k, r in enumerate(rows):
        chars[k, width - len(r):] = r
    return roots_max_real(chars)


def _upper_row(name, value_db, limit_db, w, samples, unit="dB") -> CheckRow:
    """The worst case of value <= limit over (frequency, plant); both arrays (n_w, n)."""
    limit_db = np.broadcast_to(limit_db, value_db.shape)
    margin = limit_db - value_db
    i, j = np.unravel_index(np.argmin(margin), margin.shape)
    return CheckRow(spec=name, passed=bool(margin[i, j] >= 0), value=float(value_db[i, j]),
                    limit=float(limit_db[i, j]), margin=float(margin[i, j]), unit=unit,
                    omega_rad_s=float(w[i]), params=_params_at(samples, j))


@dataclass(frozen=True)
class CheckGrid:
    """The family on the dense check grid, computed once and reused by every :func:`check` of
    the same family and spec (loop-shaping rounds, the prefilter's verification, the paper's
    controller): frequencies ``omega_rad_s`` (n_omega,), the plant ``samples``, their responses
    ``response`` (n_omega, n_plants) and, with transfer functions, their coefficients."""

    omega_rad_s: np.ndarray
    omega_range_rad_s: tuple[float, float]
    samples: dict[str, np.ndarray]
    response: np.ndarray
    polys: tuple[np.ndarray, np.ndarray] | None
    corner_mask: np.ndarray
    key: tuple[object, ...] = field(repr=False)

    @classmethod
    def of(cls, family: PlantFamily, spec: Spec, *, n_omega: int = 600,
           omega_range_rad_s: tuple[float, float] | None = None, n_edge: int = 30, n_interior: int = 100,
           rng: np.random.Generator | None = None) -> CheckGrid:
        """The grid :func:`check` uses with these arguments (see there)."""
        if n_omega < 50:
            raise SpecError("n_omega", n_omega, "an integer >= 50 (>= 500 recommended)")
        w_design = np.asarray(spec.omegas_rad_s)
        if omega_range_rad_s is not None:
            lo, hi = omega_range_rad_s
        else:  # a decade around the design frequencies; a measured family stays on its grid
            r_lo, r_hi = family.response_range_rad_s()
            lo, hi = max(w_design.min() / 10, r_lo), min(w_design.max() * 10, r_hi)
        w = np.geomspace(lo, hi, n_omega)
        samples = family.samples(n_edge=n_edge, n_interior=n_interior,
                                 rng=np.random.default_rng(1) if rng is None else rng)
        P = family.response(w, samples)
        polys = family.polys(samples) if family.has_tf else None
        for arr in (w, P, *(polys or ())):
            arr.setflags(write=False)
        key = (id(family), spec.omegas_rad_s, n_omega, omega_range_rad_s, n_edge, n_interior)
        return cls(w, (float(lo), float(hi)), samples, P, polys, family.corner_mask(samples), key)


def check(family: PlantFamily, G: control.TransferFunction, F: control.TransferFunction | None, spec: Spec, *,
          n_omega: int = 600, omega_range_rad_s: tuple[float, float] | None = None, n_edge: int = 30,
          n_interior: int = 100, n_step_plants: int = 60, step_tol: float = 0.01, tol_db: float = 0.0,
          t_end_s: float | None = None, n_t: int = 1500, rng: np.random.Generator | None = None,
          grid: CheckGrid | None = None) -> CheckReport:
    """Verify controller ``G`` (duty per N) and prefilter ``F`` (unit-free, or None) over ``family``.

    Frequencies: ``n_omega`` log-spaced points over ``omega_range_rad_s`` (default: a decade
    below the lowest design frequency to a decade above the highest one). Family:
    ``family.samples(n_edge, n_interior, rng)``. Step responses of F T for ``n_step_plants``
    plants (the box corners first) over ``t_end_s`` (default 3 x the slowest of the Tl
    settling time and the spec settling time) must lie within the Tl/Tu step envelope widened by
    ``step_tol`` (fraction of the step). With ``F`` None, tracking is checked in its
    prefilter-free form (max |T| - min |T| over the family <= |Tu| - |Tl| dB). ``tol_db``
    relaxes every frequency-domain limit by that many dB. ``grid``: the family on the grid,
    precomputed by :meth:`CheckGrid.of` with the same arguments (then ``n_omega``,
    ``omega_range_rad_s``, ``n_edge``, ``n_interior`` and ``rng`` are taken from it).
    """
    if grid is None:
        grid = CheckGrid.of(family, spec, n_omega=n_omega, omega_range_rad_s=omega_range_rad_s,
                            n_edge=n_edge, n_interior=n_interior, rng=rng)
    elif grid.key[:2] != (id(family), spec.omegas_rad_s):
        raise SpecError("grid", "a grid of another family or spec", "CheckGrid.of(family, spec)")
    w = grid.omega_rad_s
    n_omega = len(w)
    lo, hi = grid.omega_range_rad_s
    samples = grid.samples
    n = len(next(iter(samples.values())))
    P = grid.response
    Gw = _freq(G, w)
    L = Gw[:, None] * P
    S = 1.0 / (1.0 + L)
    T = L * S
    tdb = _db(T)   # |T| in dB over (frequency, plant), used by several rows
    tdb_max, tdb_min = tdb.max(axis=1), tdb.min(axis=1)
    rows: list[CheckRow] = []
    freq_cols: dict[str, np.ndarray] = {"omega_rad_s": w}
    if spec.robust_stability_m is not None:
        v = tdb
        lim = np.full_like(v, 20 * math.log10(spec.robust_stability_m) + tol_db)
        # inside the range of its own design frequencies when it has them, else everywhere
        lim[~spec.applies("robust_stability", w)] = np.inf
        rows.append(_upper_row("robust_stability", v, lim, w, samples))
        freq_cols["t_max_db"] = tdb_max
        freq_cols["robust_stability_limit_db"] = lim[:, 0]
    for name, fn in (("sensitivity", lambda: S), ("input_disturbance", lambda: P * S),
                     ("control_effort", lambda: Gw[:, None] * S)):
        weight = getattr(spec, name)
        if weight is None:
            continue
        v = _db(fn())
        # outside the spec's own frequency range there is no limit
        lim_w = np.where(weight.applies(w), _db(weight.mag(w)) + tol_db, np.inf)
        lim = np.broadcast_to(lim_w[:, None], v.shape)
        rows.append(_upper_row(name, v, lim, w, samples))
        freq_cols[f"{name}_max_db"] = v.max(axis=1)
        freq_cols[f"{name}_limit_db"] = lim[:, 0]
    curves: dict = {"omega_rad_s": w, "t_db_max": tdb_max, "t_db_min": tdb_min}
    tr = spec.tracking
    if tr is not None:
        tu_db, tl_db = _db(tr.tu_mag(w)), _db(tr.tl_mag(w))
        curves.update(tu_db=tu_db, tl_db=tl_db)
        w_max = spec.tracking_omega_max_rad_s()
        band = (w <= w_max * (1 + 1e-12)) & (w >= (tr.omegas_rad_s[0] if tr.omegas_rad_s else 0.0) * (1 - 1e-9))
        if F is None:
            spread = tdb_max - tdb_min
            delta = tu_db - tl_db + tol_db
            marg = np.where(band, delta - spread, np.inf)
            i = int(np.argmin(marg))
            rows.append(CheckRow("tracking", bool(marg[i] >= 0), float(spread[i]), float(delta[i]),
                                 float(marg[i]), "dB", omega_rad_s=float(w[i]),
                                 note="prefilter-free form: max|T| - min|T| over the family"))
        else:
            ftdb = tdb + _db(_freq(F, w))[:, None]
            ftdb_max, ftdb_min = ftdb.max(axis=1), ftdb.min(axis=1)
            curves.update(ft_db_max=ftdb_max, ft_db_min=ftdb_min)
            m_up = (tu_db + tol_db)[:, None] - ftdb
            m_lo = ftdb - (tl_db - tol_db)[:, None]
            marg = np.where(band[:, None], np.minimum(m_up, m_lo), np.inf)
            i, j = (int(v) for v in np.unravel_index(np.argmin(marg), marg.shape))
            upper = m_up[i, j] <= m_lo[i, j]
            rows.append(CheckRow("tracking", bool(marg[i, j] >= 0), float(ftdb[i, j]),
                                 float(tu_db[i] if upper else tl_db[i]), float(marg[i, j]), "dB",
                                 omega_rad_s=float(w[i]), params=_params_at(samples, j),
                                 note="|F T| above |Tu|" if upper else "|F T| below |Tl|"))
            freq_cols["ft_max_db"] = ftdb_max
            freq_cols["ft_min_db"] = ftdb_min
        freq_cols["tu_db"] = tu_db
        freq_cols["tl_db"] = tl_db
    # closed-loop stability of every sample
    if family.has_tf:
        num_g, den_g = tf_coeffs(G)
        assert grid.polys is not None
        num_p, den_p = grid.polys
        re = closed_loop_poles_max_real(num_g, den_g, num_p, den_p)
        j_re = int(np.argmax(re))
        rows.append(CheckRow("closed_loop_stability", bool(re[j_re] < -1e-9), float(re[j_re]), 0.0,
                             float(-re[j_re]), "1/s", params=_params_at(samples, j_re),
                             note=f"{int(np.sum(re >= -1e-9))} of {n} sampled plants unstable"))
    else:
        re = np.full(n, np.nan)
        rows.append(CheckRow("closed_loop_stability", False, float("nan"), 0.0, float("nan"), "1/s",
                             checked=False, note="family has no transfer functions: poles not checked"))
    # step responses of F T over the family
    if tr is not None and F is not None and family.has_tf:
        rows.extend(_step_rows(grid, G, F, tr, re, n_step_plants, step_tol, t_end_s, n_t, curves))
    checked = [r for r in rows if r.checked]
    report = CheckReport(passed=all(r.passed for r in checked), rows=tuple(rows), n_plants=n, n_omega=n_omega,
                         omega_range_rad_s=(float(lo), float(hi)), per_frequency=pd.DataFrame(freq_cols),
                         curves=curves)
    log.info("check: %s (%d plants, %d frequencies)", "passed" if report.passed else "FAILED", n, n_omega)
    return report


def step_response(num: np.ndarray, den: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The step response of ``num/den`` on the uniform grid ``t`` from 0 (:func:`step_responses`)."""
    return step_responses([num], [den], t)[0]


def _step_rows(grid: CheckGrid, G: control.TransferFunction, F: control.TransferFunction, tr: Tracking,
               re: np.ndarray, n_step_plants: int, step_tol: float, t_end_s: float | None, n_t: int,
               curves: dict[str, np.ndarray]) -> list[CheckRow]:
    samples = grid.samples
    n_corner = 2 ** len(samples)
    # the corners come first in the edge sampling only after np.unique; pick them explicitly
    is_corner = grid.corner_mask
    order = np.concatenate([np.nonzero(is_corner)[0][:n_corner], np.nonzero(~is_corner)[0]])
    if n_step_plants < len(order):
        rest = order[n_corner:]
        pick = rest[np.linspace(0, len(rest) - 1, max(0, n_step_plants - n_corner)).astype(int)]
        order = np.concatenate([order[:n_corner], pick])
    order = order[re[order] < -1e-9]
    t, y_l, y_u = tracking_steps(tr, n_t, t_end_s)
    y_l, y_u = y_l.copy(), y_u.copy()
    num_g, den_g = tf_coeffs(G)
    num_f, den_f = tf_coeffs(F)
    assert grid.polys is not None
    num_p, den_p = grid.polys
    # F T = F G P / (den_g den_p + num_g num_p) of every plant simulated, the recurrences stepped together
    y_all = step_responses([_polymul(num_f, _polymul(num_g, num_p[j])) for j in order],
                           [_polymul(den_f, np.polyadd(_polymul(den_g, den_p[j]), _polymul(num_g, num_p[j])))
                            for j in order], t)
    ys = list(y_all)
    worst: dict[str, tuple[float, int | None, float | None]] = {
        "envelope": (-np.inf, None, None), "overshoot": (-np.inf, None, None),
        "settling": (-np.inf, None, None), "sse": (-np.inf, None, None)}
    for j, y in zip(order, ys, strict=True):
        _, exc, t_w = timeresp.inside_envelope(t, y, y_l, y_u, 0.0)
        # the metrics the rows report (those of timeresp.step_metrics, without its rise time and IAE)
        for key, val, tt in (("envelope", exc, t_w), ("overshoot", timeresp.overshoot(t, y, 0.0, 1.0), None),
                             ("settling", timeresp.settling_time(t, y, 0.0, 1.0), None),
                             ("sse", timeresp.steady_state_error(t, y, 0.0, 1.0), None)):
            if val > worst[key][0]:
                worst[key] = (val, int(j), tt)
    rows = []
    if not ys:
        return [CheckRow("step_envelope", False, float("nan"), step_tol, float("nan"), "fraction",
                         note="no stable plant to simulate")]
    curves.update(step_t_s=t, step_y_min=y_all.min(axis=0), step_y_max=y_all.max(axis=0), step_tl=y_l,
                  step_tu=y_u)
    v, j, tt = worst["envelope"]
    rows.append(CheckRow("step_envelope", bool(v <= step_tol), float(v), float(step_tol), float(step_tol - v),
                         "fraction", t_s=tt, params=_params_at(samples, j),
                         note=f"largest excursion outside the Tl/Tu step envelope over {len(ys)} plants"))
    for key, name, limit in (("overshoot", "overshoot", tr.overshoot_max),
                             ("settling", "settling_time", tr.settling_time_s),
                             ("sse", "steady_state_error", tr.steady_state_error_max)):
        v, j, _ = worst[key]
        unit = "s" if key == "settling" else "fraction"
        if limit is None:
            rows.append(CheckRow(name, True, float(v), float("nan"), float("nan"), unit,
                                 params=_params_at(samples, j), checked=False, note="no limit in the spec"))
        else:
            rows.append(CheckRow(name, bool(v <= limit), float(v), float(limit), float(limit - v), unit,
                                 params=_params_at(samples, j)))
    return rows
