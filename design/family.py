"""Plant families: any plant given as a function of interval parameters, or measured responses.

Two kinds share one small interface, the :class:`PlantFamily` protocol (``kind``,
``param_names``, ``samples``, ``response``, ``nominal_response``, ``nominal_params``,
``has_tf``, ``polys``, ``corner_mask``, ``response_range_rad_s``, ...); what only one kind has
is in :class:`ParametricPlantFamily` (the parameter box) and :class:`FrfPlantFamily` (the
measured grid), told apart by ``kind`` (:func:`is_parametric`, :func:`is_frf`):

* :class:`ParametricFamily` — a box of interval parameters and a ``build`` function mapping
  parameter arrays to polynomial coefficients (highest power first), or an ``frf`` callable
  giving the complex response directly. Constructors: :func:`p2_family`,
  :func:`integrator_lag_family`, :func:`second_order_zero_family` (and
  :func:`workbench.design.paper.paper_family`).
* :class:`FrfFamily` — one measured complex response per experiment on a frequency grid,
  interpolated to the design frequencies in log-omega (log-magnitude and unwrapped phase).

Plants map duty to force: gains in N per unit duty.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol, TypeGuard

import control
import numpy as np

from workbench.design.errors import DesignError, SpecError

log = logging.getLogger(__name__)

Params = dict[str, np.ndarray]

#: The two kinds of plant family.
FamilyKind = Literal["parametric", "frf"]


class PlantFamily(Protocol):
    """What templates, bounds, loop shaping, the prefilter and the check need of a plant set.

    Responses in N per duty; ``params`` is a dict of equal-length arrays (one entry per plant)
    as returned by ``samples``. ``polys``/``tf``/``nominal_tf`` raise :class:`DesignError`
    unless ``has_tf``. ``response_range_rad_s``: where ``response`` is defined ((0, inf) for a
    model). ``corner_mask``: which of ``params`` are corners of a parameter box (none for
    measured responses)."""

    @property
    def name(self) -> str: ...
    @property
    def kind(self) -> FamilyKind: ...
    @property
    def param_names(self) -> list[str]: ...
    @property
    def has_tf(self) -> bool: ...
    @property
    def nominal_params(self) -> dict[str, float]: ...
    def samples(self, n_edge: int = ..., n_interior: int = ...,
                rng: np.random.Generator | None = ...) -> Params: ...
    def response(self, omega_rad_s: np.ndarray, params: Params) -> np.ndarray: ...
    def nominal_response(self, omega_rad_s: np.ndarray) -> np.ndarray: ...
    def nominal_phase_rad(self, omega_rad_s: np.ndarray) -> np.ndarray: ...
    def validate(self, params: Params) -> None: ...
    def polys(self, params: Params) -> tuple[np.ndarray, np.ndarray]: ...
    def tf(self, sample: dict[str, float]) -> control.TransferFunction: ...
    def nominal_tf(self) -> control.TransferFunction: ...
    def response_range_rad_s(self) -> tuple[float, float]: ...
    def corner_mask(self, params: Params) -> np.ndarray: ...


class ParametricPlantFamily(PlantFamily, Protocol):
    """A family over a box of interval parameters (``kind == "parametric"``)."""

    @property
    def param_ranges(self) -> dict[str, tuple[float, float]]: ...
    def corners(self) -> Params: ...


class FrfPlantFamily(PlantFamily, Protocol):
    """A family of measured responses on a grid (``kind == "frf"``)."""

    @property
    def omega_rad_s(self) -> np.ndarray: ...


def is_parametric(family: PlantFamily) -> TypeGuard[ParametricPlantFamily]:
    """``family`` is a parameter box (templates refine, corners exist)."""
    return family.kind == "parametric"


def is_frf(family: PlantFamily) -> TypeGuard[FrfPlantFamily]:
    """``family`` is measured responses on a grid."""
    return family.kind == "frf"


def _horner(coeffs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Evaluate polynomials ``coeffs`` (n, m) at points ``s`` (n_w,) -> (n_w, n)."""
    out = np.zeros((len(s), coeffs.shape[0]), dtype=complex)
    for j in range(coeffs.shape[1]):
        out = out * s[:, None] + coeffs[None, :, j]
    return out


