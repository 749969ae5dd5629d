"""The seed paper's numbers, and the one place where its units are converted to SI.

The paper (Robust force control of a hybrid actuator using QFT) states forces in a unit that is
consistent with its Table 1 only if it is 10 N (daN); see ``rig/MODEL.md``, section "Units".
Its duty is a fraction. So:

* a force of ``f`` paper units is ``f * PAPER_FORCE_UNIT_N`` newtons;
* its plant gain K1 (paper force unit per unit duty) is ``K1 * PAPER_FORCE_UNIT_N`` N per duty;
* its controllers G(s), F(s) and PID gains map *paper force units* to duty; acting on newtons they
  are divided by ``PAPER_FORCE_UNIT_N`` (F, a force-to-force prefilter, is unit-free).

Every conversion in the workbench goes through the functions below or, for the plain floats of
:mod:`workbench.paper`, through :data:`PAPER_FORCE_UNIT_N` there (:meth:`PaperPid.gains_si`,
:data:`PAPER_LADDER_N`, :data:`PAPER_PRELOAD_N`); nowhere else multiplies or divides by 10.

The numbers themselves are in :mod:`workbench.paper` (a constants-only package with no
dependencies, which rig-side code may read too); every one of them is re-exported here, so
``from workbench.design.paper import PAPER_PIDS`` keeps working.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from workbench.paper import (
    PAPER_DESIGN_OMEGAS_RAD_S,
    PAPER_ENERGY_LOAD_KG,
    PAPER_ENERGY_SAVINGS_PERCENT,
    PAPER_ENERGY_STIFFNESS_N_PER_M,
    PAPER_F_DEN,
    PAPER_F_NUM,
    PAPER_FORCE_UNIT_N,
    PAPER_K1_RANGE,
    PAPER_LADDER_N,
    PAPER_LADDER_PAPER_UNITS,
    PAPER_LADDER_STEP_S,
    PAPER_OVERSHOOT_MAX,
    PAPER_PIDS,
    PAPER_PRBS_AMPLITUDE,
    PAPER_PRBS_N_BITS,
    PAPER_PRELOAD_N,
    PAPER_PRELOAD_PAPER_UNITS,
    PAPER_RELIEF_PRESSURE_PA,
    PAPER_ROBUST_STABILITY_M,
    PAPER_SAMPLE_TIME_S,
    PAPER_SENSITIVITY_MAX,
    PAPER_SETTLING_TIME_S,
    PAPER_STIFFNESSES_N_PER_M,
    PAPER_TL_DEN,
    PAPER_TL_NUM,
    PAPER_TP1_RANGE_S,
    PAPER_TP2_RANGE_S,
    PAPER_TU_DEN,
    PAPER_TU_NUM,
    PaperPid,
)

if TYPE_CHECKING:  # control is imported where a transfer function is built (it takes ~1 s to import)
    import control

__all__ = [
    # the constants of workbench.paper, re-exported
    "PAPER_DESIGN_OMEGAS_RAD_S", "PAPER_ENERGY_LOAD_KG", "PAPER_ENERGY_SAVINGS_PERCENT",
    "PAPER_ENERGY_STIFFNESS_N_PER_M", "PAPER_F_DEN", "PAPER_F_NUM", "PAPER_FORCE_UNIT_N", "PAPER_K1_RANGE",
    "PAPER_LADDER_N", "PAPER_LADDER_PAPER_UNITS", "PAPER_LADDER_STEP_S", "PAPER_OVERSHOOT_MAX", "PAPER_PIDS",
    "PAPER_PRBS_AMPLITUDE", "PAPER_PRBS_N_BITS", "PAPER_PRELOAD_N", "PAPER_PRELOAD_PAPER_UNITS", "PAPER_RELIEF_PRESSURE_PA",
    "PAPER_ROBUST_STABILITY_M", "PAPER_SAMPLE_TIME_S", "PAPER_SENSITIVITY_MAX", "PAPER_SETTLING_TIME_S",
    "PAPER_STIFFNESSES_N_PER_M", "PAPER_TL_DEN", "PAPER_TL_NUM", "PAPER_TP1_RANGE_S", "PAPER_TP2_RANGE_S",
    "PAPER_TU_DEN", "PAPER_TU_NUM", "PaperPid",
    # conversions and the paper's transfer functions, family and spec
    "force_paper_to_n", "force_n_to_paper", "plant_gain_paper_to_si", "plant_gain_si_to_paper",
    "controller_gain_paper_to_si", "controller_paper_to_si", "paper_tu", "paper_tl", "paper_g_paper_units",
    "paper_g", "paper_f", "paper_family", "paper_spec",
]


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


# --- The paper's transfer functions: Eq. (5) tracking models, Eq. (8) controller, Eq. (9) prefilter ---

def paper_tu() -> control.TransferFunction:
    """Upper tracking model Tu(s) of Eq. (5)."""
    import control

    return control.tf(list(PAPER_TU_NUM), list(PAPER_TU_DEN))


def paper_tl() -> control.TransferFunction:
    """Lower tracking model Tl(s) of Eq. (5)."""
    import control

    return control.tf(list(PAPER_TL_NUM), list(PAPER_TL_DEN))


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

    return control.tf(list(PAPER_F_NUM), list(PAPER_F_DEN))


# --- The paper's QFT problem in SI ------------------------------------------------------------

def paper_family(nominal: dict[str, float] | None = None):
    """The plant family of Eq. (2) in SI: k in N per duty (K1 converted here), t1, t2 in s.

    Default nominal: the lowest-gain, slowest corner (see :func:`workbench.design.family.p2_family`).
    """
    from workbench.design.family import p2_family

    k_si = (float(plant_gain_paper_to_si(PAPER_K1_RANGE[0])), float(plant_gain_paper_to_si(PAPER_K1_RANGE[1])))
    return p2_family(k_si, PAPER_TP1_RANGE_S, PAPER_TP2_RANGE_S, nominal=nominal, name="paper_eq2")


def paper_spec(ts_s: float = PAPER_SAMPLE_TIME_S):
    """The spec of section 4.2: Eq. (5) tracking models, Eq. (6) M = 1.4, Eq. (7) |S| <= 1.2,
    the design frequencies, and the time-domain intent (settling 1.5 s, overshoot <= 10 %)."""
    from workbench.design.spec import Spec, Tracking, Weight

    tu, tl = paper_tu(), paper_tl()
    tracking = Tracking(tu_num=tuple(tu.num[0][0]), tu_den=tuple(tu.den[0][0]),
                        tl_num=tuple(tl.num[0][0]), tl_den=tuple(tl.den[0][0]),
                        settling_time_s=PAPER_SETTLING_TIME_S, overshoot_max=PAPER_OVERSHOOT_MAX)
    return Spec(omegas_rad_s=PAPER_DESIGN_OMEGAS_RAD_S, robust_stability_m=PAPER_ROBUST_STABILITY_M,
                sensitivity=Weight(value=PAPER_SENSITIVITY_MAX), tracking=tracking, ts_s=ts_s)
