"""Discretisation of G and F, the JSON form for ``controller.json``, and a realisation with
anti-windup implementing the ``Controller`` protocol of :mod:`workbench.rig.base`.

Anti-windup (Astrom & Wittenmark, *Computer-Controlled Systems*, observer form): the controller
A(q) u = B(q) e is run as

    A_aw(q) v = B(q) e + (A_aw(q) - A(q)) u,    u = sat(v),

where A_aw is A with every root on or outside the unit circle (the integrator z = 1) replaced by
the stable root ``aw_pole`` (default exp(-ts / 0.05 s)). In the linear range u = v and this is
exactly A u = B e (the correction term is identically zero, so the realisation equals
``scipy.signal.lfilter(b, a, e)``); when the duty saturates, the controller state follows the
applied duty through the stable A_aw instead of integrating the error: no windup. With
``anti_windup=False`` A_aw = A (the plain filter, then clipped).

Difference equations use q^-1 coefficients: ``a[0] = 1``, ``y_k = sum b_i x_{k-i} - sum_{i>=1}
a_i y_{k-i}``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from workbench.design.errors import SpecError


def ordered_dot(a: np.ndarray, b: np.ndarray) -> float:
    """``a . b`` summed in index order from 0, each product and each sum rounded on its own.

    The controllers' arithmetic: the same on every CPU (BLAS picks its ``ddot`` kernel by CPU,
    and some fuse multiply-adds or split the sum while others do not) and the same as the
    compiled closed loop (:mod:`workbench.rig.closed_loop`), so the two give identical samples."""
    acc = 0.0
    for x, y in zip(a.tolist(), b.tolist(), strict=True):
        acc += x * y
    return acc


@dataclass(frozen=True)
class DiscreteFilter:
    """A discrete transfer function b(q^-1)/a(q^-1) at ``ts_s`` with a[0] = 1."""

    b: tuple[float, ...]
    a: tuple[float, ...]
    ts_s: float
    method: str = "tustin"
    prewarp_rad_s: float | None = None

    def __post_init__(self) -> None:
        a = np.asarray(self.a, dtype=float)
        b = np.asarray(self.b, dtype=float)
        if len(a) == 0 or a[0] == 0 or not np.all(np.isfinite(a)) or not np.all(np.isfinite(b)):
            raise SpecError("a", self.a, "finite coefficients with a[0] != 0")
        object.__setattr__(self, "b", tuple(float(v) for v in b / a[0]))
        object.__setattr__(self, "a", tuple(float(v) for v in a / a[0]))

    def dc_gain(self) -> float:
        return float(np.sum(self.b) / np.sum(self.a)) if abs(np.sum(self.a)) > 1e-15 else float("inf")

    def to_dict(self) -> dict:
        return {"b": list(self.b), "a": list(self.a), "ts_s": self.ts_s, "method": self.method,
                "prewarp_rad_s": self.prewarp_rad_s}

    @classmethod
    def from_dict(cls, d: dict) -> DiscreteFilter:
        """The inverse of :meth:`to_dict` (``method`` defaults to tustin)."""
        return cls(tuple(d["b"]), tuple(d["a"]), float(d["ts_s"]), d.get("method", "tustin"),
                   d.get("prewarp_rad_s"))


def discretise_filter(sys: control.TransferFunction, ts_s: float, method: str = "tustin",
                      prewarp_rad_s: float | None = None) -> DiscreteFilter:
    """``sys`` at ``ts_s`` by ``tustin`` (optionally prewarped at ``prewarp_rad_s``) or ``zoh``."""
    if method not in ("tustin", "zoh"):
        raise SpecError("method", method, "one of tustin, zoh")
    if not (ts_s > 0 and math.isfinite(ts_s)):
        raise SpecError("ts_s", ts_s, "a sample period > 0 s")
    if prewarp_rad_s is not None and (method != "tustin" or not 0 < prewarp_rad_s < math.pi / ts_s):
        raise SpecError("prewarp_rad_s", prewarp_rad_s, f"a frequency in (0, {math.pi / ts_s:g}) rad/s, Tustin only")
    kw = {"prewarp_frequency": prewarp_rad_s} if prewarp_rad_s is not None else {}
    d = control.sample_system(sys, ts_s, method=method, **kw)
    num = np.asarray(d.num[0][0], dtype=float)
    den = np.asarray(d.den[0][0], dtype=float)
    # z-polynomials -> q^-1 coefficients: pad the numerator to the denominator's length
    num = np.r_[np.zeros(len(den) - len(num)), num]
    return DiscreteFilter(tuple(num), tuple(den), float(ts_s), method, prewarp_rad_s)


def inverse_tustin(num_z: list[float] | np.ndarray, den_z: list[float] | np.ndarray,
                   ts_s: float) -> tuple[list[float], list[float]]:
    """The continuous num(s)/den(s) whose Tustin discretisation at ``ts_s`` is num(z)/den(z)
    (coefficients highest power first): z = (1 + s ts/2)/(1 - s ts/2), both polynomials brought
    to the common degree with (1 - s ts/2)^n. Exact as an algebraic map: the response at omega
    equals the discrete one at the warped frequency (2/ts) atan(omega ts/2). A pole at z = -1 has
    no continuous equivalent (:class:`SpecError`)."""
    if not (ts_s > 0 and math.isfinite(ts_s)):
        raise SpecError("ts_s", ts_s, "a sample period > 0 s")
    n = max(len(num_z), len(den_z)) - 1
    plus, minus = np.array([ts_s / 2, 1.0]), np.array([-ts_s / 2, 1.0])

    def sub(c: list[float] | np.ndarray) -> np.ndarray:
        c = [0.0] * (n + 1 - len(c)) + [float(v) for v in c]
        out = np.zeros(n + 1)
        for i, ck in enumerate(c):          # ck multiplies z^(n - i)
            k = n - i
            term = np.polymul(np.poly1d(plus) ** k, np.poly1d(minus) ** (n - k)).coeffs
            out[n + 1 - len(term):] += ck * term
        return out

    num_s, den_s = np.trim_zeros(sub(num_z), "f"), np.trim_zeros(sub(den_z), "f")
    if len(den_s) == 0 or abs(den_s[0]) < 1e-12 * np.max(np.abs(den_s)) or len(num_s) > len(den_s):
        raise SpecError("den_z", list(den_z), "a discrete transfer function without a pole at z = -1 "
                        "(it has no continuous, inverse Tustin, equivalent)")
    return [float(v) for v in num_s], [float(v) for v in den_s]


def _tf_dict(sys: control.TransferFunction) -> dict:
    return {"num": [float(v) for v in sys.num[0][0]], "den": [float(v) for v in sys.den[0][0]]}


def controller_dict(G: control.TransferFunction, F: control.TransferFunction | None, ts_s: float, *,
                    method: str = "tustin", prewarp_rad_s: float | None = None,
                    structure_params: dict | None = None, units: dict | None = None) -> dict:
    """The JSON-safe content of ``controller.json``: G and F continuous (num/den) and discrete
    (b, a at ``ts_s``), and the structure parameters."""
    out = {"ts_s": float(ts_s), "method": method, "prewarp_rad_s": prewarp_rad_s,
           "units": units or {"G": "duty per N", "F": "1 (force to force)"},
           "G": {"continuous": _tf_dict(G), "discrete": discretise_filter(G, ts_s, method, prewarp_rad_s).to_dict()}}
    if F is not None:
        out["F"] = {"continuous": _tf_dict(F), "discrete": discretise_filter(F, ts_s, method, prewarp_rad_s).to_dict()}
    if structure_params is not None:
        out["structure"] = structure_params
    return out


def filter_from_dict(d: dict) -> DiscreteFilter:
    """:meth:`DiscreteFilter.from_dict` (kept for the callers in the pipelines)."""
    return DiscreteFilter.from_dict(d)


class QftController:
    """The two-degree-of-freedom QFT controller u = G (F r - y), duty-limited, with anti-windup.

    ``g_discrete``: the controller (duty per N); ``f_discrete``: the prefilter (or None);
    ``duty_limits``: (lo, hi); ``anti_windup``: observer form (module docstring) or plain;
    ``aw_pole``: the root replacing the integrator in A_aw (default exp(-ts / 0.05 s)).
    After each :meth:`step`, ``duty_unsat`` is the unsaturated output v of that sample (the
    returned duty is its clipped value) and ``saturated`` tells whether they differ; after
    :meth:`reset` it is the clipped initial duty.
    """

    def __init__(self, g_discrete: DiscreteFilter, f_discrete: DiscreteFilter | None = None, *,
                 duty_limits: tuple[float, float] = (-1.0, 1.0), anti_windup: bool = True,
                 aw_pole: float | None = None) -> None:
        lo, hi = duty_limits
        if not lo < hi:
            raise SpecError("duty_limits", duty_limits, "lo < hi")
        if f_discrete is not None and abs(f_discrete.ts_s - g_discrete.ts_s) > 1e-12:
            raise SpecError("f_discrete.ts_s", f_discrete.ts_s, f"the controller's ts_s = {g_discrete.ts_s}")
        self._ts = g_discrete.ts_s
        self.duty_limits = (float(lo), float(hi))
        a = np.asarray(g_discrete.a)
        b = np.asarray(g_discrete.b)
        b = np.r_[b, np.zeros(max(0, len(a) - len(b)))]
        a = np.r_[a, np.zeros(max(0, len(b) - len(a)))]
        self._b, self._a = b, a
        if anti_windup:
            lam = math.exp(-self._ts / 0.05) if aw_pole is None else float(aw_pole)
            if not 0 <= lam < 1:
                raise SpecError("aw_pole", aw_pole, "a root in [0, 1)")
            roots = np.roots(a)
            roots = np.where(np.abs(roots) >= 1 - 1e-6, lam, roots)
            c = np.real(np.poly(roots)) if len(roots) else np.array([1.0])
        else:
            c = a.copy()
        self._c = c
        self._fb = np.asarray(f_discrete.b) if f_discrete is not None else np.array([1.0])
        self._fa = np.asarray(f_discrete.a) if f_discrete is not None else np.array([1.0])
        n = len(a)
        self._e = np.zeros(n)      # e_k, e_{k-1}, ...
        self._u = np.zeros(n)      # u_k, u_{k-1}, ... (saturated)
        self._v = np.zeros(n)      # v_k, ... (unsaturated)
        self._r = np.zeros(len(self._fb))
        self._rf = np.zeros(len(self._fa))
        self.saturated = False
        self.duty_unsat = 0.0

    @property
    def ts_s(self) -> float:
        return self._ts

    def coefficients(self) -> dict[str, tuple[float, ...] | float | tuple[float, float]]:
        """The realisation's coefficients (q^-1, leading 1 in ``a``, ``c``, ``fa``): controller
        ``b``, ``a``, the anti-windup observer polynomial ``c`` (= ``a`` without anti-windup),
        prefilter ``fb``, ``fa``, ``duty_limits`` and ``ts_s`` -- what the exports of
        :mod:`workbench.design.export` write."""
        return {"b": tuple(float(v) for v in self._b), "a": tuple(float(v) for v in self._a),
                "c": tuple(float(v) for v in self._c), "fb": tuple(float(v) for v in self._fb),
                "fa": tuple(float(v) for v in self._fa), "duty_limits": self.duty_limits, "ts_s": self._ts}

    def reset(self, r_n: float, y_n: float, u0: float) -> None:
        """States at equilibrium: the prefilter at rest at ``r_n``, past duties ``u0``; so a zero
        error (``r_n == y_n``) keeps the duty at ``u0`` (bumpless)."""
        dc = float(np.sum(self._fb) / np.sum(self._fa))
        self._r[:] = r_n
        self._rf[:] = dc * r_n
        self._e[:] = dc * r_n - y_n
        u0c = float(np.clip(u0, *self.duty_limits))
        self._u[:] = u0c
        self._v[:] = u0c
        self.saturated = False
        self.duty_unsat = u0c

    def step(self, r_n: float, y_n: float) -> float:
        """One sample: set-point and measured force (N) -> saturated duty."""
        self._r = np.roll(self._r, 1)
        self._r[0] = r_n
        self._rf = np.roll(self._rf, 1)
        self._rf[0] = ordered_dot(self._fb, self._r) - ordered_dot(self._fa[1:], self._rf[1:])
        self._e = np.roll(self._e, 1)
        self._e[0] = self._rf[0] - y_n
        self._u = np.roll(self._u, 1)
        self._v = np.roll(self._v, 1)
        v = (ordered_dot(self._b, self._e) - ordered_dot(self._a[1:], self._u[1:])
             + ordered_dot(self._c[1:], self._u[1:] - self._v[1:]))
        u = min(max(v, self.duty_limits[0]), self.duty_limits[1])
        self.saturated = u != v
        self.duty_unsat = v
        self._v[0] = v
        self._u[0] = u
        return u

    def to_state_space(self) -> dict[str, np.ndarray | float]:
        """The realisation of :meth:`step` as plain arrays, for the rig's compiled closed loop
        (the fields of ``workbench.rig.closed_loop.ControllerStateSpace``).

        The states are the past values of the difference equations above (direct form I), so the
        bumpless :meth:`reset` is exact and the compiled loop sums the same products in the same
        groups as :meth:`step`: prefilter x_f = [r_{k-1}, ..., rf_{k-1}, ...] with

            r_f = (fb . [r_k, r_{k-1}, ...]) - (fa[1:] . [rf_{k-1}, ...]),

        controller x = [e_{k-1}, ..., u_{k-1}, ..., (u - v)_{k-1}, ...] with inputs (r_f, y, e)

            v_k = (b . [e_k, e_{k-1}, ...] - a[1:] . [u_{k-1}, ...]) + c[1:] . [(u - v)_{k-1}, ...]

        (the observer-form anti-windup), and e_k, u_k, u_k - v_k shift in.
        """
        fb, fa = self._fb, self._fa
        mr, mf = len(fb) - 1, len(fa) - 1
        nf = mr + mf
        f_a = np.zeros((nf, nf))
        f_b = np.zeros(nf)
        f_e = np.zeros(nf)
        f_c = np.zeros((2, nf))
        f_c[0, :mr] = fb[1:]
        f_c[1, mr:] = fa[1:]
        if mr:
            f_b[0] = 1.0               # r_k shifts in
        if mf:
            f_e[mr] = 1.0              # r_f,k shifts in
        for i in range(1, mr):
            f_a[i, i - 1] = 1.0
        for i in range(1, mf):
            f_a[mr + i, mr + i - 1] = 1.0
        dc = float(np.sum(self._fb) / np.sum(self._fa))
        f_x0 = np.r_[np.ones(mr), np.full(mf, dc)]
        b, a, c = self._b, self._a, self._c
        m = len(a) - 1
        n = 3 * m
        ss_a = np.zeros((n, n))
        ss_b = np.zeros((n, 3))
        ss_c = np.zeros((3, n))
        b_u = np.zeros(n)
        b_aw = np.zeros(n)
        x0 = np.zeros((n, 3))
        if m:
            ss_c[0, :m] = b[1:]
            ss_c[1, m:2 * m] = a[1:]
            ss_c[2, 2 * m:] = c[1:]
            ss_b[0, 2] = 1.0           # e_k shifts in
            b_u[m] = 1.0               # u_k
            b_aw[2 * m] = 1.0          # u_k - v_k
            x0[:m] = (dc, -1.0, 0.0)   # e = dc r0 - y0
            x0[m:2 * m, 2] = 1.0       # u = u0 (and u - v = 0)
        for block in range(3):
            for i in range(1, m):
                ss_a[block * m + i, block * m + i - 1] = 1.0
        return {"ts_s": self._ts, "duty_min": self.duty_limits[0], "duty_max": self.duty_limits[1],
                "f_a": f_a, "f_b": f_b, "f_c": f_c, "f_d": float(fb[0]), "f_e": f_e, "f_x0": f_x0,
                "a": ss_a, "b": ss_b, "c": ss_c, "d": np.array([0.0, 0.0, b[0]]),
                "b_v": np.zeros(n), "b_u": b_u, "b_aw": b_aw, "x0": x0, "hold": np.zeros(n, dtype=bool),
                "x_min": np.full(n, -np.inf), "x_max": np.full(n, np.inf)}
