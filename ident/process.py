"""Continuous-time process models (MATLAB ``procest``-like) fitted by output-error least squares.

The cost is ``sum_r ||y_r - y_hat_r||^2`` over one or more records, ``y_hat_r`` an exact
zero-order-hold *simulation* (:mod:`workbench.ident.structures`) of

    y_hat_r = K * g_r(poles, Tz, Td) + offset_r + F_r(poles, Td) x0_r

with K, the poles (``ln T1``, ``ln T2`` or ``ln wn``, ``ln zeta``), ``Tz`` and ``Td`` shared by all
records and one output offset and initial state ``x0_r`` per record (``initial='estimate'``,
the default) or ``x0_r = 0`` (``initial='zero'``). It is minimised with
``scipy.optimize.least_squares`` (``trf``, ``x_scale='jac'``) from the best point of a global
grid over the pole pair (and integer dead time), at which every linear parameter (K, K*Tz, the
offsets and initial states) is solved exactly by linear least squares (no ARX anywhere).

Naming: ``t1_s <= t2_s`` always (T1 the fast pole, the motor; T2 the slow one, the spring), as
in the seed paper's Tp1 / Tp2. Uncertainty is ``sigma^2 (J^T J)^-1`` at the optimum with
``sigma^2 = SSR / (N - p)``, J by central differences, mapped from the log parameters to
natural units by the delta method.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import control
import numpy as np
from scipy.linalg import qr
from scipy.optimize import least_squares
from scipy.signal import fftconvolve, lfilter

from .checks import ResidualTest, check_record, fit_percent, residual_test
from .errors import IdentDataError, IdentificationError
from .structures import DiscreteModel, ModelStructure, denominator, discretise_zoh, numerator

log = logging.getLogger(__name__)

_INITIAL = ("estimate", "zero")
_ZETA_GRID = (0.05, 0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0, 1.4, 2.0)


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ProcessModel:
    """A fitted process model with its uncertainty and diagnostics.

    Fields that a structure does not have are 0 (``td_s``, ``tz_s``, ``t2_s`` of ``P1``) or NaN
    (``zeta``/``wn_rad_s`` of ``P1``; ``t1_s``/``t2_s`` of an underdamped ``P2U``). For real
    poles ``wn_rad_s = 1/sqrt(T1 T2)`` and ``zeta = (T1+T2)/(2 sqrt(T1 T2))`` are derived.

    ``params`` / ``std`` hold every estimated parameter in natural units (``k``, ``t1_s``,
    ``t2_s`` / ``wn_rad_s``, ``zeta``, ``tz_s``, ``td_s``, then ``offset``, ``x0[i]`` for one
    record or ``offset[r]``, ``x0[r][i]`` for several), ``covariance`` is in the order of
    ``param_names``. ``derived`` adds ``t_sum_s = T1+T2``, ``t_prod_s2 = T1 T2`` (and their
    ``*_std``), which stay well determined when the poles nearly coincide.

    ``std_robust`` is a Newey–West (Bartlett) version of ``std`` that stays honest when the
    residuals are coloured (model error, e.g. a nonlinear rig): compare the two; where they differ
    much, the white-noise ``std`` is optimistic.

    ``fit_percent`` is the simulation fit on the estimation data with the initial state treated as
    ``initial`` says (``'estimate'`` or ``'zero'``).
    """

    structure: str
    k: float
    t1_s: float
    t2_s: float
    td_s: float
    tz_s: float
    zeta: float
    wn_rad_s: float
    offset: float
    x0: tuple[float, ...]
    params: dict[str, float]
    param_names: tuple[str, ...]
    covariance: np.ndarray
    std: dict[str, float]
    derived: dict[str, float]
    fit_percent: float
    initial: str
    residual: ResidualTest
    fpe: float
    aic: float
    aicc: float
    bic: float
    noise_std: float
    warnings: tuple[str, ...]
    n_samples: int
    ts_s: float
    n_params: int
    n_records: int = 1
    record_offsets: tuple[float, ...] = ()
    record_x0: tuple[tuple[float, ...], ...] = ()
    record_fit_percent: tuple[float, ...] = ()
    record_residuals: tuple[ResidualTest, ...] = ()
    nfev: int = 0
    label: str = ""
    meta: dict[str, float] = field(default_factory=dict)
    std_robust: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "covariance", _ro(self.covariance))

    # --- the plant ----------------------------------------------------------------------------
    @property
    def struct(self) -> ModelStructure:
        return ModelStructure.parse(self.structure)

    def _poles(self) -> dict[str, float]:
        s = self.struct
        if s.order == 1:
            return {"t1_s": self.t1_s}
        if s.underdamped:
            return {"wn_rad_s": self.wn_rad_s, "zeta": self.zeta}
        return {"t1_s": self.t1_s, "t2_s": self.t2_s}

    def num_den(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous ``(num, den)`` without the dead time (descending powers of s)."""
        s = self.struct
        return numerator(self.k, self.tz_s, s.zero), denominator(s, self._poles())

    def discrete(self, ts_s: float | None = None) -> DiscreteModel:
        """Exact ZOH discretisation (dead time included) at ``ts_s`` (default: the fit's)."""
        num, den = self.num_den()
        return discretise_zoh(num, den, self.ts_s if ts_s is None else ts_s, self.td_s)

    def to_tf(self, pade_order: int = 3) -> control.TransferFunction:
        """Continuous ``control.TransferFunction``; a dead time becomes a Padé approximation of
        ``pade_order`` (``pade_order=0`` drops it: use :meth:`frequency_response` for the exact
        ``exp(-j w Td)``)."""
        num, den = self.num_den()
        tf = control.tf(num, den)
        if self.td_s > 0.0 and pade_order > 0:
            pn, pd = control.pade(self.td_s, pade_order)
            tf = tf * control.tf(pn, pd)
        return tf

    def frequency_response(self, omega_rad_s: np.ndarray, *, discrete: bool = False) -> np.ndarray:
        """Complex response at ``omega_rad_s``: continuous ``P(jw) exp(-jw Td)`` (exact delay), or
        with ``discrete=True`` the sampled ZOH system ``H(e^{jw Ts})``."""
        w = np.asarray(omega_rad_s, dtype=float)
        if discrete:
            return self.discrete().frequency_response(w)
        num, den = self.num_den()
        s = 1j * w
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * self.td_s)

    def simulate(self, u: np.ndarray, *, x0: str | Sequence[float] = "zero", offset: bool = True,
                 record: int = 0) -> np.ndarray:
        """Simulated output for input ``u`` (held, ``u[k]`` over ``[k, k+1) Ts``).

        ``x0='zero'`` starts from rest, ``x0='fit'`` from the state estimated for record
        ``record``, or an explicit state vector; ``offset`` adds that record's output offset.
        """
        u = np.asarray(u, dtype=float)
        dm = self.discrete()
        y = self.k * _forced_unit(dm, self, u)
        if isinstance(x0, str):
            if x0 not in ("zero", "fit"):
                raise IdentDataError(f"x0 = {x0!r} is not allowed: expected 'zero', 'fit' or a state vector",
                                     reason="bad_argument", field="x0")
            state = np.asarray(self.record_x0[record] if self.record_x0 else self.x0) if x0 == "fit" else None
        else:
            state = np.asarray(x0, dtype=float)
        if state is not None and state.size:
            y = y + dm.free(state, u.size)
        if offset:
            y = y + (self.record_offsets[record] if self.record_offsets else self.offset)
        return y

    def compare(self, u: np.ndarray, y: np.ndarray, *, initial: str = "estimate") -> tuple[float, np.ndarray]:
        """Simulation fit % of this model on another record (MATLAB ``compare``).

        With ``initial='estimate'`` the offset and initial state are re-estimated on ``y`` by linear
        least squares (the plant parameters stay fixed); with ``'zero'`` the state starts at rest
        and only the offset is estimated. Returns ``(fit_percent, y_hat)``.
        """
        u, y, _ = check_record(u, y, self.ts_s)
        if initial not in _INITIAL:
            raise IdentDataError(f"initial = {initial!r} is not allowed: expected one of {_INITIAL}",
                                 reason="bad_argument", field="initial")
        dm = self.discrete()
        g = self.k * _forced_unit(dm, self, u)
        cols = [np.ones(u.size)]
        if initial == "estimate":
            cols.extend(dm.free_basis(u.size).T)
        X = np.column_stack(cols)
        coef, *_ = np.linalg.lstsq(X, y - g, rcond=None)
        y_hat = g + X @ coef
        return fit_percent(y, y_hat), y_hat

    # --- serialisation ------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-safe dictionary (NaN written as None)."""
        def f(v: float) -> float | None:
            return None if v is None or not math.isfinite(v) else float(v)
        return {
            "structure": self.structure, "k": f(self.k), "t1_s": f(self.t1_s), "t2_s": f(self.t2_s),
            "td_s": f(self.td_s), "tz_s": f(self.tz_s), "zeta": f(self.zeta), "wn_rad_s": f(self.wn_rad_s),
            "offset": f(self.offset), "x0": [f(v) for v in self.x0],
            "params": {k: f(v) for k, v in self.params.items()}, "param_names": list(self.param_names),
            "covariance": [[f(v) for v in row] for row in self.covariance.tolist()],
            "std": {k: f(v) for k, v in self.std.items()}, "derived": {k: f(v) for k, v in self.derived.items()},
            "fit_percent": f(self.fit_percent), "initial": self.initial, "residual": self.residual.to_dict(),
            "fpe": f(self.fpe), "aic": f(self.aic), "aicc": f(self.aicc), "bic": f(self.bic),
            "noise_std": f(self.noise_std), "warnings": list(self.warnings), "n_samples": self.n_samples,
            "ts_s": self.ts_s, "n_params": self.n_params, "n_records": self.n_records,
            "record_offsets": [f(v) for v in self.record_offsets],
            "record_x0": [[f(v) for v in x] for x in self.record_x0],
            "record_fit_percent": [f(v) for v in self.record_fit_percent],
            "record_residuals": [r.to_dict() for r in self.record_residuals],
            "nfev": self.nfev, "label": self.label, "meta": {k: f(v) for k, v in self.meta.items()},
            "std_robust": {k: f(v) for k, v in self.std_robust.items()},
        }

    @classmethod
    def from_dict(cls, d: dict) -> ProcessModel:
        """Inverse of :meth:`to_dict`."""
        def f(v: float | str | None) -> float:
            return float("nan") if v is None else float(v)
        return cls(
            structure=d["structure"], k=f(d["k"]), t1_s=f(d["t1_s"]), t2_s=f(d["t2_s"]), td_s=f(d["td_s"]),
            tz_s=f(d["tz_s"]), zeta=f(d["zeta"]), wn_rad_s=f(d["wn_rad_s"]), offset=f(d["offset"]),
            x0=tuple(f(v) for v in d["x0"]), params={k: f(v) for k, v in d["params"].items()},
            param_names=tuple(d["param_names"]),
            covariance=np.array([[f(v) for v in row] for row in d["covariance"]], dtype=float).reshape(
                len(d["param_names"]), len(d["param_names"])),
            std={k: f(v) for k, v in d["std"].items()}, derived={k: f(v) for k, v in d["derived"].items()},
            fit_percent=f(d["fit_percent"]), initial=d["initial"], residual=ResidualTest.from_dict(d["residual"]),
            fpe=f(d["fpe"]), aic=f(d["aic"]), aicc=f(d["aicc"]), bic=f(d["bic"]), noise_std=f(d["noise_std"]),
            warnings=tuple(d["warnings"]), n_samples=int(d["n_samples"]), ts_s=float(d["ts_s"]),
            n_params=int(d["n_params"]), n_records=int(d["n_records"]),
            record_offsets=tuple(f(v) for v in d["record_offsets"]),
            record_x0=tuple(tuple(f(v) for v in x) for x in d["record_x0"]),
            record_fit_percent=tuple(f(v) for v in d["record_fit_percent"]),
            record_residuals=tuple(ResidualTest.from_dict(r) for r in d["record_residuals"]),
            nfev=int(d["nfev"]), label=d.get("label", ""), meta={k: f(v) for k, v in d.get("meta", {}).items()},
            std_robust={k: f(v) for k, v in d.get("std_robust", {}).items()})


