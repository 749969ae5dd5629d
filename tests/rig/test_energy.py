"""Energy accounting (workbench.rig.energy): the integrals on hand-computable cases and on the rigs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.rig.energy import (
    ACCOUNTING_DEFINITIONS,
    HYBRID_ACCOUNTINGS,
    VALVE_ACCOUNTINGS,
    electrical_energy_j,
    fixed_pump_energy_j,
    on_demand_energy_j,
    saving_percent,
)
from workbench.rig.params import RigParams
from workbench.rig.sim import SimulatedRig
from workbench.rig.valve import ValveParams, ValveRig

L_PER_MIN = 1e-3 / 60.0


# --- the integrals on hand-computable cases ------------------------------------------------------

@settings(derandomize=True, deadline=None, max_examples=30)
@given(v=st.floats(1.0, 48.0), i=st.floats(0.01, 60.0), n=st.integers(1, 5000), ts=st.sampled_from([0.01, 0.001]))
def test_constant_power_gives_v_i_t(v, i, n, ts):
    power = np.full(n + 1, v * i)
    power[0] = 1e6  # sample k = 0 is the state at the start, never counted
    for regen in (False, True):
        assert electrical_energy_j(power, ts, regeneration=regen) == pytest.approx(v * i * n * ts, rel=1e-12)


def test_braking_counts_only_with_regeneration():
    # 10 periods driving at 120 W, 10 braking at -40 W, Ts = 0.01 s
    power = np.concatenate([[0.0], np.full(10, 120.0), np.full(10, -40.0)])
    assert electrical_energy_j(power, 0.01, regeneration=False) == pytest.approx(12.0)
    assert electrical_energy_j(power, 0.01, regeneration=True) == pytest.approx(8.0)


def test_fixed_pump_interval():
    # 15 MPa x 2.5 L/min = 625 W hydraulic; / 0.85 over 40 s
    assert fixed_pump_energy_j(15e6, 2.5 * L_PER_MIN, 40.0, 0.85) == pytest.approx(625.0 * 40.0 / 0.85)
    assert on_demand_energy_j(15e6, 1e-3, 0.5) == pytest.approx(15e6 * 1e-3 / 0.5)


def test_fixed_pump_energy_equals_the_valve_rigs_sampled_power():
    """The valve rig reports p_s Q_p / eta_p each period; integrating it gives E_v of the formula."""
    p = dataclasses.replace(RigParams(), stiffness_n_per_m=10e3)
    valve = ValveParams()
    rig = ValveRig(p, valve, noise=False)
    samples = [rig.start(500.0)] + [rig.step(rig.equilibrium_duty) for _ in range(300)]
    e = electrical_energy_j(np.array([s.supply_power_w for s in samples]), p.ts_s, regeneration=False)
    expected = valve.supply_pressure_pa * valve.pump_flow_m3_s * 300 * p.ts_s / valve.pump_efficiency
    assert e == pytest.approx(expected, rel=1e-12)
    assert e == pytest.approx(fixed_pump_energy_j(valve.supply_pressure_pa, valve.pump_flow_m3_s, 3.0,
                                                  valve.pump_efficiency))


def test_on_demand_at_hold_is_the_null_leakage():
    """Holding at null the valve draws only its leakage, ~0.12 L/min, so E_v,d ~ p_s 0.12 L/min T / eta."""
    p = dataclasses.replace(RigParams(), stiffness_n_per_m=10e3)
    valve = ValveParams()
    rig = ValveRig(p, valve, noise=False)
    rig.start(2356.0)  # close to p_A = p_B = p_s/2: the spool sits at null
    assert abs(rig.equilibrium_duty) < 0.01
    for _ in range(200):
        rig.step(rig.equilibrium_duty)
    vol = rig.extra_channels()["supply_volume_m3"][-1]
    e = on_demand_energy_j(valve.supply_pressure_pa, vol, valve.pump_efficiency)
    assert e == pytest.approx(15e6 * 0.12 * L_PER_MIN * 2.0 / 0.85, rel=0.02)


def test_bad_inputs_to_the_integrals():
    with pytest.raises(ValueError):
        electrical_energy_j(np.array([0.0, np.nan]), 0.01, regeneration=False)
    with pytest.raises(ValueError):
        electrical_energy_j(np.zeros(3), 0.0, regeneration=False)
    with pytest.raises(ValueError):
        fixed_pump_energy_j(15e6, 1e-5, 1.0, 1.2)
    with pytest.raises(ValueError):
        saving_percent(0.0, 1.0)


def test_saving_is_eq1():
    assert saving_percent(1000.0, 392.9) == pytest.approx(60.71)
    assert saving_percent(100.0, 150.0) == pytest.approx(-50.0)


def test_every_accounting_is_defined():
    assert set(ACCOUNTING_DEFINITIONS) == set(HYBRID_ACCOUNTINGS) | set(VALVE_ACCOUNTINGS)


def test_hybrid_holding_energy_is_the_operating_point_power():
    """Held at its equilibrium duty the hybrid draws V_m i0 every period: E = P_op T (both accountings)."""
    rig = SimulatedRig(RigParams(), noise=False)
    s0 = rig.start(5000.0)
    samples = [s0] + [rig.step(rig.equilibrium_duty) for _ in range(100)]
    power = np.array([s.supply_power_w for s in samples])
    expected = rig.operating_point.supply_power_w * 100 * rig.ts_s
    for regen in (False, True):
        assert electrical_energy_j(power, rig.ts_s, regeneration=regen) == pytest.approx(expected, rel=1e-6)


def test_hybrid_braking_is_what_regeneration_returns():
    """Dropping the duty from u0 = 0.45 to 0.05 at 5 kN: the back-emf (~7.5 V) exceeds V_m = 1.2 V, the
    current reverses and the motor brakes into the supply (power < 0); no-regen exceeds regen-net by
    exactly the negative part of the sampled power."""
    rig = SimulatedRig(RigParams(), noise=False)
    samples = [rig.start(5000.0)] + [rig.step(0.05) for _ in range(30)]
    power = np.array([s.supply_power_w for s in samples])
    assert power[1:].min() < 0.0
    e_no = electrical_energy_j(power, rig.ts_s, regeneration=False)
    e_net = electrical_energy_j(power, rig.ts_s, regeneration=True)
    assert e_no - e_net == pytest.approx(-np.minimum(power[1:], 0.0).sum() * rig.ts_s, rel=1e-12)
    assert e_no > e_net
