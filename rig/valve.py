"""A valve-controlled hydraulic force rig: the conventional system of the seed paper's section 3.

The same cylinder, moving mass, seal friction, environment spring, end stops, oil and load cell as
the hybrid actuator, driven by a critically lapped 4/3 proportional valve from a constant supply
instead of a speed-controlled pump (``rig/MODEL.md``, "Valve-controlled rig"). The two systems
cannot drift apart because they share both the values and the code: the parameter vector of the
kernel is the hybrid's :class:`workbench.rig.RigParams` vector followed by the valve's entries, and
the orifice law, the bulk modulus, the chamber volumes, the seal friction, the end stops, the
contact force, the piston equation and the RK4 loop are the functions of
:mod:`workbench.rig.hydraulics` that the hybrid's :mod:`workbench.rig.model` calls too (including
its numerical guards, ``rig/MODEL.md``, "Numerical guards").

States ``y = [x_v, p_A, p_B, x_p, v, V_sup, V_rel, V_def]`` (spool opening as a fraction, gauge
pressures in Pa, piston position in m and speed in m/s, cumulative supply, relief and supply-deficit
volumes in m³)::

    tau_v dx_v/dt = sat(u, ±1) − x_v
    edge openings (critically lapped, with a null-leakage opening x_lk on every edge):
        a_PA = a_BT = K_v (x_v⁺ + x_lk),   a_AT = a_PB = K_v (x_v⁻ + x_lk)
    Q_A = a_PA o(p_s − p_A) − a_AT o(p_A − p_T),   Q_B = a_PB o(p_s − p_B) − a_BT o(p_B − p_T)
        o(Δp) = Δp / (Δp² + p_tr²)^{1/4}            (orifice with a laminar core)
    (V_A/β_e(p_A)) dp_A/dt = Q_A − C_c (p_A − p_B) − A1 v,   V_A = V_A0 + A1 x_p
    (V_B/β_e(p_B)) dp_B/dt = Q_B + C_c (p_A − p_B) + A2 v,   V_B = V_B0 + A2 (L_s − x_p)
    m dv/dt = p_A A1 − p_B A2 − F_env − F_fr + F_stop          (the hybrid's, same function)
    Q_sup = a_PA o(p_s − p_A) + a_PB o(p_s − p_B)      dV_sup/dt = Q_sup
    Q_rel = max(Q_p − Q_sup, 0)                         dV_rel/dt = Q_rel
    Q_def = max(Q_sup − Q_p, 0)                         dV_def/dt = Q_def

The supply pressure ``p_s`` is held constant: a fixed-displacement pump delivers ``Q_p`` at all
times and the relief valve passes whatever the valve does not take. If the valve ever draws more
than ``Q_p`` the held pressure is an idealisation (a real supply would sag); ``V_def`` measures by
how much, so a result can say whether it relied on it (with the defaults, 2.5 L/min against at
most ~2.5 L/min drawn, it stays essentially zero). The null-leakage opening
``x_lk`` is set so that the blocked-port leakage P→T at ``x_v = 0`` equals the data-sheet value
(two paths of two edges each, every edge at ``p_s/2``)::

    Q_null = 2 K_v x_lk sqrt(p_s / 2)   =>   x_lk = Q_null / (2 K_v sqrt(p_s / 2))

The pump motor runs at a constant speed; the :class:`~workbench.rig.base.Sample` fields
``speed_rad_s`` and ``current_a`` are that motor's (``current_a`` is the DC-equivalent current
``supply_power_w / pump_motor_voltage_v``), and ``supply_power_w`` is the electrical input of the
fixed pump, ``p_s Q_p / η_p``. The spool opening, the supply and relief flows (mean over each
period, exact from the integrated volumes) are in :meth:`ValveRig.extra_channels`.
"""

from __future__ import annotations

import hashlib
import logging
import math
from dataclasses import asdict, dataclass, fields

import numba
import numpy as np
from scipy.optimize import brentq

from workbench.paper import PAPER_RELIEF_PRESSURE_PA
from workbench.rig.base import RigError, RigParamError, Sample
from workbench.rig.hydraulics import (
    KERNEL_FIELDS,
    KERNEL_INDEX,
    chamber_volumes,
    oil_bulk_modulus_pa,
    orifice,
    piston_acceleration,
    rig_contact_force,
    rk4_steps,
)
from workbench.rig.params import RigParams
from workbench.rig.sim import measure_force

