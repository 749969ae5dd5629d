"""Cramér–Rao bound of a process-model fit, and a preview of a planned PRBS experiment.

The library does not generate excitations: the caller passes the planned input (the workbench
uses ``workbench.rig.signals.prbs``).

For output error ``y = y_hat(theta) + e`` with white Gaussian ``e`` of standard deviation
``noise_std``, the Fisher information is ``J^T J / noise_std^2`` with ``J = d y_hat / d theta``
(the same model, parameters and nuisance parameters — offset, initial state — as the fitter),
so the bound is ``noise_std^2 (J^T J)^-1`` evaluated at the *true* parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .checks import check_signal
from .errors import IdentDataError
from .process import _Problem
from .structures import ModelStructure


@dataclass(frozen=True)
class CramerRao:
    """Bound on the covariance of ``names`` (natural units) for one input and noise level.

    ``covariance``/``std`` cover K, the time constants (and ``td_s``/``tz_s``) only; the
    nuisance parameters (offset, initial state) are estimated but marginalised out.
    """

    names: tuple[str, ...]
    values: tuple[float, ...]
    covariance: np.ndarray
    std: dict[str, float]
    relative_std: dict[str, float]
    n_samples: int

    def __post_init__(self) -> None:
        c = np.array(self.covariance, dtype=float)
        c.setflags(write=False)
        object.__setattr__(self, "covariance", c)


def crb_p2(u: np.ndarray, ts_s: float, k: float, t1_s: float, t2_s: float, noise_std: float, *,
           structure: str = "P2", initial: str = "estimate", x0: np.ndarray | None = None,
           td_s: float = 0.0, tz_s: float = 0.0) -> CramerRao:
    """Cramér–Rao bound of (K, T1, T2 [, Tz, Td]) for input ``u`` (held) and white noise ``noise_std``.

    ``x0`` is the true initial state in the fitter's coordinates (default zero: the record starts
    at rest); with ``initial='estimate'`` it is a nuisance parameter, as in :func:`fit_p2`.

    Raises:
        IdentDataError: non-positive time constants or noise, a structure other than P1/P2[D][Z].
    """
    s = ModelStructure.parse(structure)
    if s.underdamped:
        raise IdentDataError("crb_p2 covers real-pole structures (P1, P2, with D and Z)", reason="bad_argument",
                             field="structure")
    for name, v in (("t1_s", t1_s), ("noise_std", noise_std), ("ts_s", ts_s)):
        if not (np.isfinite(v) and v > 0):
            raise IdentDataError(f"{name} = {v!r} is not allowed: expected > 0", reason="bad_argument", field=name)
    if s.order == 2 and not (np.isfinite(t2_s) and t2_s > 0):
        raise IdentDataError(f"t2_s = {t2_s!r} is not allowed: expected > 0", reason="bad_argument", field="t2_s")
    u = np.asarray(u, dtype=float)
    prob = _Problem(s, [(u, np.zeros(u.size))], float(ts_s), initial, max(td_s, ts_s) * 2.0)
    theta = np.zeros(prob.n_theta)
    theta[0] = math.log(t1_s)
    names = ["t1_s"]
    values = [t1_s]
    if s.order == 2:
        theta[1] = math.log(t2_s)
        names.append("t2_s")
        values.append(t2_s)
    if s.zero:
        theta[prob.struct_names.index("tz_s")] = tz_s
        names.append("tz_s")
        values.append(tz_s)
    if s.delay:
        theta[prob.struct_names.index("td_s")] = td_s
        names.append("td_s")
        values.append(td_s)
    theta[prob.n_struct] = k
    if x0 is not None and prob.n_x0:
        theta[prob.n_struct + 2: prob.n_struct + 2 + prob.n_x0] = np.asarray(x0, dtype=float)
    J = prob.jac(theta, central=True)
    norms = np.linalg.norm(J, axis=0)
    norms[norms == 0] = 1.0
    Js = J / norms
    cov_theta = noise_std**2 * np.linalg.pinv(Js.T @ Js, rcond=1e-15, hermitian=True) / np.outer(norms, norms)
    # natural units: T = exp(ln T)
    idx = list(range(prob.n_struct)) + [prob.n_struct]
    scale = np.ones(len(idx))
    for j, nm in enumerate(prob.struct_names):
        if nm.startswith("ln_"):
            scale[j] = math.exp(theta[j])
    sub = cov_theta[np.ix_(idx, idx)] * np.outer(scale, scale)
    order = [len(idx) - 1] + list(range(len(idx) - 1))
    cov = sub[np.ix_(order, order)]
    names = ["k"] + names
    values = [k] + values
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    return CramerRao(names=tuple(names), values=tuple(float(v) for v in values), covariance=cov,
                     std={n: float(v) for n, v in zip(names, sd, strict=True)},
                     relative_std={n: float(v / abs(x)) if x else float("inf")
                                   for n, v, x in zip(names, sd, values, strict=True)},
                     n_samples=int(u.size))


def steady_state_x0(k: float, t1_s: float, t2_s: float, u0: float) -> np.ndarray:
    """Initial state (fitter coordinates) of a P2 at rest under a constant input ``u0``.

    Solves ``A x + b u0 = 0`` in the observable form: ``x = [K u0, a1 K u0]``, ``a1 = 1/T1 + 1/T2``.
    """
    x1 = k * u0
    return np.array([x1, (1.0 / t1_s + 1.0 / t2_s) * x1])


@dataclass(frozen=True)
class PrbsPreview:
    """Expected 1-sd of each parameter for a planned PRBS, before running it."""

    crb: CramerRao
    lowest_line_rad_s: float
    highest_useful_rad_s: float
    duration_s: float
    n_samples: int
    warnings: tuple[str, ...]

    @property
    def std(self) -> dict[str, float]:
        return self.crb.std

    @property
    def relative_std(self) -> dict[str, float]:
        return self.crb.relative_std


def preview_prbs(prior: tuple[float, float, float, float], u: np.ndarray, ts_s: float, *, bit_period_s: float,
                 period_bits: int, u_rest: float | None = None, initial: str = "estimate") -> PrbsPreview:
    """Cramér–Rao preview of a planned PRBS ``u`` from a prior ``(k, t1_s, t2_s, noise_std)``.

    The excitation comes from the caller (the workbench uses ``workbench.rig.signals.prbs``);
    ``bit_period_s`` (Tb) and ``period_bits`` (bits per sequence period, ``2^n_bits - 1``)
    describe it. The record is assumed to start at rest at the steady state of ``u_rest``
    (default: the middle of the input range, the offset of a two-level PRBS), its initial state
    estimated by the fitter. Warns when ``1/T2`` lies below the lowest PRBS line
    ``2 pi / (N_seq Tb)``, when the bit period is outside 2-4 times T1, when there are fewer than
    3 periods and when a sequence period is shorter than 10 T2.

    Raises:
        IdentDataError: a bit period that is not a positive multiple of ``ts_s``, fewer than one
            bit per period, or an input that is not a whole number of sequence periods long.
    """
    k, t1, t2, noise = (float(v) for v in prior)
    t1, t2 = min(t1, t2), max(t1, t2)
    u = check_signal("u", u)
    if not (np.isfinite(ts_s) and ts_s > 0):
        raise IdentDataError(f"ts_s = {ts_s!r} s is not allowed: expected > 0", reason="bad_argument", field="ts_s")
    bit = int(round(bit_period_s / ts_s))
    if bit < 1 or abs(bit * ts_s - bit_period_s) > 1e-9 * bit_period_s:
        raise IdentDataError(f"bit_period_s = {bit_period_s!r} s is not allowed: expected a positive multiple of"
                             f" ts_s = {ts_s!r} s", reason="bad_argument", field="bit_period_s")
    if isinstance(period_bits, bool) or not isinstance(period_bits, int | np.integer) or period_bits < 1:
        raise IdentDataError(f"period_bits = {period_bits!r} is not allowed: expected an integer >= 1",
                             reason="bad_argument", field="period_bits")
    period_samples = int(period_bits) * bit
    n_periods, rest = divmod(u.size, period_samples)
    if n_periods < 1 or rest:
        raise IdentDataError(f"u has {u.size} samples, not a whole number of sequence periods of"
                             f" {period_bits} bits x {bit} samples", reason="shape", field="u")
    u0 = 0.5 * (float(np.min(u)) + float(np.max(u))) if u_rest is None else float(u_rest)
    x0 = steady_state_x0(k, t1, t2, u0)
    crb = crb_p2(u, ts_s, k, t1, t2, noise, initial=initial, x0=x0)
    n_seq = int(period_bits)
    tb = bit * ts_s
    w_low = 2.0 * math.pi / (n_seq * tb)
    w_high = 2.0 * math.pi / tb * 0.44  # the PRBS spectrum is 3 dB down at about 0.44 / Tb Hz
    warns = []
    if 1.0 / t2 < w_low:
        warns.append(f"slow_pole_below_lowest_line: 1/T2 = {1 / t2:.3g} rad/s is below the lowest PRBS line"
                     f" 2 pi/(N Tb) = {w_low:.3g} rad/s; T2 will be poorly determined (lengthen the sequence"
                     f" or the bit period)")
    if not 2.0 * t1 <= tb <= 4.0 * t1:
        warns.append(f"bit_period: Tb = {tb:.3g} s is outside 2-4 T1 = [{2 * t1:.3g}, {4 * t1:.3g}] s")
    if n_periods < 3:
        warns.append(f"few_periods: {n_periods} periods; use at least 3 and discard the first")
    if n_seq * tb < 10.0 * t2:
        warns.append(f"short_period: sequence period {n_seq * tb:.3g} s is below 10 T2 = {10 * t2:.3g} s")
    return PrbsPreview(crb=crb, lowest_line_rad_s=w_low, highest_useful_rad_s=w_high, duration_s=u.size * ts_s,
                       n_samples=int(u.size), warnings=tuple(warns))
