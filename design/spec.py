"""The QFT design spec: design frequencies, the closed-loop specs and the tracking models.

A spec is a frozen dataclass, validated on construction; :meth:`Spec.from_dict` and
:meth:`Spec.from_toml` reject unknown keys (listing the valid ones) and out-of-range values
(naming the field, the range and the value). Example TOML::

    omegas_rad_s = [0.01, 0.1, 1, 10, 100]
    robust_stability_m = 1.4                 # or { value = 1.4, omegas_rad_s = [...] }
    sensitivity = 1.2                        # or { num = [...], den = [...] }, { points = [[w, m], ...] },
                                             # each optionally with its own omegas_rad_s = [...]
    ts_s = 0.01
    [tracking]
    settling_time_s = 1.5
    overshoot_max = 0.10

Units: frequencies in rad/s, times in s; weights are magnitudes (not dB) of the closed-loop
function they bound, in that function's unit (sensitivity: 1; input disturbance: N per duty;
control effort: duty per N).

Tracking models synthesised from time-domain targets (:func:`synthesise_tracking`), in the form
of the seed paper's Eq. (5):

* ``Tu(s) = wn^2 p / ((s^2 + 2 z wn s + wn^2)(s + p))`` with ``p = 8 z wn``. ``z`` is found by
  bisection so that the step overshoot of Tu equals ``overshoot_max``; the shape then scales in
  time with ``1/wn``, so ``wn`` is set in closed form so that Tu's 10-90 % rise time equals
  ``rise_time_s`` (if given) or else so that Tu's 2 % settling time is 0.8 ``settling_time_s``.
* ``Tl(s) = prod(a_i) / prod(s + a_i)``, four real poles ``a_i = a (1, 3, 8, 12)``
  (overdamped), with ``a`` set in closed form so that Tl's 2 % settling time equals
  ``settling_time_s``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

import control
import numpy as np
from scipy import signal

from workbench.design import timeresp
from workbench.design.errors import SpecError

_TL_POLE_RATIOS = (1.0, 3.0, 8.0, 12.0)
_TU_REAL_POLE_RATIO = 8.0
_TU_SETTLING_FRACTION = 0.8


def _poly(values: object, name: str) -> tuple[float, ...]:
    try:
        arr = np.atleast_1d(np.asarray(values, dtype=float))
    except (TypeError, ValueError):
        raise SpecError(name, values, "a list of polynomial coefficients (highest power first)") from None
    if arr.ndim != 1 or len(arr) == 0 or not np.all(np.isfinite(arr)):
        raise SpecError(name, values, "a non-empty list of finite coefficients")
    arr = np.trim_zeros(arr, "f")
    if len(arr) == 0:
        raise SpecError(name, values, "a polynomial that is not identically zero")
    return tuple(float(v) for v in arr)


def _check_keys(d: dict, cls: type, where: str) -> None:
    if not isinstance(d, dict):
        raise SpecError(where, d, "a table of keys")
    valid = [f.name for f in fields(cls)]
    for key in d:
        if key not in valid:
            raise SpecError(f"{where}.{key}" if where else key, d[key],
                            f"one of the keys {', '.join(valid)}")


def _omegas(values: object, name: str) -> tuple[float, ...]:
    """A sorted tuple of distinct finite frequencies > 0 (rad/s); anything else names ``name``."""
    try:
        om = np.atleast_1d(np.asarray(values, dtype=float))
    except (TypeError, ValueError):
        raise SpecError(name, values, "a list of frequencies > 0 in rad/s") from None
    if om.ndim != 1 or len(om) == 0 or not np.all(np.isfinite(om)) or np.any(om <= 0):
        raise SpecError(name, values, "a non-empty list of finite frequencies > 0 rad/s")
    if len(np.unique(om)) != len(om):
        raise SpecError(name, values, "distinct frequencies")
    return tuple(float(w) for w in np.sort(om))


def _in_range(omegas: tuple[float, ...] | None, omega_rad_s: np.ndarray) -> np.ndarray:
    """True where ``omega_rad_s`` lies in [min, max] of ``omegas`` (everywhere for None)."""
    w = np.asarray(omega_rad_s, dtype=float)
    if omegas is None:
        return np.ones(w.shape, dtype=bool)
    return (w >= omegas[0] * (1 - 1e-9)) & (w <= omegas[-1] * (1 + 1e-9))


@dataclass(frozen=True)
class Weight:
    """A magnitude bound W(omega): a constant ``value``, a transfer function ``num/den`` (proper
    or not: a bound is only evaluated at frequencies), or ``points`` = [[omega_rad_s, magnitude],
    ...] (at least two, increasing in omega; interpolated linearly in log omega and log magnitude,
    held constant beyond the first and last points).

    ``omegas_rad_s``: the spec's own design frequencies. Given, the spec is bounded at them and
    at any other bound frequency inside their range [min, max], and checked over that range only;
    absent, it applies at every frequency."""

    value: float | None = None
    num: tuple[float, ...] | None = None
    den: tuple[float, ...] | None = None
    points: tuple[tuple[float, float], ...] | None = None
    omegas_rad_s: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        given = [n for n, v in (("value", self.value), ("num/den", self.num if self.num is not None else self.den),
                                ("points", self.points)) if v is not None]
        if len(given) != 1:
            raise SpecError("weight", self, "exactly one of value, num/den or points")
        if self.value is not None:
            v = self.value
            if isinstance(v, bool) or not isinstance(v, int | float) or not (np.isfinite(v) and v > 0):
                raise SpecError("weight.value", self.value, "a finite magnitude > 0")
            object.__setattr__(self, "value", float(v))
        elif self.points is not None:
            try:
                pts = np.asarray(self.points, dtype=float)
            except (TypeError, ValueError):
                raise SpecError("weight.points", self.points, "a list of [omega_rad_s, magnitude] pairs") from None
            if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2 or not np.all(np.isfinite(pts)) \
                    or np.any(pts <= 0) or np.any(np.diff(pts[:, 0]) <= 0):
                raise SpecError("weight.points", self.points,
                                "at least two [omega_rad_s, magnitude] pairs, omega increasing, both > 0")
            object.__setattr__(self, "points", tuple((float(a), float(b)) for a, b in pts))
        else:
            if self.num is None or self.den is None:
                raise SpecError("weight", self, "a value, or both num and den")
            object.__setattr__(self, "num", _poly(self.num, "weight.num"))
            object.__setattr__(self, "den", _poly(self.den, "weight.den"))
        if self.omegas_rad_s is not None:
            object.__setattr__(self, "omegas_rad_s", _omegas(self.omegas_rad_s, "weight.omegas_rad_s"))

    @classmethod
    def coerce(cls, obj: object, name: str) -> Weight | None:
        if obj is None or isinstance(obj, Weight):
            return obj
        if isinstance(obj, int | float) and not isinstance(obj, bool):
            try:
                return cls(value=float(obj))
            except SpecError as exc:
                raise SpecError(name, obj, exc.allowed) from None
        if isinstance(obj, dict):
            _check_keys(obj, cls, name)
            try:
                return cls(**obj)
            except SpecError as exc:   # name the spec's key, not the generic "weight"
                raise SpecError(exc.field.replace("weight", name, 1), exc.value, exc.allowed) from None
        raise SpecError(name, obj, "a number or a table {num = [...], den = [...]}, {value = ...} or "
                                   "{points = [[omega_rad_s, magnitude], ...]}")

    @property
    def is_flat(self) -> bool:
        """A bare constant (the flat form ``name = number``)."""
        return self.value is not None and self.omegas_rad_s is None

    def to_spec_value(self) -> float | dict:
        """The value in a spec table: the bare number for a flat constant, else :meth:`to_dict`."""
        return self.value if self.is_flat and self.value is not None else self.to_dict()

    def applies(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """Where the bound applies: inside the range of its own frequencies (everywhere without)."""
        return _in_range(self.omegas_rad_s, omega_rad_s)

    def mag(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """|W(j omega)| at each frequency (same shape as ``omega_rad_s``)."""
        w = np.asarray(omega_rad_s, dtype=float)
        if self.value is not None:
            return np.full(w.shape, self.value)
        if self.points is not None:
            pts = np.asarray(self.points)
            return np.exp(np.interp(np.log(w), np.log(pts[:, 0]), np.log(pts[:, 1])))
        num, den = self._tf()
        s = 1j * w
        return np.abs(np.polyval(num, s) / np.polyval(den, s))

    def _tf(self) -> tuple[np.ndarray, np.ndarray]:
        if self.num is None or self.den is None:
            raise SpecError("weight", self, "a transfer function num/den")
        return np.asarray(self.num), np.asarray(self.den)

    def to_dict(self) -> dict:
        """``{"value": v}``, ``{"num": [...], "den": [...]}`` or ``{"points": [...]}`` (with
        ``omegas_rad_s`` when set); :meth:`from_dict` inverts it."""
        if self.value is not None:
            out: dict = {"value": self.value}
        elif self.points is not None:
            out = {"points": [list(p) for p in self.points]}
        else:
            num, den = self._tf()
            out = {"num": [float(v) for v in num], "den": [float(v) for v in den]}
        if self.omegas_rad_s is not None:
            out["omegas_rad_s"] = list(self.omegas_rad_s)
        return out

    @classmethod
    def from_dict(cls, d: dict) -> Weight:
        """A weight from :meth:`to_dict`'s form; unknown keys raise :class:`SpecError`."""
        _check_keys(d, cls, "weight")
        return cls(**d)


