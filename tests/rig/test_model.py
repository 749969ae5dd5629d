"""Physics of the rig model: steady state, flows and limits, accuracy, small-signal models.

References are computed here independently of the implementation: quasi-static balances written
out by hand, geometric limits, RK4 convergence order, and the closed-form P2 of ``rig/MODEL.md``
("Small-signal model") set against the numerical linearisation and against simulated step
responses; the shared laws of workbench.rig.hydraulics against their closed forms and limits.
"""

from __future__ import annotations

import dataclasses

import control
import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import optimize

from workbench.rig import (
    RigParamError,
    RigParams,
    SimulatedRig,
    linearize,
    operating_point,
    p2_from_params,
    p2_tf_from_params,
    prbs,
    sliding_params,
)
from workbench.rig import hydraulics as hyd
from workbench.rig import model as kernel

P50 = RigParams()
P30 = dataclasses.replace(P50, stiffness_n_per_m=30e3)
P75 = dataclasses.replace(P50, stiffness_n_per_m=75e3)


def _rhs(p: RigParams, x6: np.ndarray, u: float) -> np.ndarray:
    x = np.zeros(kernel.N_KSTATE)
    x[:6] = x6
    dx = np.empty(kernel.N_KSTATE)
    kernel.rhs(x, u, kernel.pack_params(p), dx)
    return dx


def _run(p: RigParams, preload_n: float, duty: np.ndarray):
    rig = SimulatedRig(p, noise=False)
    s0 = rig.start(preload_n)
    return rig, s0, rig.run_open_loop(np.asarray(duty, dtype=float))


# --- steady state -----------------------------------------------------------------------------

@pytest.mark.parametrize("p", [P30, P50, P75], ids=["k30", "k50", "k75"])
def test_equilibrium_residual_is_zero_and_it_stays_put(p: RigParams) -> None:
    op = operating_point(p, 5000.0)
    dx = _rhs(p, op.state, op.duty)
    # relative to each equation's own scale: V/L, N*m/J, Pa/s at 1 GPa over 20 cm^3, N/m
    scales = np.array([p.supply_voltage_v / p.armature_inductance_h, 0.3 / p.rotor_inertia_kg_m2,
                       1e9 * 1e-6 / 2e-5, 1e9 * 1e-6 / 2e-5, 1.0, 5000.0 / p.moving_mass_kg])
    assert np.all(np.abs(dx[:6]) / scales < 1e-9)
    assert op.position_m == pytest.approx(p.contact_position_m + 5000.0 / p.stiffness_n_per_m)
    _, s0, rec = _run(p, 5000.0, np.full(200, op.duty))
    assert np.max(np.abs(rec["force_n"] - 5000.0)) < 1e-6


def test_equilibrium_matches_a_hand_written_quasi_static_balance() -> None:
    p, f = P50, 5000.0
    op = operating_point(p, f)
    # POCV B is open (p_A - p_B far above its pilot), so p_B ~ p_T; the rest follows by hand
    pb = p.tank_pressure_pa
    pa = (f + pb * p.annulus_area_m2) / p.piston_area_m2
    w = (p.internal_leakage_m3_per_s_pa * (pa - pb) + p.external_leakage_m3_per_s_pa * (pa - pb)) \
        / p.pump_displacement_m3_per_rad
    torque = (p.pump_displacement_m3_per_rad * (pa - pb) * (1 + p.pump_friction_coeff)
              + p.motor_coulomb_torque_n_m + p.motor_viscous_friction_n_m_s_per_rad * w)
    i = torque / p.torque_constant_n_m_per_a
    u = (p.armature_resistance_ohm * i + p.back_emf_constant_v_s_per_rad * w) / p.supply_voltage_v
    assert op.pressure_b_pa == pytest.approx(pb, rel=1e-2) and op.pressure_b_pa < pb
    assert op.pressure_a_pa == pytest.approx(pa, rel=1e-3)
    assert op.speed_rad_s == pytest.approx(w, rel=1e-3)
    assert op.current_a == pytest.approx(i, rel=1e-3)
    assert op.duty == pytest.approx(u, rel=1e-3)
    assert op.supply_power_w == pytest.approx(p.supply_voltage_v * op.duty * op.current_a, rel=1e-12)
    # power: copper loss + shaft power (all of it ends in leakage and friction at rest)
    assert op.supply_power_w == pytest.approx(
        p.armature_resistance_ohm * op.current_a**2 + p.back_emf_constant_v_s_per_rad * op.speed_rad_s * op.current_a,
        rel=1e-9)