def _forced_unit(dm: DiscreteModel, model: ProcessModel, u: np.ndarray) -> np.ndarray:
    """Forced response of the model divided by K (the zero and the dead time included)."""
    num = numerator(1.0, model.tz_s, model.struct.zero)
    return discretise_zoh(num, model.num_den()[1], dm.ts_s, model.td_s).forced(u)


# ----------------------------------------------------------------------------------------------
# The estimation problem
# ----------------------------------------------------------------------------------------------

class _Problem:
    """Parameter layout and model evaluation for one structure over one or more records.

    theta = [structural (ln T1, ln T2 | ln wn, ln zeta; tz_s; td_s), K, per record: offset, x0...]
    """

    def __init__(self, structure: ModelStructure, records: list[tuple[np.ndarray, np.ndarray]], ts_s: float,
                 initial: str, max_delay_s: float) -> None:
        self.s = structure
        self.records = records
        self.ts_s = ts_s
        self.initial = initial
        self.n = structure.order
        self.n_x0 = self.n if initial == "estimate" else 0
        self.max_delay_s = max_delay_s
        names = ["ln_t1", "ln_t2"] if (self.n == 2 and not structure.underdamped) else (
            ["ln_wn", "ln_zeta"] if structure.underdamped else ["ln_t1"])
        if structure.zero:
            names.append("tz_s")
        if structure.delay:
            names.append("td_s")
        self.struct_names = names
        self.n_struct = len(names)
        self.R = len(records)
        self.n_per = 1 + self.n_x0
        self.n_theta = self.n_struct + 1 + self.R * self.n_per
        self.n_total = int(sum(u.size for u, _ in records))
        self.y_all = np.concatenate([y for _, y in records])
        duration = min(u.size for u, _ in records) * ts_s
        self.duration_s = duration
        lo, hi = [], []
        for nm in names:
            if nm == "ln_t1" or nm == "ln_t2":
                lo.append(math.log(ts_s * 1e-3))
                hi.append(math.log(duration * 1e3))
            elif nm == "ln_wn":
                lo.append(math.log(1e-3 / duration))
                hi.append(math.log(1e3 / ts_s))
            elif nm == "ln_zeta":
                lo.append(math.log(1e-3))
                hi.append(math.log(1e2))
            elif nm == "tz_s":
                lo.append(-1e3 * duration)
                hi.append(1e3 * duration)
            else:  # td_s
                lo.append(0.0)
                hi.append(max_delay_s)
        lo += [-np.inf] * (1 + self.R * self.n_per)
        hi += [np.inf] * (1 + self.R * self.n_per)
        self.lower = np.array(lo)
        self.upper = np.array(hi)
        self._parts_cache: tuple[bytes, list[tuple[np.ndarray, np.ndarray | None]]] | None = None
        self._free_cache: dict[tuple[tuple[str, float], ...], list[np.ndarray | None]] = {}

    # structural parameters -> (poles dict, tz, td)
    def natural(self, th: np.ndarray) -> tuple[dict[str, float], float, float]:
        it = iter(range(self.n_struct))
        poles: dict[str, float] = {}
        if self.s.underdamped:
            poles["wn_rad_s"] = math.exp(th[next(it)])
            poles["zeta"] = math.exp(th[next(it)])
        else:
            poles["t1_s"] = math.exp(th[next(it)])
            if self.n == 2:
                poles["t2_s"] = math.exp(th[next(it)])
        tz = th[next(it)] if self.s.zero else 0.0
        td = th[next(it)] if self.s.delay else 0.0
        return poles, float(tz), float(td)

    def parts(self, th: np.ndarray) -> list[tuple[np.ndarray, np.ndarray | None]]:
        """Per record: unit-gain forced response g_r and free basis F_r (or None).

        The last result is kept (``least_squares`` asks for the Jacobian at the point whose residual
        it has just evaluated), and so are the last few free bases, which do not depend on ``tz_s`` (a
        difference step in it reuses them; ``td_s`` changes ``Phi`` by rounding, so it is part of the key).
        """
        key = np.asarray(th, dtype=float).tobytes()
        if self._parts_cache is not None and self._parts_cache[0] == key:
            return self._parts_cache[1]
        poles, tz, td = self.natural(th)
        dm = discretise_zoh(numerator(1.0, tz, self.s.zero), denominator(self.s, poles), self.ts_s, td)
        pole_key = (*sorted(poles.items()), ("td_s", td))
        frees = self._free_cache.get(pole_key)
        if frees is None:
            frees = [dm.free_basis(u.size) if self.n_x0 else None for u, _ in self.records]
            if len(self._free_cache) >= 4:
                self._free_cache.pop(next(iter(self._free_cache)))
            self._free_cache[pole_key] = frees
        out = [(dm.forced(u), F) for (u, _), F in zip(self.records, frees, strict=True)]
        self._parts_cache = (key, out)
        return out

    def predict(self, theta: np.ndarray, parts=None) -> np.ndarray:
        if parts is None:
            parts = self.parts(theta[: self.n_struct])
        k = theta[self.n_struct]
        ys = []
        for r, (g, F) in enumerate(parts):
            base = self.n_struct + 1 + r * self.n_per
            y = k * g + theta[base]
            if F is not None:
                y = y + F @ theta[base + 1: base + self.n_per]
            ys.append(y)
        return np.concatenate(ys)

    def residual(self, theta: np.ndarray) -> np.ndarray:
        return self.y_all - self.predict(theta)

    def jac(self, theta: np.ndarray, central: bool = False) -> np.ndarray:
        """Jacobian of the residual (analytic in the linear parameters, differences in the rest)."""
        parts = self.parts(theta[: self.n_struct])
        J = np.zeros((self.n_total, self.n_theta))
        y0 = self.predict(theta, parts)
        for j in range(self.n_struct):
            name = self.struct_names[j]
            if name.startswith("ln_"):
                h = 1e-6
            elif name == "td_s":
                h = 1e-5 * self.ts_s
            else:
                h = 1e-6 * max(abs(theta[j]), self.ts_s)
            tp = theta.copy()
            if central:
                tm = theta.copy()
                tp[j] += h
                tm[j] -= h
                if name == "td_s" and tm[j] < 0.0:
                    tm[j] = theta[j]
                    J[:, j] = -(self.predict(tp) - y0) / h
                else:
                    J[:, j] = -(self.predict(tp) - self.predict(tm)) / (2 * h)
            else:
                if name == "td_s" and theta[j] + h > self.upper[j]:
                    h = -h
                tp[j] += h
                J[:, j] = -(self.predict(tp) - y0) / h
        J[:, self.n_struct] = -np.concatenate([g for g, _ in parts])
        row = 0
        for r, (g, F) in enumerate(parts):
            base = self.n_struct + 1 + r * self.n_per
            J[row: row + g.size, base] = -1.0
            if F is not None:
                J[row: row + g.size, base + 1: base + self.n_per] = -F
            row += g.size
        return J

    # --- the global grid --------------------------------------------------------------------
    def grid(self, n_grid: int, delays: Sequence[int]) -> tuple[np.ndarray, float]:
        """Best theta over the grid (linear parameters exact) and its SSR.

        With several delays a coarse pole grid picks the delay first, then the full pole grid is
        searched at that delay and its neighbours.
        """
        delays = list(delays)
        if len(delays) > 1:
            _, _, d_best = self._grid_search(max(5, n_grid // 2), delays)
            near = [d for d in delays if abs(d - d_best) <= 1] or [d_best]
            theta, ssr, _ = self._grid_search(n_grid, near)
            return theta, ssr
        theta, ssr, _ = self._grid_search(n_grid, delays)
        return theta, ssr

    def _pole_points(self, n_grid: int) -> list[tuple[float, ...]]:
        ts, dur = self.ts_s, self.duration_s
        if self.s.underdamped:
            wns = np.geomspace(2.0 / dur, 0.9 * np.pi / ts, n_grid)
            return [(math.log(w), math.log(z)) for w in wns for z in _ZETA_GRID]
        ts_grid = np.geomspace(ts / 2.0, dur, n_grid)
        if self.n == 1:
            return [(math.log(t),) for t in ts_grid]
        return [(math.log(ts_grid[i]), math.log(ts_grid[j])) for i in range(n_grid) for j in range(i + 1, n_grid)]

    def _grid_search(self, n_grid: int, delays: Sequence[int]) -> tuple[np.ndarray, float, int]:
        """Grid search. The linear least squares uses every ``stride``-th sample (at most about
        4000 rows per record; the simulation itself is always over the full record), which only
        affects which grid point starts the optimiser.

        Real poles: every grid point's SSR at once (:meth:`_grid_ssr_real`), then the best point
        evaluated again in the fitter's own coordinates (:meth:`_grid_point`), so the start is
        exactly what a point-by-point search gives. Underdamped poles: point by point.
        """
        strides = [max(1, u.size // 4000) for u, _ in self.records]
        rows = [np.arange(0, u.size, st) for (u, _), st in zip(self.records, strides, strict=True)]
        y_sub = np.concatenate([y[ix] for (_, y), ix in zip(self.records, rows, strict=True)])
        points = self._pole_points(n_grid)
        if self.s.underdamped:
            best: tuple[float, np.ndarray, int] | None = None
            for d in delays:
                for pp in points:
                    ssr, full = self._grid_point(pp, d, rows, strides, y_sub)
                    if np.isfinite(ssr) and (best is None or ssr < best[0]):
                        best = (ssr, full, d)
        else:
            ssr_all = self._grid_ssr_real(n_grid, delays, rows, y_sub)
            best = None
            if np.any(np.isfinite(ssr_all)):
                flat = int(np.argmin(np.where(np.isfinite(ssr_all), ssr_all, np.inf)))
                d = int(delays[flat // len(points)])
                ssr, full = self._grid_point(points[flat % len(points)], d, rows, strides, y_sub)
                if np.isfinite(ssr):
                    best = (ssr, full, d)
        if best is None:
            raise IdentificationError("the initialisation grid found no finite fit", reason="non_finite",
                                      structure=self.s.name)
        return best[1], best[0], best[2]

    def _grid_point(self, pole_pt: tuple[float, ...], d: int, rows: list[np.ndarray], strides: list[int],
                    y_sub: np.ndarray) -> tuple[float, np.ndarray]:
        """SSR and full theta (linear parameters solved) at one grid point, integer delay ``d``."""
        ts = self.ts_s
        td = d * ts
        n_shared = 2 if self.s.zero else 1
        th = self._grid_theta(pole_pt, td)
        poles, _, _ = self.natural(th)
        den = denominator(self.s, poles)
        dm1 = discretise_zoh(numerator(1.0), den, ts, td)
        dms = discretise_zoh(np.array([1.0, 0.0]), den, ts, td) if self.s.zero else None
        X = np.zeros((y_sub.size, n_shared + self.R * self.n_per))
        row = 0
        for r, ((u, _), ix, st) in enumerate(zip(self.records, rows, strides, strict=True)):
            m = ix.size
            X[row: row + m, 0] = dm1.forced(u)[ix]
            if dms is not None:
                X[row: row + m, 1] = dms.forced(u)[ix]
            base = n_shared + r * self.n_per
            X[row: row + m, base] = 1.0
            if self.n_x0:
                X[row: row + m, base + 1: base + self.n_per] = _strided_free_basis(dm1, st, m)
            row += m
        coef, ssr = _linear_ls(X, y_sub)
        full = np.zeros(self.n_theta)
        full[: self.n_struct] = th
        k = coef[0]
        full[self.n_struct] = k
        if self.s.zero:
            full[self.struct_names.index("tz_s")] = coef[1] / k if abs(k) > 0 else 0.0
        full[self.n_struct + 1:] = coef[n_shared:]
        return ssr, full

    def _grid_ssr_real(self, n_grid: int, delays: Sequence[int], rows: list[np.ndarray],
                       y_sub: np.ndarray) -> np.ndarray:
        """SSR of every (delay, pole point) of :meth:`_pole_points` for real poles, shape (delays, points).

        Exact ZOH algebra instead of one simulation per point: with ``h_T`` the unit-gain first-order
        response, ``1/((1+T1 s)(1+T2 s)) = (T2 h_T2 - T1 h_T1)/(T2 - T1)`` and
        ``s/((1+T1 s)(1+T2 s)) = (h_T1 - h_T2)/(T2 - T1)``; an integer delay ``d`` with the prehistory
        ``u[0]`` is ``u[0] (1 - lam^k) + h0_T[k - d]`` (``h0_T`` the response to ``u - u[0]``); the
        free response spans ``{lam1^k, lam2^k}``, the same least-squares column space as the
        observable-form basis. So every design matrix is ``B W_p`` with one base ``B`` per record
        (the ``h_T``, the ``lam_T^k`` and a constant; one first-order filter per time constant) and
        sparse weights ``W_p``. With ``B = Q R`` (the R of ``[B y]``, Q never formed), the SSR is
        ``||y - Q Q^T y||^2`` (once per delay) plus the least-squares residual of ``Q^T y`` on ``R W_p`` (a problem with 2 n_grid + 1 rows per
        record), solved like :func:`_linear_ls` (scaled normal equations, the same cut-off) and its
        residual computed explicitly.
        """
        ts = self.ts_s
        n_t = n_grid
        taus = np.geomspace(ts / 2.0, self.duration_s, n_t)
        lam = np.exp(-ts / taus)
        if self.n == 1:
            ii = np.arange(n_t)
            jj = ii
        else:
            ii, jj = np.triu_indices(n_t, k=1)
        n_pts = ii.size
        pts = np.arange(n_pts)
        d_max = int(max(delays))
        n_shared = 2 if self.s.zero else 1
        ncols = n_shared + self.R * self.n_per
        nb = 2 * n_t + 1  # base vectors per record: h_T, lam_T^k, 1
        W = np.zeros((n_pts, self.R * nb, ncols))
        t_i, t_j = taus[ii], taus[jj]
        for r in range(self.R):
            o = r * nb
            if self.n == 1:
                W[pts, o + ii, 0] = 1.0
            else:
                W[pts, o + jj, 0] = t_j / (t_j - t_i)
                W[pts, o + ii, 0] = -t_i / (t_j - t_i)
                if self.s.zero:
                    W[pts, o + ii, 1] = 1.0 / (t_j - t_i)
                    W[pts, o + jj, 1] = -1.0 / (t_j - t_i)
            base = n_shared + r * self.n_per
            W[pts, o + 2 * n_t, base] = 1.0
            if self.n_x0:
                W[pts, o + n_t + ii, base + 1] = 1.0
                if self.n == 2:
                    W[pts, o + n_t + jj, base + 2] = 1.0
        pre = []
        row = 0
        for (u, _), ix in zip(self.records, rows, strict=True):
            du = u - u[0]
            h0 = np.zeros((n_t, d_max + u.size))
            for t in range(n_t):
                h0[t, d_max:] = lfilter([0.0, 1.0 - lam[t]], [1.0, -lam[t]], du)
            powers = lam[:, None] ** ix[None, :].astype(float)
            pre.append((float(u[0]), h0, powers, ix, y_sub[row: row + ix.size]))
            row += ix.size
        out = np.full((len(delays), n_pts), np.inf)
        for a, d in enumerate(delays):
            Rb = np.zeros((self.R * nb, self.R * nb))
            z = np.zeros(self.R * nb)
            perp = 0.0
            for r, (u0, h0, powers, ix, yr) in enumerate(pre):
                B = np.empty((ix.size, nb + 1))
                B[:, :n_t] = (u0 * (1.0 - powers) + h0[:, d_max + ix - d]).T
                B[:, n_t: 2 * n_t] = powers.T
                B[:, 2 * n_t] = 1.0
                B[:, nb] = yr
                if not np.all(np.isfinite(B)):
                    break
                R = qr(B, mode="r", overwrite_a=True, check_finite=False)[0]  # [B y] = Q [[R, Q^T y], [0, +/-||y - Q Q^T y||]]
                sl = slice(r * nb, (r + 1) * nb)
                Rb[sl, sl] = R[:nb, :nb]
                z[sl] = R[:nb, nb]
                perp += float(R[nb, nb] ** 2)
            else:
                A = Rb @ W  # (points, R nb, columns): the design matrices in the base's orthonormal coordinates
                G = np.transpose(A, (0, 2, 1)) @ A
                norms = np.sqrt(np.einsum("pcc->pc", G))
                norms[norms == 0.0] = 1.0
                Gs = G / (norms[:, :, None] * norms[:, None, :])
                bs = np.einsum("pkc,k->pc", A, z) / norms
                c = np.einsum("pcd,pd->pc", np.linalg.pinv(Gs, rcond=1e-13, hermitian=True), bs) / norms
                res = z[None, :] - np.einsum("pkc,pc->pk", A, c)
                out[a] = perp + np.einsum("pk,pk->p", res, res)
        return out

    def _grid_theta(self, pole_pt: tuple[float, ...], td: float) -> np.ndarray:
        th = np.zeros(self.n_struct)
        th[: len(pole_pt)] = pole_pt
        if self.s.delay:
            th[self.struct_names.index("td_s")] = td
        return th


def _strided_free_basis(dm: DiscreteModel, stride: int, n_rows: int) -> np.ndarray:
    """Free-response basis at samples 0, stride, 2 stride, ... (the system with Phi^stride)."""
    if stride == 1:
        return dm.free_basis(n_rows)
    phi_m = np.linalg.matrix_power(dm.phi, stride)
    sub = DiscreteModel(phi=phi_m, g0=dm.g0, g1=dm.g1, d=0, tau_s=0.0, ts_s=dm.ts_s * stride)
    return sub.free_basis(n_rows)


def _linear_ls(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    """Least squares through the column-scaled Gram matrix; residual computed explicitly."""
    norms = np.linalg.norm(X, axis=0)
    norms[norms == 0.0] = 1.0
    Xs = X / norms
    G = Xs.T @ Xs
    b = Xs.T @ y
    c, *_ = np.linalg.lstsq(G, b, rcond=1e-13)
    coef = c / norms
    r = y - X @ coef
    return coef, float(r @ r)


def _delay_grid(max_delay_samples: int) -> list[int]:
    if max_delay_samples <= 12:
        return list(range(max_delay_samples + 1))
    geo = np.round(np.geomspace(12, max_delay_samples, 8)).astype(int)
    return sorted(set(range(12)) | set(int(v) for v in geo))


# ----------------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------------

def fit_p2(u: np.ndarray, y: np.ndarray, ts_s: float | None, *, structure: str = "P2",
           initial: str = "estimate", t_s: np.ndarray | None = None, max_delay_s: float | None = None,
           n_grid: int = 20, max_nfev: int = 500, residual_max_lag: int = 25, label: str = "") -> ProcessModel:
    """Fit a continuous process model to one input/output record (MATLAB ``procest``-like).

    Args:
        u: input, shape (N,), held over each sample period (e.g. duty, unit 1).
        y: output, shape (N,), sampled at the period starts (e.g. force, N).
        ts_s: sample period in s (None: taken from ``t_s``).
        structure: ``P1``, ``P1D``, ``P2``, ``P2D``, ``P2Z``, ``P2DZ``, ``P2U``, ``P2DU``, ...
        initial: ``'estimate'`` (default; the initial state is a parameter) or ``'zero'``.
        t_s: optional time vector (s), checked to be uniform.
        max_delay_s: largest dead time searched (D structures; default min(30 Ts, 10 % of record)).
        n_grid: points of the log grid of each time constant over [Ts/2, record length] (or of wn).
        max_nfev: optimiser budget; running out raises :class:`IdentificationError`.
        residual_max_lag: lags of the residual tests.

    Returns:
        A :class:`ProcessModel`; check ``warnings``.

    Raises:
        IdentDataError: too short, constant input, NaN/inf (first bad index), non-uniform time.
        IdentificationError: the optimiser did not converge or produced a non-finite model.

    Example:
        >>> m = fit_p2(u, y, 0.01)           # doctest: +SKIP
        >>> m.k, m.t1_s, m.t2_s, m.std["t2_s"], m.fit_percent
    """
    return fit_joint([(u, y)], ts_s, structure=structure, initial=initial, t_s=[t_s] if t_s is not None else None,
                     max_delay_s=max_delay_s, n_grid=n_grid, max_nfev=max_nfev,
                     residual_max_lag=residual_max_lag, label=label)


def fit_joint(records: Sequence[tuple[np.ndarray, np.ndarray]], ts_s: float | None, *, structure: str = "P2",
              initial: str = "estimate", t_s: Sequence[np.ndarray] | None = None,
              max_delay_s: float | None = None, n_grid: int = 20, max_nfev: int = 500,
              residual_max_lag: int = 25, label: str = "") -> ProcessModel:
    """One output-error cost over several records with shared K and poles (never concatenated).

    Each record ``(u_r, y_r)`` gets its own output offset and initial state; the records may have
    different lengths but share ``ts_s``. Arguments as :func:`fit_p2`; the returned model's
    ``record_offsets``, ``record_x0``, ``record_fit_percent`` and ``record_residuals`` are per
    record, ``offset``/``x0``/``residual`` those of the first record.
    """
    s = ModelStructure.parse(structure)
    if initial not in _INITIAL:
        raise IdentDataError(f"initial = {initial!r} is not allowed: expected one of {_INITIAL}",
                             reason="bad_argument", field="initial")
    if not isinstance(n_grid, int | np.integer) or n_grid < 3:
        raise IdentDataError(f"n_grid = {n_grid!r} is not allowed: expected an integer >= 3",
                             reason="bad_argument", field="n_grid")
    if len(records) == 0:
        raise IdentDataError("no records given", reason="too_short", field="records")
    n_par_est = 4 + s.order * 2
    checked = []
    ts_common = ts_s
    for r, rec in enumerate(records):
        u_r, y_r = rec
        tr = None if t_s is None else t_s[r]
        u_r, y_r, ts_r = check_record(u_r, y_r, ts_s, tr, n_params=n_par_est,
                                      label=f"record {r}" if len(records) > 1 else "")
        if ts_common is None:
            ts_common = ts_r
        elif abs(ts_r - ts_common) > 1e-9 * ts_common:
            raise IdentDataError(f"record {r} has sample period {ts_r} s, expected {ts_common} s",
                                 reason="non_uniform_time", field="t_s")
        checked.append((u_r, y_r))
    ts_s = float(ts_r if ts_common is None else ts_common)
    n_min = min(u.size for u, _ in checked)
    if s.delay:
        if max_delay_s is None:
            max_delay_s = ts_s * min(30, max(1, n_min // 10))
        if not max_delay_s > 0:
            raise IdentDataError(f"max_delay_s = {max_delay_s!r} s is not allowed: expected > 0",
                                 reason="bad_argument", field="max_delay_s")
        delays = _delay_grid(int(np.floor(max_delay_s / ts_s + 1e-9)))
    else:
        max_delay_s = 0.0
        delays = [0]
    prob = _Problem(s, checked, ts_s, initial, float(max_delay_s))
    theta0, ssr0 = prob.grid(n_grid, delays)
    log.debug("grid start %s: ssr %.4g theta %s", s.name, ssr0, theta0)
    theta0 = np.clip(theta0, prob.lower, prob.upper)
    try:
        res = least_squares(prob.residual, theta0, jac=prob.jac, method="trf", x_scale="jac",
                            bounds=(prob.lower, prob.upper), ftol=1e-12, xtol=1e-12, gtol=1e-12,
                            max_nfev=max_nfev)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise IdentificationError(f"{s.name} fit failed in the optimiser: {exc}", reason="optimizer_failed",
                                  structure=s.name, detail=str(exc)) from exc
    if res.status == 0:
        raise IdentificationError(
            f"{s.name} fit did not converge within max_nfev={max_nfev} function evaluations"
            f" (cost {res.cost:.4g}); raise max_nfev or check the data",
            reason="not_converged", structure=s.name, detail=str(res.message))
    if res.status < 0 or not np.all(np.isfinite(res.x)) or not np.isfinite(res.cost):
        raise IdentificationError(f"{s.name} fit failed: {res.message}", reason="optimizer_failed",
                                  structure=s.name, detail=str(res.message))
    theta = res.x.copy()
    if s.order == 2 and not s.underdamped and theta[0] > theta[1]:
        theta[[0, 1]] = theta[[1, 0]]
    return _build_model(prob, theta, int(res.nfev), residual_max_lag, label)


def _build_model(prob: _Problem, theta: np.ndarray, nfev: int, max_lag: int, label: str) -> ProcessModel:
    s = prob.s
    parts = prob.parts(theta[: prob.n_struct])
    yhat = prob.predict(theta, parts)
    e = prob.y_all - yhat
    if not np.all(np.isfinite(e)):
        raise IdentificationError(f"{s.name} fit produced a non-finite simulation", reason="non_finite",
                                  structure=s.name)
    n, p = prob.n_total, prob.n_theta
    ssr = float(e @ e)
    sigma2 = ssr / max(n - p, 1)
    J = prob.jac(theta, central=True)
    norms = np.linalg.norm(J, axis=0)
    norms[norms == 0.0] = 1.0
    Js = J / norms
    sv = np.linalg.svd(Js, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    JtJ = Js.T @ Js
    cov_s = np.linalg.pinv(JtJ, rcond=1e-15, hermitian=True)
    cov_theta = sigma2 * cov_s / np.outer(norms, norms)

    # natural parameters and the delta-method map
    poles, tz, td = prob.natural(theta[: prob.n_struct])
    names: list[str] = []
    values: list[float] = []
    dmap = np.ones(p)
    order_idx: list[int] = []
    for j, nm in enumerate(prob.struct_names):
        if nm.startswith("ln_"):
            natural = {"ln_t1": "t1_s", "ln_t2": "t2_s", "ln_wn": "wn_rad_s", "ln_zeta": "zeta"}[nm]
            v = math.exp(theta[j])
            dmap[j] = v
        else:
            natural, v = nm, float(theta[j])
        names.append(natural)
        values.append(v)
        order_idx.append(j)
    k = float(theta[prob.n_struct])
    names.insert(0, "k")
    values.insert(0, k)
    order_idx.insert(0, prob.n_struct)
    for r in range(prob.R):
        base = prob.n_struct + 1 + r * prob.n_per
        names.append("offset" if prob.R == 1 else f"offset[{r}]")
        values.append(float(theta[base]))
        order_idx.append(base)
        for i in range(prob.n_x0):
            names.append(f"x0[{i}]" if prob.R == 1 else f"x0[{r}][{i}]")
            values.append(float(theta[base + 1 + i]))
            order_idx.append(base + 1 + i)
    D = np.diag(dmap)
    cov_nat_theta = D @ cov_theta @ D
    cov = cov_nat_theta[np.ix_(order_idx, order_idx)]
    std_v = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    params = dict(zip(names, values, strict=True))
    std = dict(zip(names, (float(v) for v in std_v), strict=True))
    cov_rob_theta, robust_lag = _robust_covariance(J, e, [y.size for _, y in prob.records], cov_s, norms)
    cov_rob = (D @ cov_rob_theta @ D)[np.ix_(order_idx, order_idx)]
    std_robust = dict(zip(names, (float(v) for v in np.sqrt(np.clip(np.diag(cov_rob), 0.0, None))), strict=True))

    # derived quantities
    derived: dict[str, float] = {}
    warnings: list[str] = []
    t1 = params.get("t1_s", float("nan"))
    t2 = params.get("t2_s", 0.0 if s.order == 1 else float("nan"))
    if s.underdamped:
        wn, zeta = params["wn_rad_s"], params["zeta"]
        if zeta >= 1.0:
            root = math.sqrt(zeta * zeta - 1.0)
            t1, t2 = 1.0 / (wn * (zeta + root)), 1.0 / (wn * (zeta - root)) if zeta > 1.0 else 1.0 / wn
        else:
            t1 = t2 = float("nan")
        derived["t_sum_s"] = 2.0 * zeta / wn
        derived["t_prod_s2"] = 1.0 / wn**2
        iw, iz = names.index("wn_rad_s"), names.index("zeta")
        g = np.zeros(len(names))
        g[iw], g[iz] = -2.0 * zeta / wn**2, 2.0 / wn
        derived["t_sum_s_std"] = float(np.sqrt(max(float(g @ cov @ g), 0.0)))
        derived["t_prod_s2_std"] = float(2.0 / wn**3 * std["wn_rad_s"])
    elif s.order == 2:
        wn = 1.0 / math.sqrt(t1 * t2)
        zeta = (t1 + t2) / (2.0 * math.sqrt(t1 * t2))
        i1, i2 = names.index("t1_s"), names.index("t2_s")
        gs = np.zeros(len(names))
        gs[i1] = gs[i2] = 1.0
        gp = np.zeros(len(names))
        gp[i1], gp[i2] = t2, t1
        gd = np.zeros(len(names))
        gd[i1], gd[i2] = -1.0, 1.0
        derived.update(t_sum_s=t1 + t2, t_prod_s2=t1 * t2,
                       t_sum_s_std=float(np.sqrt(max(float(gs @ cov @ gs), 0.0))),
                       t_prod_s2_std=float(np.sqrt(max(float(gp @ cov @ gp), 0.0))))
        sd_diff = float(np.sqrt(max(float(gd @ cov @ gd), 0.0)))
        corr = cov[i1, i2] / (std["t1_s"] * std["t2_s"]) if std["t1_s"] * std["t2_s"] > 0 else 0.0
        derived["corr_t1_t2"] = float(corr)
        if (t2 - t1) < 2.0 * sd_diff or t2 / t1 < 1.15:
            warnings.append(
                f"near_coincident_poles: T1 = {t1:.4g} s and T2 = {t2:.4g} s are not separable"
                f" (T2-T1 = {t2 - t1:.3g} +/- {sd_diff:.3g} s, corr {corr:.3f}); use"
                f" T1+T2 = {derived['t_sum_s']:.4g} +/- {derived['t_sum_s_std']:.3g} s and"
                f" T1*T2 = {derived['t_prod_s2']:.4g} +/- {derived['t_prod_s2_std']:.3g} s^2")
    else:
        wn = zeta = float("nan")

    for j, nm in enumerate(prob.struct_names):
        lo, hi = prob.lower[j], prob.upper[j]
        v = theta[j]
        span = max(hi - lo, 1e-300)
        if (v - lo) < 1e-6 * span or (hi - v) < 1e-6 * span:
            nat = names[order_idx.index(j)]
            warnings.append(f"at_bound: {nat} = {values[order_idx.index(j)]:.4g} is at its bound"
                            f" [{lo if not nm.startswith('ln_') else math.exp(lo):.4g},"
                            f" {hi if not nm.startswith('ln_') else math.exp(hi):.4g}]")
    if s.order >= 1 and not s.underdamped and t1 < prob.ts_s / 2.0:
        warnings.append(f"fast_pole: t1_s = {t1:.3g} s is below half the sample period {prob.ts_s:.3g} s")
    if cond > 1e8:
        warnings.append(f"ill_conditioned: scaled Jacobian condition number {cond:.3g}")

    # per-record statistics
    rec_off, rec_x0, rec_fit, rec_res = [], [], [], []
    row = 0
    for r, (u, y) in enumerate(prob.records):
        base = prob.n_struct + 1 + r * prob.n_per
        rec_off.append(float(theta[base]))
        rec_x0.append(tuple(float(v) for v in theta[base + 1: base + prob.n_per]))
        yh = yhat[row: row + y.size]
        rec_fit.append(fit_percent(y, yh))
        rt = residual_test(y - yh, u, max_lag)
        rec_res.append(rt)
        where = f" (record {r})" if prob.R > 1 else ""
        if not rt.auto_passed:
            warnings.append(f"residual_whiteness{where}: {rt.auto_n_outside} of {rt.max_lag} autocorrelation lags"
                            f" outside +/-{rt.auto_band:.3g}")
        if not rt.xcorr_passed:
            warnings.append(f"residual_input_correlation{where}: {rt.xcorr_n_outside} of {2 * rt.max_lag + 1}"
                            f" cross-correlation lags outside +/-{rt.xcorr_band:.3g}")
        row += y.size
    if prob.R == 1:
        fit_all = rec_fit[0]
    else:
        dev = np.concatenate([y - np.mean(y) for _, y in prob.records])
        fit_all = float(100.0 * (1.0 - np.linalg.norm(e) / np.linalg.norm(dev)))

    if not fit_all > 50.0:
        warnings.append(f"poor_fit: simulation fit {fit_all:.1f} % (initial state {prob.initial}); the structure"
                        f" or the data may be wrong")
    v = ssr / n
    ll_const = n * (math.log(2 * math.pi) + 1.0)
    aic = n * math.log(v) + 2 * p + ll_const
    aicc = aic + 2.0 * p * (p + 1) / max(n - p - 1, 1)
    bic = n * math.log(v) + p * math.log(n) + ll_const
    fpe = v * (1 + p / n) / (1 - p / n)
    meta = {"cond": cond, "ssr": ssr, "robust_lag": float(robust_lag)}
    for w in warnings:
        log.info("%s: %s", s.name, w)
    return ProcessModel(
        structure=s.name, k=k, t1_s=float(t1), t2_s=float(t2), td_s=float(td), tz_s=float(tz),
        zeta=float(zeta), wn_rad_s=float(wn), offset=rec_off[0], x0=rec_x0[0], params=params,
        param_names=tuple(names), covariance=cov, std=std, derived=derived, fit_percent=float(fit_all),
        initial=prob.initial, residual=rec_res[0], fpe=float(fpe), aic=float(aic), aicc=float(aicc),
        bic=float(bic), noise_std=float(math.sqrt(sigma2)), warnings=tuple(warnings), n_samples=n,
        ts_s=prob.ts_s, n_params=p, n_records=prob.R, record_offsets=tuple(rec_off), record_x0=tuple(rec_x0),
        record_fit_percent=tuple(rec_fit), record_residuals=tuple(rec_res), nfev=nfev, label=label, meta=meta,
        std_robust=std_robust)


def _robust_covariance(J: np.ndarray, e: np.ndarray, sizes: list[int], cov_s: np.ndarray,
                       norms: np.ndarray) -> tuple[np.ndarray, int]:
    """Newey–West (Bartlett-weighted) covariance ``(J^T J)^-1 S (J^T J)^-1`` for coloured residuals.

    ``S = sum_l w_l sum_k (e_k J_k)^T (e_{k+l} J_{k+l})`` within each record, ``w_l = 1 - l/(L+1)``;
    the lag ``L`` is three times the first lag at which the residual autocorrelation enters its
    99 % band (capped at N/10), so for white residuals it is a few samples and the result equals
    the usual ``sigma^2 (J^T J)^-1`` up to estimation noise. The weighted lag sum is one correlation
    of each column of ``e J`` with the weights (direct for a few lags, ``fftconvolve`` for many).
    """
    p = J.shape[1]
    S = np.zeros((p, p))
    lag_used = 0
    row = 0
    for n in sizes:
        Jr = J[row: row + n] / norms
        er = e[row: row + n]
        row += n
        ec = er - er.mean()
        nfft = 1 << int(np.ceil(np.log2(2 * n)))
        fe = np.fft.rfft(ec, nfft)
        r = np.fft.irfft(fe * np.conj(fe), nfft)[: n // 10 + 2]
        r = r / r[0] if r[0] > 0 else r
        band = 2.58 / np.sqrt(n)
        inside = np.flatnonzero(np.abs(r[1:]) < band)
        tau = int(inside[0]) + 1 if inside.size else n // 10
        L = int(min(max(3 * tau, 1), n // 10))
        lag_used = max(lag_used, L)
        G = er[:, None] * Jr
        w = 1.0 - np.arange(L + 1) / (L + 1.0)
        # sum_l w_l C[l] = G^T H with H_k = sum_l w_l G_{k+l}: one correlation per column
        if L <= 32:
            H = G.copy()
            for lag in range(1, L + 1):
                H[: n - lag] += w[lag] * G[lag:]
        else:
            H = fftconvolve(G, w[::-1, None], mode="full", axes=0)[L: L + n]
        Sr = G.T @ H
        S += Sr + Sr.T - G.T @ G
    cov = cov_s @ S @ cov_s / np.outer(norms, norms)
    return cov, lag_used


def select_structure(models: Sequence[ProcessModel], criterion: str = "aic") -> ProcessModel:
    """The model with the smallest ``fpe``/``aic``/``aicc``/``bic`` (same data assumed)."""
    if criterion not in ("fpe", "aic", "aicc", "bic"):
        raise IdentDataError(f"criterion = {criterion!r} is not allowed: expected fpe, aic, aicc or bic",
                             reason="bad_argument", field="criterion")
    return min(models, key=lambda m: getattr(m, criterion))
