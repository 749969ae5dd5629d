"""Small-signal models of the rig: the quasi-static P2 of ``rig/MODEL.md`` and a numerical Jacobian.

:func:`p2_from_params` evaluates the closed-form formulas (quasi-static motor, stiff oil)::

    B_m  = Kt Ke / R + b
    G_eq = C_i + C_e + C_c + Dp^2 (1 + c_hm) / B_m        droop conductance of the source
    K1   = A1 Vs Dp Kt / (R B_m G_eq)                     N per unit duty
    Tp1  = J / B_m                                        motor and pump speed
    Tp2  = A1^2 / (k G_eq) + sigma / k                    spring compliance through 1/G_eq

:func:`linearize` differentiates the full nonlinear RHS (central differences) at the *sliding*
steady state: the Coulomb/Stribeck terms of the seal and of the motor are switched off, because at
v = 0 the regularised stiction would act as a damper of F_s/v_eps (``rig/MODEL.md``, "Small-signal model").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import control
import numpy as np

from workbench.rig import model
from workbench.rig.params import RigParams
from workbench.rig.sim import OperatingPoint, operating_point

__all__ = ["p2_from_params", "p2_tf_from_params", "LinearModel", "linearize", "sliding_params"]


def p2_from_params(params: RigParams) -> tuple[float, float, float]:
    """``(k_n_per_duty, t1_s, t2_s)`` of the quasi-static P2 model K / ((1 + T1 s)(1 + T2 s))."""
    p = params
    b_m = p.torque_constant_n_m_per_a * p.back_emf_constant_v_s_per_rad / p.armature_resistance_ohm \
        + p.motor_viscous_friction_n_m_s_per_rad
    dp = p.pump_displacement_m3_per_rad
    g_eq = (p.internal_leakage_m3_per_s_pa + p.external_leakage_m3_per_s_pa + p.piston_leakage_m3_per_s_pa
            + dp * dp * (1.0 + p.pump_friction_coeff) / b_m)
    k1 = p.piston_area_m2 * p.supply_voltage_v * dp * p.torque_constant_n_m_per_a / (
        p.armature_resistance_ohm * b_m * g_eq)
    t1 = p.rotor_inertia_kg_m2 / b_m
    t2 = p.piston_area_m2**2 / (p.stiffness_n_per_m * g_eq) + p.seal_viscous_n_s_per_m / p.stiffness_n_per_m
    return float(k1), float(t1), float(t2)


def p2_tf_from_params(params: RigParams) -> control.TransferFunction:
    """:func:`p2_from_params` as a ``control.TransferFunction`` (duty -> N)."""
    k1, t1, t2 = p2_from_params(params)
    return control.tf([k1], [t1 * t2, t1 + t2, 1.0])


def sliding_params(params: RigParams) -> RigParams:
    """``params`` with the Coulomb and Stribeck terms of seal and motor set to zero."""
    return dataclasses.replace(params, seal_coulomb_n=0.0, seal_breakaway_n=0.0, motor_coulomb_torque_n_m=0.0,
                               motor_breakaway_torque_n_m=0.0)


@dataclass(frozen=True)
class LinearModel:
    """dx = A dx + B du, dF = C dx about ``operating``; states as :data:`model.STATE_NAMES`."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    eigenvalues: np.ndarray
    operating: OperatingPoint
    state_names: tuple[str, ...] = model.STATE_NAMES

    def __post_init__(self) -> None:
        for name in ("a", "b", "c", "d", "eigenvalues"):
            getattr(self, name).setflags(write=False)

    @property
    def ss(self) -> control.StateSpace:
        """Duty -> contact force (N) as a ``control.StateSpace``."""
        return control.ss(np.array(self.a), np.array(self.b), np.array(self.c), np.array(self.d))

    def dc_gain(self) -> float:
        """Steady-state force per unit duty, -C A^-1 B (N)."""
        return float(-(self.c @ np.linalg.solve(self.a, self.b))[0, 0])


def _f(P: np.ndarray, x6: np.ndarray, u: float) -> np.ndarray:
    x = np.zeros(model.N_KSTATE)
    x[:model.N_STATES] = x6
    dx = np.empty(model.N_KSTATE)
    model.rhs(x, u, P, dx)
    return dx[:model.N_STATES]


def linearize(params: RigParams, preload_n: float, *, coulomb_off: bool = True) -> LinearModel:
    """Numerical Jacobian of the model at rest at ``preload_n`` N of contact force.

    Args:
        params: the rig parameters.
        preload_n: contact force of the operating point (N), see :func:`operating_point`.
        coulomb_off: linearise the sliding piston (:func:`sliding_params`); ``False`` keeps the
            regularised stiction, which at v = 0 acts as a stiff damper (a mode near -F_s/(m v_eps)).

    Returns:
        LinearModel with A (6x6), B (6x1), C (1x6, contact force), D = 0 and the eigenvalues.

    Raises:
        RigParamError: as :func:`operating_point`.
    """
    p = sliding_params(params) if coulomb_off else params
    op = operating_point(p, preload_n)
    P = model.pack_params(p)
    x0 = op.state
    u0 = op.duty
    # step per state: relative to a typical magnitude of that state
    typ = np.array([10.0, 100.0, 1e6, 1e6, 0.1, 0.01])
    h = 1e-6 * typ
    a = np.empty((model.N_STATES, model.N_STATES))
    for j in range(model.N_STATES):
        e = np.zeros(model.N_STATES)
        e[j] = h[j]
        a[:, j] = (_f(P, x0 + e, u0) - _f(P, x0 - e, u0)) / (2.0 * h[j])
    hu = 1e-6
    b = ((_f(P, x0, u0 + hu) - _f(P, x0, u0 - hu)) / (2.0 * hu)).reshape(-1, 1)
    c = np.zeros((1, model.N_STATES))
    c[0, 4] = p.stiffness_n_per_m
    c[0, 5] = p.env_damping_n_s_per_m
    d = np.zeros((1, 1))
    eig = np.linalg.eigvals(a)
    eig = eig[np.argsort(-eig.real)]
    return LinearModel(a=a, b=b, c=c, d=d, eigenvalues=eig, operating=op)