def test_equilibrium_out_of_reach_names_the_limit() -> None:
    relief_force = P75.relief_pressure_pa * P75.piston_area_m2 - P75.tank_pressure_pa * P75.annulus_area_m2
    with pytest.raises(RigParamError, match="relief") as info:
        operating_point(P75, relief_force + 1.0)
    assert info.value.field == "preload_n"
    stroke_force = P30.stiffness_n_per_m * (P30.stroke_m - P30.contact_position_m)
    assert stroke_force < relief_force
    with pytest.raises(RigParamError, match="stroke"):
        operating_point(P30, stroke_force + 1.0)
    operating_point(P30, stroke_force - 100.0)
    with pytest.raises(RigParamError, match="preload_n"):
        operating_point(P50, -1.0)
    with pytest.raises(RigParamError, match="duty"):
        operating_point(dataclasses.replace(P50, duty_max=0.3), 5000.0)


# --- flows, limits, energy --------------------------------------------------------------------

def test_relief_limits_the_pressure() -> None:
    p = P75
    _, _, rec = _run(p, 5000.0, np.ones(2500))
    pa = rec["pressure_a_pa"]
    # the relief must pass at most the whole no-load pump flow Dp Vs / Ke at full duty
    q_max = p.pump_displacement_m3_per_rad * p.supply_voltage_v / p.back_emf_constant_v_s_per_rad
    p_ceiling = p.relief_pressure_pa + q_max / p.relief_coeff_m3_per_s_pa + p.valve_smoothing_pa
    assert pa.max() > p.relief_pressure_pa  # it got there
    assert pa.max() < p_ceiling
    f_end = rec["force_n"][-1]
    assert f_end == pytest.approx(pa[-1] * p.piston_area_m2 - rec["pressure_b_pa"][-1] * p.annulus_area_m2,
                                  rel=1e-3)


def test_end_stops_hold_the_piston_inside_the_stroke() -> None:
    p = dataclasses.replace(P50, stiffness_n_per_m=1e2)  # a weak spring: the piston reaches the ends
    _, _, out = _run(p, 1.0, np.full(1200, 0.8))
    x = out["position_m"]
    # penetration at most the relief force over the stop stiffness
    pen = p.relief_pressure_pa * p.piston_area_m2 / p.end_stop_stiffness_n_per_m
    assert x.max() > p.stroke_m - 1e-3
    assert x.max() < p.stroke_m + 2 * pen
    _, _, back = _run(p, 1.0, np.full(400, -0.8))
    y = back["position_m"]
    assert y.min() < 1e-3 and y.min() > -2 * pen
    # retracting, the B side is the high pressure and the POCV on A (piloted by B) returns A's oil
    assert back["pressure_b_pa"][-1] > 10 * back["pressure_a_pa"][-1]


def test_contact_lost_gives_zero_force() -> None:
    p = P50
    _, _, rec = _run(p, 1000.0, np.full(300, -0.5))
    lost = rec["position_m"] <= p.contact_position_m
    assert lost[-1]
    assert np.all(rec["force_n"][lost] == 0.0)
    assert np.all(rec["force_n"] >= 0.0)


