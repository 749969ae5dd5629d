"""The seed paper's numbers, and the one place where its units are converted to SI.

The paper (Robust force control of a hybrid actuator using QFT) states forces in a unit that is
consistent with its Table 1 only if it is 10 N (daN); see ``rig/MODEL.md``, section "Units".
Its duty is a fraction. So:

* a force of ``f`` paper units is ``f * PAPER_FORCE_UNIT_N`` newtons;
* its plant gain K1 (paper force unit per unit duty) is ``K1 * PAPER_FORCE_UNIT_N`` N per duty;
* its controllers G(s), F(s) and PID gains map *paper force units* to duty; acting on newtons they
  are divided by ``PAPER_FORCE_UNIT_N`` (F, a force-to-force prefilter, is unit-free).

Every conversion in the workbench goes through the functions below; nowhere else multiplies or
divides by 10.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # control is imported where a transfer function is built (it takes ~1 s to import)
    import control

#: Newtons per paper force unit (daN).
PAPER_FORCE_UNIT_N: float = 10.0


def force_paper_to_n(force_paper: float | np.ndarray) -> float | np.ndarray:
    """Paper force units (daN) to newtons."""
    return np.multiply(force_paper, PAPER_FORCE_UNIT_N)


def force_n_to_paper(force_n: float | np.ndarray) -> float | np.ndarray:
    """Newtons to paper force units (daN)."""
    return np.divide(force_n, PAPER_FORCE_UNIT_N)


def plant_gain_paper_to_si(k_paper_per_duty: float | np.ndarray) -> float | np.ndarray:
    """A plant gain in paper units per unit duty to N per unit duty."""
    return np.multiply(k_paper_per_duty, PAPER_FORCE_UNIT_N)


def plant_gain_si_to_paper(k_n_per_duty: float | np.ndarray) -> float | np.ndarray:
    """A plant gain in N per unit duty to paper units per unit duty (the paper's K1)."""
    return np.divide(k_n_per_duty, PAPER_FORCE_UNIT_N)


def controller_gain_paper_to_si(gain_duty_per_paper: float | np.ndarray) -> float | np.ndarray:
    """A controller gain in duty per paper force unit to duty per newton."""
    return np.divide(gain_duty_per_paper, PAPER_FORCE_UNIT_N)


def controller_paper_to_si(g_paper: control.TransferFunction) -> control.TransferFunction:
    """A controller TF from paper force error (daN) to duty, acting on newtons instead."""
    return g_paper * (1.0 / PAPER_FORCE_UNIT_N)


# --- Section 4: the identified family (paper units) -----------------------------------------

#: Interval box of Eq. (2), K1 in paper force units per unit duty, time constants in s.
PAPER_K1_RANGE: tuple[float, float] = (900.0, 1200.0)
PAPER_TP1_RANGE_S: tuple[float, float] = (0.1, 0.3)
PAPER_TP2_RANGE_S: tuple[float, float] = (3.5, 17.0)

#: Design frequencies of section 4.2.
PAPER_DESIGN_OMEGAS_RAD_S: tuple[float, ...] = (0.01, 0.05, 0.1, 0.5, 1.0, 5.0, 10.0, 50.0, 100.0)

#: Robust stability bound M of Eq. (6) and output sensitivity bound of Eq. (7).
PAPER_ROBUST_STABILITY_M: float = 1.4
PAPER_SENSITIVITY_MAX: float = 1.2

#: Time-domain intent of section 4.2.
PAPER_SETTLING_TIME_S: float = 1.5
PAPER_OVERSHOOT_MAX: float = 0.10


def paper_tu() -> control.TransferFunction:
    """Upper tracking model Tu(s) of Eq. (5)."""
    import control

    return control.tf([625.0], [1.0, 31.5, 187.5, 625.0])


def paper_tl() -> control.TransferFunction:
    """Lower tracking model Tl(s) of Eq. (5)."""
    import control

    return control.tf([1250.0], [1.0, 33.5, 250.5, 1000.0, 1250.0])


def paper_g_paper_units() -> control.TransferFunction:
    """The published controller G(s) of Eq. (8), paper force units (daN) to duty."""
    import control

    s = control.tf("s")
    return 0.1367 * (s**2 / 9.5481 + 2.376 * s / 3.09 + 1) * (s / 59 + 1) / (
        s * (s / 132.6 + 1) * (s / 42.38 + 1))


def paper_g() -> control.TransferFunction:
    """The published controller G(s) of Eq. (8) acting on newtons (duty per N)."""
    return controller_paper_to_si(paper_g_paper_units())


def paper_f() -> control.TransferFunction:
    """The published prefilter F(s) of Eq. (9) (force to force, unit-free)."""
    import control

    return control.tf([0.7663, 1.0], [0.04521, 0.3459, 1.301, 1.0])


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
        """(kp, ki, kd) in duty per N, duty per (N s), duty s per N."""
        return (float(controller_gain_paper_to_si(self.kp)), float(controller_gain_paper_to_si(self.ki)),
                float(controller_gain_paper_to_si(self.kd)))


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

#: Environment stiffnesses of the identification and validation experiments, N/m.
PAPER_STIFFNESSES_N_PER_M: tuple[float, ...] = (30e3, 50e3, 75e3)

#: Energy comparison (section 3): savings the paper reports, percent, for step, sine, saw.
PAPER_ENERGY_SAVINGS_PERCENT: dict[str, float] = {"step": 60.71, "sine": 55.72, "saw": 43.01}


# --- The paper's QFT problem in SI ------------------------------------------------------------

def paper_family(nominal: dict[str, float] | None = None):
    """The plant family of Eq. (2) in SI: k in N per duty (K1 converted here), t1, t2 in s.

    Default nominal: the lowest-gain, slowest corner (see :func:`workbench.design.family.p2_family`).
    """
    from workbench.design.family import p2_family

    k_si = (float(plant_gain_paper_to_si(PAPER_K1_RANGE[0])), float(plant_gain_paper_to_si(PAPER_K1_RANGE[1])))
    return p2_family(k_si, PAPER_TP1_RANGE_S, PAPER_TP2_RANGE_S, nominal=nominal, name="paper_eq2")


def paper_spec(ts_s: float = 0.01):
    """The spec of section 4.2: Eq. (5) tracking models, Eq. (6) M = 1.4, Eq. (7) |S| <= 1.2,
    the design frequencies, and the time-domain intent (settling 1.5 s, overshoot <= 10 %)."""
    from workbench.design.spec import Spec, Tracking, Weight

    tu, tl = paper_tu(), paper_tl()
    tracking = Tracking(tu_num=tuple(tu.num[0][0]), tu_den=tuple(tu.den[0][0]),
                        tl_num=tuple(tl.num[0][0]), tl_den=tuple(tl.den[0][0]),
                        settling_time_s=PAPER_SETTLING_TIME_S, overshoot_max=PAPER_OVERSHOOT_MAX)
    return Spec(omegas_rad_s=PAPER_DESIGN_OMEGAS_RAD_S, robust_stability_m=PAPER_ROBUST_STABILITY_M,
                sensitivity=Weight(value=PAPER_SENSITIVITY_MAX), tracking=tracking, ts_s=ts_s)
