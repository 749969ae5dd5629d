"""Controller structures of the automatic loop shaping and their shape parameters.

A structure fixes the counts of the controller's factors,
``G(s) = k prod(s/z + 1) prod(s^2/wz^2 + 2 zz s/wz + 1) /
(s^n_int prod(s/p + 1) prod(s^2/wp^2 + 2 zp s/wp + 1))``; the *shape* is the vector of its
zeros and poles (log10 rad/s) and damping ratios, in that order (see :func:`decode`). The gain
``k`` is not part of the shape: :mod:`workbench.design.loopshape_objective` solves for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from workbench.design.errors import SpecError


@dataclass(frozen=True)
class ControllerStructure:
    """Counts of the controller's factors (see the module docstring)."""

    name: str
    n_integrators: int = 1
    n_real_zeros: int = 0
    n_complex_zeros: int = 0
    n_real_poles: int = 0
    n_complex_poles: int = 0


CONTROLLER_STRUCTURES: dict[str, ControllerStructure] = {
    "pi": ControllerStructure("pi", 1, 1, 0, 0, 0),
    "pi_lead": ControllerStructure("pi_lead", 1, 2, 0, 1, 0),
    "pid_lead": ControllerStructure("pid_lead", 1, 2, 0, 2, 0),
    # the seed paper's Eq. (8): integrator, complex zero pair, real zero, two real poles
    "paper": ControllerStructure("paper", 1, 1, 1, 2, 0),
}


def controller_structure(structure: str | ControllerStructure) -> ControllerStructure:
    """The structure of that name (or the structure itself); :class:`SpecError` lists the names."""
    if isinstance(structure, ControllerStructure):
        return structure
    if structure not in CONTROLLER_STRUCTURES:
        raise SpecError("structure", structure, f"one of {', '.join(CONTROLLER_STRUCTURES)}")
    return CONTROLLER_STRUCTURES[structure]


@dataclass(frozen=True)
class ShapeParams:
    """Zeros and poles in rad/s, damping ratios unit-free."""

    real_zeros: tuple[float, ...] = ()
    complex_zeros: tuple[tuple[float, float], ...] = ()  # (wn_rad_s, zeta)
    real_poles: tuple[float, ...] = ()
    complex_poles: tuple[tuple[float, float], ...] = ()


def decode(structure: ControllerStructure, x: np.ndarray) -> ShapeParams:
    """Shape vector -> zeros and poles (log10 frequencies, then damping ratios)."""
    x = np.asarray(x, dtype=float)
    i = 0
    rz = tuple(float(10 ** v) for v in x[i:i + structure.n_real_zeros])
    i += structure.n_real_zeros
    cz = tuple((float(10 ** x[i + 2 * j]), float(x[i + 2 * j + 1])) for j in range(structure.n_complex_zeros))
    i += 2 * structure.n_complex_zeros
    rp = tuple(float(10 ** v) for v in x[i:i + structure.n_real_poles])
    i += structure.n_real_poles
    cp = tuple((float(10 ** x[i + 2 * j]), float(x[i + 2 * j + 1])) for j in range(structure.n_complex_poles))
    return ShapeParams(rz, cz, rp, cp)


def encode(structure: ControllerStructure, sp: ShapeParams) -> np.ndarray:
    """The shape vector of ``sp`` (the inverse of :func:`decode`); its counts must be the structure's."""
    counts = (len(sp.real_zeros), len(sp.complex_zeros), len(sp.real_poles), len(sp.complex_poles))
    want = (structure.n_real_zeros, structure.n_complex_zeros, structure.n_real_poles, structure.n_complex_poles)
    if counts != want:
        raise SpecError("shape", counts, f"the counts of structure {structure.name!r} {want} "
                        "(real zeros, complex zeros, real poles, complex poles)")
    if any(not (w > 0 and math.isfinite(w)) for w in (*sp.real_zeros, *sp.real_poles,
                                                      *(w for w, _ in sp.complex_zeros),
                                                      *(w for w, _ in sp.complex_poles))):
        raise SpecError("shape", sp, "zeros and poles at finite frequencies > 0 rad/s")
    x: list[float] = [math.log10(w) for w in sp.real_zeros]
    for wn, zeta in sp.complex_zeros:
        x += [math.log10(wn), float(zeta)]
    x += [math.log10(w) for w in sp.real_poles]
    for wn, zeta in sp.complex_poles:
        x += [math.log10(wn), float(zeta)]
    return np.array(x, dtype=float)


def shape_polys(structure: ControllerStructure, sp: ShapeParams) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator (k = 1) with unit-DC-gain factors."""
    num = np.array([1.0])
    den = np.array([1.0])
    for z in sp.real_zeros:
        num = np.convolve(num, [1.0 / z, 1.0])
    for wn, zeta in sp.complex_zeros:
        num = np.convolve(num, [1.0 / wn**2, 2 * zeta / wn, 1.0])
    for p in sp.real_poles:
        den = np.convolve(den, [1.0 / p, 1.0])
    for wn, zeta in sp.complex_poles:
        den = np.convolve(den, [1.0 / wn**2, 2 * zeta / wn, 1.0])
    den = np.convolve(den, np.r_[1.0, np.zeros(structure.n_integrators)])
    return num, den


def batch_shape_polys(structure: ControllerStructure, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`shape_polys` of every row of X (B, d): numerators (B, m) and denominators (B, n).

    Row by row on purpose: the coefficients are then bit-identical to the single-shape path
    (a vectorised power or convolution rounds differently in the last bit), so a batch of one
    and a row of a large batch give the same objective."""
    rows = [shape_polys(structure, decode(structure, x)) for x in np.atleast_2d(X)]
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


def controller_tf(structure: str | ControllerStructure, gain: float, sp: ShapeParams) -> control.TransferFunction:
    """The controller as a transfer function (duty per N)."""
    st = controller_structure(structure)
    num, den = shape_polys(st, sp)
    return control.tf(list(gain * num), list(den))


def shape_box(structure: ControllerStructure, omega_lo_rad_s: float,
              omega_hi_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The search box of the shape vector for design frequencies in [lo, hi]: zero and pole
    frequencies from half a decade below lo to 1.5 decades above hi (poles half a decade more),
    zero damping in [0.2, 2], pole damping in [0.3, 1]."""
    lo_f, hi_f = math.log10(omega_lo_rad_s) - 0.5, math.log10(omega_hi_rad_s) + 1.5
    lows: list[float] = []
    highs: list[float] = []
    for _ in range(structure.n_real_zeros):
        lows.append(lo_f)
        highs.append(hi_f)
    for _ in range(structure.n_complex_zeros):
        lows += [lo_f, 0.2]
        highs += [hi_f, 2.0]
    for _ in range(structure.n_real_poles):
        lows.append(lo_f)
        highs.append(hi_f + 0.5)
    for _ in range(structure.n_complex_poles):
        lows += [lo_f, 0.3]
        highs += [hi_f + 0.5, 1.0]
    return np.array(lows), np.array(highs)