def test_zero_duty_draws_no_power_and_the_force_only_leaks_down() -> None:
    _, _, rec = _run(P50, 5000.0, np.zeros(1500))
    assert np.all(rec["supply_power_w"][1:] == 0.0)
    f = rec["force_n"]
    assert np.all(np.diff(f) <= 1e-9) and f[-1] < 0.7 * f[0]


def test_supply_energy_exceeds_the_spring_energy_gained() -> None:
    p = P50
    rig, s0, rec = _run(p, 2000.0, np.full(1500, 0.8))
    x0 = s0.position_m - p.contact_position_m
    x1 = rec["position_m"][-1] - p.contact_position_m
    spring = 0.5 * p.stiffness_n_per_m * (x1**2 - x0**2)
    supplied = np.sum(rec["supply_power_w"][1:]) * p.ts_s
    assert spring > 0 and supplied > spring
    # and the period-mean supply power is consistent with V_m i at the samples (slow current)
    vi = p.supply_voltage_v * 0.8 * rec["current_a"][-200:]
    assert np.allclose(rec["supply_power_w"][-200:], vi, rtol=1e-3)


# --- integration accuracy ---------------------------------------------------------------------

def test_rk4_step_of_0p2_ms_against_0p05_ms() -> None:
    """dt = 0.2 ms vs a 0.05 ms reference over 1 s of a fast PRBS at k = 75 kN/m.

    RK4 is 4th order: err(dt) ~ c dt^4, so err(0.4 ms) / err(0.2 ms) should be about 16 and
    err(0.2 ms) - err(0.05 ms) = err(0.2 ms) (1 - 1/256). We require at least 3rd-order
    convergence (ratio > 8, the tanh friction and valve kinks may cost some order) and an
    absolute error under 0.02 N, 25 times below the 0.5 N load-cell quantum.
    """
    u = prbs(n_bits=8, bit_period_s=0.05, n_periods=1, offset=0.45, amplitude=0.5)[:100]
    forces = {}
    for dt in (4e-4, 2e-4, 5e-5):
        _, _, rec = _run(dataclasses.replace(P75, dt_s=dt), 5000.0, u)
        forces[dt] = rec["force_n"]
    e2 = np.max(np.abs(forces[2e-4] - forces[5e-5]))
    e4 = np.max(np.abs(forces[4e-4] - forces[5e-5]))
    assert e2 < 0.02
    assert e4 / e2 > 8.0


# --- small-signal models ----------------------------------------------------------------------

def test_linearisation_dc_gain_and_slow_poles_match_the_quasi_static_p2() -> None:
    for p in (P30, P50, P75):
        k1, t1, t2 = p2_from_params(p)
        lm = linearize(p, 5000.0)
        # exact at DC up to p_B's tiny dependence on p_A through the open POCV
        assert lm.dc_gain() == pytest.approx(k1, rel=1e-3)
        real = np.sort(-lm.eigenvalues.real[np.abs(lm.eigenvalues.imag) < 1e-9])
        assert real[0] == pytest.approx(1.0 / t2, rel=0.01)  # oil compliance < 1 %
        assert real[1] == pytest.approx(1.0 / t1, rel=0.03)  # motor inductance, slow-mode coupling
        assert np.all(lm.eigenvalues.real < 0)
        assert lm.ss.nstates == 6


def test_p2_frequency_response_matches_linearisation() -> None:
    omega = np.logspace(-2, 1, 25)
    for p in (P30, P75):
        full = control.frequency_response(linearize(p, 5000.0).ss, omega).complex.ravel()
        p2 = control.frequency_response(p2_tf_from_params(p), omega).complex.ravel()
        assert np.max(np.abs(np.abs(full) / np.abs(p2) - 1.0)) < 0.01
        assert np.max(np.abs(np.angle(full / p2, deg=True))) < 2.0


