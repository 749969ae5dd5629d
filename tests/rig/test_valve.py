"""The valve-controlled rig (workbench.rig.valve): parameters, kernel, equilibrium, Rig contract, and
its agreement with the hybrid model where the two share the physics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.rig import hydraulics as hyd
from workbench.rig import model as kernel
from workbench.rig.base import Rig, RigError, RigParamError
from workbench.rig.params import RigParams
from workbench.rig.valve import (
    _N_STATE,
    _VALVE_RANGES,
    CylinderLoad,
    ValveParams,
    ValveRig,
    _param_vector,
    _rhs,
    valve_equilibrium,
)

L_PER_MIN = 1e-3 / 60.0
MPA = 1e6


def _params(**kw) -> RigParams:
    return dataclasses.replace(RigParams(), stiffness_n_per_m=10e3, **kw)


def _deriv(params: RigParams, valve: ValveParams, y: np.ndarray, u: float) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    assert y.shape == (_N_STATE,)
    dy = np.empty(_N_STATE)
    _rhs(y, u, _param_vector(params, valve), dy)
    return dy


# --- ValveParams ----------------------------------------------------------------------------------

def test_defaults_are_the_spec_values():
    v = ValveParams()
    assert v.supply_pressure_pa == pytest.approx(15 * MPA)
    assert v.pump_flow_m3_s == pytest.approx(2.5 * L_PER_MIN)
    assert v.spool_time_constant_s == pytest.approx(0.010)
    # K_v = 1.2 L/min at 3.5 MPa across one edge
    assert v.valve_coefficient_m3_s_sqrt_pa * math.sqrt(3.5 * MPA) == pytest.approx(1.2 * L_PER_MIN)


@pytest.mark.parametrize("field, value", [
    ("supply_pressure_pa", 0.0), ("supply_pressure_pa", 1e9), ("pump_efficiency", 1.5),
    ("pump_efficiency", 0.0), ("spool_time_constant_s", -0.01), ("pump_flow_m3_s", float("nan")),
    ("null_leakage_m3_s", -1e-6), ("valve_coefficient_m3_s_sqrt_pa", 1.0), ("tank_pressure_pa", True),
])
def test_out_of_range_names_field_and_value(field, value):
    with pytest.raises(RigParamError) as info:
        ValveParams(**{field: value})
    assert info.value.field == field
    assert field in str(info.value)


def test_relief_below_supply_is_rejected():
    with pytest.raises(RigParamError, match="relief_pressure_pa"):
        ValveParams(supply_pressure_pa=15 * MPA, relief_pressure_pa=10 * MPA)


def test_from_dict_rejects_unknown_key_by_name():
    with pytest.raises(RigParamError) as info:
        ValveParams.from_dict({"supply_presure_pa": 15e6})
    assert info.value.field == "supply_presure_pa"
    assert ValveParams.from_dict({"pump_efficiency": 0.9}).pump_efficiency == 0.9


def test_rig_rejects_non_rigparams():
    with pytest.raises(TypeError):
        ValveRig({"stroke_m": 0.3})


# --- kernel against hand-computed flows ------------------------------------------------------------

def test_null_leakage_matches_data_sheet():
    """Blocked ports, spool at null, both chambers at p_s/2: the supply draws the null leakage."""
    params = _params(piston_leakage_m3_per_s_pa=0.0)
    valve = ValveParams()
    ps = valve.supply_pressure_pa
    y = np.array([0.0, ps / 2, ps / 2, 0.1, 0.0, 0.0, 0.0, 0.0])
    dy = _deriv(params, valve, y, 0.0)
    assert dy[5] == pytest.approx(0.12 * L_PER_MIN, rel=1e-6)
    assert dy[1] == pytest.approx(0.0, abs=1e-3)  # chamber A balanced
    assert dy[2] == pytest.approx(0.0, abs=1e-3)
    assert dy[6] == pytest.approx((2.5 - 0.12) * L_PER_MIN, rel=1e-6)  # the rest over the relief


def test_full_opening_flow_against_14_mpa():
    """x_v = 1, p_A = 1 MPa (14 MPa across P->A), p_B = p_s (no flow P->B): Q = K_v (1 + x_lk) sqrt(14 MPa)."""
    valve = ValveParams()
    y = np.array([1.0, 1 * MPA, valve.supply_pressure_pa, 0.1, 0.0, 0.0, 0.0, 0.0])
    dy = _deriv(_params(), valve, y, 1.0)
    q_full = 1.2 * L_PER_MIN * math.sqrt(14.0 / 3.5)  # 2.4 L/min
    assert q_full / L_PER_MIN == pytest.approx(2.4)
    assert dy[5] == pytest.approx(q_full * (1.0 + valve.null_leak_opening), rel=1e-6)
    assert dy[0] == pytest.approx(0.0)


def test_spool_is_a_first_order_lag():
    """From rest, a spool command u0 + du settles as du (1 - exp(-t/tau_v)) (RK4 at Ts/50)."""
    rig = ValveRig(_params(), noise=False)
    rig.start(1000.0)
    u0 = rig.equilibrium_duty
    du = 0.3
    tau = rig.valve.spool_time_constant_s
    for _ in range(3):
        rig.step(u0 + du)
    xv = rig.extra_channels()["spool_position"]
    t = np.arange(4) * rig.ts_s
    assert xv == pytest.approx(u0 + du * (1.0 - np.exp(-t / tau)), abs=1e-8)


def test_spool_command_saturates():
    rig = ValveRig(_params(), noise=False)
    rig.start(1000.0)
    rig.step(5.0)
    assert rig.extra_channels()["spool_position"][-1] <= 1.0


# --- equilibrium ---------------------------------------------------------------------------------

@settings(derandomize=True, deadline=None, max_examples=15)
@given(force=st.floats(100.0, 2700.0), stiffness=st.sampled_from([10e3, 30e3]))
def test_equilibrium_carries_the_force(force, stiffness):
    params = dataclasses.replace(RigParams(), stiffness_n_per_m=stiffness)
    load = CylinderLoad.from_rig_params(params)
    valve = ValveParams()
    y = valve_equilibrium(load, valve, force)
    assert y[1] * load.area_a_m2 - y[2] * load.area_b_m2 == pytest.approx(force, rel=1e-9, abs=1e-6)
    assert y[3] == pytest.approx(load.contact_m + force / stiffness)
    dy = _deriv(params, valve, y, y[0])
    # at rest: no spool motion, no chamber flow, no acceleration
    assert abs(dy[0]) < 1e-9 and abs(dy[4]) < 1e-6
    assert abs(dy[1]) < 1.0 and abs(dy[2]) < 1.0  # Pa/s


def test_rig_holds_its_preload():
    rig = ValveRig(_params(), noise=False)
    s0 = rig.start(1200.0)
    assert s0.force_n == pytest.approx(1200.0)
    for _ in range(200):
        s = rig.step(rig.equilibrium_duty)
    assert s.force_n == pytest.approx(1200.0, abs=0.05)


def test_preload_beyond_stroke_names_the_limit():
    p = _params()
    limit = (p.stroke_m - p.contact_position_m) * p.stiffness_n_per_m
    rig = ValveRig(p, noise=False)
    with pytest.raises(RigParamError) as info:
        rig.start(limit + 10.0)
    assert info.value.field == "preload_n"
    assert f"{limit:.1f}" in str(info.value)


# --- volumes and the Rig contract ----------------------------------------------------------------

def test_supply_plus_relief_is_the_pump_flow():
    """While the valve draws less than Q_p, supply + relief volume = Q_p t exactly."""
    rig = ValveRig(_params(), noise=False)
    rig.start(800.0)
    u0 = rig.equilibrium_duty
    for k in range(150):
        rig.step(u0 + 0.5 * math.sin(0.1 * k))
    ex = rig.extra_channels()
    t = np.arange(151) * rig.ts_s
    assert ex["supply_volume_m3"] + ex["relief_volume_m3"] == pytest.approx(rig.valve.pump_flow_m3_s * t,
                                                                             rel=1e-9, abs=1e-15)
    # the per-period mean flows integrate back to the volumes
    assert np.cumsum(ex["supply_flow_m3_s"][1:]) * rig.ts_s == pytest.approx(ex["supply_volume_m3"][1:])
    assert np.all(ex["supply_flow_m3_s"] > 0.0)


def test_supply_deficit_is_measured_when_the_pump_is_too_small():
    """A 1 L/min pump cannot feed a fully open valve (~2 L/min at this load): the deficit is counted."""
    small = ValveParams(pump_flow_m3_s=1.0 * L_PER_MIN)
    for valve, expect_deficit in ((ValveParams(), False), (small, True)):
        rig = ValveRig(_params(), valve, noise=False)
        rig.start(800.0)
        for _ in range(50):
            rig.step(1.0)
        ex = rig.extra_channels()
        assert bool(ex["supply_deficit_m3"][-1] > 1e-7) is expect_deficit
        if expect_deficit:
            assert np.all(ex["relief_flow_m3_s"][-10:] == 0.0)


def test_extending_moves_the_piston_and_raises_the_force():
    rig = ValveRig(_params(), noise=False)
    s0 = rig.start(800.0)
    for _ in range(100):
        s = rig.step(0.5)
    assert s.position_m > s0.position_m + 0.005
    assert s.force_n > s0.force_n + 50.0


def test_rig_contract_and_determinism():
    p = _params()
    a, b, c = ValveRig(p, seed=7), ValveRig(p, seed=7), ValveRig(p, seed=8)
    assert isinstance(a, Rig)
    assert a.ts_s == p.ts_s and a.rig_id == b.rig_id and a.rig_id != c.rig_id
    # the duty clip changes what the rig does, so it changes the rig's identity
    assert ValveRig(dataclasses.replace(p, duty_max=0.5), seed=7).rig_id != a.rig_id
    runs = []
    for rig in (a, b, c):
        s0 = rig.start(1000.0)
        assert s0.k == 0 and s0.t_s == 0.0
        samples = [rig.step(rig.equilibrium_duty + 0.01) for _ in range(20)]
        assert [s.k for s in samples] == list(range(1, 21))
        assert samples[-1].t_s == pytest.approx(20 * p.ts_s)
        assert samples[-1].supply_power_w == pytest.approx(rig.valve.fixed_pump_power_w)
        assert samples[-1].speed_rad_s == pytest.approx(rig.valve.pump_speed_rad_s)
        runs.append([s.force_n for s in samples])
        rig.close()
        with pytest.raises(RigError):
            rig.step(0.0)
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_step_before_start_and_bad_duty_raise():
    rig = ValveRig(_params())
    with pytest.raises(RigError):
        rig.step(0.0)
    rig.start(500.0)
    with pytest.raises(RigError):
        rig.step(float("nan"))


@pytest.mark.parametrize("field", sorted(_VALVE_RANGES))
def test_every_field_rejects_both_ends_of_its_range(field):
    lo, hi, _unit = _VALVE_RANGES[field]
    below = lo - max(abs(lo), 1.0) * 0.5 if lo > 0 else -1.0
    for bad in (below, hi * 2.0 + 1.0):
        with pytest.raises(RigParamError) as info:
            ValveParams(**{field: bad})
        assert info.value.field == field and repr(bad) in str(info.value)


def test_force_beyond_the_supply_is_rejected():
    """At k = 75 kN/m the stroke allows 21 kN but p_s A1 is only 18.8 kN: the supply limit is named."""
    p = dataclasses.replace(RigParams(), stiffness_n_per_m=75e3)
    load = CylinderLoad.from_rig_params(p)
    assert load.max_force_n > 15e6 * load.area_a_m2
    with pytest.raises(RigParamError, match="supply can hold"):
        valve_equilibrium(load, ValveParams(), 20e3)


def test_rk4_agrees_with_an_adaptive_reference():
    """0.3 s of spool steps: the rig's RK4 at Ts/50 against solve_ivp (DOP853, rtol 1e-10)."""
    from scipy.integrate import solve_ivp

    p = _params()
    valve = ValveParams()
    rig = ValveRig(p, valve, noise=False)
    rig.start(1000.0)
    load = rig.load
    prm = _param_vector(p, valve)
    y = valve_equilibrium(load, valve, 1000.0).astype(float)
    duties = [0.3] * 10 + [-0.2] * 10 + [0.05] * 10
    got = [rig.step(u) for u in duties]

    def f(_t, state, u):
        dy = np.empty(_N_STATE)
        _rhs(state, u, prm, dy)
        return dy

    for u, sample in zip(duties, got, strict=True):
        sol = solve_ivp(f, (0.0, p.ts_s), y, args=(u,), method="DOP853", rtol=1e-10,
                        atol=[1e-12, 1e-3, 1e-3, 1e-13, 1e-11, 1e-16, 1e-16, 1e-16])
        y = sol.y[:, -1]
        assert sample.pressure_a_pa == pytest.approx(y[1], abs=2e3)  # 2 kPa of ~MPa
        assert sample.position_m == pytest.approx(y[3], abs=1e-7)
    assert rig.extra_channels()["supply_volume_m3"][-1] == pytest.approx(y[5], rel=1e-5)