logger = logging.getLogger(__name__)

_L_PER_MIN = 1e-3 / 60.0  # m³/s per L/min
_MPA = 1e6

#: ValveParams field -> (low, high, unit); bounds inclusive.
_VALVE_RANGES: dict[str, tuple[float, float, str]] = {
    "supply_pressure_pa": (1e6, 35e6, "Pa"),
    "relief_pressure_pa": (1e6, 40e6, "Pa"),
    "pump_flow_m3_s": (0.1 * _L_PER_MIN, 100.0 * _L_PER_MIN, "m^3/s"),
    "pump_efficiency": (0.3, 1.0, "1"),
    "pump_speed_rad_s": (10.0, 500.0, "rad/s"),
    "pump_motor_voltage_v": (12.0, 1000.0, "V"),
    "valve_coefficient_m3_s_sqrt_pa": (1e-10, 1e-6, "m^3/(s*sqrt(Pa))"),
    "null_leakage_m3_s": (0.0, 2.0 * _L_PER_MIN, "m^3/s"),
    "spool_time_constant_s": (1e-4, 0.2, "s"),
    "tank_pressure_pa": (0.0, 1e6, "Pa"),
}


@dataclass(frozen=True)
class ValveParams:
    """Parameters of the valve-controlled system that the hybrid does not have (SI units).

    Defaults are those of ``rig/MODEL.md``, "Valve-controlled rig": a critically lapped 4/3 proportional valve with
    ``K_v = 1.2 L/min / sqrt(3.5 MPa)`` (2.4 L/min at full opening against 14 MPa), 0.12 L/min null
    leakage at 15 MPa, a 10 ms spool; a fixed pump of 2.5 L/min (η = 0.85 pump plus motor) whose
    relief valve (150 bar, the paper's Table 2) holds the supply at 15 MPa.

    The orifices' laminar core, the oil, the integration step and everything mechanical come from
    :class:`~workbench.rig.RigParams` (see :class:`CylinderLoad`). Raises :class:`~workbench.rig.RigParamError` naming the field,
    its range and the value for anything out of range, and for unknown keys in :meth:`from_dict`.
    """

    supply_pressure_pa: float = PAPER_RELIEF_PRESSURE_PA  # the relief valve holds the supply
    relief_pressure_pa: float = PAPER_RELIEF_PRESSURE_PA
    pump_flow_m3_s: float = 2.5 * _L_PER_MIN
    pump_efficiency: float = 0.85
    pump_speed_rad_s: float = 1500.0 * 2.0 * math.pi / 60.0
    pump_motor_voltage_v: float = 400.0
    valve_coefficient_m3_s_sqrt_pa: float = 1.2 * _L_PER_MIN / math.sqrt(3.5 * _MPA)
    null_leakage_m3_s: float = 0.12 * _L_PER_MIN
    spool_time_constant_s: float = 0.010
    tank_pressure_pa: float = 0.0

    def __post_init__(self) -> None:
        for name, (lo, hi, unit) in _VALVE_RANGES.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise RigParamError(name, value, f"a finite number in [{lo:g}, {hi:g}]", unit)
            if not lo <= value <= hi:
                raise RigParamError(name, value, f"[{lo:g}, {hi:g}]", unit)
        if self.relief_pressure_pa < self.supply_pressure_pa:
            raise RigParamError("relief_pressure_pa", self.relief_pressure_pa,
                                f">= supply_pressure_pa = {self.supply_pressure_pa:g} Pa "
                                "(the relief valve holds the supply)", "Pa")

    @classmethod
    def from_dict(cls, values: dict) -> ValveParams:
        """Build from a mapping (e.g. a TOML table); unknown keys are an error naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise RigParamError(unknown[0], values[unknown[0]], f"one of {sorted(known)}")
        return cls(**values)

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    @property
    def null_leak_opening(self) -> float:
        """Equivalent opening x_lk of every edge that gives the null leakage at ``p_s`` (fraction)."""
        q_edge = self.valve_coefficient_m3_s_sqrt_pa * math.sqrt(self.supply_pressure_pa / 2.0)
        return self.null_leakage_m3_s / (2.0 * q_edge)

    @property
    def fixed_pump_power_w(self) -> float:
        """Electrical input of the fixed pump, p_s Q_p / η_p (constant: the excess goes over the relief)."""
        return self.supply_pressure_pa * self.pump_flow_m3_s / self.pump_efficiency


@dataclass(frozen=True)
class CylinderLoad:
    """The mechanics both systems share, in SI units (a view of :class:`RigParams`).

    Built with :meth:`from_rig_params`, so the valve rig has the hybrid's cylinder, mass, seal
    friction, spring, end stops, oil, chamber dead volumes and load cell.
    """

    area_a_m2: float
    area_b_m2: float
    stroke_m: float
    mass_kg: float
    coulomb_friction_n: float
    static_friction_n: float
    stribeck_speed_m_s: float
    friction_smoothing_m_s: float
    viscous_friction_n_s_per_m: float
    stiffness_n_per_m: float
    env_damping_n_s_per_m: float
    contact_m: float
    stop_stiffness_n_per_m: float
    stop_damping_n_s_per_m: float
    bulk_modulus_pa: float
    air_fraction: float
    polytropic_index: float
    atmospheric_pressure_pa: float
    dead_volume_a_m3: float
    dead_volume_b_m3: float
    piston_leakage_m3_s_pa: float
    orifice_transition_pa: float
    noise_std_n: float
    quantum_n: float
    ts_s: float
    dt_s: float

    @property
    def n_substeps(self) -> int:
        """RK4 steps per sample period, ``ts_s / dt_s`` (the hybrid's integration step)."""
        return max(1, int(round(self.ts_s / self.dt_s)))

    @property
    def max_force_n(self) -> float:
        """The largest contact force the stroke allows, (L_s − x_c)·k."""
        return (self.stroke_m - self.contact_m) * self.stiffness_n_per_m

    @classmethod
    def from_rig_params(cls, params: RigParams) -> CylinderLoad:
        """Take the shared mechanics from a :class:`workbench.rig.RigParams`."""
        return cls(**{name: float(getattr(params, src)) for name, src in _RIG_PARAM_NAMES.items()})


#: CylinderLoad field -> RigParams attribute.
_RIG_PARAM_NAMES: dict[str, str] = {
    "area_a_m2": "piston_area_m2",
    "area_b_m2": "annulus_area_m2",
    "stroke_m": "stroke_m",
    "mass_kg": "moving_mass_kg",
    "coulomb_friction_n": "seal_coulomb_n",
    "static_friction_n": "seal_breakaway_n",
    "stribeck_speed_m_s": "seal_stribeck_speed_m_s",
    "friction_smoothing_m_s": "seal_reg_speed_m_s",
    "viscous_friction_n_s_per_m": "seal_viscous_n_s_per_m",
    "stiffness_n_per_m": "stiffness_n_per_m",
    "env_damping_n_s_per_m": "env_damping_n_s_per_m",
    "contact_m": "contact_position_m",
    "stop_stiffness_n_per_m": "end_stop_stiffness_n_per_m",
    "stop_damping_n_s_per_m": "end_stop_damping_n_s_per_m",
    "bulk_modulus_pa": "bulk_modulus_pa",
    "air_fraction": "air_fraction",
    "polytropic_index": "polytropic_index",
    "atmospheric_pressure_pa": "atmospheric_pressure_pa",
    "dead_volume_a_m3": "dead_volume_a_m3",
    "dead_volume_b_m3": "dead_volume_b_m3",
    "piston_leakage_m3_s_pa": "piston_leakage_m3_per_s_pa",
    "orifice_transition_pa": "orifice_transition_pa",
    "noise_std_n": "load_cell_noise_n",
    "quantum_n": "load_cell_quantum_n",
    "ts_s": "ts_s",
    "dt_s": "dt_s",
}

# --- the numba kernel --------------------------------------------------------------------------

# The parameter vector is the hybrid's (RigParams, order KERNEL_FIELDS) followed by the valve's own
# entries, so the shared cylinder, spring, friction and oil blocks of workbench.rig.hydraulics read
# the same positions in both models.
_N_RIG = len(KERNEL_FIELDS)
_PS, _PT_VALVE, _KV, _XLK, _TAUV, _QP = range(_N_RIG, _N_RIG + 6)
_N_PRM = _N_RIG + 6
_PTR = KERNEL_INDEX["orifice_transition_pa"]
_CC = KERNEL_INDEX["piston_leakage_m3_per_s_pa"]
_A1 = KERNEL_INDEX["piston_area_m2"]
_A2 = KERNEL_INDEX["annulus_area_m2"]
_N_STATE = 8


@numba.njit(cache=True, error_model="numpy")
def _rhs(y, u, prm, dy):
    xv, pa, pb, x, v = y[0], y[1], y[2], y[3], y[4]
    us = min(max(u, -1.0), 1.0)
    dy[0] = (us - xv) / prm[_TAUV]
    kv, xlk, ps, pt, ptr = prm[_KV], prm[_XLK], prm[_PS], prm[_PT_VALVE], prm[_PTR]
    a_pa = kv * (max(xv, 0.0) + xlk)
    a_at = kv * (max(-xv, 0.0) + xlk)
    q_pa = a_pa * orifice(ps - pa, ptr)
    q_pb = a_at * orifice(ps - pb, ptr)  # a_PB = a_AT
    q_a = q_pa - a_at * orifice(pa - pt, ptr)
    q_b = q_pb - a_pa * orifice(pb - pt, ptr)  # a_BT = a_PA
    q_c = prm[_CC] * (pa - pb)
    va, vb = chamber_volumes(x, prm)
    dy[1] = oil_bulk_modulus_pa(pa, prm) / va * (q_a - q_c - prm[_A1] * v)
    dy[2] = oil_bulk_modulus_pa(pb, prm) / vb * (q_b + q_c + prm[_A2] * v)
    dy[3] = v
    dy[4] = piston_acceleration(pa, pb, x, v, prm)
    q_sup = q_pa + q_pb
    dy[5] = q_sup
    dy[6] = max(prm[_QP] - q_sup, 0.0)
    dy[7] = max(q_sup - prm[_QP], 0.0)


@numba.njit(cache=True, error_model="numpy")
def _advance(y, u, n_sub, dt, prm):
    """``n_sub`` RK4 steps of ``dt`` (:func:`workbench.rig.hydraulics.rk4_steps`) with ``u`` held."""
    n = y.shape[0]
    rk4_steps(_rhs, y, u, prm, n_sub, dt, np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n))