def test_p2_scales_with_stiffness_and_leakage() -> None:
    k1a, t1a, t2a = p2_from_params(P30)
    k1b, t1b, t2b = p2_from_params(P75)
    assert k1a == k1b and t1a == t1b
    assert t2a * 30e3 == pytest.approx(t2b * 75e3)
    # more leakage: lower gain and faster slow mode, both like 1/G_eq
    q = dataclasses.replace(P50, internal_leakage_m3_per_s_pa=2 * P50.internal_leakage_m3_per_s_pa)
    assert p2_from_params(q)[0] < p2_from_params(P50)[0]
    assert p2_from_params(q)[2] < p2_from_params(P50)[2]


def test_linearising_at_rest_with_stiction_adds_the_stiff_mode() -> None:
    p = P50
    lm = linearize(p, 5000.0, coulomb_off=False)
    lam_stick = p.seal_breakaway_n / (p.moving_mass_kg * p.seal_reg_speed_m_s)
    assert np.min(lm.eigenvalues.real) == pytest.approx(-lam_stick, rel=0.05)
    # the stuck piston's damper F_s / v_eps slows the slow mode
    assert -1.0 / np.max(lm.eigenvalues.real) > p2_from_params(p)[2]


def _fit_step(t: np.ndarray, y: np.ndarray, guess: tuple[float, float, float]) -> np.ndarray:
    def resp(th: np.ndarray) -> np.ndarray:
        k, t1, t2 = th[0], np.exp(th[1]), np.exp(th[2])
        return k * (1.0 - (t2 * np.exp(-t / t2) - t1 * np.exp(-t / t1)) / (t2 - t1))

    sol = optimize.least_squares(lambda th: resp(th) - y, [guess[0] * 0.9, np.log(guess[1] * 1.3),
                                                           np.log(guess[2] * 0.8)], x_scale=[1e3, 1.0, 1.0])
    return np.array([sol.x[0], np.exp(sol.x[1]), np.exp(sol.x[2])])


def test_small_step_response_matches_p2_from_params() -> None:
    """A +0.05 duty step from 5 kN at 75 kN/m, fitted by an analytic P2 step response.

    With the Coulomb terms off (a sliding piston) the simulation should agree with the quasi-static
    formulas to the size of what they neglect: oil compliance and motor inductance (< 1 % on K1 and
    Tp2, a few % on Tp1). With full friction the piston creeps at v < v_eps while the step settles,
    so the regularised stiction adds a damper of at most F_s / v_eps: Tp2 lies between the formula
    and the formula + F_s / (v_eps k).
    """
    du = 0.05
    k1, t1, t2 = p2_from_params(P75)
    for p, sliding in ((sliding_params(P75), True), (P75, False)):
        _, s0, rec = _run(p, 5000.0, np.full(int(8 * t2 / p.ts_s), operating_point(p, 5000.0).duty + du))
        y = (rec["force_n"] - s0.force_n) / du
        kf, t1f, t2f = _fit_step(rec["t_s"], y, (k1, t1, t2))
        assert kf == pytest.approx(k1, rel=0.01)
        if sliding:
            assert t2f == pytest.approx(t2, rel=0.01)
            assert t1f == pytest.approx(t1, rel=0.05)
        else:
            assert t2 < t2f < t2 + p.seal_breakaway_n / (p.seal_reg_speed_m_s * p.stiffness_n_per_m)


@settings(derandomize=True, deadline=None, max_examples=25)
@given(k=st.floats(1e4, 1e5), preload=st.floats(0.0, 6000.0), offset=st.floats(-0.5, 0.8),
       amplitude=st.floats(0.0, 0.5), seed=st.integers(0, 1000))
