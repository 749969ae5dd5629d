"""The in-process simulated rig: equilibrium start, lockstep stepping, open-loop fast path, batches.

>>> rig = SimulatedRig(RigParams(), seed=1)
>>> s0 = rig.start(5000.0)             # at rest, 5 kN on the spring
>>> s1 = rig.step(rig.equilibrium_duty + 0.1)
>>> rec = rig.run_open_loop(np.full(100, rig.equilibrium_duty))   # 1 s more, one kernel call
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from workbench.rig import model
from workbench.rig.base import Recording, RigError, RigParamError, Sample
from workbench.rig.closed_loop import PlantSnapshot
from workbench.rig.params import RigParams

__all__ = ["OperatingPoint", "operating_point", "SimulatedRig", "simulate_batch", "measure_force"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OperatingPoint:
    """A steady state of the rig at rest (v = 0) pressing ``preload_n`` on the spring."""

    preload_n: float
    duty: float
    current_a: float
    speed_rad_s: float
    pressure_a_pa: float
    pressure_b_pa: float
    position_m: float
    supply_power_w: float
    #: largest |dx/dt| of the scaled steady-state equations at the solution (0 ideally)
    residual: float

    @property
    def state(self) -> np.ndarray:
        """The 6 states [i, w, p_A, p_B, x_p, v]."""
        return np.array([self.current_a, self.speed_rad_s, self.pressure_a_pa, self.pressure_b_pa,
                         self.position_m, 0.0])


def _scaled_derivative(params: RigParams, P: np.ndarray, x: np.ndarray, u: float) -> np.ndarray:
    dx = np.empty(model.N_KSTATE)
    model.rhs(x, u, P, dx)
    va = params.dead_volume_a_m3 + params.piston_area_m2 * x[4]
    vb = params.dead_volume_b_m3 + params.annulus_area_m2 * (params.stroke_m - x[4])
    beta = params.bulk_modulus_pa
    # each equation in a "natural" unit: V, N*m, cm^3/s, cm^3/s, kN (all O(1) at the rated point)
    return np.array([dx[0] * params.armature_inductance_h, dx[1] * params.rotor_inertia_kg_m2 * 10.0,
                     dx[2] * va / beta * 1e6, dx[3] * vb / beta * 1e6, dx[5] * params.moving_mass_kg * 1e-3])


def max_holdable_force_n(params: RigParams) -> tuple[float, str]:
    """The largest contact force a static piston can hold and the limit that sets it."""
    f_stroke = params.stiffness_n_per_m * (params.stroke_m - params.contact_position_m)
    f_relief = params.relief_pressure_pa * params.piston_area_m2 - params.tank_pressure_pa * params.annulus_area_m2
    if f_stroke <= f_relief:
        return f_stroke, "stroke (stiffness_n_per_m * (stroke_m - contact_position_m))"
    return f_relief, "relief (relief_pressure_pa * piston_area_m2 - tank_pressure_pa * annulus_area_m2)"


def operating_point(params: RigParams, preload_n: float, *, tol: float = 1e-8) -> OperatingPoint:
    """Solve the steady state (v = 0) at contact force ``preload_n`` N.

    The piston sits at ``x_c + F/k``; the remaining unknowns ``(i, w, p_A, p_B, u)`` make di/dt,
    dw/dt, dp_A/dt, dp_B/dt and dv/dt vanish (``scipy.optimize.fsolve`` on the model's RHS, started
    from the quasi-static solution: p_B = p_T, p_A from the force balance, w feeding the leakage).

    At the defaults and 5 kN this gives (any k; computed, compare ``rig/MODEL.md``, "Operating point"): u0 = 0.4490,
    i = 8.231 A, w = 187.1 rad/s, p_A = 4.1287 MPa, p_B = 0.19974 MPa (265 Pa below p_T: the POCV
    feeds line B's external leakage), supply power 88.7 W; x_p = 186.7 / 120.0 / 86.7 mm at
    k = 30 / 50 / 75 kN/m.

    Raises:
        RigParamError: ``preload_n`` negative / non-finite, beyond the stroke or the relief force, or
            needing a duty outside ``[duty_min, duty_max]`` (the field names the limit).
        RigError: the solver did not reach a residual below ``tol`` (reason ``equilibrium``).
    """
    f = float(preload_n)
    fmax, limit = max_holdable_force_n(params)
    if not math.isfinite(f) or f < 0.0:
        raise RigParamError("preload_n", preload_n, "a finite force >= 0", "N")
    if f >= fmax:
        raise RigParamError("preload_n", preload_n, f"< {fmax:.6g} N, the limit set by the {limit}", "N")
    p = params
    P = model.pack_params(p)
    xp = p.contact_position_m + f / p.stiffness_n_per_m
    pb0 = p.tank_pressure_pa
    pa0 = (f + pb0 * p.annulus_area_m2) / p.piston_area_m2
    dpl = pa0 - pb0
    w0 = ((p.internal_leakage_m3_per_s_pa + p.piston_leakage_m3_per_s_pa) * dpl
          + p.external_leakage_m3_per_s_pa * (pa0 - p.tank_pressure_pa)) / p.pump_displacement_m3_per_rad
    sgn = 1.0 if w0 >= 0.0 else -1.0
    i0 = (p.pump_displacement_m3_per_rad * dpl + sgn * p.pump_friction_coeff * p.pump_displacement_m3_per_rad
          * abs(dpl) + sgn * p.motor_coulomb_torque_n_m + p.motor_viscous_friction_n_m_s_per_rad * w0
          ) / p.torque_constant_n_m_per_a
    u0 = (p.armature_resistance_ohm * i0 + p.back_emf_constant_v_s_per_rad * w0) / p.supply_voltage_v
    scale = np.array([10.0, 100.0, 1e6, 1e6, 1.0])

    def state(z: np.ndarray) -> np.ndarray:
        zz = z * scale
        return np.array([zz[0], zz[1], zz[2], zz[3], xp, 0.0, 0.0])

    def resid(z: np.ndarray) -> np.ndarray:
        return _scaled_derivative(p, P, state(z), z[4] * scale[4])

    z0 = np.array([i0, w0, pa0, pb0, u0]) / scale
    z, _info, ier, msg = optimize.fsolve(resid, z0, xtol=1e-13, full_output=True)
    res = float(np.max(np.abs(resid(z))))
    if res > tol:
        raise RigError(f"no steady state found at preload {f:g} N: residual {res:.3g} ({msg.strip()})",
                       reason="equilibrium")
    zz = z * scale
    u = float(zz[4])
    if not p.duty_min <= u <= p.duty_max:
        raise RigParamError("preload_n", preload_n,
                            f"a force held by a duty in [{p.duty_min:g}, {p.duty_max:g}] (needs {u:.4f})", "N")
    power = p.supply_voltage_v * max(min(u, 1.0), -1.0) * zz[0]
    return OperatingPoint(preload_n=f, duty=u, current_a=float(zz[0]), speed_rad_s=float(zz[1]),
                          pressure_a_pa=float(zz[2]), pressure_b_pa=float(zz[3]), position_m=xp,
                          supply_power_w=float(power), residual=res)


def measure_force(force_n: np.ndarray | float, params: RigParams, rng: np.random.Generator | None
                  ) -> np.ndarray:
    """Load-cell reading ``q round((F + n)/q)``, ``n ~ N(0, sigma_n^2)`` drawn from ``rng``.

    ``rng=None`` is an ideal load cell (no noise, no quantisation). One normal is drawn per element,
    in order, so element-wise and one-at-a-time calls consume the generator identically.
    """
    f = np.asarray(force_n, dtype=float)
    if rng is None:
        return f.copy()
    y = f + params.load_cell_noise_n * rng.standard_normal(f.shape)
    q = params.load_cell_quantum_n
    if q > 0.0:
        y = q * np.round(y / q)
    return y


class SimulatedRig:
    """The hybrid actuator simulated in process; implements :class:`workbench.rig.base.Rig`.

    Args:
        params: the rig parameters (stiffness included).
        seed: seed of the load-cell noise generator (``numpy.random.default_rng``). The generator is
            not re-seeded by :meth:`start`, so repeated experiments on one rig see fresh noise.
        noise: ``False`` gives an ideal load cell (exact contact force: no noise, no quantisation).
        rng: a Generator to use instead of ``seed``.

    Each :meth:`step` clips the duty to ``[duty_min, duty_max]``, holds it over ``ts_s`` (RK4 with
    ``params.n_substeps`` steps) and returns the sample at the end of the period.
    ``supply_power_w`` is the *mean* V_m i over that period, so ``sum(P) * ts_s`` is the exact
    supply energy. Sample k = 0 (from :meth:`start`) carries the equilibrium duty that held the rig
    there and its supply power.
    """

    def __init__(self, params: RigParams = RigParams(), *, seed: int = 0, noise: bool = True,
                 rng: np.random.Generator | None = None) -> None:
        if not isinstance(params, RigParams):
            raise TypeError(f"params must be RigParams, got {type(params).__name__}")
        self._params = params
        self._P = model.pack_params(params)
        self._rng = rng if rng is not None else np.random.default_rng(seed)
        self._noise = bool(noise)
        self._x: np.ndarray | None = None
        self._k = 0
        self._op: OperatingPoint | None = None
        self._closed = False
        self._last: Sample | None = None
        # RK4 stability on the regularised-stiction mode F_s / (m v_eps) (rig/MODEL.md, "Integration")
        if not params.rk4_stable:
            log.warning("dt_s = %g s exceeds the RK4 stability bound 2.78/%.3g s^-1 of the stiction mode "
                        "(RigParams.with_stable_step() shortens it)", params.dt_s, params.stiction_rate_1_s)

    # --- Rig protocol ----------------------------------------------------------------------
    @property
    def ts_s(self) -> float:
        return self._params.ts_s

    @property
    def rig_id(self) -> str:
        return f"sim-{self._params.digest()[:12]}"

    @property
    def params(self) -> RigParams:
        return self._params

    @property
    def equilibrium_duty(self) -> float:
        """Duty u0 that holds the preload of :meth:`start` (for a bumpless controller start)."""
        if self._op is None:
            raise RigError("equilibrium_duty is known after start()", reason="not_started")
        return self._op.duty

    @property
    def operating_point(self) -> OperatingPoint:
        if self._op is None:
            raise RigError("operating_point is known after start()", reason="not_started")
        return self._op

    @property
    def state(self) -> np.ndarray:
        """Read-only copy of [i, w, p_A, p_B, x_p, v] (A, rad/s, Pa, Pa, m, m/s)."""
        if self._x is None:
            raise RigError("the rig has no state before start()", reason="not_started")
        s = self._x[:model.N_STATES].copy()
        s.setflags(write=False)
        return s

    @property
    def k(self) -> int:
        """Index of the last sample returned."""
        return self._k

    def start(self, preload_n: float) -> Sample:
        """Put the rig at rest at ``preload_n`` N (see :func:`operating_point`); return sample k = 0."""
        if self._closed:
            raise RigError("the rig is closed", reason="closed")
        op = operating_point(self._params, preload_n)
        self._op = op
        self._x = np.zeros(model.N_KSTATE)
        self._x[:model.N_STATES] = op.state
        self._k = 0
        force = float(model.env_force(op.position_m, 0.0, self._P))
        y = float(measure_force(force, self._params, self._rng if self._noise else None))
        self._last = self._sample(0, op.duty, y, self._x, op.supply_power_w)
        log.debug("start at %g N: u0 = %.4f, p_A = %.4g Pa", preload_n, op.duty, op.pressure_a_pa)
        return self._last

    def _check_running(self) -> np.ndarray:
        if self._closed:
            raise RigError("the rig is closed", reason="closed")
        if self._x is None:
            raise RigError("call start(preload_n) before step()", reason="not_started")
        return self._x

    def _clip(self, duty: float | np.ndarray) -> np.ndarray:
        d = np.asarray(duty, dtype=float)
        if not np.all(np.isfinite(d)):
            raise RigError("duty command is not finite", reason="bad_command")
        return np.clip(d, self._params.duty_min, self._params.duty_max)

    def _sample(self, k: int, duty: float, y: float, x: np.ndarray, power: float) -> Sample:
        return Sample(k=k, t_s=k * self._params.ts_s, duty=float(duty), force_n=float(y),
                      pressure_a_pa=float(x[2]), pressure_b_pa=float(x[3]), current_a=float(x[0]),
                      speed_rad_s=float(x[1]), position_m=float(x[4]), supply_power_w=float(power))

    def step(self, duty: float) -> Sample:
        """Hold ``duty`` (clipped to the duty limits) over one period; return the sample at its end."""
        x = self._check_running()
        u = float(self._clip(duty))
        p = self._params
        model.integrate_period(x, u, self._P, p.n_substeps, p.dt_s)
        if not np.all(np.isfinite(x)):
            raise RigError(f"simulation diverged at sample {self._k + 1}", reason="diverged")
        self._k += 1
        force = float(model.env_force(x[4], x[5], self._P))
        y = float(measure_force(force, p, self._rng if self._noise else None))
        self._last = self._sample(self._k, u, y, x, x[6] / p.ts_s)
        return self._last

    def run_open_loop(self, duty: np.ndarray, *, include_current: bool = True) -> Recording:
        """Apply a whole duty sequence in one kernel call (same samples as repeated :meth:`step`).

        Args:
            duty: (N,) duty per period (clipped to the duty limits).
            include_current: prepend the last sample returned (e.g. k = 0 from :meth:`start`).

        Returns:
            Recording with N (+1) rows.
        """
        x = self._check_running()
        u = self._clip(np.atleast_1d(duty)).astype(np.float64)
        if u.ndim != 1:
            raise ValueError(f"duty must be one-dimensional, got shape {u.shape}")
        p = self._params
        out = model.integrate_open_loop(x, u, self._P, p.n_substeps, p.dt_s)
        if not np.all(np.isfinite(out)):
            raise RigError("simulation diverged", reason="diverged")
        n = len(u)
        force = np.array([model.env_force(out[j, 4], out[j, 5], self._P) for j in range(n)])
        y = measure_force(force, p, self._rng if self._noise else None)
        k = self._k + 1 + np.arange(n, dtype=np.int64)
        cols = {"k": k, "t_s": k * p.ts_s, "duty": u, "force_n": y, "pressure_a_pa": out[:, 2],
                "pressure_b_pa": out[:, 3], "current_a": out[:, 0], "speed_rad_s": out[:, 1],
                "position_m": out[:, 4], "supply_power_w": out[:, 6] / p.ts_s}
        if n:
            x[:] = out[-1]
            self._k += n
            last = {name: cols[name][-1] for name in cols}
            new_last = Sample(k=int(last["k"]), **{nm: float(v) for nm, v in last.items() if nm != "k"})
        if include_current and self._last is not None:
            prev = self._last.as_dict()
            cols = {name: np.concatenate([[prev[name]], col]).astype(col.dtype) for name, col in cols.items()}
        if n:
            self._last = new_last
        return Recording(columns=cols)

    # --- compiled closed loop (workbench.rig.base.SupportsCompiledLoop) ----------------------
    def compiled_plant(self, n_periods: int) -> PlantSnapshot:
        """The kernel parameters and state of the started rig, with the next ``n_periods``
        load-cell normals of its generator pre-drawn (the generator itself is not advanced)."""
        x = self._check_running()
        p = self._params
        if self._noise:
            state = self._rng.bit_generator.state
            z = self._rng.standard_normal(int(n_periods))
            self._rng.bit_generator.state = state
        else:
            z = np.zeros(int(n_periods))
        return PlantSnapshot(params=self._P, n_substeps=int(p.n_substeps), dt_s=p.dt_s, ts_s=p.ts_s,
                             duty_min=p.duty_min, duty_max=p.duty_max, noise_n=p.load_cell_noise_n,
                             quantum_n=p.load_cell_quantum_n, noisy=self._noise, x=x.copy(), k=self._k, z=z)

    def commit_compiled(self, snapshot: PlantSnapshot, x: np.ndarray, n_steps: int, last: Sample) -> None:
        """Take over the state after ``n_steps`` periods run by the compiled loop on ``snapshot``:
        as if :meth:`step` had been called ``n_steps`` times (``x`` may be a diverged state)."""
        state = self._check_running()
        if snapshot.k != self._k:
            raise RigError(f"the snapshot was taken at sample {snapshot.k}, the rig is at {self._k}",
                           reason="stale_snapshot")
        state[:] = x
        self._k = snapshot.k + int(n_steps)
        if self._noise and n_steps:
            self._rng.standard_normal(int(n_steps))  # consume what the kernel used, in order
        self._last = last

    def close(self) -> None:
        """Release the rig; further :meth:`step` calls raise :class:`RigError`."""
        self._closed = True


def _variants(params: Sequence[RigParams] | Mapping[str, Sequence[float]], base: RigParams) -> list[RigParams]:
    if isinstance(params, Mapping):
        arrays = {name: np.asarray(vals, dtype=float).ravel() for name, vals in params.items()}
        unknown = [n for n in arrays if n not in RigParams.field_names()]
        if unknown:
            RigParams.from_dict({unknown[0]: arrays[unknown[0]][0]})  # raises naming the field
        sizes = {len(a) for a in arrays.values()}
        if len(sizes) != 1:
            raise ValueError(f"varied fields differ in length: { {n: len(a) for n, a in arrays.items()} }")
        m = sizes.pop()
        return [dataclasses.replace(base, **{n: float(a[r]) for n, a in arrays.items()}) for r in range(m)]
    out = list(params)
    for q in out:
        if not isinstance(q, RigParams):
            raise TypeError(f"params must be RigParams, got {type(q).__name__}")
    return out


def simulate_batch(params: Sequence[RigParams] | Mapping[str, Sequence[float]], duty: np.ndarray, *,
                   base: RigParams | None = None, preload_n: float = 5000.0, noise: bool = False,
                   seed: int = 0) -> np.ndarray:
    """Run one open-loop duty sequence on many parameter variants in parallel (numba ``prange``).

    Args:
        params: a sequence of RigParams, or ``{field: array}`` of varied fields applied to ``base``
            (all arrays of one length M).
        duty: (N,) duty per period, shared by all variants (clipped to each variant's limits).
        base: the parameters not varied (default ``RigParams()``).
        preload_n: every variant starts at rest at this force (its own equilibrium).
        noise: add load-cell noise and quantisation (one generator seeded with ``seed``, row by row).

    Returns:
        (M, N + 1) contact force in N, column 0 at the equilibrium.

    Raises:
        RigParamError: a varied value is out of range, or variants differ in ``ts_s``/``dt_s``.
    """
    variants = _variants(params, base if base is not None else RigParams())
    if not variants:
        raise ValueError("simulate_batch needs at least one parameter variant")
    ts, dt = variants[0].ts_s, variants[0].dt_s
    for q in variants:
        if q.ts_s != ts or q.dt_s != dt:
            raise RigParamError("dt_s", q.dt_s, f"the same ts_s = {ts:g} s and dt_s = {dt:g} s for all variants",
                                "s")
    u = np.asarray(duty, dtype=float).ravel()
    m = len(variants)
    PM = np.empty((m, len(model.KERNEL_FIELDS)))
    X0 = np.zeros((m, model.N_KSTATE))
    U = np.empty((m, len(u)))
    for r, q in enumerate(variants):
        PM[r] = model.pack_params(q)
        X0[r, :model.N_STATES] = operating_point(q, preload_n).state
        U[r] = np.clip(u, q.duty_min, q.duty_max)
    if np.all(U == U[0]):
        force = model.integrate_batch(X0, U[0], PM, variants[0].n_substeps, dt)
    else:  # per-variant duty limits differ: group variants by their clipped sequence
        force = np.empty((m, len(u) + 1))
        keys: dict[bytes, list[int]] = {}
        for r in range(m):
            keys.setdefault(U[r].tobytes(), []).append(r)
        for rows in keys.values():
            idx = np.array(rows)
            force[idx] = model.integrate_batch(X0[idx], U[idx[0]], PM[idx], variants[0].n_substeps, dt)
    if noise:
        rng = np.random.default_rng(seed)
        for r, q in enumerate(variants):
            force[r] = measure_force(force[r], q, rng)
    return force
