"""The seed paper's numbers, as plain constants: one source that every package may read.

The seed paper (Robust force control of a hybrid actuator using QFT) fixes the experiment the
workbench reproduces: the plant family it identified, its QFT specification, its published
controllers and PID baselines, its identification and validation experiments and its energy
comparison. Those numbers live here, and only here.

Why a package of its own, with no dependencies: the libraries ``rig``, ``ident``, ``design`` and
``datasets`` never import each other (an import-linter contract in ``pyproject.toml``), yet both
sides need the paper's numbers (the valve-controlled rig its 150 bar relief valve, the design its
specification, the pipeline its stiffnesses and ladder). This module imports nothing but the
standard library ``dataclasses`` (another contract: nothing from the other ``workbench`` packages,
and no numpy), so any package, benchmark or test may read it at no import cost; a cached
``workbench run`` reads its defaults from here without loading numpy.

Units are the paper's where the paper's unit is part of the name (``_PAPER_UNITS``: its force unit,
which is consistent with its Table 1 only if it is 10 N, daN; see ``rig/MODEL.md``, section
"Units"), SI everywhere else. The conversions that act on arrays or transfer functions are in
:mod:`workbench.design.paper`, which also re-exports every name of this module.

What is here:

* units: :data:`PAPER_FORCE_UNIT_N`;
* section 4, the identified family of Eq. (2): :data:`PAPER_K1_RANGE`,
  :data:`PAPER_TP1_RANGE_S`, :data:`PAPER_TP2_RANGE_S`;
* section 4.2, the specification: :data:`PAPER_DESIGN_OMEGAS_RAD_S`,
  :data:`PAPER_ROBUST_STABILITY_M` (Eq. 6), :data:`PAPER_SENSITIVITY_MAX` (Eq. 7), the tracking
  models of Eq. (5) (:data:`PAPER_TU_NUM`, ...), :data:`PAPER_SETTLING_TIME_S`,
  :data:`PAPER_OVERSHOOT_MAX`; the published prefilter F(s) of Eq. (9) (:data:`PAPER_F_NUM`, ...);
* section 4.1, the identification experiments: :data:`PAPER_PRBS_N_BITS`,
  :data:`PAPER_PRBS_AMPLITUDE`, :data:`PAPER_SAMPLE_TIME_S`, :data:`PAPER_STIFFNESSES_N_PER_M`;
* section 5, the validation: :data:`PAPER_PIDS` (:class:`PaperPid`), the ladder
  (:data:`PAPER_LADDER_PAPER_UNITS`, :data:`PAPER_LADDER_STEP_S`), :data:`PAPER_PRELOAD_PAPER_UNITS`,
  and both in newtons (:data:`PAPER_LADDER_N`, :data:`PAPER_PRELOAD_N`);
* section 3 and Table 2, the energy comparison: :data:`PAPER_ENERGY_SAVINGS_PERCENT`,
  :data:`PAPER_ENERGY_STIFFNESS_N_PER_M`, :data:`PAPER_ENERGY_LOAD_KG`,
  :data:`PAPER_RELIEF_PRESSURE_PA` (the conventional system's relief valve).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "PAPER_FORCE_UNIT_N",
    "PAPER_K1_RANGE", "PAPER_TP1_RANGE_S", "PAPER_TP2_RANGE_S",
    "PAPER_DESIGN_OMEGAS_RAD_S", "PAPER_ROBUST_STABILITY_M", "PAPER_SENSITIVITY_MAX",
    "PAPER_SETTLING_TIME_S", "PAPER_OVERSHOOT_MAX",
    "PAPER_TU_NUM", "PAPER_TU_DEN", "PAPER_TL_NUM", "PAPER_TL_DEN", "PAPER_F_NUM", "PAPER_F_DEN",
    "PAPER_PRBS_N_BITS", "PAPER_PRBS_AMPLITUDE", "PAPER_SAMPLE_TIME_S", "PAPER_STIFFNESSES_N_PER_M",
    "PaperPid", "PAPER_PIDS",
    "PAPER_LADDER_PAPER_UNITS", "PAPER_LADDER_STEP_S", "PAPER_PRELOAD_PAPER_UNITS", "PAPER_LADDER_N",
    "PAPER_PRELOAD_N",
    "PAPER_ENERGY_SAVINGS_PERCENT", "PAPER_ENERGY_STIFFNESS_N_PER_M", "PAPER_ENERGY_LOAD_KG",
    "PAPER_RELIEF_PRESSURE_PA",
]

# --- Units ------------------------------------------------------------------------------------

#: Newtons per paper force unit (daN).
PAPER_FORCE_UNIT_N: float = 10.0

# --- Section 4: the identified family (paper units) -----------------------------------------

#: Interval box of Eq. (2), K1 in paper force units per unit duty, time constants in s.
PAPER_K1_RANGE: tuple[float, float] = (900.0, 1200.0)
PAPER_TP1_RANGE_S: tuple[float, float] = (0.1, 0.3)
PAPER_TP2_RANGE_S: tuple[float, float] = (3.5, 17.0)

# --- Section 4.2: the specification ---------------------------------------------------------

#: Design frequencies of section 4.2.
PAPER_DESIGN_OMEGAS_RAD_S: tuple[float, ...] = (0.01, 0.05, 0.1, 0.5, 1.0, 5.0, 10.0, 50.0, 100.0)

#: Robust stability bound M of Eq. (6) and output sensitivity bound of Eq. (7).
PAPER_ROBUST_STABILITY_M: float = 1.4
PAPER_SENSITIVITY_MAX: float = 1.2

#: Time-domain intent of section 4.2.
PAPER_SETTLING_TIME_S: float = 1.5
PAPER_OVERSHOOT_MAX: float = 0.10

#: Upper tracking model Tu(s) of Eq. (5): numerator and denominator, highest power of s first.
PAPER_TU_NUM: tuple[float, ...] = (625.0,)
PAPER_TU_DEN: tuple[float, ...] = (1.0, 31.5, 187.5, 625.0)
#: Lower tracking model Tl(s) of Eq. (5).
PAPER_TL_NUM: tuple[float, ...] = (1250.0,)
PAPER_TL_DEN: tuple[float, ...] = (1.0, 33.5, 250.5, 1000.0, 1250.0)

#: The published prefilter F(s) of Eq. (9) (force to force, unit-free).
PAPER_F_NUM: tuple[float, ...] = (0.7663, 1.0)
PAPER_F_DEN: tuple[float, ...] = (0.04521, 0.3459, 1.301, 1.0)

# --- Section 4.1: the identification experiments --------------------------------------------

#: PRBS register length m (one period is 2^m - 1 bits) and bit magnitude (±50 % duty).
PAPER_PRBS_N_BITS: int = 8
PAPER_PRBS_AMPLITUDE: float = 0.5
#: Sampling time of the identification (and of the controllers), s.
PAPER_SAMPLE_TIME_S: float = 0.01
#: Environment stiffnesses of the identification and validation experiments, N/m.
PAPER_STIFFNESSES_N_PER_M: tuple[float, ...] = (30e3, 50e3, 75e3)

# --- Section 5: PID baselines (continuous-time gains, duty per paper force unit) -----------


@dataclass(frozen=True)
class PaperPid:
    """A PID of the paper, gains in duty per paper force unit (per daN, per daN s, daN / s)."""

    name: str
    kp: float
    ki: float
    kd: float
    tuned_for: str

    def gains_si(self) -> tuple[float, float, float]:
        """(kp, ki, kd) in duty per N, duty per (N s), duty s per N (each divided by
        :data:`PAPER_FORCE_UNIT_N`, the same double as numpy's division)."""
        return (float(self.kp) / PAPER_FORCE_UNIT_N, float(self.ki) / PAPER_FORCE_UNIT_N,
                float(self.kd) / PAPER_FORCE_UNIT_N)


PAPER_PIDS: dict[str, PaperPid] = {
    "pid75": PaperPid("pid75", 0.06, 0.008, 0.0005, "75 kN/m (Fig. 16)"),
    "pid30": PaperPid("pid30", 0.078, 0.012, 0.0003, "30 kN/m (Fig. 17)"),
    # Section 3, Table 2 (energy comparison at 10 kN/m)
    "energy_hybrid": PaperPid("energy_hybrid", 0.405, 0.003, 0.0125, "hybrid actuator, 10 kN/m (Table 2)"),
    "energy_valve": PaperPid("energy_valve", 1.0, 0.003, 0.005, "valve-controlled system, 10 kN/m (Table 2)"),
}

#: The ladder of Figs. 21-23, paper force units, a step every 5 s.
PAPER_LADDER_PAPER_UNITS: tuple[float, ...] = (200.0, 400.0, 600.0, 800.0)
PAPER_LADDER_STEP_S: float = 5.0
#: The "500 N" reference of Fig. 18 (paper units, so 5 kN).
PAPER_PRELOAD_PAPER_UNITS: float = 500.0
#: The ladder and the preload in newtons (each value times :data:`PAPER_FORCE_UNIT_N`).
PAPER_LADDER_N: tuple[float, ...] = tuple(v * PAPER_FORCE_UNIT_N for v in PAPER_LADDER_PAPER_UNITS)
PAPER_PRELOAD_N: float = PAPER_PRELOAD_PAPER_UNITS * PAPER_FORCE_UNIT_N

# --- Section 3 and Table 2: the energy comparison -------------------------------------------

#: Savings the paper reports, percent, for step, sine, saw.
PAPER_ENERGY_SAVINGS_PERCENT: dict[str, float] = {"step": 60.71, "sine": 55.72, "saw": 43.01}
#: Environment stiffness (N/m) and load (kg) of the simulations of Table 2.
PAPER_ENERGY_STIFFNESS_N_PER_M: float = 10e3
PAPER_ENERGY_LOAD_KG: float = 10.0
#: Relief valve cracking pressure of the conventional (valve-controlled) system, Table 2: 150 bar.
PAPER_RELIEF_PRESSURE_PA: float = 150e5
