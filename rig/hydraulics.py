"""The physics both rig models share, as numba kernels: one source for the hybrid and the valve rig.

The hybrid actuator (:mod:`workbench.rig.model`) and the valve-controlled rig
(:mod:`workbench.rig.valve`) push the same cylinder into the same spring through the same oil. Every
law they have in common lives here, once, and both right-hand sides call it; ``rig/MODEL.md``
(sections "Shared physics" and "Numerical guards") states the equations and the reasons.

Laws on scalars (SI units):

* :func:`smooth_pos` — ``pos(x)``, the C1 smooth positive part that opens every valve;
* :func:`orifice` — the orifice law with a laminar core, ``o(Δp) = Δp / (Δp² + p_tr²)^(1/4)``;
* :func:`beta_eff` — the effective bulk modulus of oil with entrained air;
* :func:`stribeck_friction` — the tanh-regularised Coulomb + Stribeck + viscous friction law
  (the cylinder seals, and the motor/pump friction torque of the hybrid), with :func:`tanh_ratio`,
  ``tanh(v/v_ε)`` without the library call where it is exactly ±1;
* :func:`end_stop_force` — the penalty end stops at 0 and ``L_s``;
* :func:`contact_force` — the environment spring and damper (= the load-cell force).

Blocks on the rig parameter vector (order :data:`KERNEL_FIELDS`, i.e. ``RigParams.field_names()``;
the valve rig's vector is this one followed by its own entries, so both read the cylinder, spring,
friction and oil from the same positions): :func:`chamber_volumes`, :func:`oil_bulk_modulus_pa`
(β_e with the rig's oil),
:func:`rig_contact_force` and :func:`piston_acceleration`.

Integration: :func:`rk4_steps` is the one classical fixed-step RK4 loop; it takes the right-hand
side ``f(x, u, P, dx)`` (a jitted function) as its first argument, so numba compiles one
specialisation per model and caches it on disk (``cache=True`` works for dispatcher arguments).

Every kernel is compiled with numba's ``error_model="numpy"``: a float division by zero gives the
IEEE inf or nan (which the loops report as a diverged run) instead of a Python ``ZeroDivisionError``
check before each of the right-hand side's twenty divisions. For non-zero divisors the doubles are
the same; the checks cost about a sixth of the run time.

Numerical guards, decided once for both models (``rig/MODEL.md``, "Numerical guards"):

* **Contact force clamped at zero.** ``F_env = max(k (x_p − x_c) + c_env v, 0)`` while in contact:
  a rod pressing on a spring cannot pull on it. When the piston retracts faster than the damped
  spring can follow, the spring separates from the rod and the force is zero, not negative. (The
  valve rig used to let the damper pull; with the energy tests' ≥ 500 N preload at 10 kN/m that
  needs a retraction faster than 5 m/s, so its numbers do not move.)
* **Absolute pressure floor of 1e-3 p_atm in the air law.** In exact arithmetic the air law keeps
  the absolute pressure positive by itself: as ``p_a → 0`` the entrained air makes
  ``β_e → n p_a → 0``, so a chamber being emptied approaches vacuum asymptotically. The floor only
  keeps the fractional power defined when an RK4 stage overshoots below vacuum; it must be as low as
  that allows, because below it ``β_e`` is frozen and the pressure can keep falling. At 1e-3 p_atm
  (101 Pa) the frozen ``β_e`` is ~3.5e2 Pa; the valve rig's former floor of 1 kPa froze it at
  ~1.2e4 Pa, 34 times stiffer, letting a cavitating chamber be pulled below vacuum that much faster.
  The model has no cavitation; a trajectory that reaches the floor is outside its validity.
* **Chamber volume floor** of 1e-3 of the smaller dead volume: only reached with the piston far
  beyond an end stop (a diverging simulation); it keeps the pressure derivative finite.
"""

from __future__ import annotations

import math

import numba as nb

from workbench.rig.params import RigParams

__all__ = [
    "ABS_PRESSURE_FLOOR_FRACTION", "KERNEL_FIELDS", "KERNEL_INDEX", "STRIBECK_CUTOFF", "TANH_SATURATION",
    "VOLUME_FLOOR_FRACTION", "air_ratio", "beta_eff", "beta_eff_at", "chamber_volumes", "contact_force",
    "end_stop_force", "oil_air_ratio", "oil_bulk_modulus_at", "oil_bulk_modulus_pa", "orifice",
    "piston_acceleration", "piston_acceleration_tanh", "rig_contact_force", "rk4_steps", "seal_tanh",
    "smooth_pos", "stribeck_friction", "stribeck_friction_tanh", "tanh_ratio",
]

