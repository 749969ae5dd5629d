"""Process-model structures and their exact zero-order-hold simulation.

A structure name follows MATLAB's ``idproc``: ``P1`` or ``P2`` followed by any of the letters
``D`` (dead time), ``Z`` (a zero) and ``U`` (underdamped pair, ``P2`` only), e.g. ``P2``,
``P2D``, ``P2Z``, ``P2DZ``, ``P2U``, ``P1D``::

    P1   K / (1 + T1 s)
    P2   K / ((1 + T1 s)(1 + T2 s))                 here T1 <= T2 (T1 the fast pole)
    P2Z  K (1 + Tz s) / ((1 + T1 s)(1 + T2 s))
    P2U  K / (1 + 2 zeta s / wn + s^2 / wn^2)
    ...D the same times exp(-Td s)

Conventions used everywhere in :mod:`workbench.ident`:

* ``u[k]`` is held constant over ``[k Ts, (k+1) Ts)`` (zero-order hold) and ``y[k]`` is the
  output sampled at ``k Ts`` (MATLAB ``iddata`` with ``InterSample='zoh'``). A rig
  :class:`~workbench.rig.base.Recording` stores the duty held over the period that *ends* at
  sample k, so align it with :func:`align_rig_convention` first.
* The continuous state is in observable canonical form with ``y = x[0]``: ``x0[0]`` is the
  initial output deviation from the offset (N for a force), ``x0[1]`` (second order) is
  ``dy/dt(0) + a1 y(0) - b1 u(0)`` for the monic denominator ``s^2 + a1 s + a2`` and numerator
  ``b1 s + b2``.
* Dead time ``Td = d Ts + tau`` with integer ``d >= 0`` and ``0 <= tau < Ts`` is exact (modified
  z-transform): ``x[k+1] = Phi x[k] + G0 u[k-d] + G1 u[k-d-1]`` with
  ``G0 = int_0^{Ts-tau} e^{A s} ds B`` and ``G1 = e^{A (Ts-tau)} int_0^{tau} e^{A s} ds B``.
  Inputs before the first sample are taken equal to ``u[0]``.
* The simulation is the closed-form discretisation (``scipy.linalg.expm`` of the augmented
  matrix) run with ``scipy.signal.lfilter``; the free response ``C Phi^k x0`` is the impulse
  response of ``z C (zI - Phi)^-1 x0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from .errors import IdentDataError

_LETTERS = frozenset("DZU")


@dataclass(frozen=True)
class ModelStructure:
    """A parsed process-model structure name (``P2D`` -> order 2, delay)."""

    name: str
    order: int
    delay: bool
    zero: bool
    underdamped: bool

    @classmethod
    def parse(cls, name: str) -> ModelStructure:
        """Parse ``P1``, ``P2``, ``P2D``, ``P2Z``, ``P2DZ``, ``P2U``, ``P1D``, ... (case-insensitive).

        Raises:
            IdentDataError: an unknown structure (``reason='bad_argument'``, ``field='structure'``).
        """
        if isinstance(name, ModelStructure):
            return name
        text = str(name).upper()
        allowed = "P1, P2 followed by any of D, Z, U (U and Z need P2), e.g. P2, P2D, P2Z, P2DZ, P2U, P1D"
        if len(text) < 2 or text[0] != "P" or text[1] not in "12":
            raise IdentDataError(f"structure = {name!r} is not allowed: expected {allowed}",
                                 reason="bad_argument", field="structure")
        letters = text[2:]
        if set(letters) - _LETTERS or len(set(letters)) != len(letters):
            raise IdentDataError(f"structure = {name!r} is not allowed: expected {allowed}",
                                 reason="bad_argument", field="structure")
        order = int(text[1])
        zero, under = "Z" in letters, "U" in letters
        if order == 1 and (zero or under):
            raise IdentDataError(f"structure = {name!r} is not allowed: expected {allowed}",
                                 reason="bad_argument", field="structure")
        canon = f"P{order}" + ("D" if "D" in letters else "") + ("Z" if zero else "") + ("U" if under else "")
        return cls(name=canon, order=order, delay="D" in letters, zero=zero, underdamped=under)


def denominator(structure: ModelStructure, poles: dict[str, float]) -> np.ndarray:
    """Continuous denominator coefficients (descending powers of s, constant term 1)."""
    if structure.order == 1:
        return np.array([poles["t1_s"], 1.0])
    if structure.underdamped:
        wn, zeta = poles["wn_rad_s"], poles["zeta"]
        return np.array([1.0 / wn**2, 2.0 * zeta / wn, 1.0])
    t1, t2 = poles["t1_s"], poles["t2_s"]
    return np.array([t1 * t2, t1 + t2, 1.0])


def numerator(k: float, tz_s: float = 0.0, zero: bool = False) -> np.ndarray:
    """Continuous numerator ``K (Tz s + 1)`` or ``K`` (descending powers of s)."""
    return np.array([k * tz_s, k]) if zero else np.array([k])


def observable_ss(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Observable canonical (A, B) of a strictly proper ``num/den``; ``C = [1, 0, ...]``.

    ``den`` is normalised to be monic; ``num`` must have fewer coefficients than ``den``.
    """
    den = np.asarray(den, dtype=float)
    num = np.asarray(num, dtype=float)
    n = den.size - 1
    a = den[1:] / den[0]
    b = np.zeros(n)
    b[n - num.size:] = num / den[0]
    A = np.zeros((n, n))
    A[:, 0] = -a
    A[: n - 1, 1:] += np.eye(n - 1)
    return A, b