def _step(num, den, t):
    _, y = signal.step((num, den), T=t)
    return y


def _tl_poly(a: float) -> tuple[np.ndarray, np.ndarray]:
    poles = a * np.asarray(_TL_POLE_RATIOS)
    return np.array([np.prod(poles)]), np.real(np.poly(-poles))


def _tu_poly(zeta: float, wn: float) -> tuple[np.ndarray, np.ndarray]:
    p = _TU_REAL_POLE_RATIO * zeta * wn
    den = np.polymul([1.0, 2 * zeta * wn, wn * wn], [1.0, p])
    return np.array([wn * wn * p]), den


def synthesise_tracking(settling_time_s: float, overshoot_max: float,
                        rise_time_s: float | None = None) -> tuple[tuple, tuple, tuple, tuple]:
    """Tu and Tl (num, den each) from time-domain targets; see the module docstring.

    Returns ``(tu_num, tu_den, tl_num, tl_den)``. Raises :class:`SpecError` when the targets
    contradict each other (a Tu rise time so slow that Tu would not settle in time).
    """
    t_ref = np.linspace(0.0, 40.0, 8001)
    # Tl: time scaling, settling(a) = settling(1) / a
    num, den = _tl_poly(1.0)
    ts1 = timeresp.settling_time(t_ref, _step(num, den, t_ref), 0.0, 1.0)
    a = ts1 / settling_time_s
    tl_num, tl_den = _tl_poly(a)
    # Tu: zeta by bisection on the overshoot (decreasing in zeta), wn = 1 reference
    def os_of(z: float) -> float:
        n, d = _tu_poly(z, 1.0)
        return timeresp.overshoot(t_ref, _step(n, d, t_ref), 0.0, 1.0)

    lo, hi = 0.05, 1.5
    if overshoot_max <= os_of(hi):
        zeta = hi
    else:
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if os_of(mid) > overshoot_max:
                lo = mid
            else:
                hi = mid
        zeta = hi
    n, d = _tu_poly(zeta, 1.0)
    y1 = _step(n, d, t_ref)
    if rise_time_s is not None:
        wn = timeresp.rise_time(t_ref, y1, 0.0, 1.0) / rise_time_s
        if timeresp.settling_time(t_ref, y1, 0.0, 1.0) / wn > settling_time_s:
            raise SpecError("tracking.rise_time_s", rise_time_s,
                            f"a rise time fast enough for Tu to settle within {settling_time_s} s")
    else:
        wn = timeresp.settling_time(t_ref, y1, 0.0, 1.0) / (_TU_SETTLING_FRACTION * settling_time_s)
    tu_num, tu_den = _tu_poly(zeta, wn)
    return (tuple(map(float, tu_num)), tuple(map(float, tu_den)),
            tuple(map(float, tl_num)), tuple(map(float, tl_den)))


