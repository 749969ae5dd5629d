"""Prefilter design: F placing |F T| inside [|Tl|, |Tu|] over the family, verified in time.

Given G, the closed loops T = L/(1+L) over a family sample give, on a dense grid up to the
tracking band edge, the admissible band for |F|:  20log|Tl| - min 20log|T| <= 20log|F| <=
20log|Tu| - max 20log|T|. The prefilter ``F(s) = prod(s/z + 1) / (prod(s/p + 1)
prod(s^2/wn^2 + 2 zeta s/wn + 1))`` (unit DC gain) minimises the squared band violation (dB) plus
the squared excursions of the step responses of F T outside the Tl/Tu step envelope (and beyond
the settling and overshoot targets) for a subset of plants. The step responses of F T are
computed by filtering the precomputed step responses of T through F (Tustin at the simulation
step), so each evaluation is cheap. Search: a Sobol sample, then Nelder-Mead from the best points.
The result is verified by :func:`workbench.design.check`.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import control
import numpy as np
from scipy import optimize, signal
from scipy.stats import qmc

from workbench.design._check import CheckGrid, CheckReport, check, step_responses, tf_coeffs, tracking_steps
from workbench.design._starts import run_starts
from workbench.design.errors import DesignError, SpecError
from workbench.design.family import PlantFamily
from workbench.design.spec import Spec

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PrefilterResult:
    """``F`` (unit-free), its zeros/poles, the objective reached and the full check."""

    F: control.TransferFunction
    real_zeros_rad_s: tuple[float, ...]
    real_poles_rad_s: tuple[float, ...]
    complex_poles: tuple[tuple[float, float], ...]
    objective: float
    check: CheckReport | None
    elapsed_s: float

    def structure_params(self) -> dict:
        return {"real_zeros_rad_s": list(self.real_zeros_rad_s), "real_poles_rad_s": list(self.real_poles_rad_s),
                "complex_poles": [{"wn_rad_s": w, "zeta": z} for w, z in self.complex_poles]}


class Tustin:
    """``scipy.signal.bilinear(b, a, fs)`` for many (b, a) of one order ``n``, bit for bit.

    scipy builds the powers of (z + 1) / sqrt(2 fs) and (z - 1) sqrt(2 fs) with
    ``numpy.polynomial`` on every call (most of the prefilter search's time); they depend only
    on ``fs`` and ``n``, so they are built here once, the same way, and each call does what
    scipy then does: (b_q (z+1)^(n-q)/.. ) (z-1)^q/.., summed in order, normalised by the
    leading denominator coefficient. ``tests/design/test_prefilter.py`` checks the equality."""

    def __init__(self, fs: float, n: int) -> None:
        fac = np.sqrt(fs * 2)
        zp1 = np.polynomial.Polynomial((+1, 1)) / fac
        zm1 = np.polynomial.Polynomial((-1, 1)) * fac
        self.n = n
        self.plus = [(zp1 ** (n - q)).coef for q in range(n + 1)]
        self.minus = [(zm1 ** q).coef for q in range(n + 1)]

    def _poly(self, c: np.ndarray) -> np.ndarray:
        acc: np.ndarray = np.zeros(1)
        for q, c_q in enumerate(c[::-1]):   # Polynomial(c_q * plus_q) * minus_q, then the sum
            term = np.convolve(c_q * self.plus[q], self.minus[q])
            if len(term) > len(acc):
                term[:len(acc)] += acc
                acc = term
            else:
                acc[:len(term)] += term
        nz = np.nonzero(acc)[0]   # numpy.polynomial trims zero high-order coefficients
        return acc[:nz[-1] + 1] if len(nz) else acc[:1]

    def __call__(self, b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b, a = np.trim_zeros(np.atleast_1d(b), "f"), np.trim_zeros(np.atleast_1d(a), "f")
        if max(len(a), len(b)) - 1 != self.n:
            raise ValueError(f"order {max(len(a), len(b)) - 1}, built for {self.n}")
        num = self._poly(b)[::-1]
        den = np.trim_zeros(self._poly(a)[::-1], "f")
        num, den = num / den[0], den / den[0]
        lead = 0
        while lead < len(num) - 1 and abs(num[lead]) <= 1e-14:
            lead += 1
        return num[lead:], den


def _build(x: np.ndarray, n_z: int, n_p: int, n_c: int):
    rz = tuple(10 ** x[:n_z])
    rp = tuple(10 ** x[n_z:n_z + n_p])
    cp = tuple((10 ** x[n_z + n_p + 2 * i], x[n_z + n_p + 2 * i + 1]) for i in range(n_c))
    num = np.array([1.0])
    den = np.array([1.0])
    for z in rz:
        num = np.polymul(num, [1 / z, 1.0])
    for p in rp:
        den = np.polymul(den, [1 / p, 1.0])
    for wn, zeta in cp:
        den = np.polymul(den, [1 / wn**2, 2 * zeta / wn, 1.0])
    return num, den, rz, rp, cp


def _nelder_mead(objective, x0: np.ndarray, maxfev: int) -> tuple[np.ndarray, float]:
    """One start of the prefilter search: (end point, objective there)."""
    res = optimize.minimize(objective, x0, method="Nelder-Mead", options={"maxfev": maxfev, "xatol": 1e-5,
                                                                          "fatol": 1e-12})
    return res.x, float(res.fun)


def prefilter(family: PlantFamily, G: control.TransferFunction, spec: Spec, *, n_real_zeros: int = 1, n_real_poles: int = 1,
              n_complex_poles: int = 1, seed: int = 0, n_init: int = 256, n_starts: int = 3,
              maxfev: int = 800, n_omega: int = 300, n_time_plants: int = 40, n_t: int = 1500,
              time_weight: float = 1e4, band_margin_db: float = 0.1,
              verify: bool = True, grid: CheckGrid | None = None, workers: int = 1) -> PrefilterResult:
    """Design the prefilter for ``G`` over ``family`` (see the module docstring).

    ``band_margin_db`` keeps |F| that far inside the band (the dense check uses more plants);
    ``time_weight`` weighs the step-response terms against the band violation. ``grid``: the
    family on the check grid (:meth:`CheckGrid.of`) for the verification, if already computed.
    ``workers``: processes for the Nelder-Mead starts (:mod:`workbench.design._starts`; the
    result is the same for any number).
    Raises :class:`SpecError` when the spec has no tracking part, :class:`DesignError` when the
    relative degree of F would be < 1.
    """
    tr = spec.tracking
    if tr is None:
        raise SpecError("tracking", None, "a tracking spec to design a prefilter for")
    if n_real_poles + 2 * n_complex_poles <= n_real_zeros:
        raise DesignError("the prefilter must be strictly proper", reason="improper_prefilter")
    t0 = time.perf_counter()
    w_design = np.asarray(spec.omegas_rad_s)
    w_max = spec.tracking_omega_max_rad_s()
    w = np.geomspace(w_design.min() / 10, w_max, n_omega)
    samples = family.samples(n_edge=12, n_interior=40, rng=np.random.default_rng(2))
    P = family.response(w, samples)
    num_g, den_g = tf_coeffs(G)
    Gw = np.polyval(num_g, 1j * w) / np.polyval(den_g, 1j * w)
    L = Gw[:, None] * P
    tdb = 20 * np.log10(np.abs(L / (1 + L)))
    hi_db = 20 * np.log10(tr.tu_mag(w)) - tdb.max(axis=1) - band_margin_db
    lo_db = 20 * np.log10(tr.tl_mag(w)) - tdb.min(axis=1) + band_margin_db
    # time domain: step responses of T for a subset of plants (corners first)
    t, y_l, y_u = tracking_steps(tr, n_t)   # the check's window and its kept responses
    dt = t[1] - t[0]
    n = len(next(iter(samples.values())))
    corner = family.corner_mask(samples)
    idx = np.concatenate([np.nonzero(corner)[0], np.nonzero(~corner)[0][::max(1, n // n_time_plants)]])
    idx = idx[:n_time_plants]
    num_p, den_p = family.polys(samples)
    num_t = [np.polymul(num_g, num_p[j]) for j in idx]  # T = G P / (1 + G P) of each plant
    ty = step_responses(num_t, [np.polyadd(np.polymul(den_g, den_p[j]), n_j) for j, n_j in zip(idx, num_t, strict=True)],
                        t)
    # "impulse" of T steps: filter the step of T through F <=> step of F T
    n_z, n_p, n_c = n_real_zeros, n_real_poles, n_complex_poles
    lo_f, hi_f = math.log10(w_design.min()), math.log10(w_max) + 0.5
    lo = np.r_[[lo_f] * (n_z + n_p), np.tile([lo_f, 0.4], n_c)]
    hi = np.r_[[hi_f] * (n_z + n_p), np.tile([hi_f, 1.5], n_c)]
    ts_target = tr.settling_time_s
    os_target = tr.overshoot_max

    tustin = Tustin(1.0 / dt, max(n_z, n_p + 2 * n_c))

    def objective(x):
        x = np.clip(x, lo, hi)
        num, den, *_ = _build(x, n_z, n_p, n_c)
        fdb = 20 * np.log10(np.abs(np.polyval(num, 1j * w) / np.polyval(den, 1j * w)))
        jf = 100 * np.mean(np.clip(fdb - hi_db, 0, None) ** 2 + np.clip(lo_db - fdb, 0, None) ** 2)
        b, a = tustin(num, den)
        y = signal.lfilter(b, a, ty, axis=1)
        exc = np.maximum(y_l - y, y - y_u)
        jt = np.mean(np.clip(exc, 0, None) ** 2) * time_weight
        if os_target is not None:
            jt += time_weight * np.sum(np.clip(y.max(axis=1) - 1 - os_target * 0.95, 0, None) ** 2)
        if ts_target is not None:
            late = t > 0.9 * ts_target
            jt += time_weight * np.mean(np.clip(np.abs(y[:, late] - 1) - 0.016, 0, None) ** 2)
        return float(jf + jt)

    sob = qmc.Sobol(len(lo), scramble=True, seed=seed)
    xs = lo + (hi - lo) * sob.random(n_init)
    f = np.array([objective(x) for x in xs])
    order = np.argsort(f)
    best_x, best_f = xs[order[0]], f[order[0]]
    # the starts side by side in `workers` processes, reduced in their order (the same result)
    for x_end, f_end in run_starts(_nelder_mead, objective, [(xs[i], maxfev) for i in order[:n_starts]],
                                   workers=workers):
        if f_end < best_f:
            best_x, best_f = np.clip(x_end, lo, hi), f_end
    num, den, rz, rp, cp = _build(best_x, n_z, n_p, n_c)
    F = control.tf(list(num), list(den))
    report = check(family, G, F, spec, grid=grid) if verify else None
    return PrefilterResult(F=F, real_zeros_rad_s=tuple(float(v) for v in rz), real_poles_rad_s=tuple(float(v) for v in rp),
                           complex_poles=tuple((float(a), float(b)) for a, b in cp), objective=float(best_f),
                           check=report, elapsed_s=time.perf_counter() - t0)