def _param_vector(params: RigParams, valve: ValveParams) -> np.ndarray:
    """The kernel's parameter vector: ``pack_params(params)`` then p_s, p_T, K_v, x_lk, tau_v, Q_p."""
    prm = np.empty(_N_PRM)
    prm[:_N_RIG] = [getattr(params, name) for name in KERNEL_FIELDS]
    prm[_PS], prm[_PT_VALVE] = valve.supply_pressure_pa, valve.tank_pressure_pa
    prm[_KV], prm[_XLK] = valve.valve_coefficient_m3_s_sqrt_pa, valve.null_leak_opening
    prm[_TAUV], prm[_QP] = valve.spool_time_constant_s, valve.pump_flow_m3_s
    return prm


def valve_equilibrium(load: CylinderLoad, valve: ValveParams, force_n: float) -> np.ndarray:
    """The state at rest with ``force_n`` of contact force (spool, both pressures, position).

    At rest both chamber flows are zero, so each chamber sits where its two metering edges (plus
    the piston leakage) balance for the given spool opening; the opening is then found so that
    ``p_A A1 − p_B A2`` carries the spring force. Raises :class:`RigParamError` when the force is
    outside the stroke or beyond what the supply can hold.
    """
    f_max = load.max_force_n
    if not 0.0 < force_n <= f_max:
        raise RigParamError("preload_n", force_n,
                            f"(0, {f_max:.1f}] N: the stroke limit (L_s - x_c)·k = "
                            f"({load.stroke_m:g} - {load.contact_m:g}) m x {load.stiffness_n_per_m:g} N/m", "N")
    ps, pt, ptr, xlk, cc = valve.supply_pressure_pa, valve.tank_pressure_pa, load.orifice_transition_pa, \
        valve.null_leak_opening, load.piston_leakage_m3_s_pa
    kv = valve.valve_coefficient_m3_s_sqrt_pa

    def chamber_pressures(xv: float) -> tuple[float, float]:
        a_in_a = kv * (max(xv, 0.0) + xlk)
        a_out_a = kv * (max(-xv, 0.0) + xlk)

        def net(pa_pb: np.ndarray) -> np.ndarray:
            pa, pb = pa_pb
            q_c = cc * (pa - pb)
            return np.array([a_in_a * orifice(ps - pa, ptr) - a_out_a * orifice(pa - pt, ptr) - q_c,
                             a_out_a * orifice(ps - pb, ptr) - a_in_a * orifice(pb - pt, ptr) + q_c])

        if cc == 0.0:
            pa = brentq(lambda p: net(np.array([p, 0.0]))[0], pt, ps, xtol=1e-6)
            pb = brentq(lambda p: net(np.array([0.0, p]))[1], pt, ps, xtol=1e-6)
            return pa, pb
        from scipy.optimize import fsolve

        sol = fsolve(net, np.array([0.5 * (ps + pt), 0.5 * (ps + pt)]), xtol=1e-12)
        return float(sol[0]), float(sol[1])

    def force_residual(xv: float) -> float:
        pa, pb = chamber_pressures(xv)
        return pa * load.area_a_m2 - pb * load.area_b_m2 - force_n

    lo, hi = force_residual(-1.0), force_residual(1.0)
    if lo * hi > 0.0:
        raise RigParamError("preload_n", force_n,
                            f"a force the supply can hold, [{lo + force_n:.0f}, {hi + force_n:.0f}] N", "N")
    xv = brentq(force_residual, -1.0, 1.0, xtol=1e-12)
    pa, pb = chamber_pressures(xv)
    y = np.zeros(_N_STATE)
    y[0], y[1], y[2] = xv, pa, pb
    y[3] = load.contact_m + force_n / load.stiffness_n_per_m
    return y