@dataclass(frozen=True)
class Tracking:
    """Tracking tolerances |Tl| <= |F T| <= |Tu| and the time-domain intent.

    Give ``tu_num/tu_den/tl_num/tl_den`` (transfer functions with unit DC gain), or give
    ``settling_time_s`` and ``overshoot_max`` (and optionally ``rise_time_s``) and the models are
    synthesised. ``settling_time_s``, ``overshoot_max`` and ``steady_state_error_max`` are also
    what :func:`workbench.design.check` tests the step responses of F T against, when given.
    ``omega_max_rad_s`` caps the frequency range of the frequency-domain tracking check
    (default: the largest design frequency, or of ``omegas_rad_s``). ``omegas_rad_s``: tracking's
    own design frequencies (bounded there and at any bound frequency inside their range; checked
    over that range), as for a :class:`Weight`.
    """

    tu_num: tuple[float, ...] | None = None
    tu_den: tuple[float, ...] | None = None
    tl_num: tuple[float, ...] | None = None
    tl_den: tuple[float, ...] | None = None
    settling_time_s: float | None = None
    overshoot_max: float | None = None
    rise_time_s: float | None = None
    steady_state_error_max: float | None = None
    omega_max_rad_s: float | None = None
    omegas_rad_s: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.omegas_rad_s is not None:
            object.__setattr__(self, "omegas_rad_s", _omegas(self.omegas_rad_s, "tracking.omegas_rad_s"))
        for name, lo, hi in (("settling_time_s", 0.0, 1e6), ("rise_time_s", 0.0, 1e6),
                             ("overshoot_max", 0.0, 1.0), ("steady_state_error_max", 0.0, 1.0),
                             ("omega_max_rad_s", 0.0, 1e9)):
            v = getattr(self, name)
            if v is not None:
                if not isinstance(v, int | float) or not np.isfinite(v) or not lo < v <= hi:
                    raise SpecError(f"tracking.{name}", v, f"a number in ({lo}, {hi}]")
                object.__setattr__(self, name, float(v))
        given = [getattr(self, n) is not None for n in ("tu_num", "tu_den", "tl_num", "tl_den")]
        if any(given) and not all(given):
            raise SpecError("tracking", "partial Tu/Tl", "all of tu_num, tu_den, tl_num, tl_den")
        if all(given):
            for n in ("tu_num", "tu_den", "tl_num", "tl_den"):
                object.__setattr__(self, n, _poly(getattr(self, n), f"tracking.{n}"))
            for which in ("tu", "tl"):
                num, den = getattr(self, f"{which}_num"), getattr(self, f"{which}_den")
                if len(num) > len(den):
                    raise SpecError(f"tracking.{which}_num", num, "a proper model (deg num <= deg den)")
                if np.any(np.real(np.roots(den)) >= 0):
                    raise SpecError(f"tracking.{which}_den", den, "a stable model (poles in Re s < 0)")
        else:
            if self.settling_time_s is None or self.overshoot_max is None:
                raise SpecError("tracking", "no models",
                                "tu_num/tu_den/tl_num/tl_den, or settling_time_s and overshoot_max")
            tu_num, tu_den, tl_num, tl_den = synthesise_tracking(
                self.settling_time_s, self.overshoot_max, self.rise_time_s)
            object.__setattr__(self, "tu_num", tu_num)
            object.__setattr__(self, "tu_den", tu_den)
            object.__setattr__(self, "tl_num", tl_num)
            object.__setattr__(self, "tl_den", tl_den)

    def models(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(tu_num, tu_den, tl_num, tl_den) as arrays (always set after construction)."""
        if self.tu_num is None or self.tu_den is None or self.tl_num is None or self.tl_den is None:
            raise SpecError("tracking", "no models", "tu_num/tu_den/tl_num/tl_den")
        return np.asarray(self.tu_num), np.asarray(self.tu_den), np.asarray(self.tl_num), np.asarray(self.tl_den)

    def applies(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """Where tracking is bounded: inside the range of its own frequencies (everywhere without)."""
        return _in_range(self.omegas_rad_s, omega_rad_s)

    def tu(self) -> control.TransferFunction:
        num, den, _, _ = self.models()
        return control.tf(list(num), list(den))

    def tl(self) -> control.TransferFunction:
        _, _, num, den = self.models()
        return control.tf(list(num), list(den))

    def tu_mag(self, omega_rad_s: np.ndarray) -> np.ndarray:
        num, den, _, _ = self.models()
        s = 1j * np.asarray(omega_rad_s, dtype=float)
        return np.abs(np.polyval(num, s) / np.polyval(den, s))

    def tl_mag(self, omega_rad_s: np.ndarray) -> np.ndarray:
        _, _, num, den = self.models()
        s = 1j * np.asarray(omega_rad_s, dtype=float)
        return np.abs(np.polyval(num, s) / np.polyval(den, s))

    def delta_db(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """Allowed variation 20 log|Tu| - 20 log|Tl| in dB at each frequency."""
        return 20 * np.log10(self.tu_mag(omega_rad_s)) - 20 * np.log10(self.tl_mag(omega_rad_s))

    def to_dict(self) -> dict:
        """The set fields (models as lists); :meth:`from_dict` inverts it."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, d: dict) -> Tracking:
        """Tracking from a table of its fields; unknown keys raise :class:`SpecError`."""
        _check_keys(d, cls, "tracking")
        return cls(**d)


_WEIGHT_FIELDS = ("sensitivity", "input_disturbance", "control_effort")


@dataclass(frozen=True)
class Spec:
    """A QFT design spec (see the module docstring for units and the TOML form).

    ``robust_stability_m``: |L/(1+L)| <= M (a number, or ``{value = M, omegas_rad_s = [...]}``:
    its own design frequencies, kept in ``robust_stability_omegas_rad_s``, which is not a key of
    the TOML form); ``sensitivity``: |1/(1+L)| <= W;
    ``input_disturbance``: |P/(1+L)| <= W (N/duty); ``control_effort``: |G/(1+L)| <= W
    (duty/N); ``tracking``: :class:`Tracking`; ``ts_s``: sample period for discretisation and
    the cost of feedback.

    ``omegas_rad_s`` after construction: every design frequency (the common list and the specs'
    own ``omegas_rad_s``, sorted); the common list may be left out when some spec has its own.
    A spec without its own frequencies applies at every frequency (:meth:`applies`).
    """

    omegas_rad_s: tuple[float, ...] = ()
    robust_stability_m: float | None = None
    sensitivity: Weight | None = None
    input_disturbance: Weight | None = None
    control_effort: Weight | None = None
    tracking: Tracking | None = None
    ts_s: float = 0.01
    robust_stability_omegas_rad_s: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        self._coerce_robust_stability()
        for name in _WEIGHT_FIELDS:
            object.__setattr__(self, name, Weight.coerce(getattr(self, name), name))
        if isinstance(self.tracking, dict):
            object.__setattr__(self, "tracking", Tracking.from_dict(self.tracking))
        elif self.tracking is not None and not isinstance(self.tracking, Tracking):
            raise SpecError("tracking", self.tracking, "a table or a Tracking")
        own = [w for w in self._own_omegas() if w is not None]
        given = self.omegas_rad_s is not None and not (isinstance(self.omegas_rad_s, tuple | list)
                                                       and len(self.omegas_rad_s) == 0)
        if not given and not own:
            raise SpecError("omegas_rad_s", None, "a list of design frequencies (required)")
        om = _omegas(self.omegas_rad_s, "omegas_rad_s") if given else ()
        if own:  # the design frequencies: the common ones and every spec's own
            om = tuple(float(w) for w in np.unique(np.concatenate([np.asarray(om, dtype=float), *own])))
        object.__setattr__(self, "omegas_rad_s", om)
        if self.robust_stability_m is not None:
            m = self.robust_stability_m
            if not isinstance(m, int | float) or not np.isfinite(m) or not 1.0 < m <= 100.0:
                raise SpecError("robust_stability_m", m, "a number in (1, 100]")
            object.__setattr__(self, "robust_stability_m", float(m))
        if self.sensitivity is not None and self.sensitivity.is_flat and self.sensitivity.value is not None \
                and self.sensitivity.value <= 1.0:
            # |S| <= W < 1 at every frequency is impossible for a strictly proper loop
            raise SpecError("sensitivity", self.sensitivity.value,
                            "a constant bound > 1, a frequency weight, or {value = ..., omegas_rad_s = [...]}")
        for name in _WEIGHT_FIELDS + ("tracking",):
            item = getattr(self, name)
            if isinstance(item, Weight) and item.points is not None and item.omegas_rad_s is not None:
                lo, hi = item.points[0][0], item.points[-1][0]
                if item.omegas_rad_s[0] < lo * (1 - 1e-9) or item.omegas_rad_s[-1] > hi * (1 + 1e-9):
                    raise SpecError(f"{name}.omegas_rad_s", list(item.omegas_rad_s),
                                    f"frequencies inside the points' range [{lo:g}, {hi:g}] rad/s")
        ts = self.ts_s
        if not isinstance(ts, int | float) or not np.isfinite(ts) or not 0.0 < ts <= 10.0:
            raise SpecError("ts_s", ts, "a sample period in (0, 10] s")
        object.__setattr__(self, "ts_s", float(ts))
        if self.ts_s > 0 and max(self.omegas_rad_s) >= math.pi / self.ts_s:
            raise SpecError("omegas_rad_s", max(self.omegas_rad_s),
                            f"frequencies below the Nyquist frequency pi/ts_s = {math.pi / self.ts_s:g} rad/s")

    def _coerce_robust_stability(self) -> None:
        """``robust_stability_m`` given as ``{value = M, omegas_rad_s = [...]}``: M, and its own
        frequencies in ``robust_stability_omegas_rad_s``."""
        m = self.robust_stability_m
        if isinstance(m, dict):
            for key in m:
                if key not in ("value", "omegas_rad_s"):
                    raise SpecError(f"robust_stability_m.{key}", m[key], "one of the keys value, omegas_rad_s")
            if "value" not in m:
                raise SpecError("robust_stability_m", m, "a number M, or a table {value = M, omegas_rad_s = [...]}")
            if "omegas_rad_s" in m and self.robust_stability_omegas_rad_s is not None:
                raise SpecError("robust_stability_omegas_rad_s", self.robust_stability_omegas_rad_s,
                                "not given beside robust_stability_m.omegas_rad_s")
            object.__setattr__(self, "robust_stability_m", m["value"])
            if "omegas_rad_s" in m:
                object.__setattr__(self, "robust_stability_omegas_rad_s", m["omegas_rad_s"])
        if self.robust_stability_omegas_rad_s is not None:
            if self.robust_stability_m is None:
                raise SpecError("robust_stability_omegas_rad_s", self.robust_stability_omegas_rad_s,
                                "frequencies of a robust_stability_m that is set")
            object.__setattr__(self, "robust_stability_omegas_rad_s",
                               _omegas(self.robust_stability_omegas_rad_s, "robust_stability_m.omegas_rad_s"))

    def _own_omegas(self) -> list[tuple[float, ...] | None]:
        return [self.robust_stability_omegas_rad_s] + [getattr(getattr(self, n), "omegas_rad_s", None)
                                                        for n in _WEIGHT_FIELDS + ("tracking",)]

    def applies(self, name: str, omega_rad_s: np.ndarray) -> np.ndarray:
        """Where spec ``name`` is bounded and checked: inside the range of its own frequencies,
        everywhere without."""
        omega = np.asarray(omega_rad_s, dtype=float)
        if name == "robust_stability":
            return _in_range(self.robust_stability_omegas_rad_s, omega)
        item = getattr(self, name)
        if item is None:
            return np.ones(omega.shape, dtype=bool)
        return item.applies(omega)

    def tracking_omega_max_rad_s(self) -> float:
        """The top of the frequency-domain tracking check: ``tracking.omega_max_rad_s``, else the
        largest of tracking's own frequencies, else the largest design frequency."""
        tr = self.tracking
        if tr is not None and tr.omega_max_rad_s is not None:
            return tr.omega_max_rad_s
        if tr is not None and tr.omegas_rad_s is not None:
            return tr.omegas_rad_s[-1]
        return max(self.omegas_rad_s)

    @staticmethod
    def valid_keys() -> list[str]:
        """The keys of the TOML / dict form (robust stability's own frequencies go in its table)."""
        return [f.name for f in fields(Spec) if f.name != "robust_stability_omegas_rad_s"]

    @property
    def spec_names(self) -> list[str]:
        """The names of the specs that are set, in the order bounds are computed."""
        out = []
        if self.robust_stability_m is not None:
            out.append("robust_stability")
        for name in _WEIGHT_FIELDS:
            if getattr(self, name) is not None:
                out.append(name)
        if self.tracking is not None:
            out.append("tracking")
        return out

    @classmethod
    def from_dict(cls, d: dict) -> Spec:
        """A spec from a plain dict (e.g. parsed TOML); unknown keys raise :class:`SpecError`."""
        if not isinstance(d, dict):
            raise SpecError("spec", d, "a table of keys")
        valid = cls.valid_keys()
        for key in d:
            if key not in valid:
                raise SpecError(key, d[key], f"one of the keys {', '.join(valid)}")
        return cls(**d)

    @classmethod
    def from_toml(cls, path_or_text: str | Path) -> Spec:
        """A spec from a TOML file path or TOML text."""
        if isinstance(path_or_text, Path) or (isinstance(path_or_text, str) and "=" not in path_or_text
                                              and Path(path_or_text).is_file()):
            text = Path(path_or_text).read_text()
        else:
            text = str(path_or_text)
        try:
            d = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise SpecError("toml", str(exc), "valid TOML") from None
        return cls.from_dict(d)

    def to_dict(self) -> dict:
        """A plain, JSON- and TOML-safe dict; ``Spec.from_dict(s.to_dict()) == s``."""
        out: dict = {"omegas_rad_s": list(self.omegas_rad_s), "ts_s": self.ts_s}
        if self.robust_stability_m is not None:
            out["robust_stability_m"] = (self.robust_stability_m if self.robust_stability_omegas_rad_s is None else
                                         {"value": self.robust_stability_m,
                                          "omegas_rad_s": list(self.robust_stability_omegas_rad_s)})
        for name in _WEIGHT_FIELDS:
            w = getattr(self, name)
            if w is not None:
                out[name] = w.to_spec_value()
        if self.tracking is not None:
            out["tracking"] = self.tracking.to_dict()
        return out

    def weight_mag(self, name: str, omega_rad_s: np.ndarray) -> np.ndarray:
        """The bound's magnitude for a spec name at the given frequencies."""
        omega = np.asarray(omega_rad_s, dtype=float)
        if name == "robust_stability":
            return np.full(omega.shape, self.robust_stability_m)
        w = getattr(self, name)
        return w.mag(omega)
