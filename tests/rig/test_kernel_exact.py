"""The hybrid's kernel computes the equations of ``rig/MODEL.md`` to the last bit.

The right-hand side skips work whose result it knows exactly (a closed valve's square roots, a
tanh that is ±1.0, a Stribeck term that underflows to 0.0, a division whose quotient is clamped
to 1) and the RK4 period keeps its stages in registers instead of scratch arrays. None of that
may change a single double. The references here are the plain formulas, written out in Python
without any shortcut (Python's ``math`` and ``**`` call the same C library as the kernel), and
the generic array RK4 loop :func:`workbench.rig.hydraulics.rk4_steps`; every comparison is
bit-for-bit (``np.array_equal`` on the float64 values, and their bit patterns).
"""

from __future__ import annotations

import dataclasses
import math

import numba as nb
import numpy as np
import pytest

from workbench.rig import RigParams, SimulatedRig, prbs
from workbench.rig import hydraulics as hyd
from workbench.rig import model as kernel


def _bits(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).view(np.uint64)


def _pos(x: float, w: float) -> float:
    if x <= 0.0:
        return 0.0
    if x < w:
        return 0.5 * x * x / w
    return x - 0.5 * w


def _orifice(dp: float, ptr: float) -> float:
    return dp / math.sqrt(math.sqrt(dp * dp + ptr * ptr))


def _beta(p: float, q: RigParams) -> float:
    patm = q.atmospheric_pressure_pa
    pa = max(p + patm, hyd.ABS_PRESSURE_FLOOR_FRACTION * patm)
    r = math.exp(math.log(patm / pa) / q.polytropic_index)
    a = q.air_fraction
    return q.bulk_modulus_pa * ((1.0 - a) + a * r) / ((1.0 - a) + a * r * q.bulk_modulus_pa / (q.polytropic_index * pa))


def _friction_ref(v: float, fc: float, fs: float, vs: float, ve: float, sig: float, tv: float | None = None) -> float:
    tv = math.tanh(v / ve) if tv is None else tv
    vr = v / vs
    return (fc + (fs - fc) * math.exp(-vr * vr)) * tv + sig * v


def _reference_rhs(x: np.ndarray, u: float, q: RigParams) -> np.ndarray:
    """The equations of the module docstring of workbench.rig.model, term by term, no shortcut."""
    i, w, pA, pB, xp, v = (float(s) for s in x[:6])
    vm = q.supply_voltage_v * min(max(u, -1.0), 1.0)
    dpl = pA - pB
    tw = math.tanh(w / q.motor_friction_reg_speed_rad_s)
    tf = (_friction_ref(w, q.motor_coulomb_torque_n_m, q.motor_breakaway_torque_n_m, q.motor_stribeck_speed_rad_s,
                        q.motor_friction_reg_speed_rad_s, q.motor_viscous_friction_n_m_s_per_rad, tw)
          + q.pump_friction_coeff * q.pump_displacement_m3_per_rad * abs(dpl) * tw)
    di = (vm - q.armature_resistance_ohm * i - q.back_emf_constant_v_s_per_rad * w) / q.armature_inductance_h
    dw = (q.torque_constant_n_m_per_a * i - q.pump_displacement_m3_per_rad * dpl - tf) / q.rotor_inertia_kg_m2
    pT, ptr, wp = q.tank_pressure_pa, q.orifice_transition_pa, q.valve_smoothing_pa
    qcv_a = q.makeup_check_coeff_m3_per_s_sqrt_pa * _pos(pT - q.makeup_check_crack_pa - pA, wp) / math.sqrt(
        math.sqrt((pT - pA) ** 2 + ptr * ptr))
    qcv_b = q.makeup_check_coeff_m3_per_s_sqrt_pa * _pos(pT - q.makeup_check_crack_pa - pB, wp) / math.sqrt(
        math.sqrt((pT - pB) ** 2 + ptr * ptr))
    s_b = min(_pos(pA - pB - q.pocv_pilot_crack_pa, wp) / q.pocv_pilot_span_pa, 1.0)
    s_a = min(_pos(pB - pA - q.pocv_pilot_crack_pa, wp) / q.pocv_pilot_span_pa, 1.0)
    qpo_a = q.pocv_coeff_m3_per_s_sqrt_pa * s_a * _orifice(pA - pT, ptr) if s_a != 0.0 else 0.0
    qpo_b = q.pocv_coeff_m3_per_s_sqrt_pa * s_b * _orifice(pB - pT, ptr) if s_b != 0.0 else 0.0
    qrv_a = q.relief_coeff_m3_per_s_pa * _pos(pA - q.relief_pressure_pa, wp)
    qrv_b = q.relief_coeff_m3_per_s_pa * _pos(pB - q.relief_pressure_pa, wp)
    vmin = hyd.VOLUME_FLOOR_FRACTION * min(q.dead_volume_a_m3, q.dead_volume_b_m3)
    va = max(q.dead_volume_a_m3 + q.piston_area_m2 * xp, vmin)
    vb = max(q.dead_volume_b_m3 + q.annulus_area_m2 * (q.stroke_m - xp), vmin)
    qpump = q.pump_displacement_m3_per_rad * w
    qleak = (q.internal_leakage_m3_per_s_pa + q.piston_leakage_m3_per_s_pa) * dpl
    dpa = (_beta(pA, q) / va) * (qpump - qleak - q.external_leakage_m3_per_s_pa * (pA - pT) + qcv_a - qpo_a - qrv_a
                                 - q.piston_area_m2 * v)
    dpb = (_beta(pB, q) / vb) * (-qpump + qleak - q.external_leakage_m3_per_s_pa * (pB - pT) + qcv_b - qpo_b
                                 - qrv_b + q.annulus_area_m2 * v)
    ffr = _friction_ref(v, q.seal_coulomb_n, q.seal_breakaway_n, q.seal_stribeck_speed_m_s, q.seal_reg_speed_m_s,
                    q.seal_viscous_n_s_per_m)
    fstop = hyd.end_stop_force(xp, v, q.stroke_m, q.end_stop_stiffness_n_per_m, q.end_stop_damping_n_s_per_m)
    fenv = hyd.contact_force(xp, v, q.contact_position_m, q.stiffness_n_per_m, q.env_damping_n_s_per_m)
    dv = (pA * q.piston_area_m2 - pB * q.annulus_area_m2 - fenv - ffr + fstop) / q.moving_mass_kg
    return np.array([di, dw, dpa, dpb, v, dv, vm * i])