def expm_small(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: scaling and squaring with an order-18 Taylor series.

    Used instead of ``scipy.linalg.expm`` because on a loaded machine the LAPACK/BLAS calls inside
    the latter cost milliseconds each for a 3x3 matrix; the truncation error after scaling to
    ``||M|| <= 1/2`` is below 1e-20 relative (tests compare with ``scipy.linalg.expm``).
    """
    norm = float(np.max(np.sum(np.abs(M), axis=1)))
    s = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    X = M / (2.0**s)
    n = M.shape[0]
    E = np.eye(n)
    term = np.eye(n)
    for j in range(1, 19):
        term = term @ X / j
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def _expm_pair(A: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A h}, int_0^h e^{A s} ds b) from the exponential of the augmented matrix."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A * h
    M[:n, n] = b * h
    E = expm_small(M)
    return E[:n, :n], E[:n, n]


@dataclass(frozen=True)
class DiscreteModel:
    """Exact ZOH discretisation ``x[k+1] = Phi x[k] + g0 u[k-d] + g1 u[k-d-1]``, ``y = x[0]``."""

    phi: np.ndarray
    g0: np.ndarray
    g1: np.ndarray
    d: int
    tau_s: float
    ts_s: float
    real_poles: tuple[float, ...] | None = None

    @property
    def den(self) -> np.ndarray:
        """Denominator of the discrete TF in powers of z^-1 (``lfilter`` convention)."""
        phi = self.phi
        if phi.shape[0] == 1:
            return np.array([1.0, -phi[0, 0]])
        return np.array([1.0, -(phi[0, 0] + phi[1, 1]), phi[0, 0] * phi[1, 1] - phi[0, 1] * phi[1, 0]])

    def _num(self, g: np.ndarray) -> np.ndarray:
        """Numerator of ``C (zI - Phi)^-1 g`` (leading 0 = one-sample delay), ``lfilter`` convention."""
        phi = self.phi
        if phi.shape[0] == 1:
            return np.array([0.0, g[0]])
        return np.array([0.0, g[0], -phi[1, 1] * g[0] + phi[0, 1] * g[1]])

    def forced(self, u: np.ndarray) -> np.ndarray:
        """Zero-state response to ``u`` (inputs before the record equal ``u[0]``)."""
        u = np.asarray(u, dtype=float)
        y = self._filter(self._num(self.g0), _shift(u, self.d))
        if self.tau_s > 0.0:
            y = y + self._filter(self._num(self.g1), _shift(u, self.d + 1))
        return y

    def _filter(self, num: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``num/den`` applied to ``v``; with real poles as a cascade of first-order sections
        (poles from ``exp(-Ts/T)``), which keeps the low-frequency gain accurate to ~1e-15 where
        the direct second-order form loses ``eps / ((1-l1)(1-l2))`` for poles near 1."""
        if self.real_poles is None:
            return lfilter(num, self.den, v)
        w = v
        for lam in self.real_poles[1:]:
            w = lfilter([1.0], [1.0, -lam], w)
        return lfilter(num, [1.0, -self.real_poles[0]], w)

    def free_basis(self, n_samples: int) -> np.ndarray:
        """``(n_samples, n)`` matrix whose column i is ``C Phi^k e_i``, k = 0..n_samples-1."""
        n = self.phi.shape[0]
        delta = np.zeros(n_samples)
        delta[0] = 1.0
        den = self.den
        out = np.empty((n_samples, n))
        for i in range(n):
            e = np.zeros(n)
            e[i] = 1.0
            out[:, i] = lfilter(self._num(e)[1:], den, delta)
        return out

    def free(self, x0: np.ndarray, n_samples: int) -> np.ndarray:
        """Free response ``C Phi^k x0``."""
        delta = np.zeros(n_samples)
        delta[0] = 1.0
        return lfilter(self._num(np.asarray(x0, dtype=float))[1:], self.den, delta)

    def frequency_response(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """``H(e^{j w Ts})`` from ``u`` to ``y`` (includes the hold and the dead time exactly)."""
        z = np.exp(1j * np.asarray(omega_rad_s, dtype=float) * self.ts_s)
        n = self.phi.shape[0]
        out = np.empty(z.shape, dtype=complex)
        for i, zi in enumerate(z.ravel()):
            gz = self.g0 + self.g1 / zi
            out.ravel()[i] = np.linalg.solve(zi * np.eye(n) - self.phi, gz)[0] * zi ** (-self.d)
        return out


def _shift(u: np.ndarray, d: int) -> np.ndarray:
    """``u`` delayed by ``d`` samples, the prehistory equal to ``u[0]``."""
    if d <= 0:
        return u
    out = np.empty_like(u)
    out[:d] = u[0]
    out[d:] = u[: u.size - d]
    return out


def discretise_zoh(num: np.ndarray, den: np.ndarray, ts_s: float, td_s: float = 0.0) -> DiscreteModel:
    """Exact ZOH discretisation of ``num/den * exp(-td_s s)`` at ``ts_s`` (see module docstring)."""
    A, b = observable_ss(num, den)
    if td_s < 0.0 or not np.isfinite(td_s):
        raise IdentDataError(f"td_s = {td_s!r} s is not allowed: expected a finite value >= 0",
                             reason="bad_argument", field="td_s")
    ratio = td_s / ts_s
    d = int(np.floor(ratio + 1e-12))
    tau = td_s - d * ts_s
    if tau < 1e-12 * ts_s:
        tau = 0.0
    if tau == 0.0:
        phi, g0 = _expm_pair(A, b, ts_s)
        g1 = np.zeros_like(g0)
    else:
        ea, g0 = _expm_pair(A, b, ts_s - tau)
        eb, gt = _expm_pair(A, b, tau)
        phi = ea @ eb
        g1 = ea @ gt
    den = np.asarray(den, dtype=float)
    real: tuple[float, ...] | None = None
    if den.size == 2:
        real = (float(np.exp(-ts_s * den[1] / den[0])),)
    elif den.size == 3:
        disc = den[1] ** 2 - 4.0 * den[0] * den[2]
        if disc >= 0.0:
            # roots of den[0] s^2 + den[1] s + den[2] in a cancellation-free form
            q = -0.5 * (den[1] + math.copysign(math.sqrt(disc), den[1]))
            r1, r2 = q / den[0], den[2] / q
            real = (float(np.exp(r1 * ts_s)), float(np.exp(r2 * ts_s)))
    return DiscreteModel(phi=phi, g0=g0, g1=g1, d=d, tau_s=float(tau), ts_s=float(ts_s), real_poles=real)


def align_rig_convention(duty: np.ndarray, force: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Align a rig recording (``duty[k]`` held over the period *ending* at sample k) to ``(u, y)``.

    Returns ``u = duty[1:]`` (held over ``[k, k+1)``) and ``y = force[:-1]``, one sample shorter.
    """
    duty = np.asarray(duty, dtype=float)
    force = np.asarray(force, dtype=float)
    return duty[1:], force[:-1]
