"""The nonlinear model of the hybrid actuator as numba kernels (``rig/MODEL.md``, "Hybrid actuator").

States ``x = [i, w, p_A, p_B, x_p, v]`` (A, rad/s, Pa gauge, Pa gauge, m, m/s); the kernels carry a
seventh entry, the supply energy ``∫ V_m i dt`` (J) accumulated since the start of the current
sample period. The input is the duty ``u`` (held constant over each period ``Ts``).

::

    V_m = Vs sat(u, ±1)
    L di/dt = V_m - R i - Ke w
    J dw/dt = Kt i - Dp (p_A - p_B) - T_f
       T_f = [Tc + (Ts - Tc) exp(-(w/w_s)^2)] tanh(w/w_eps) + b w + c_hm Dp |p_A - p_B| tanh(w/w_eps)
    (V_A/β_e(p_A)) dp_A/dt = Dp w - (C_i + C_c)(p_A - p_B) - C_e (p_A - p_T) + Q_cv,A - Q_po,A - Q_rv,A - A1 v
    (V_B/β_e(p_B)) dp_B/dt = -Dp w + (C_i + C_c)(p_A - p_B) - C_e (p_B - p_T) + Q_cv,B - Q_po,B - Q_rv,B + A2 v
    m dv/dt = p_A A1 - p_B A2 - F_env - F_fr + F_stop

Valve openings use ``pos(x)``, a C1 smooth max(x, 0) that is exactly 0 for x <= 0, x^2/(2w) on
(0, w) and x - w/2 beyond (w = ``valve_smoothing_pa``), so a closed valve passes no flow at all.

What the hybrid shares with the valve-controlled rig (:mod:`workbench.rig.valve`) comes from
:mod:`workbench.rig.hydraulics`, the one source of both models: the orifice law, ``pos``, the
effective bulk modulus, the friction law (seals, and the motor torque T_f above), the chamber
volumes, the end stops, the contact force ``F_env = max(k (x_p - x_c) + c_env v, 0)`` while
``x_p > x_c`` (a contact cannot pull) and 0 otherwise, the piston equation and the RK4 loop (which
:func:`_period` repeats on scalars, see below). The
numerical guards (absolute-pressure floor of the air law, chamber-volume floor, contact clamp) are
decided there and explained in ``rig/MODEL.md``, "Numerical guards".

Integration: classical RK4 with a fixed step ``dt = Ts / n_sub`` (``rig/MODEL.md``,
"Integration"). :func:`integrate_period` advances one period (lockstep use by a controller),
:func:`integrate_open_loop` a whole duty sequence in one call and :func:`integrate_batch` many
parameter variants in parallel (``prange``). All three call the same per-period routine
:func:`_period`, so they give bit-identical trajectories. ``_period`` is
:func:`workbench.rig.hydraulics.rk4_steps` on :func:`rhs` operation for operation, written on the
scalars of :func:`derivatives` so that the stages stay in registers instead of scratch arrays
(about 10 % of the run time; a test checks the two give the same doubles).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from workbench.rig.hydraulics import (
    KERNEL_FIELDS,
    KERNEL_INDEX,
    chamber_volumes,
    oil_air_ratio,
    oil_bulk_modulus_at,
    orifice,
    piston_acceleration_tanh,
    rig_contact_force,
    seal_tanh,
    smooth_pos,
    stribeck_friction_tanh,
    tanh_ratio,
)
from workbench.rig.params import RigParams

__all__ = [
    "KERNEL_FIELDS", "N_STATES", "STATE_NAMES", "pack_params", "derivatives", "rhs", "env_force",
    "integrate_period",
    "integrate_open_loop", "integrate_batch",
]

_IDX = KERNEL_INDEX

STATE_NAMES: tuple[str, ...] = ("current_a", "speed_rad_s", "pressure_a_pa", "pressure_b_pa", "position_m",
                                "velocity_m_s")
N_STATES = 6
#: Length of the kernel state (the 6 states + the period's supply energy in J).
N_KSTATE = 7

# Indices into the parameter vector (module globals are compile-time constants for numba).
_VS = _IDX["supply_voltage_v"]
_R = _IDX["armature_resistance_ohm"]
_L = _IDX["armature_inductance_h"]
_KT = _IDX["torque_constant_n_m_per_a"]
_KE = _IDX["back_emf_constant_v_s_per_rad"]
_J = _IDX["rotor_inertia_kg_m2"]
_BM = _IDX["motor_viscous_friction_n_m_s_per_rad"]
_TC = _IDX["motor_coulomb_torque_n_m"]
_TS = _IDX["motor_breakaway_torque_n_m"]
_WS = _IDX["motor_stribeck_speed_rad_s"]
_WE = _IDX["motor_friction_reg_speed_rad_s"]
_CHM = _IDX["pump_friction_coeff"]
_DP = _IDX["pump_displacement_m3_per_rad"]
_CI = _IDX["internal_leakage_m3_per_s_pa"]
_CE = _IDX["external_leakage_m3_per_s_pa"]
_CC = _IDX["piston_leakage_m3_per_s_pa"]
_PT = _IDX["tank_pressure_pa"]
_KCV = _IDX["makeup_check_coeff_m3_per_s_sqrt_pa"]
_PCV = _IDX["makeup_check_crack_pa"]
_KPO = _IDX["pocv_coeff_m3_per_s_sqrt_pa"]
_PPO = _IDX["pocv_pilot_crack_pa"]
_DPPO = _IDX["pocv_pilot_span_pa"]
_PRV = _IDX["relief_pressure_pa"]
_KRV = _IDX["relief_coeff_m3_per_s_pa"]
_PTR = _IDX["orifice_transition_pa"]
_WPOS = _IDX["valve_smoothing_pa"]
_A1 = _IDX["piston_area_m2"]
_A2 = _IDX["annulus_area_m2"]


def pack_params(params: RigParams) -> np.ndarray:
    """The parameter vector (float64, order :data:`KERNEL_FIELDS`) the kernels read."""
    return np.array([getattr(params, name) for name in KERNEL_FIELDS], dtype=np.float64)


@nb.njit(cache=True, error_model="numpy")
def env_force(xp, v, P):
    """Contact (load-cell) force in N: ``max(k (x_p - x_c) + c_env v, 0)`` in contact, else 0."""
    return rig_contact_force(xp, v, P)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _pilot_opening(pilot_pa, span_pa):
    """Opening in [0, 1] of a POCV whose pilot is ``pilot_pa`` past its crack: ``min(pilot / span,
    1)``, without the division where the value is known exactly (0 shut, 1 at or past the span,
    where the quotient is >= 1)."""
    if pilot_pa >= span_pa:
        return 1.0
    if pilot_pa == 0.0:
        return 0.0
    return pilot_pa / span_pa


@nb.njit(cache=True, inline="always", error_model="numpy")
def derivatives(i, w, pA, pB, xp, v, u, P):
    """dx/dt of the states ``(i, w, p_A, p_B, x_p, v)`` for duty ``u``, and the supply power V_m i
    (W), as a 7-tuple: the right-hand side on scalars, which the RK4 loop keeps in registers."""
    # the calls into the C library that are always made come first, while few values are live
    # (every live value is saved around a call): about 5 % of the run time, the same doubles
    pa_a, r_a = oil_air_ratio(pA, P)
    pa_b, r_b = oil_air_ratio(pB, P)
    tv = seal_tanh(v, P)
    us = u
    if us > 1.0:
        us = 1.0
    elif us < -1.0:
        us = -1.0
    vm = P[_VS] * us
    # motor: Coulomb + Stribeck + viscous (the law of the seals) plus the pump's pressure-proportional loss
    dpl = pA - pB
    tw = tanh_ratio(w, P[_WE])
    tf = (stribeck_friction_tanh(w, tw, P[_TC], P[_TS], P[_WS], P[_BM])
          + P[_CHM] * P[_DP] * abs(dpl) * tw)
    di = (vm - P[_R] * i - P[_KE] * w) / P[_L]
    dw = (P[_KT] * i - P[_DP] * dpl - tf) / P[_J]
    # valves
    pT = P[_PT]
    ptr = P[_PTR]
    wp = P[_WPOS]
    # a closed valve (pos(.) = 0, the usual case) passes exactly 0: its square roots are skipped
    qcv_a = 0.0
    open_a = smooth_pos(pT - P[_PCV] - pA, wp)
    if open_a != 0.0:
        qcv_a = P[_KCV] * open_a / math.sqrt(math.sqrt((pT - pA) ** 2 + ptr * ptr))
    qcv_b = 0.0
    open_b = smooth_pos(pT - P[_PCV] - pB, wp)
    if open_b != 0.0:
        qcv_b = P[_KCV] * open_b / math.sqrt(math.sqrt((pT - pB) ** 2 + ptr * ptr))
    s_b = _pilot_opening(smooth_pos(pA - pB - P[_PPO], wp), P[_DPPO])
    s_a = _pilot_opening(smooth_pos(pB - pA - P[_PPO], wp), P[_DPPO])
    qpo_a = P[_KPO] * s_a * orifice(pA - pT, ptr) if s_a != 0.0 else 0.0
    qpo_b = P[_KPO] * s_b * orifice(pB - pT, ptr) if s_b != 0.0 else 0.0
    qrv_a = P[_KRV] * smooth_pos(pA - P[_PRV], wp)
    qrv_b = P[_KRV] * smooth_pos(pB - P[_PRV], wp)
    # chambers
    va, vb = chamber_volumes(xp, P)
    qpump = P[_DP] * w
    qleak = (P[_CI] + P[_CC]) * dpl
    dpa = (oil_bulk_modulus_at(pa_a, r_a, P) / va) * (qpump - qleak - P[_CE] * (pA - pT) + qcv_a - qpo_a
                                                      - qrv_a - P[_A1] * v)
    dpb = (oil_bulk_modulus_at(pa_b, r_b, P) / vb) * (-qpump + qleak - P[_CE] * (pB - pT) + qcv_b - qpo_b
                                                      - qrv_b + P[_A2] * v)
    return di, dw, dpa, dpb, v, piston_acceleration_tanh(pA, pB, xp, v, tv, P), vm * i


@nb.njit(cache=True, error_model="numpy")
def rhs(x, u, P, dx):
    """Write dx/dt of the kernel state ``x`` (length >= 6; dx[6] = supply power V_m i) for duty ``u``."""
    d = derivatives(x[0], x[1], x[2], x[3], x[4], x[5], u, P)
    dx[0] = d[0]
    dx[1] = d[1]
    dx[2] = d[2]
    dx[3] = d[3]
    dx[4] = d[4]
    dx[5] = d[5]
    dx[6] = d[6]


#: RK4's stage offsets (stage n evaluates at x + c_n dt k_(n-1)) and weights (k1 + 2 k2 + 2 k3 + k4).
#: The first offset and the sums start at -0.0, the additive identity of IEEE arithmetic (x + -0.0
#: is x for every x, signed zeros included), so each stage adds exactly what rk4_steps adds:
#: 0.5 dt k, dt k, then ((k1 + 2 k2) + 2 k3) + k4.
_RK4_OFFSET = (-0.0, 0.5, 0.5, 1.0)
_RK4_WEIGHT = (1.0, 2.0, 2.0, 1.0)


@nb.njit(cache=True, error_model="numpy")
def _period(x, u, P, n_sub, dt):
    """One sample period: ``n_sub`` classical RK4 steps of ``dt`` on ``x`` (float64[>= 7], in place)
    with the duty held; ``x[6]`` becomes the supply energy of this period (J).

    The arithmetic of :func:`workbench.rig.hydraulics.rk4_steps` on :func:`rhs`, operation for
    operation (a test checks the two are bit-identical), with the stages in scalars instead of
    scratch arrays so that they stay in registers: the loop every hybrid run spends its time in.
    """
    i = x[0]
    w = x[1]
    pa = x[2]
    pb = x[3]
    xp = x[4]
    v = x[5]
    e = 0.0
    s = dt / 6.0
    for _ in range(n_sub):
        k0 = k1 = k2 = k3 = k4 = k5 = k6 = 0.0
        t0 = t1 = t2 = t3 = t4 = t5 = t6 = -0.0
        for stage in range(4):  # one copy of the right-hand side in the code (it compiles in 3 s, not 11)
            c = _RK4_OFFSET[stage] * dt
            k0, k1, k2, k3, k4, k5, k6 = derivatives(i + c * k0, w + c * k1, pa + c * k2, pb + c * k3, xp + c * k4,
                                                     v + c * k5, u, P)
            g = _RK4_WEIGHT[stage]
            t0 += g * k0
            t1 += g * k1
            t2 += g * k2
            t3 += g * k3
            t4 += g * k4
            t5 += g * k5
            t6 += g * k6
        i += s * t0
        w += s * t1
        pa += s * t2
        pb += s * t3
        xp += s * t4
        v += s * t5
        e += s * t6
    x[0] = i
    x[1] = w
    x[2] = pa
    x[3] = pb
    x[4] = xp
    x[5] = v
    x[6] = e


@nb.njit(cache=True, error_model="numpy")
def integrate_period(x, u, P, n_sub, dt):
    """Advance the kernel state ``x`` (float64[7], in place) over one period of ``n_sub`` RK4 steps."""
    _period(x, u, P, n_sub, dt)


@nb.njit(cache=True, error_model="numpy")
def integrate_open_loop(x0, duties, P, n_sub, dt):
    """Integrate a duty sequence from ``x0`` (float64[7]); return the kernel states at the end of
    every period, shape (len(duties), 7) (column 6 = supply energy of that period, J)."""
    n = duties.shape[0]
    out = np.empty((n, N_KSTATE))
    x = x0.copy()
    for k in range(n):
        _period(x, duties[k], P, n_sub, dt)
        for j in range(N_KSTATE):
            out[k, j] = x[j]
    return out


@nb.njit(cache=True, parallel=True, error_model="numpy")
def integrate_batch(X0, duties, PM, n_sub, dt):
    """Many variants at once: ``X0`` (M, 7), ``PM`` (M, n_params), shared ``duties`` (N,).

    Returns the noise-free contact force (M, N + 1) in N, column 0 at the initial state.
    """
    m = X0.shape[0]
    n = duties.shape[0]
    force = np.empty((m, n + 1))
    for r in nb.prange(m):
        x = X0[r].copy()
        P = PM[r]
        force[r, 0] = env_force(x[4], x[5], P)
        for k in range(n):
            _period(x, duties[k], P, n_sub, dt)
            force[r, k + 1] = env_force(x[4], x[5], P)
    return force