def _states(q: RigParams, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random states over every regime: the motor fast and slow (around 22 ω_ε and √746 ω_s),
    each valve shut and open (make-up below p_T, POCV pilots either way, relief), the piston sticking
    and sliding, out of contact, against either end stop; duties in and beyond ±1."""
    rng = np.random.default_rng(seed)
    we, ws = q.motor_friction_reg_speed_rad_s, q.motor_stribeck_speed_rad_s
    w_marks = np.array([0.0, hyd.TANH_SATURATION * we, hyd.STRIBECK_CUTOFF * ws])
    w = np.where(rng.random(n) < 0.5, rng.uniform(-400.0, 400.0, n),
                 rng.choice(w_marks, n) * (1.0 + rng.uniform(-1e-6, 1e-6, n)) * rng.choice([-1.0, 1.0], n))
    p = rng.uniform(-0.9e5, 8.5e6, (n, 2))
    near = rng.random(n) < 0.3  # the POCV pilot around crack and crack + span
    p[near, 1] = p[near, 0] - q.pocv_pilot_crack_pa - rng.uniform(-0.1, 1.2, near.sum()) * (
        q.pocv_pilot_span_pa + q.valve_smoothing_pa)
    xp = rng.uniform(-0.01, q.stroke_m + 0.01, n)
    v = np.where(rng.random(n) < 0.5, rng.uniform(-2e-3, 2e-3, n), rng.uniform(-0.5, 0.5, n))
    x = np.column_stack([rng.uniform(-30.0, 30.0, n), w, p, xp, v, np.zeros(n)])
    return x, rng.uniform(-1.3, 1.3, n)


@pytest.mark.parametrize("k", [10e3, 75e3])
def test_rhs_is_the_equations_bit_for_bit(k: float) -> None:
    q = dataclasses.replace(RigParams(), stiffness_n_per_m=k)
    P = kernel.pack_params(q)
    x, u = _states(q, 4000, seed=int(k))
    got = np.empty((len(u), kernel.N_KSTATE))
    want = np.empty_like(got)
    for j in range(len(u)):
        kernel.rhs(x[j].copy(), float(u[j]), P, got[j])
        want[j] = _reference_rhs(x[j], float(u[j]), q)
    assert np.array_equal(_bits(got), _bits(want))
    # every shortcut was taken and every full path computed somewhere in the sample
    we, ws = q.motor_friction_reg_speed_rad_s, q.motor_stribeck_speed_rad_s
    sat = hyd.TANH_SATURATION * we
    assert (np.abs(x[:, 1]) >= sat).any() and (np.abs(x[:, 1]) < sat).any()
    assert (np.abs(x[:, 1]) > hyd.STRIBECK_CUTOFF * ws).any() and (np.abs(x[:, 1]) < hyd.STRIBECK_CUTOFF * ws).any()
    pilot = x[:, 2] - x[:, 3] - q.pocv_pilot_crack_pa
    assert (pilot <= 0).any() and (pilot > q.pocv_pilot_span_pa + q.valve_smoothing_pa).any()
    assert ((pilot > 0) & (pilot < q.pocv_pilot_span_pa)).any()


@nb.njit(error_model="numpy")
def _tanh_plain(v, v_reg):
    return math.tanh(v / v_reg)


@nb.njit(error_model="numpy")
def _friction_plain(v, fc, fs, vs, ve, sig):
    vr = v / vs
    return (fc + (fs - fc) * math.exp(-vr * vr)) * math.tanh(v / ve) + sig * v


@nb.njit(error_model="numpy")
def _tanh_ratio(v, v_reg):
    return hyd.tanh_ratio(v, v_reg)


@nb.njit(error_model="numpy")
def _friction_kernel(v, fc, fs, vs, ve, sig):
    return hyd.stribeck_friction(v, fc, fs, vs, ve, sig)


@pytest.mark.parametrize("v_reg", [0.5, 1e-3, 3.7e-2, 1e-4, 7.0])
def test_tanh_shortcut_is_exact_across_its_threshold(v_reg: float) -> None:
    ratio = np.concatenate([np.linspace(18.0, 26.0, 40001), hyd.TANH_SATURATION + np.arange(-200, 201) * 1e-15,
                            [0.0, 1e-300, 0.3, 5.0, 1e6, np.inf]])
    for v in np.concatenate([ratio * v_reg, -ratio * v_reg, [np.nan]]):
        got, want = _tanh_ratio(v, v_reg), _tanh_plain(v, v_reg)
        assert _bits(got) == _bits(want) or (math.isnan(got) and math.isnan(want)), (v, got, want)
    # and the library agrees that the value is exactly 1 from 22 on (the premise of the shortcut)
    assert math.tanh(hyd.TANH_SATURATION) == 1.0 and math.tanh(19.7) == 1.0


@pytest.mark.parametrize("law", [
    (0.030, 0.050, 5.0, 0.5, 2e-5),     # the motor's
    (50.0, 80.0, 5e-3, 1e-3, 1500.0),   # the seals'
    (0.0, 3.0, 1e-3, 1e-4, 0.0),        # no Coulomb level: the Stribeck term alone
])
def test_stribeck_shortcut_is_exact_across_its_threshold(law) -> None:
    fc, fs, vs, ve, sig = law
    ratio = np.concatenate([np.linspace(20.0, 35.0, 30001), hyd.STRIBECK_CUTOFF + np.arange(-300, 301) * 1e-14,
                            [0.0, 1e-9, 1.0, 3.0, 1e5]])
    for v in np.concatenate([ratio * vs, -ratio * vs]):
        got, want = _friction_kernel(v, fc, fs, vs, ve, sig), _friction_plain(v, fc, fs, vs, ve, sig)
        assert _bits(got) == _bits(want), (v, got, want)
    assert math.exp(-hyd.STRIBECK_CUTOFF ** 2 * (1 - 1e-12)) == 0.0  # the premise: underflow to 0 there


def test_period_is_the_generic_rk4_loop_bit_for_bit() -> None:
    """``model._period`` (stages in registers) against ``hydraulics.rk4_steps`` on ``model.rhs``
    (stages in scratch arrays), period after period of a PRBS from rest, noise off."""
    q = dataclasses.replace(RigParams(), stiffness_n_per_m=30e3)
    rig = SimulatedRig(q, noise=False)
    rig.start(3000.0)
    P = kernel.pack_params(q)
    a = rig._check_running().copy()  # the started kernel state (7)
    b = a.copy()
    scratch = [np.empty(kernel.N_KSTATE) for _ in range(5)]
    duties = np.concatenate([prbs(n_bits=6, bit_period_s=0.05, n_periods=1, offset=0.3, amplitude=0.65)[:400],
                             [-1.4, 1.4, 0.0]])
    for u in duties:
        kernel._period(a, float(u), P, q.n_substeps, q.dt_s)
        b[6] = 0.0
        hyd.rk4_steps(kernel.rhs, b, float(u), P, q.n_substeps, q.dt_s, *scratch)
        assert np.array_equal(_bits(a), _bits(b))


def test_period_from_states_with_exact_zeros_is_the_generic_loop() -> None:
    """States with exact (signed) zeros, duties ±0, a piston at the contact point and chambers at
    the tank pressure (valves on their edges): the same bits as the array loop."""
    q = RigParams()
    P = kernel.pack_params(q)
    scratch = [np.empty(kernel.N_KSTATE) for _ in range(5)]
    starts = [np.zeros(kernel.N_KSTATE), np.array([0.0, -0.0, 0.0, -0.0, q.contact_position_m, -0.0, 0.0]),
              np.array([-0.0, 0.0, q.tank_pressure_pa, q.tank_pressure_pa, 0.0, 0.0, 0.0])]
    for x0 in starts:
        for u in (0.0, -0.0, 0.3):
            a, b = x0.copy(), x0.copy()
            for _ in range(20):
                kernel._period(a, u, P, 3, q.dt_s)
                b[6] = 0.0
                hyd.rk4_steps(kernel.rhs, b, u, P, 3, q.dt_s, *scratch)
                assert np.array_equal(_bits(a), _bits(b)), (x0, u, a, b)