class ValveRig:
    """The valve-controlled system as a :class:`~workbench.rig.base.Rig` (simulated, in process).

    ``ValveRig(params, valve=ValveParams(), *, seed=0, noise=True)``: ``params`` is the hybrid's
    :class:`~workbench.rig.RigParams`; the duty is the spool command, clipped to
    ``[duty_min, duty_max]`` and saturated to [-1, 1]. The load cell is the hybrid's
    (:func:`workbench.rig.sim.measure_force`): with ``noise`` N(0, σ_n²) from
    ``numpy.random.default_rng(seed)`` (not re-seeded by :meth:`start`, like the hybrid) then
    quantisation; ``noise=False`` is an ideal load cell. The same seed gives the same samples.
    Sample k = 0 carries the equilibrium spool command. :meth:`extra_channels` returns the
    channels a :class:`Sample` has no field for.

    Example::

        rig = ValveRig(params, seed=1, noise=False)
        s0 = rig.start(500.0)
        s1 = rig.step(rig.equilibrium_duty)
    """

    def __init__(self, params: RigParams, valve: ValveParams | None = None, *, seed: int | None = 0,
                 noise: bool = True) -> None:
        if not isinstance(params, RigParams):
            raise TypeError(f"params must be RigParams, got {type(params).__name__}")
        self._params = params
        self._load = CylinderLoad.from_rig_params(params)
        self._valve = ValveParams() if valve is None else valve
        if not isinstance(self._valve, ValveParams):
            raise TypeError(f"valve must be a ValveParams, got {type(self._valve).__name__}")
        self._noise = bool(noise)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._prm = _param_vector(params, self._valve)
        self._n_sub = self._load.n_substeps
        self._dt = self._load.ts_s / self._n_sub
        self._y: np.ndarray | None = None
        self._k = 0
        self._u0: float | None = None
        self._closed = False
        self._extra: dict[str, list[float]] = {}
        digest = hashlib.sha256(repr((asdict(self._load), asdict(self._valve), seed, noise,
                                      params.duty_min, params.duty_max)).encode())   # the duty clip too
        self._rig_id = "valve-sim-" + digest.hexdigest()[:12]

    # --- Rig protocol ---------------------------------------------------------------------------
    @property
    def ts_s(self) -> float:
        return self._load.ts_s

    @property
    def rig_id(self) -> str:
        return self._rig_id

    @property
    def params(self) -> RigParams:
        return self._params

    @property
    def load(self) -> CylinderLoad:
        return self._load

    @property
    def valve(self) -> ValveParams:
        return self._valve

    @property
    def equilibrium_duty(self) -> float:
        """The spool command that holds the preload of the last :meth:`start` (bumpless start).

        Raises :class:`~workbench.rig.RigError` (reason ``not_started``) before :meth:`start`.
        """
        if self._u0 is None:
            raise RigError("equilibrium_duty is known after start()", reason="not_started")
        return self._u0

    def start(self, preload_n: float) -> Sample:
        """At rest with ``preload_n`` on the spring, spool at its holding opening; sample k = 0."""
        if self._closed:
            raise RigError("the valve rig is closed", reason="closed")
        y = valve_equilibrium(self._load, self._valve, float(preload_n))
        self._y = y
        self._u0 = u0 = float(y[0])
        self._k = 0
        self._extra = {"spool_position": [], "supply_flow_m3_s": [], "relief_flow_m3_s": [],
                       "supply_volume_m3": [], "relief_volume_m3": [], "supply_deficit_m3": []}
        dy = np.empty(_N_STATE)
        _rhs(y, u0, self._prm, dy)
        q_sup = float(dy[5])
        self._record_extra(y, q_sup, max(self._valve.pump_flow_m3_s - q_sup, 0.0))
        return self._sample(y, u0)

    def step(self, duty: float) -> Sample:
        """Hold ``duty`` (clipped to the duty limits, saturated to ±1) over one period; the sample at its end."""
        if self._closed:
            raise RigError("the valve rig is closed", reason="closed")
        y = self._y
        if y is None:
            raise RigError("ValveRig.step called before start", reason="not_started")
        u = float(duty)
        if not math.isfinite(u):
            raise RigError(f"duty must be finite, got {duty!r}", reason="bad_command")
        u = min(max(u, self._params.duty_min), self._params.duty_max)
        v_sup0, v_rel0 = y[5], y[6]
        _advance(y, u, self._n_sub, self._dt, self._prm)
        if not np.all(np.isfinite(y)):
            raise RigError(f"valve rig simulation diverged at sample {self._k + 1}", reason="diverged")
        self._k += 1
        ts = self._load.ts_s
        self._record_extra(y, (y[5] - v_sup0) / ts, (y[6] - v_rel0) / ts)
        return self._sample(y, u)

    def close(self) -> None:
        """Release the rig (idempotent); :meth:`start` and :meth:`step` then raise :class:`RigError`."""
        self._closed = True
        self._y = None

    # --- extras ---------------------------------------------------------------------------------
    def extra_channels(self) -> dict[str, np.ndarray]:
        """Per sample since :meth:`start` (aligned with k = 0, 1, ...): ``spool_position`` [1],
        ``supply_flow_m3_s`` and ``relief_flow_m3_s`` (mean over the period ending at the sample;
        at k = 0 the instantaneous value), ``supply_volume_m3`` and ``relief_volume_m3``
        (cumulative from k = 0)."""
        return {name: np.array(vals) for name, vals in self._extra.items()}

    def _record_extra(self, y: np.ndarray, q_sup: float, q_rel: float) -> None:
        e = self._extra
        e["spool_position"].append(float(y[0]))
        e["supply_flow_m3_s"].append(float(q_sup))
        e["relief_flow_m3_s"].append(float(q_rel))
        e["supply_volume_m3"].append(float(y[5]))
        e["relief_volume_m3"].append(float(y[6]))
        e["supply_deficit_m3"].append(float(y[7]))

    def _sample(self, y: np.ndarray, duty: float) -> Sample:
        load = self._load
        force = measure_force(rig_contact_force(y[3], y[4], self._prm), self._params,
                              self._rng if self._noise else None)
        power = self._valve.fixed_pump_power_w
        return Sample(k=self._k, t_s=self._k * load.ts_s, duty=duty, force_n=float(force),
                      pressure_a_pa=float(y[1]), pressure_b_pa=float(y[2]),
                      current_a=power / self._valve.pump_motor_voltage_v,
                      speed_rad_s=self._valve.pump_speed_rad_s, position_m=float(y[3]),
                      supply_power_w=power)