# --- agreement with the hybrid: same cylinder, spring, friction, oil ------------------------------

def _hybrid_deriv(params: RigParams, pa: float, pb: float, xp: float, v: float) -> np.ndarray:
    x = np.array([0.0, 0.0, pa, pb, xp, v, 0.0])
    dx = np.empty(kernel.N_KSTATE)
    kernel.rhs(x, 0.0, kernel.pack_params(params), dx)
    return dx


def _hand_piston_force(p: RigParams, pa: float, pb: float, xp: float, v: float) -> float:
    """p_A A1 - p_B A2 - F_env - F_fr + F_stop written out from rig/MODEL.md ("Shared physics")."""
    d = xp - p.contact_position_m
    f_env = max(p.stiffness_n_per_m * d + p.env_damping_n_s_per_m * v, 0.0) if d > 0 else 0.0
    f_fr = ((p.seal_coulomb_n + (p.seal_breakaway_n - p.seal_coulomb_n) * math.exp(-(v / p.seal_stribeck_speed_m_s) ** 2))
            * math.tanh(v / p.seal_reg_speed_m_s) + p.seal_viscous_n_s_per_m * v)
    if xp > p.stroke_m:
        f_stop = -p.end_stop_stiffness_n_per_m * (xp - p.stroke_m) - p.end_stop_damping_n_s_per_m * v
    elif xp < 0.0:
        f_stop = -p.end_stop_stiffness_n_per_m * xp - p.end_stop_damping_n_s_per_m * v
    else:
        f_stop = 0.0
    return pa * p.piston_area_m2 - pb * p.annulus_area_m2 - f_env - f_fr + f_stop


