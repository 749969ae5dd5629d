"""Energy accounting of the two rigs: the integrals and the named accountings (pure, no I/O).

The hybrid actuator (:class:`~workbench.rig.SimulatedRig`) and the valve-controlled system
(:class:`~workbench.rig.ValveRig`) are charged under explicitly named accountings
(``rig/ENERGY.md``; the model behind them is ``rig/MODEL.md``, "Valve-controlled rig"):

=====================  =====================================================================
``hybrid_no_regen``    E_h = ∫ max(V_m·i, 0) dt: the H-bridge supply, no regeneration
``hybrid_regen_net``   ∫ V_m·i dt: the same with the braking energy returned to the supply
``valve_fixed_pump``   E_v = p_s·Q_p·T / η_p: a fixed pump at constant pressure (the excess
                       flow passes the relief valve), as the seed paper describes its system
``valve_on_demand``    E_v,d = p_s·∫Q_supply dt / η_p: only the flow the valve draws
                       (a pressure-compensated pump, or an ideal accumulator)
=====================  =====================================================================

The saving of Eq. (1) of the paper is ``100 (E_conv − E_new) / E_conv`` (:func:`saving_percent`).

The hybrid's ``supply_power_w`` of sample k ≥ 1 is the mean V_m·i over the period that ends at
sample k (the simulation integrates it), so ``E = Σ_{k≥1} p_k·Ts`` is exact for the regen-net
value; the no-regeneration value rectifies each period's mean, which equals ∫max(V_m·i, 0) dt
whenever the current keeps its sign within a period (the drive's L/R = 0.75 ms is far below
Ts = 10 ms, so only a reversal inside a period differs). The valve's supply volume is integrated
inside its simulation (exact to the RK4 step), not from samples.

Example::

    e_h = electrical_energy_j(rec["supply_power_w"], rig.ts_s, regeneration=False)
    e_v = fixed_pump_energy_j(15e6, 2.5e-3 / 60, 40.0, 0.85)     # 29 412 J
    saving_percent(e_v, e_h)
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "ACCOUNTING_DEFINITIONS", "HYBRID_ACCOUNTINGS", "VALVE_ACCOUNTINGS", "electrical_energy_j",
    "fixed_pump_energy_j", "on_demand_energy_j", "saving_percent",
]

HYBRID_ACCOUNTINGS: tuple[str, ...] = ("hybrid_no_regen", "hybrid_regen_net")
VALVE_ACCOUNTINGS: tuple[str, ...] = ("valve_fixed_pump", "valve_on_demand")
ACCOUNTING_DEFINITIONS: dict[str, str] = {
    "hybrid_no_regen": "E_h = sum_k max(V_m i, 0)_k Ts (H-bridge supply, no regeneration)",
    "hybrid_regen_net": "E_h,net = sum_k (V_m i)_k Ts (braking energy returned to the supply)",
    "valve_fixed_pump": "E_v = p_s Q_p T / eta_p (fixed pump, excess over the relief valve)",
    "valve_on_demand": "E_v,d = p_s integral(Q_supply dt) / eta_p (pump delivers only what the valve draws)",
}


def electrical_energy_j(power_w: np.ndarray, ts_s: float, *, regeneration: bool) -> float:
    """Energy of a per-period supply power (W) over periods of ``ts_s``, J.

    ``power_w[k]`` for k ≥ 1 is the (mean) power of the period that ends at sample k
    (``power_w[0]`` is the state at the start and is not counted). Without ``regeneration`` negative power (braking)
    counts as zero: ``Σ_{k≥1} max(p_k, 0)·Ts``; with it, ``Σ_{k≥1} p_k·Ts``.

    Raises :class:`ValueError` for a power that is not a finite 1-D array or a bad ``ts_s``.
    """
    p = np.asarray(power_w, dtype=float)
    if p.ndim != 1 or not np.all(np.isfinite(p)):
        raise ValueError("power_w must be a finite 1-D array")
    if not (math.isfinite(ts_s) and ts_s > 0.0):
        raise ValueError(f"ts_s must be finite and > 0, got {ts_s!r}")
    p = p[1:]
    if not regeneration:
        p = np.maximum(p, 0.0)
    return float(np.sum(p) * ts_s)


def fixed_pump_energy_j(supply_pressure_pa: float, pump_flow_m3_s: float, duration_s: float,
                        efficiency: float) -> float:
    """E_v = p_s·Q_p·T / η_p, J (the whole pump flow at the supply pressure for the whole test)."""
    _check_efficiency(efficiency)
    return supply_pressure_pa * pump_flow_m3_s * duration_s / efficiency


def on_demand_energy_j(supply_pressure_pa: float, supply_volume_m3: float, efficiency: float) -> float:
    """E_v,d = p_s·∫Q_supply dt / η_p, J, from the volume the valve drew from the supply (m³)."""
    _check_efficiency(efficiency)
    return supply_pressure_pa * supply_volume_m3 / efficiency


def saving_percent(e_conv_j: float, e_new_j: float) -> float:
    """The paper's Eq. (1): 100 (E_conv − E_new) / E_conv. Raises :class:`ValueError` if E_conv <= 0."""
    if not e_conv_j > 0.0:
        raise ValueError(f"e_conv_j must be > 0, got {e_conv_j!r}")
    return 100.0 * (e_conv_j - e_new_j) / e_conv_j


def _check_efficiency(efficiency: float) -> None:
    if not 0.0 < efficiency <= 1.0:
        raise ValueError(f"efficiency must be in (0, 1], got {efficiency!r}")
