"""Discrete PID baselines (the paper's section 5 comparison), with anti-windup and bumpless start.

Continuous law (gains in SI: ``kp`` duty/N, ``ki`` duty/(N s), ``kd`` duty s/N):

    u = kp e + ki ∫e dt + kd d/dt(x) / (1 + Tf s),   e = r - y,  x = e or -y

Discretisation at Ts (documented choice):

* integral, backward Euler:          I[k] = I[k-1] + ki Ts e[k]
* derivative, backward difference with a first-order filter Tf (``derivative_filter_s``):

      D[k] = Tf / (Tf + Ts) D[k-1] + kd / (Tf + Ts) (x[k] - x[k-1])

  Its pole Tf / (Tf + Ts) lies in [0, 1) for every Tf >= 0, so it never rings (Tustin's pole
  (2Tf - Ts)/(2Tf + Ts) goes negative for Tf < Ts/2 and makes the D-term alternate sign).
  ``derivative_filter_s=None`` gives the unfiltered difference kd (x[k] - x[k-1]) / Ts.
* ``derivative_on="measurement"`` (default) differentiates -y, so a set-point step gives no
  derivative kick; ``"error"`` differentiates e.

Saturation and anti-windup: v = kp e + I + D (``duty_unsat``), u = clip(v, duty_limits).

* ``"back_calculation"`` (default): I[k] += (Ts / Tt)(u - v), with the tracking time
  Tt = sqrt(Ti Td) (Åström & Hägglund; Ti = kp/ki, Td = kd/kp) or Ti when kd = 0, or the
  ``tracking_time_s`` given; Ts/Tt is limited to 1.
* ``"clamp"``: conditional integration, the integrator is not advanced when v is saturated and
  e would drive it further into saturation.
* ``None``: no anti-windup (to show what windup does).

Bumpless start: ``reset(r, y, u0)`` puts the integrator at u0 (clipped to the limits), the
derivative state at 0 and the previous derivative input at the present one, so a zero error
gives u = u0 from the first step.
"""

from __future__ import annotations

import math
import numbers

import control
import numpy as np

from workbench.design.errors import SpecError


def _is_real(value: object) -> bool:
    """``value`` is a real number (``numbers.Real``: int, float, numpy scalars; not complex)."""
    return isinstance(value, numbers.Real)


class PidParamError(SpecError):
    """A PID parameter is outside its range; ``field``, ``value``, ``allowed`` say which."""


_DERIVATIVE_ON = ("measurement", "error")
_ANTI_WINDUP = ("back_calculation", "clamp", None)