def test_any_excitation_keeps_the_state_physical(k, preload, offset, amplitude, seed) -> None:
    """Force never pulls, the piston stays inside the stops, pressures stay below relief + override."""
    p = dataclasses.replace(P50, stiffness_n_per_m=k)
    fmax = k * (p.stroke_m - p.contact_position_m)
    u = prbs(n_bits=6, bit_period_s=0.1, n_periods=1, offset=offset, amplitude=amplitude, seed=seed,
             limits=None)[:200]
    _, _, rec = _run(p, min(preload, 0.9 * fmax), u)
    pen = p.relief_pressure_pa * p.piston_area_m2 / p.end_stop_stiffness_n_per_m
    q_max = p.pump_displacement_m3_per_rad * p.supply_voltage_v / p.back_emf_constant_v_s_per_rad
    p_ceiling = p.relief_pressure_pa + q_max / p.relief_coeff_m3_per_s_pa + p.valve_smoothing_pa
    assert np.all(np.isfinite(rec["force_n"]))
    assert np.all(rec["force_n"] >= 0.0)
    assert np.all(rec["position_m"] > -2 * pen) and np.all(rec["position_m"] < p.stroke_m + 2 * pen)
    assert np.all(rec["pressure_a_pa"] < p_ceiling) and np.all(rec["pressure_b_pa"] < p_ceiling)
    assert np.all(rec["pressure_a_pa"] > -p.atmospheric_pressure_pa)
    assert np.all(rec["pressure_b_pa"] > -p.atmospheric_pressure_pa)


# --- the shared physics (workbench.rig.hydraulics) against closed forms ----------------------------

def test_smooth_pos_is_zero_below_and_c1_at_its_corners() -> None:
    w = 5e4
    assert hyd.smooth_pos(-1.0, w) == 0.0 and hyd.smooth_pos(0.0, w) == 0.0
    h = 1e-3
    for x0 in (0.0, w):  # value and slope continuous at both corners
        lo, hi = hyd.smooth_pos(x0 - h, w), hyd.smooth_pos(x0 + h, w)
        assert hi - lo == pytest.approx(2.0 * h * (0.0 if x0 == 0.0 else 1.0), abs=1e-6)
    assert hyd.smooth_pos(w, w) == pytest.approx(w / 2)
    assert hyd.smooth_pos(3 * w, w) == pytest.approx(2.5 * w)


def test_orifice_is_turbulent_far_from_zero_and_laminar_near_it() -> None:
    ptr = 5e3
    for dp in (1e6, 5e6):
        assert hyd.orifice(dp, ptr) == pytest.approx(np.sqrt(dp), rel=1e-5)
        assert hyd.orifice(-dp, ptr) == -hyd.orifice(dp, ptr)
    assert hyd.orifice(1.0, ptr) == pytest.approx(1.0 / np.sqrt(ptr), rel=1e-7)
    assert hyd.orifice(0.0, ptr) == 0.0


def test_bulk_modulus_is_the_series_compliance_of_oil_and_air() -> None:
    """At p = 0 gauge (air at p_atm): 1/β_e = (1 - α)/β + α/(n p_atm); α = 0 gives β; stiffer with p."""
    p = RigParams()
    beta, alpha, n, patm = p.bulk_modulus_pa, p.air_fraction, p.polytropic_index, p.atmospheric_pressure_pa
    assert 1.0 / hyd.beta_eff(0.0, beta, alpha, n, patm) == pytest.approx((1 - alpha) / beta + alpha / (n * patm),
                                                                         rel=1e-12)
    assert hyd.beta_eff(3e6, beta, 0.0, n, patm) == beta
    pressures = np.linspace(-0.9e5, 20e6, 200)
    values = np.array([hyd.beta_eff(q, beta, alpha, n, patm) for q in pressures])
    assert np.all(np.diff(values) > 0) and values[-1] < beta
    # the numerical floor: below 1e-3 p_atm absolute the law is frozen at its floor value, finite
    floor = hyd.beta_eff(-patm * (1 - 1e-3), beta, alpha, n, patm)
    assert hyd.beta_eff(-2 * patm, beta, alpha, n, patm) == floor
    assert 0.0 < floor < 1e3