#: Order of the rig parameter vector the kernels read (all fields of RigParams).
KERNEL_FIELDS: tuple[str, ...] = RigParams.field_names()
#: Field name -> position in the parameter vector.
KERNEL_INDEX: dict[str, int] = {name: i for i, name in enumerate(KERNEL_FIELDS)}

# Indices of the shared block (module globals are compile-time constants for numba).
_BETA = KERNEL_INDEX["bulk_modulus_pa"]
_ALPHA = KERNEL_INDEX["air_fraction"]
_NPOLY = KERNEL_INDEX["polytropic_index"]
_PATM = KERNEL_INDEX["atmospheric_pressure_pa"]
_VA0 = KERNEL_INDEX["dead_volume_a_m3"]
_VB0 = KERNEL_INDEX["dead_volume_b_m3"]
_A1 = KERNEL_INDEX["piston_area_m2"]
_A2 = KERNEL_INDEX["annulus_area_m2"]
_LS = KERNEL_INDEX["stroke_m"]
_M = KERNEL_INDEX["moving_mass_kg"]
_FC = KERNEL_INDEX["seal_coulomb_n"]
_FS = KERNEL_INDEX["seal_breakaway_n"]
_VST = KERNEL_INDEX["seal_stribeck_speed_m_s"]
_VE = KERNEL_INDEX["seal_reg_speed_m_s"]
_SIG = KERNEL_INDEX["seal_viscous_n_s_per_m"]
_KST = KERNEL_INDEX["end_stop_stiffness_n_per_m"]
_CST = KERNEL_INDEX["end_stop_damping_n_s_per_m"]
_K = KERNEL_INDEX["stiffness_n_per_m"]
_CENV = KERNEL_INDEX["env_damping_n_s_per_m"]
_XC = KERNEL_INDEX["contact_position_m"]

#: Floor of the absolute pressure in the air law, as a fraction of p_atm (see the module docstring).
ABS_PRESSURE_FLOOR_FRACTION = 1e-3
#: Floor of a chamber volume, as a fraction of the smaller dead volume.
VOLUME_FLOOR_FRACTION = 1e-3
#: ``|x|`` from which ``tanh(x)`` is exactly ±1.0 in double precision (see :func:`tanh_ratio`).
TANH_SATURATION = 22.0
#: ``|v| / v_s`` beyond which ``exp(−(v/v_s)²)`` is exactly 0.0 in double precision: √746, where
#: the square is past 745.2 (half the smallest subnormal, 4.9e-324 = exp(−744.4), rounds to 0).
STRIBECK_CUTOFF = math.sqrt(746.0)


# --- laws on scalars ----------------------------------------------------------------------------

@nb.njit(cache=True, inline="always", error_model="numpy")
def smooth_pos(x, w):
    """C1 smooth max(x, 0): exactly 0 for x <= 0, x²/(2w) on (0, w), x − w/2 beyond (w > 0)."""
    if x <= 0.0:
        return 0.0
    if x < w:
        return 0.5 * x * x / w
    return x - 0.5 * w


@nb.njit(cache=True, inline="always", error_model="numpy")
def orifice(dp, ptr):
    """Orifice law with a laminar core, ``dp / (dp² + ptr²)^(1/4)`` (√Pa; ×K gives the flow).

    Turbulent ``sign(dp) sqrt(|dp|)`` for ``|dp| >> ptr``, linear ``dp / sqrt(ptr)`` near 0.
    """
    return dp / math.sqrt(math.sqrt(dp * dp + ptr * ptr))


@nb.njit(cache=True, inline="always", error_model="numpy")
def beta_eff(p, beta, alpha, npoly, patm):
    """Effective bulk modulus (Pa) of oil with an entrained-air volume fraction ``alpha`` at ``p_atm``.

    ``β_e = β [(1−α) + α r] / [(1−α) + α r β/(n p_a)]``, ``r = (p_atm/p_a)^(1/n)``,
    ``p_a = max(p + p_atm, 1e-3 p_atm)`` (``p`` gauge, Pa; the floor is the numerical guard of the
    module docstring).
    """
    pa, r = air_ratio(p, npoly, patm)
    return beta_eff_at(pa, r, beta, alpha, npoly)