def continuous_phase_rad(num: np.ndarray, den: np.ndarray, omega_rad_s: np.ndarray) -> np.ndarray:
    """Phase of num(jw)/den(jw) (rad), continuous in omega (sum of the angles of each root).

    ``num``/``den`` are 1-D coefficient arrays; poles or zeros at s = 0 count -90/+90 deg each.
    """
    w = np.asarray(omega_rad_s, dtype=float)
    s = 1j * w

    def ang(poly: np.ndarray) -> np.ndarray:
        poly = np.trim_zeros(np.asarray(poly, dtype=float), "f")
        total = np.where(poly[0] < 0, np.pi, 0.0) * np.ones_like(w)
        for r in np.roots(poly):
            total = total + np.angle(s - r)
        return total

    return ang(num) - ang(den)


@dataclass(frozen=True)
class ParametricFamily:
    """A plant family P(s; p) over a box of interval parameters.

    ``param_ranges``: name -> (lo, hi); ``build(params)`` takes a dict of equal-length arrays
    and returns ``(num, den)`` coefficient arrays of shape (n, m) (or (m,) to broadcast),
    highest power first. Alternatively ``frf(omega_rad_s, params)`` returns the complex response
    (n_omega, n) directly (closed-loop stability can then not be checked from poles).
    ``nominal``: parameter values of the nominal plant (default: the lower corner of the box).
    ``allow_unstable``: unless True, a plant with a pole in Re s > 0 raises :class:`DesignError`
    (poles at s = 0 are allowed); ``allow_improper``: likewise for deg num > deg den.
    ``delay(params)``: optional dead time tau (s, one per plant) of P(s) e^{-s tau}. The
    responses (templates, bounds, the frequency rows of the check) use the exact delay; ``polys``
    and ``tf`` (closed-loop poles and step responses of the check) carry the rational part times
    the [``pade_order``/``pade_order``] Pade approximant of the delay.
    """

    name: str
    param_ranges: dict[str, tuple[float, float]]
    build: Callable[[Params], tuple[np.ndarray, np.ndarray]] | None = None
    nominal: dict[str, float] | None = None
    frf: Callable[[np.ndarray, Params], np.ndarray] | None = None
    allow_unstable: bool = False
    meta: dict = field(default_factory=dict, compare=False)
    allow_improper: bool = False
    delay: Callable[[Params], np.ndarray] | None = None
    pade_order: int = 4

    def __post_init__(self) -> None:
        if (self.build is None) == (self.frf is None):
            raise SpecError("build", self.build, "exactly one of build or frf")
        if not self.param_ranges:
            raise SpecError("param_ranges", self.param_ranges, "at least one parameter")
        ranges = {}
        for key, rng in self.param_ranges.items():
            try:
                lo, hi = (float(v) for v in rng)
            except (TypeError, ValueError):
                raise SpecError(f"param_ranges.{key}", rng, "a pair (lo, hi)") from None
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise SpecError(f"param_ranges.{key}", rng, "finite lo <= hi")
            ranges[key] = (lo, hi)
        object.__setattr__(self, "param_ranges", ranges)
        nominal = self.nominal if self.nominal is not None else {k: v[0] for k, v in ranges.items()}
        if set(nominal) != set(ranges):
            raise SpecError("nominal", nominal, f"values for exactly the parameters {sorted(ranges)}")
        object.__setattr__(self, "nominal", {k: float(nominal[k]) for k in ranges})
        if self.delay is not None and self.frf is not None:
            raise SpecError("delay", self.delay, "a delay with build (an frf callable includes its own)")
        if not (isinstance(self.pade_order, int) and 1 <= self.pade_order <= 10):
            raise SpecError("pade_order", self.pade_order, "an integer in [1, 10]")
        if self.build is not None:
            corners = self._corners()
            self.validate(corners)
            self.validate({k: np.array([v]) for k, v in self._nominal.items()})

    @property
    def _nominal(self) -> dict[str, float]:
        if self.nominal is None:  # set by __post_init__
            raise DesignError(f"family {self.name!r} has no nominal plant", reason="no_nominal")
        return self.nominal

    # --- sampling ------------------------------------------------------------------------
    @property
    def kind(self) -> Literal["parametric"]:
        return "parametric"

    @property
    def param_names(self) -> list[str]:
        return list(self.param_ranges)

    def response_range_rad_s(self) -> tuple[float, float]:
        return (0.0, math.inf)

    def corners(self) -> Params:
        """The corners of the box, each once (``samples(n_edge=2, n_interior=0)``)."""
        return self.samples(n_edge=2, n_interior=0)

    def corner_mask(self, params: Params) -> np.ndarray:
        """Which of ``params`` lie (to ``np.isclose``) on a corner of the box."""
        n = len(next(iter(params.values())))
        mask = np.ones(n, dtype=bool)
        for k in self.param_names:
            lo_k, hi_k = self.param_ranges[k]
            mask &= np.isclose(params[k], lo_k) | np.isclose(params[k], hi_k)
        return mask

    @property
    def has_tf(self) -> bool:
        return self.build is not None

    def _axis(self, key: str, n: int) -> np.ndarray:
        lo, hi = self.param_ranges[key]
        if lo == hi:
            return np.array([lo])
        if lo > 0 and hi / lo > 3:
            return np.geomspace(lo, hi, n)
        return np.linspace(lo, hi, n)

    def _corners(self) -> Params:
        names = self.param_names
        combos = np.array(list(itertools.product(*[self.param_ranges[k] for k in names])))
        return {k: combos[:, i] for i, k in enumerate(names)}

    def samples(self, n_edge: int = 200, n_interior: int = 200,
                rng: np.random.Generator | None = None) -> Params:
        """Edge-plus-interior samples of the box: ``n_edge`` points on every edge of the box
        (geometric spacing when lo > 0 and hi/lo > 3, else linear; corners included once) plus
        ``n_interior`` points drawn uniformly inside (``rng``, default ``default_rng(0)``).
        Returns a dict of equal-length arrays."""
        if n_edge < 2:
            raise SpecError("n_edge", n_edge, "an integer >= 2")
        if n_interior < 0:
            raise SpecError("n_interior", n_interior, "an integer >= 0")
        rng = np.random.default_rng(0) if rng is None else rng
        names = self.param_names
        rows = []
        for i, key in enumerate(names):
            others = [self.param_ranges[k] for j, k in enumerate(names) if j != i]
            axis = self._axis(key, n_edge)
            for corner in itertools.product(*others):
                block = np.empty((len(axis), len(names)))
                block[:, i] = axis
                block[:, [j for j in range(len(names)) if j != i]] = corner
                rows.append(block)
        pts = np.unique(np.vstack(rows), axis=0)
        if n_interior:
            lo = np.array([self.param_ranges[k][0] for k in names])
            hi = np.array([self.param_ranges[k][1] for k in names])
            pts = np.vstack([pts, lo + (hi - lo) * rng.random((n_interior, len(names)))])
        return {k: pts[:, i].copy() for i, k in enumerate(names)}

    # --- responses -----------------------------------------------------------------------
    def rational_polys(self, params: Params) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator coefficients, each (n, m), of the rational part (without the delay)."""
        if self.build is None:
            raise DesignError(f"family {self.name!r} is given by its frequency response only",
                              reason="no_tf")
        n = len(next(iter(params.values())))
        num, den = self.build({k: np.asarray(v, dtype=float) for k, v in params.items()})
        num = np.broadcast_to(np.atleast_2d(np.asarray(num, dtype=float)), (n, np.shape(num)[-1]))
        den = np.broadcast_to(np.atleast_2d(np.asarray(den, dtype=float)), (n, np.shape(den)[-1]))
        return num, den

    def delays_s(self, params: Params) -> np.ndarray:
        """The dead time of each plant (s); zeros without a delay."""
        n = len(next(iter(params.values())))
        if self.delay is None:
            return np.zeros(n)
        tau = np.broadcast_to(np.asarray(self.delay({k: np.asarray(v, dtype=float) for k, v in params.items()}),
                                         dtype=float), (n,))
        if not np.all(np.isfinite(tau)) or np.any(tau < 0):
            raise DesignError(f"family {self.name!r}: a delay must be finite and >= 0 s", reason="bad_delay")
        return tau

    def polys(self, params: Params) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator coefficients, each (n, m), for parameter arrays (with a
        delay: the rational part times the Pade approximant of the delay, see the class)."""
        num, den = self.rational_polys(params)
        if self.delay is None:
            return num, den
        pn, pd_ = pade_coefficients(self.delays_s(params), self.pade_order)
        return _rowmul(num, pn), _rowmul(den, pd_)

    def response(self, omega_rad_s: np.ndarray, params: Params) -> np.ndarray:
        """Complex responses P(j omega; p), shape (n_omega, n_samples)."""
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
        if self.frf is not None:
            return np.asarray(self.frf(w, params), dtype=complex)
        num, den = self.rational_polys(params)
        s = 1j * w
        resp = _horner(num, s) / _horner(den, s)
        if self.delay is not None:
            resp = resp * np.exp(-1j * w[:, None] * self.delays_s(params)[None, :])
        return resp

    @property
    def nominal_params(self) -> dict[str, float]:
        return dict(self._nominal)

    def nominal_response(self, omega_rad_s: np.ndarray) -> np.ndarray:
        return self.response(omega_rad_s, {k: np.array([v]) for k, v in self._nominal.items()})[:, 0]

    def nominal_phase_rad(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """Continuous (unwrapped) phase of the nominal plant, rad."""
        if self.build is None:
            w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
            fine = np.geomspace(min(w.min(), 1e-4), w.max(), 4000)
            ph = np.unwrap(np.angle(self.nominal_response(fine)))
            return np.interp(np.log(w), np.log(fine), ph)
        p0 = {k: np.array([v]) for k, v in self._nominal.items()}
        num, den = self.rational_polys(p0)
        return continuous_phase_rad(num[0], den[0], omega_rad_s) - np.asarray(omega_rad_s, dtype=float) * self.delays_s(p0)[0]

    def tf(self, sample: dict[str, float]) -> control.TransferFunction:
        """The plant for one parameter sample as a ``control.TransferFunction``."""
        num, den = self.polys({k: np.array([float(sample[k])]) for k in self.param_names})
        return control.tf(list(np.trim_zeros(num[0], "f")), list(np.trim_zeros(den[0], "f")))

    def nominal_tf(self) -> control.TransferFunction:
        return self.tf(self._nominal)

    def validate(self, params: Params) -> None:
        """Raise :class:`DesignError` if a sampled plant is improper or (unless allowed) unstable."""
        if self.build is None:
            return
        num, den = self.rational_polys(params)
        self.delays_s(params)
        n_len, d_len = _trimmed_lengths(num), _trimmed_lengths(den)
        unstable = np.zeros(len(den), dtype=bool) if self.allow_unstable else roots_max_real(den) > 1e-9
        bad = (d_len == 0) | ((n_len > d_len) & (not self.allow_improper)) | unstable
        if not bad.any():
            return
        i = int(np.argmax(bad))   # the first bad plant, named as the plant-by-plant test named it
        where = {k: float(v[i]) for k, v in params.items()}
        if d_len[i] == 0:
            raise DesignError(f"family {self.name!r} has a zero denominator at {where}",
                              reason="improper_plant", params=where)
        if n_len[i] > d_len[i] and not self.allow_improper:
            raise DesignError(f"family {self.name!r} has an improper plant at {where}: "
                              "deg num > deg den (allow_improper = true overrides)",
                              reason="improper_plant", params=where)
        raise DesignError(f"family {self.name!r} has an unstable plant at {where}; the bounds "
                          "assume a stable family (pass allow_unstable=True to override)",
                          reason="unstable_plant", params=where)


def _trimmed_lengths(polys: np.ndarray) -> np.ndarray:
    """Length of each row (highest power first) without its leading zeros (0 for a zero row)."""
    nz = polys != 0
    first = np.argmax(nz, axis=1)
    return np.where(nz.any(axis=1), polys.shape[1] - first, 0)


def roots_max_real(polys: np.ndarray) -> np.ndarray:
    """The largest real part of the roots of each row of ``polys`` (highest power first, rows
    left-padded with zeros; -inf for a row of degree 0): the eigenvalues of the rows' companion
    matrices in one batched call (what ``np.roots`` does per polynomial, so the same numbers), the
    rare rows with a leading or trailing zero coefficient through ``np.roots`` itself."""
    polys = np.asarray(polys, dtype=float)
    out = np.full(polys.shape[0], -np.inf)
    regular = (polys[:, 0] != 0) & (polys[:, -1] != 0) & np.all(np.isfinite(polys), axis=1)
    if polys.shape[1] > 1 and np.any(regular):
        c = polys[regular]
        n = c.shape[1] - 1
        comp = np.zeros((len(c), n, n))
        comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
        comp[:, 0, :] = -c[:, 1:] / c[:, :1]
        out[regular] = np.max(np.real(np.linalg.eigvals(comp)), axis=1)
    for i in np.nonzero(~regular)[0]:
        p = np.trim_zeros(polys[i], "f")
        roots = np.roots(p) if len(p) > 1 else np.zeros(0)
        out[i] = np.max(np.real(roots)) if len(roots) else -np.inf
    return out


def pade_coefficients(tau_s: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """The [order/order] Pade approximant of e^{-s tau} for each tau: (num, den), each
    (n, order + 1), highest power first; tau = 0 gives 1/1 (leading zeros)."""
    tau = np.asarray(tau_s, dtype=float)
    k = np.arange(order + 1)
    c = np.array([math.factorial(2 * order - i) * math.factorial(order)
                  / (math.factorial(2 * order) * math.factorial(i) * math.factorial(order - i)) for i in k])
    powers = tau[:, None] ** k[None, :]          # coefficient of s^i: c_i tau^i (den), (-1)^i c_i tau^i (num)
    den = (c[None, :] * powers)[:, ::-1]
    num = (c[None, :] * powers * (-1.0) ** k[None, :])[:, ::-1]
    return num, den


def _rowmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise polynomial products of (n, m1) and (n, m2) coefficient arrays."""
    out = np.zeros((a.shape[0], a.shape[1] + b.shape[1] - 1))
    for j in range(b.shape[1]):
        out[:, j:j + a.shape[1]] += a * b[:, j:j + 1]
    return out


def _pair(name: str, rng: Sequence[float]) -> tuple[float, float]:
    """An interval (lo, hi); anything but two values raises :class:`SpecError` naming it."""
    vals = tuple(rng)
    if len(vals) != 2:
        raise SpecError(f"param_ranges.{name}", rng, "a pair (lo, hi)")
    return (vals[0], vals[1])


def p2_family(k_n_per_duty: tuple[float, float], t1_s: tuple[float, float], t2_s: tuple[float, float],
              nominal: dict[str, float] | None = None, name: str = "p2") -> ParametricFamily:
    """P(s) = k / ((1 + t1 s)(1 + t2 s)), k in N per duty; parameters ``k``, ``t1``, ``t2``.

    Default nominal: the lowest-gain, slowest corner (k lo, t1 hi, t2 hi).
    """
    def build(p: Params) -> tuple[np.ndarray, np.ndarray]:
        k, t1, t2 = p["k"], p["t1"], p["t2"]
        den = np.stack([t1 * t2, t1 + t2, np.ones_like(t1)], axis=1)
        return k[:, None], den

    if nominal is None:
        nominal = {"k": k_n_per_duty[0], "t1": t1_s[1], "t2": t2_s[1]}
    return ParametricFamily(name, {"k": _pair("k", k_n_per_duty), "t1": _pair("t1", t1_s), "t2": _pair("t2", t2_s)},
                            build=build, nominal=nominal)


def integrator_lag_family(k: tuple[float, float], a_rad_s: tuple[float, float],
                          nominal: dict[str, float] | None = None,
                          name: str = "integrator_lag") -> ParametricFamily:
    """P(s) = k a / (s (s + a)); parameters ``k`` and ``a`` (rad/s)."""
    def build(p: Params) -> tuple[np.ndarray, np.ndarray]:
        k_, a = p["k"], p["a"]
        den = np.stack([np.ones_like(a), a, np.zeros_like(a)], axis=1)
        return (k_ * a)[:, None], den

    return ParametricFamily(name, {"k": _pair("k", k), "a": _pair("a", a_rad_s)}, build=build, nominal=nominal)


def second_order_zero_family(k: tuple[float, float], wn_rad_s: tuple[float, float],
                             zeta: tuple[float, float], a_rad_s: tuple[float, float],
                             nominal: dict[str, float] | None = None,
                             name: str = "second_order_zero") -> ParametricFamily:
    """P(s) = k wn^2 (s + a) / (s^2 + 2 zeta wn s + wn^2); parameters ``k, wn, zeta, a``."""
    def build(p: Params) -> tuple[np.ndarray, np.ndarray]:
        k_, wn, z, a = p["k"], p["wn"], p["zeta"], p["a"]
        num = np.stack([k_ * wn**2, k_ * wn**2 * a], axis=1)
        den = np.stack([np.ones_like(wn), 2 * z * wn, wn**2], axis=1)
        return num, den

    return ParametricFamily(name, {"k": _pair("k", k), "wn": _pair("wn", wn_rad_s), "zeta": _pair("zeta", zeta),
                                   "a": _pair("a", a_rad_s)}, build=build, nominal=nominal)


@dataclass(frozen=True)
class FrfFamily:
    """A family given by measured frequency responses, one per experiment.

    ``omega_rad_s``: (n_grid,) increasing; ``responses``: (n_exp, n_grid) complex;
    ``nominal_index``: the experiment used as the nominal plant. Responses are interpolated to
    other frequencies linearly in log omega, in log magnitude and in unwrapped phase; asking
    outside the grid raises :class:`DesignError`. ``labels``: optional name per experiment.
    """

    name: str
    omega_rad_s: np.ndarray
    responses: np.ndarray
    nominal_index: int = 0
    labels: tuple[str, ...] | None = None
    _logmag: np.ndarray = field(init=False, repr=False, compare=False)
    _phase: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        w = np.asarray(self.omega_rad_s, dtype=float)
        r = np.atleast_2d(np.asarray(self.responses, dtype=complex))
        if w.ndim != 1 or len(w) < 2 or np.any(np.diff(w) <= 0) or np.any(w <= 0):
            raise SpecError("omega_rad_s", self.omega_rad_s, "an increasing grid of > 1 frequencies > 0")
        if r.shape[1] != len(w):
            raise SpecError("responses", r.shape, f"shape (n_exp, {len(w)})")
        if not np.all(np.isfinite(r)) or np.any(r == 0):
            raise SpecError("responses", "non-finite or zero", "finite non-zero complex responses")
        if not 0 <= self.nominal_index < r.shape[0]:
            raise SpecError("nominal_index", self.nominal_index, f"an index in [0, {r.shape[0]})")
        w.setflags(write=False)
        r.setflags(write=False)
        object.__setattr__(self, "omega_rad_s", w)
        object.__setattr__(self, "responses", r)
        logmag = np.log(np.abs(r))
        phase = np.unwrap(np.angle(r), axis=1)
        object.__setattr__(self, "_logmag", logmag)
        object.__setattr__(self, "_phase", phase)

    @property
    def kind(self) -> Literal["frf"]:
        return "frf"

    @property
    def param_names(self) -> list[str]:
        return ["experiment"]

    def response_range_rad_s(self) -> tuple[float, float]:
        return (float(self.omega_rad_s[0]), float(self.omega_rad_s[-1]))

    def corner_mask(self, params: Params) -> np.ndarray:
        """Measured responses have no box: no sample is a corner."""
        return np.zeros(len(params["experiment"]), dtype=bool)

    @property
    def has_tf(self) -> bool:
        return False

    @property
    def nominal_params(self) -> dict[str, float]:
        return {"experiment": float(self.nominal_index)}

    def samples(self, n_edge: int = 0, n_interior: int = 0,
                rng: np.random.Generator | None = None) -> Params:
        """Every experiment (the sampling arguments are accepted for interface parity)."""
        return {"experiment": np.arange(self.responses.shape[0], dtype=float)}

    def _interp(self, omega: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        lo, hi = self.omega_rad_s[0], self.omega_rad_s[-1]
        if np.any(w < lo * (1 - 1e-12)) or np.any(w > hi * (1 + 1e-12)):
            raise DesignError(f"family {self.name!r} is measured on [{lo:g}, {hi:g}] rad/s only; "
                              f"asked for {w.min():g}..{w.max():g}", reason="outside_grid")
        x = np.log(self.omega_rad_s)
        lw = np.log(w)
        mags = np.stack([np.interp(lw, x, self._logmag[i]) for i in idx], axis=1)
        phs = np.stack([np.interp(lw, x, self._phase[i]) for i in idx], axis=1)
        return mags, phs

    def response(self, omega_rad_s: np.ndarray, params: Params) -> np.ndarray:
        idx = np.asarray(params["experiment"]).astype(int)
        mags, phs = self._interp(omega_rad_s, idx)
        return np.exp(mags + 1j * phs)

    def nominal_response(self, omega_rad_s: np.ndarray) -> np.ndarray:
        return self.response(omega_rad_s, {"experiment": np.array([self.nominal_index])})[:, 0]

    def nominal_phase_rad(self, omega_rad_s: np.ndarray) -> np.ndarray:
        return self._interp(omega_rad_s, np.array([self.nominal_index]))[1][:, 0]

    def polys(self, params: Params) -> tuple[np.ndarray, np.ndarray]:
        raise DesignError(f"family {self.name!r} is given by measured responses only", reason="no_tf")

    def tf(self, sample: dict[str, float]) -> control.TransferFunction:
        raise DesignError(f"family {self.name!r} is given by measured responses only", reason="no_tf")

    def nominal_tf(self) -> control.TransferFunction:
        raise DesignError(f"family {self.name!r} is given by measured responses only", reason="no_tf")

    def validate(self, params: Params) -> None:
        return None