@nb.njit
def _air_ratios(p, npoly, patm):
    out = np.empty_like(p)
    for j in range(p.shape[0]):
        out[j] = hyd.air_ratio(p[j], npoly, patm)[1]
    return out


def test_air_ratio_is_the_polytropic_power_to_a_few_ulp() -> None:
    """The air law's ``(p_atm/p_a)^(1/n)``, computed as ``exp(ln(p_atm/p_a)/n)``, against the power
    itself from the pressure floor to 40 MPa: within 8 ulp, as ``hydraulics.air_ratio`` states."""
    p0 = RigParams()
    patm = p0.atmospheric_pressure_pa
    gauge = np.concatenate([np.linspace(-patm, 0.0, 100001), np.geomspace(1.0, 4e7, 200001)])
    for n in (p0.polytropic_index, 1.0, 1.2, 2.0):
        got = _air_ratios(gauge, n, patm)
        pa = np.maximum(gauge + patm, hyd.ABS_PRESSURE_FLOOR_FRACTION * patm)
        want = np.array([(patm / a) ** (1.0 / n) for a in pa.tolist()])
        assert np.all(np.abs(got - want) <= 8 * np.spacing(want)), n


def test_stribeck_friction_limits() -> None:
    fc, fs, vs, ve, sig = 50.0, 80.0, 5e-3, 1e-3, 1500.0
    assert hyd.stribeck_friction(0.0, fc, fs, vs, ve, sig) == 0.0
    for v in (0.1, 0.5):  # far beyond v_s and v_eps: Coulomb + viscous, odd
        assert hyd.stribeck_friction(v, fc, fs, vs, ve, sig) == pytest.approx(fc + sig * v, rel=1e-9)
        assert hyd.stribeck_friction(-v, fc, fs, vs, ve, sig) == -hyd.stribeck_friction(v, fc, fs, vs, ve, sig)
    # near v_eps the breakaway force shows: above the Coulomb level
    assert hyd.stribeck_friction(3e-3, fc, fs, vs, ve, sig) > fc + sig * 3e-3


def test_end_stops_and_contact_force() -> None:
    ls, kst, cst = 0.3, 5e7, 5e3
    assert hyd.end_stop_force(0.15, 1.0, ls, kst, cst) == 0.0
    assert hyd.end_stop_force(ls + 1e-4, 0.0, ls, kst, cst) == pytest.approx(-5e3)
    assert hyd.end_stop_force(-1e-4, 0.0, ls, kst, cst) == pytest.approx(5e3)
    xc, k, c = 0.02, 50e3, 100.0
    assert hyd.contact_force(xc, 1.0, xc, k, c) == 0.0  # touching: no force
    assert hyd.contact_force(xc + 0.1, 0.2, xc, k, c) == pytest.approx(5000.0 + 20.0)
    # a contact cannot pull: retracting faster than k d / c = 500 mm/s at 1 mm gives 0, not < 0
    assert hyd.contact_force(xc + 1e-3, -0.6, xc, k, c) == 0.0


@nb.njit
def _oscillator(x, u, P, dx):
    dx[0] = x[1]
    dx[1] = -P[0] * x[0] + u


def test_rk4_steps_is_fourth_order() -> None:
    """x'' = -ω² x + u from (1, 0): error at t = 1 against the closed form falls 16x per halved step."""
    omega2 = 4.0
    P = np.array([omega2])
    errors = []
    for n in (20, 40, 80):
        x = np.array([1.0, 0.0])
        scratch = [np.empty(2) for _ in range(5)]
        hyd.rk4_steps(_oscillator, x, 0.0, P, n, 1.0 / n, *scratch)
        errors.append(abs(x[0] - np.cos(np.sqrt(omega2))))
    assert errors[0] / errors[1] == pytest.approx(16.0, rel=0.05)
    assert errors[1] / errors[2] == pytest.approx(16.0, rel=0.05)