@settings(derandomize=True, deadline=None, max_examples=60)
@given(pa=st.floats(-0.09e6, 14e6), pb=st.floats(-0.09e6, 14e6), xp=st.floats(-2e-3, 0.302),
       v=st.floats(-0.2, 0.2), stiffness=st.sampled_from([10e3, 50e3]), mass=st.sampled_from([10.0, 40.0]),
       coulomb=st.sampled_from([0.0, 50.0, 300.0]))
def test_same_state_same_force_and_acceleration(pa, pb, xp, v, stiffness, mass, coulomb):
    """For the same chamber pressures and piston state the two models see the same contact force and
    the same acceleration, bit for bit, and both equal the equation written out by hand."""
    p = dataclasses.replace(RigParams(), stiffness_n_per_m=stiffness, moving_mass_kg=mass, seal_coulomb_n=coulomb,
                            seal_breakaway_n=max(80.0, coulomb))
    dx = _hybrid_deriv(p, pa, pb, xp, v)
    prm = _param_vector(p, ValveParams())
    dy = np.empty(_N_STATE)
    _rhs(np.array([0.3, pa, pb, xp, v, 0.0, 0.0, 0.0]), 0.3, prm, dy)
    assert dy[3] == dx[4] == v
    assert dy[4] == dx[5]
    assert hyd.rig_contact_force(xp, v, prm) == kernel.env_force(xp, v, kernel.pack_params(p))
    assert dx[5] * mass == pytest.approx(_hand_piston_force(p, pa, pb, xp, v), rel=1e-9, abs=1e-6)