class PidController:
    """Discrete PID implementing the :class:`workbench.rig.base.Controller` protocol (see module doc).

    Parameters
    ----------
    kp, ki, kd : float
        Gains in duty per N, duty per (N s), duty s per N (>= 0).
    ts_s : float
        Sample period, s.
    duty_limits : (float, float)
        Output saturation (lo < hi).
    derivative_filter_s : float or None
        Derivative filter time constant Tf, s (>= 0), or None for the raw difference.
    derivative_on : "measurement" or "error"
    anti_windup : "back_calculation", "clamp" or None
    tracking_time_s : float or None
        Back-calculation tracking time Tt, s; None chooses it from the gains.

    Raises
    ------
    PidParamError
        A parameter is outside its range.
    """

    def __init__(self, kp: float, ki: float, kd: float, *, ts_s: float, duty_limits: tuple[float, float] = (-1.0, 1.0),
                 derivative_filter_s: float | None = None, derivative_on: str = "measurement",
                 anti_windup: str | None = "back_calculation", tracking_time_s: float | None = None) -> None:
        for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
            if not (_is_real(value) and math.isfinite(value) and value >= 0):
                raise PidParamError(name, value, "a finite gain >= 0")
        if not (_is_real(ts_s) and math.isfinite(ts_s) and ts_s > 0):
            raise PidParamError("ts_s", ts_s, "a finite period > 0 s")
        lo, hi = duty_limits
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise PidParamError("duty_limits", duty_limits, "(lo, hi) finite with lo < hi")
        if derivative_filter_s is not None and not (math.isfinite(derivative_filter_s) and derivative_filter_s >= 0):
            raise PidParamError("derivative_filter_s", derivative_filter_s, "None or a finite time >= 0 s")
        if derivative_on not in _DERIVATIVE_ON:
            raise PidParamError("derivative_on", derivative_on, f"one of {_DERIVATIVE_ON}")
        if anti_windup not in _ANTI_WINDUP:
            raise PidParamError("anti_windup", anti_windup, f"one of {_ANTI_WINDUP}")
        if tracking_time_s is not None and not (math.isfinite(tracking_time_s) and tracking_time_s > 0):
            raise PidParamError("tracking_time_s", tracking_time_s, "None or a finite time > 0 s")
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self._ts_s = float(ts_s)
        self.duty_limits = (float(lo), float(hi))
        self.derivative_filter_s = derivative_filter_s
        self.derivative_on = derivative_on
        self.anti_windup = anti_windup
        if tracking_time_s is None and self.ki > 0:
            ti = self.kp / self.ki if self.kp > 0 else self._ts_s
            tracking_time_s = math.sqrt(ti * self.kd / self.kp) if self.kd > 0 and self.kp > 0 else ti
        self.tracking_time_s = tracking_time_s
        self._aw_gain = min(1.0, self._ts_s / tracking_time_s) if tracking_time_s else 0.0
        tf = derivative_filter_s
        if tf is None:
            self._d_pole, self._d_gain = 0.0, self.kd / self._ts_s
        else:
            self._d_pole, self._d_gain = tf / (tf + self._ts_s), self.kd / (tf + self._ts_s)
        self.integral = 0.0
        self.derivative = 0.0
        self.duty_unsat = 0.0
        self._x_prev: float | None = None

    @classmethod
    def from_paper(cls, name: str, ts_s: float, **opts) -> PidController:
        """A PID of the paper by name (``pid75``, ``pid30``, ...), gains converted to SI.

        ``opts`` are the keyword arguments of the constructor (unknown ones raise ``TypeError``).
        """
        from workbench.paper import PAPER_PIDS

        if name not in PAPER_PIDS:
            raise PidParamError("name", name, f"one of {sorted(PAPER_PIDS)}")
        kp, ki, kd = PAPER_PIDS[name].gains_si()
        return cls(kp, ki, kd, ts_s=ts_s, **opts)

    @property
    def ts_s(self) -> float:
        return self._ts_s

    def reset(self, r_n: float, y_n: float, u0: float) -> None:
        """Bumpless start at duty ``u0``: integrator = u0, derivative at rest."""
        lo, hi = self.duty_limits
        self.integral = min(max(float(u0), lo), hi)
        self.derivative = 0.0
        self.duty_unsat = self.integral
        self._x_prev = self._d_input(r_n, y_n)

    def step(self, r_n: float, y_n: float) -> float:
        """One period: set-point and measured force in N; returns the saturated duty."""
        e = r_n - y_n
        x = self._d_input(r_n, y_n)
        if self._x_prev is None:
            self._x_prev = x
        self.derivative = self._d_pole * self.derivative + self._d_gain * (x - self._x_prev)
        self._x_prev = x
        i_prev = self.integral
        self.integral = i_prev + self.ki * self._ts_s * e
        v = self.kp * e + self.integral + self.derivative
        lo, hi = self.duty_limits
        u = min(max(v, lo), hi)
        if self.ki > 0 and u != v:
            if self.anti_windup == "back_calculation":
                self.integral += self._aw_gain * (u - v)
            elif self.anti_windup == "clamp" and (v > hi and e > 0 or v < lo and e < 0):
                self.integral = i_prev
        if self.anti_windup is not None:
            self.integral = min(max(self.integral, lo), hi)
        self.duty_unsat = v
        return u

    def to_state_space(self) -> dict[str, np.ndarray | float]:
        """The realisation of :meth:`step` as plain arrays, for the rig's compiled closed loop
        (the fields of ``workbench.rig.closed_loop.ControllerStateSpace``).

        No prefilter; states x = [I_{k-1}, D_{k-1}, x_{k-1}] (integral, derivative, previous
        derivative input), inputs (r, y, e = r - y), derivative input x_k = -y or e:

            v = kp e + (I + ki Ts e) + (pole D + gain (x_k - x_{k-1}))
            I <- I + ki Ts e + g_aw (u - v)      (back-calculation; held when clamping)
            D <- pole D + gain (x_k - x_{k-1}),   x_{k-1} <- x_k

        with the integrator limited to the duty limits whenever anti-windup is on.
        """
        on_error = self.derivative_on == "error"
        x_w = np.array([0.0, 0.0, 1.0]) if on_error else np.array([0.0, -1.0, 0.0])  # x_k in terms of w
        kits = self.ki * self._ts_s
        pole, gain = self._d_pole, self._d_gain
        lo, hi = self.duty_limits
        integrating = self.ki > 0
        b_aw = self._aw_gain if integrating and self.anti_windup == "back_calculation" else 0.0
        limited = self.anti_windup is not None
        c = np.zeros((3, 3))
        c[0] = (1.0, pole, -gain)
        return {"ts_s": self._ts_s, "duty_min": lo, "duty_max": hi,
                "f_a": np.zeros((0, 0)), "f_b": np.zeros(0), "f_c": np.zeros((2, 0)), "f_d": 1.0,
                "f_e": np.zeros(0), "f_x0": np.zeros(0),
                "a": np.array([[1.0, 0.0, 0.0], [0.0, pole, -gain], [0.0, 0.0, 0.0]]),
                "b": np.array([[0.0, 0.0, kits], gain * x_w, x_w]),
                "c": c, "d": np.array([0.0, 0.0, self.kp + kits]) + gain * x_w,
                "b_v": np.zeros(3), "b_u": np.zeros(3), "b_aw": np.array([b_aw, 0.0, 0.0]),
                "x0": np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [1.0 if on_error else 0.0, -1.0, 0.0]]),
                "hold": np.array([integrating and self.anti_windup == "clamp", False, False]),
                "x_min": np.array([lo if limited else -np.inf, -np.inf, -np.inf]),
                "x_max": np.array([hi if limited else np.inf, np.inf, np.inf])}

    def to_tf(self) -> control.TransferFunction:
        """The continuous law kp + ki/s + kd s/(Tf s + 1), duty per N (filter as configured)."""
        tf = self.derivative_filter_s or 0.0
        s = control.tf("s")
        return self.kp + self.ki / s + self.kd * s / (tf * s + 1)

    def _d_input(self, r_n: float, y_n: float) -> float:
        return (r_n - y_n) if self.derivative_on == "error" else -y_n