@nb.njit(cache=True, inline="always", error_model="numpy")
def air_ratio(p, npoly, patm):
    """``(p_a, r)`` of :func:`beta_eff`: the floored absolute pressure and ``(p_atm/p_a)^(1/n)``,
    the air's volume ratio.

    The power is computed as ``exp(ln(p_atm/p_a) / n)``: glibc's ``pow`` carries a double-double
    logarithm for its last half ulp and was 47 % of the rig kernel's time; ``log`` then ``exp``
    make the whole simulation about 6 % faster and stay within 8 ulp (1e-15 relative) of ``pow``
    over the model's pressure range, far below anything the model resolves.
    """
    pa = p + patm
    if pa < ABS_PRESSURE_FLOOR_FRACTION * patm:
        pa = ABS_PRESSURE_FLOOR_FRACTION * patm
    return pa, math.exp(math.log(patm / pa) / npoly)


@nb.njit(cache=True, inline="always", error_model="numpy")
def beta_eff_at(pa, r, beta, alpha, npoly):
    """:func:`beta_eff` from the :func:`air_ratio` ``(p_a, r)`` (a kernel computes its library
    calls first, while few values are live)."""
    return beta * ((1.0 - alpha) + alpha * r) / ((1.0 - alpha) + alpha * r * beta / (npoly * pa))


@nb.njit(cache=True, inline="always", error_model="numpy")
def tanh_ratio(v, v_reg):
    """``math.tanh(v / v_reg)`` (``v_reg > 0``), without the division and the library call where the
    value is exactly ±1.0: ``|v| >= 22 v_reg``.

    1 − tanh(x) < 2e-17 for x >= 19.6, below half the spacing of doubles under 1 (5.6e-17), so
    tanh is exactly 1.0 there (and glibc returns ±1 for |x| >= 22 without computing). Whether
    ``v / v_reg`` rounds to a little under or over 22 does not matter: both give 1.0. A test checks
    the two agree across the threshold. A motor spinning at more than 22 ω_ε (11 rad/s) needs no
    tanh at all.
    """
    lim = TANH_SATURATION * v_reg
    if v >= lim:
        return 1.0
    if v <= -lim:
        return -1.0
    return math.tanh(v / v_reg)


@nb.njit(cache=True, inline="always", error_model="numpy")
def stribeck_friction(v, f_coulomb, f_breakaway, v_stribeck, v_reg, viscous):
    """``[F_c + (F_s − F_c) exp(−(v/v_s)²)] tanh(v/v_ε) + σ v`` (force or torque, unit of the inputs)."""
    return stribeck_friction_tanh(v, tanh_ratio(v, v_reg), f_coulomb, f_breakaway, v_stribeck, viscous)


@nb.njit(cache=True, inline="always", error_model="numpy")
def stribeck_friction_tanh(v, tanh_v, f_coulomb, f_breakaway, v_stribeck, viscous):
    """:func:`stribeck_friction` with ``tanh(v/v_ε)`` given (a caller that needs it too computes it once).

    Beyond ``|v| > √746 v_s`` the Stribeck term ``exp(−(v/v_s)²)`` underflows to exactly 0.0 (the
    rounding of ``v/v_s`` cannot bring the square below 745.2, where it starts to), so the level is
    exactly ``F_c``: the division and the call are skipped (the same double; a test checks it).
    """
    if abs(v) > STRIBECK_CUTOFF * v_stribeck:
        level = f_coulomb
    else:
        vr = v / v_stribeck
        level = f_coulomb + (f_breakaway - f_coulomb) * math.exp(-vr * vr)
    return level * tanh_v + viscous * v


@nb.njit(cache=True, inline="always", error_model="numpy")
def end_stop_force(xp, v, stroke, k_stop, c_stop):
    """Penalty end stops (N): ``−k_st (x_p − L_s) − c_st v`` beyond L_s, ``−k_st x_p − c_st v`` below 0."""
    if xp > stroke:
        return -k_stop * (xp - stroke) - c_stop * v
    if xp < 0.0:
        return -k_stop * xp - c_stop * v
    return 0.0