@settings(derandomize=True, deadline=None, max_examples=40)
@given(pa=st.floats(0.3e6, 7e6), dpb=st.floats(-0.29e6, 0.29e6), xp=st.floats(0.0, 0.3), v=st.floats(-0.1, 0.1))
def test_same_chamber_compliance_when_no_flow_enters(pa, dpb, xp, v):
    """Blocked hydraulics (hybrid: pump at rest, no leakage, every valve closed; valve: spool at null,
    no null leakage): the chamber pressures move only by the piston, dp/dt = ∓β_e(p) A v / V, identical."""
    p = dataclasses.replace(RigParams(), internal_leakage_m3_per_s_pa=0.0, external_leakage_m3_per_s_pa=0.0,
                            piston_leakage_m3_per_s_pa=0.0)
    pb = pa + dpb
    dx = _hybrid_deriv(p, pa, pb, xp, v)
    dy = np.empty(_N_STATE)
    _rhs(np.array([0.0, pa, pb, xp, v, 0.0, 0.0, 0.0]), 0.0, _param_vector(p, ValveParams(null_leakage_m3_s=0.0)), dy)
    assert dy[1] == dx[2] and dy[2] == dx[3]
    va = p.dead_volume_a_m3 + p.piston_area_m2 * xp
    beta_a = hyd.beta_eff(pa, p.bulk_modulus_pa, p.air_fraction, p.polytropic_index, p.atmospheric_pressure_pa)
    assert dy[1] == pytest.approx(-beta_a * p.piston_area_m2 * v / va, rel=1e-12, abs=1e-9)


def test_both_rigs_read_the_same_cylinder_from_the_same_params():
    """The valve vector starts with the hybrid's: every RigParams value sits where the hybrid reads it."""
    p = dataclasses.replace(RigParams(), stiffness_n_per_m=10e3, seal_viscous_n_s_per_m=900.0)
    prm = _param_vector(p, ValveParams())
    np.testing.assert_array_equal(prm[:len(kernel.KERNEL_FIELDS)], kernel.pack_params(p))
    assert ValveRig(p).load == CylinderLoad.from_rig_params(p)


def test_equilibrium_duty_and_restart_after_close():
    rig = ValveRig(_params())
    with pytest.raises(RigError):
        _ = rig.equilibrium_duty
    rig.start(800.0)
    rig.close()
    rig.close()
    with pytest.raises(RigError):
        rig.start(800.0)