@nb.njit(cache=True, inline="always", error_model="numpy")
def contact_force(xp, v, x_contact, k, c_env):
    """Environment (load-cell) force, N: ``max(k (x_p − x_c) + c_env v, 0)`` in contact, else 0."""
    d = xp - x_contact
    if d <= 0.0:
        return 0.0
    f = k * d + c_env * v
    return f if f > 0.0 else 0.0


# --- blocks on the rig parameter vector ---------------------------------------------------------

@nb.njit(cache=True, inline="always", error_model="numpy")
def chamber_volumes(xp, P):
    """``(V_A, V_B)`` in m³: ``V_A0 + A1 x_p`` and ``V_B0 + A2 (L_s − x_p)``, each floored."""
    va = P[_VA0] + P[_A1] * xp
    vb = P[_VB0] + P[_A2] * (P[_LS] - xp)
    vmin = VOLUME_FLOOR_FRACTION * min(P[_VA0], P[_VB0])
    if va < vmin:
        va = vmin
    if vb < vmin:
        vb = vmin
    return va, vb


@nb.njit(cache=True, inline="always", error_model="numpy")
def oil_bulk_modulus_pa(p, P):
    """``β_e(p)`` of the rig's oil at gauge pressure ``p`` (Pa): :func:`beta_eff` with the rig's values."""
    return beta_eff(p, P[_BETA], P[_ALPHA], P[_NPOLY], P[_PATM])


@nb.njit(cache=True, inline="always", error_model="numpy")
def oil_air_ratio(p, P):
    """:func:`air_ratio` with the rig's oil: ``(p_a, r)`` for :func:`oil_bulk_modulus_at`."""
    return air_ratio(p, P[_NPOLY], P[_PATM])


@nb.njit(cache=True, inline="always", error_model="numpy")
def oil_bulk_modulus_at(pa, r, P):
    """:func:`oil_bulk_modulus_pa` from :func:`oil_air_ratio` (the same double)."""
    return beta_eff_at(pa, r, P[_BETA], P[_ALPHA], P[_NPOLY])


@nb.njit(cache=True, inline="always", error_model="numpy")
def rig_contact_force(xp, v, P):
    """:func:`contact_force` with the rig's spring ``k``, damping ``c_env`` and contact ``x_c``."""
    return contact_force(xp, v, P[_XC], P[_K], P[_CENV])


@nb.njit(cache=True, inline="always", error_model="numpy")
def piston_acceleration(pa, pb, xp, v, P):
    """``dv/dt = (p_A A1 − p_B A2 − F_env − F_fr + F_stop) / m`` (m/s²) with the seal friction law."""
    return piston_acceleration_tanh(pa, pb, xp, v, seal_tanh(v, P), P)


@nb.njit(cache=True, inline="always", error_model="numpy")
def seal_tanh(v, P):
    """``tanh(v/v_ε)`` of the seal friction law (:func:`tanh_ratio` with the rig's ``v_ε``)."""
    return tanh_ratio(v, P[_VE])


@nb.njit(cache=True, inline="always", error_model="numpy")
def piston_acceleration_tanh(pa, pb, xp, v, tanh_v, P):
    """:func:`piston_acceleration` with :func:`seal_tanh` given (the same double)."""
    ffr = stribeck_friction_tanh(v, tanh_v, P[_FC], P[_FS], P[_VST], P[_SIG])
    fstop = end_stop_force(xp, v, P[_LS], P[_KST], P[_CST])
    return (pa * P[_A1] - pb * P[_A2] - rig_contact_force(xp, v, P) - ffr + fstop) / P[_M]


# --- the integrator -----------------------------------------------------------------------------

@nb.njit(cache=True, inline="always", error_model="numpy")
def rk4_steps(f, x, u, P, n_sub, dt, k1, k2, k3, k4, xt):
    """``n_sub`` classical RK4 steps of ``dt`` on ``x`` (in place) with the input ``u`` held.

    ``f(x, u, P, dx)`` writes dx/dt; ``k1..k4`` and ``xt`` are scratch arrays of ``x``'s length.
    """
    n = x.shape[0]
    for _ in range(n_sub):
        f(x, u, P, k1)
        for j in range(n):
            xt[j] = x[j] + 0.5 * dt * k1[j]
        f(xt, u, P, k2)
        for j in range(n):
            xt[j] = x[j] + 0.5 * dt * k2[j]
        f(xt, u, P, k3)
        for j in range(n):
            xt[j] = x[j] + dt * k3[j]
        f(xt, u, P, k4)
        for j in range(n):
            x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
