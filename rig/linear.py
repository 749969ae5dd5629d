"""A linear reference rig: the P2 process model of the paper, discretised exactly.

The plant from duty u (fraction) to contact force F (N) is

    F(s) / U(s) = K / ((1 + T1 s)(1 + T2 s))

realised as two first-order lags in series, x = [z, F_dev]:

    T1 dz/dt = K u - z ,    T2 dF/dt = z - F

and discretised with a zero-order hold on u (the duty is held over each period ``ts_s``):

    x[k+1] = Ad x[k] + Bd u[k] ,   [[Ad, Bd], [0, 1]] = expm([[A, B], [0, 0]] ts_s)

which is exact for piecewise-constant input (no approximation beyond float rounding). The steady
state of the model is F = K u, so ``start(preload_n)`` puts both states at rest at ``preload_n``
with the *equilibrium duty* u0 = preload_n / K (exposed as :attr:`LinearRig.equilibrium_duty`).

The load cell adds seeded Gaussian noise (``noise_n`` rms) and quantises to ``quantum_n``:
``y[k] = q round((F[k] + n[k]) / q)``, like the hybrid's load cell (``rig/MODEL.md``, "Load cell"). The duty is saturated to
[-1, 1] (the recorded ``duty`` is the applied, saturated value). An optional pure transport delay
of ``delay_samples`` periods sits in front of the plant.

Not modelled (the channels are present so the rig satisfies the :class:`~workbench.rig.base.Rig`
contract, with documented placeholder values): ``pressure_a_pa``, ``pressure_b_pa``,
``current_a``, ``speed_rad_s`` and ``supply_power_w`` are 0; ``position_m`` is the spring
deflection F / ``stiffness_n_per_m`` when a stiffness is given (contact offset 0), else 0.

It is the fast reference plant for controller and identification tests: its model is known
exactly, so an identification should recover (K, T1, T2) and a closed loop can be checked against
``control`` analytically.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import numbers
from collections import deque

import numpy as np
from scipy.linalg import expm

from workbench.rig.base import Recording, RigError, RigParamError, Sample

logger = logging.getLogger(__name__)

DUTY_MIN: float = -1.0
DUTY_MAX: float = 1.0


def _is_real(value: object) -> bool:
    # numbers.Real admits numpy scalars too; a plain bool result keeps type checkers from narrowing
    # the float-annotated parameters to an impossible intersection type
    return isinstance(value, numbers.Real)


def _is_integral(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def zoh_p2(k_n_per_duty: float, t1_s: float, t2_s: float, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of K / ((1 + T1 s)(1 + T2 s)) as two lags in series.

    Returns ``(ad, bd)`` with shapes (2, 2) and (2,), state x = [z, F] where z is the output of the
    first lag (N) and F the force (N).
    """
    a = np.array([[-1.0 / t1_s, 0.0], [1.0 / t2_s, -1.0 / t2_s]])
    b = np.array([k_n_per_duty / t1_s, 0.0])
    m = np.zeros((3, 3))
    m[:2, :2] = a
    m[:2, 2] = b
    em = expm(m * ts_s)
    return em[:2, :2].copy(), em[:2, 2].copy()


class LinearRig:
    """P2 plant K/((1+T1 s)(1+T2 s)) in N per unit duty, ZOH-exact, with a noisy quantised load cell.

    Parameters
    ----------
    k_n_per_duty : float
        Static gain K, N per unit duty (> 0).
    t1_s, t2_s : float
        Time constants, s (> 0).
    ts_s : float
        Sample period, s (> 0).
    noise_n : float
        Load-cell noise, N rms (>= 0).
    quantum_n : float
        Load-cell quantum, N (>= 0; 0 disables quantisation).
    seed : int
        Seed of the noise generator. As in :class:`~workbench.rig.sim.SimulatedRig`, ``start`` does
        not re-seed: two rigs built with the same seed give the same samples, repeated
        experiments on one rig see fresh noise.
    delay_samples : int
        Pure input delay in periods (>= 0).
    stiffness_n_per_m : float or None
        If given, ``position_m`` reports the spring deflection F / k.

    Raises
    ------
    RigParamError
        A parameter is outside its range.
    """

    def __init__(self, k_n_per_duty: float, t1_s: float, t2_s: float, *, ts_s: float = 0.01,
                 noise_n: float = 2.0, quantum_n: float = 0.5, seed: int = 0, delay_samples: int = 0,
                 stiffness_n_per_m: float | None = None) -> None:
        for name, value in (("k_n_per_duty", k_n_per_duty), ("t1_s", t1_s), ("t2_s", t2_s), ("ts_s", ts_s)):
            if not (_is_real(value) and math.isfinite(value) and value > 0):
                raise RigParamError(name, value, "a finite number > 0")
        for name, value in (("noise_n", noise_n), ("quantum_n", quantum_n)):
            if not (_is_real(value) and math.isfinite(value) and value >= 0):
                raise RigParamError(name, value, "a finite number >= 0", "N")
        if not _is_integral(delay_samples) or delay_samples < 0:
            raise RigParamError("delay_samples", delay_samples, "an integer >= 0")
        if not _is_integral(seed):
            raise RigParamError("seed", seed, "an integer")
        if stiffness_n_per_m is not None and not (math.isfinite(stiffness_n_per_m) and stiffness_n_per_m > 0):
            raise RigParamError("stiffness_n_per_m", stiffness_n_per_m, "None or a finite number > 0", "N/m")
        self.k_n_per_duty = float(k_n_per_duty)
        self.t1_s = float(t1_s)
        self.t2_s = float(t2_s)
        self._ts_s = float(ts_s)
        self.noise_n = float(noise_n)
        self.quantum_n = float(quantum_n)
        self.seed = int(seed)
        self.delay_samples = int(delay_samples)
        self.stiffness_n_per_m = None if stiffness_n_per_m is None else float(stiffness_n_per_m)
        self._ad, self._bd = zoh_p2(self.k_n_per_duty, self.t1_s, self.t2_s, self._ts_s)
        digest = hashlib.sha256(json.dumps(
            [self.k_n_per_duty, self.t1_s, self.t2_s, self._ts_s, self.noise_n, self.quantum_n,
             self.delay_samples, self.stiffness_n_per_m]).encode()).hexdigest()[:12]
        self._rig_id = f"linear-{digest}"
        self._rng = np.random.default_rng(seed)
        self._x = np.zeros(2)
        self._k = -1
        self._u0: float | None = None
        self._queue: deque[float] = deque()
        self._last: Sample | None = None
        self._closed = False

    # --- Rig protocol -----------------------------------------------------------------------
    @property
    def ts_s(self) -> float:
        return self._ts_s

    @property
    def rig_id(self) -> str:
        return self._rig_id

    @property
    def equilibrium_duty(self) -> float:
        """Duty that holds the preload of the last ``start`` at rest (preload / K)."""
        if self._u0 is None:
            raise AttributeError("equilibrium_duty is known after start()")
        return self._u0

    def start(self, preload_n: float) -> Sample:
        """Put the plant at rest at ``preload_n`` (N) and return sample k = 0.

        Sample 0 carries the equilibrium duty (the duty that held the rig at rest before k = 0),
        like :class:`~workbench.rig.sim.SimulatedRig`.

        Raises ``RigParamError`` if the preload needs a duty outside [-1, 1] or is not finite.
        """
        if self._closed:
            raise RigError("LinearRig is closed", reason="closed")
        if not math.isfinite(preload_n):
            raise RigParamError("preload_n", preload_n, "a finite force", "N")
        u0 = preload_n / self.k_n_per_duty
        if not DUTY_MIN <= u0 <= DUTY_MAX:
            raise RigParamError("preload_n", preload_n,
                                f"a force reachable with |duty| <= 1 (|F| <= {self.k_n_per_duty} N)", "N")
        self._u0 = u0
        self._x = np.array([preload_n, preload_n], dtype=float)
        self._queue = deque([u0] * self.delay_samples)
        self._k = 0
        return self._sample(u0)

    def step(self, duty: float) -> Sample:
        """Hold ``duty`` (saturated to [-1, 1]) for one period; return the sample at its end."""
        self._check_running()
        if not math.isfinite(duty):
            raise RigError(f"duty command {duty!r} is not finite", reason="bad_command")
        u = min(max(float(duty), DUTY_MIN), DUTY_MAX)
        if self.delay_samples:
            self._queue.append(u)
            u_plant = self._queue.popleft()
        else:
            u_plant = u
        self._x = self._ad @ self._x + self._bd * u_plant
        self._k += 1
        return self._sample(u)

    def close(self) -> None:
        """Release the rig; idempotent. ``step`` afterwards raises ``RigError``."""
        self._closed = True

    # --- fast path --------------------------------------------------------------------------
    def run_open_loop(self, duty: np.ndarray, *, include_current: bool = True) -> Recording:
        """Step every ``duty[i]`` on the started rig; the same samples as repeated :meth:`step`.

        Same signature as :meth:`workbench.rig.sim.SimulatedRig.run_open_loop`: with
        ``include_current`` the last sample returned (k = 0 right after ``start``) is row 0.
        """
        duty = np.asarray(duty, dtype=float)
        if duty.ndim != 1:
            raise RigParamError("duty", f"shape {duty.shape}", "a 1-D array")
        self._check_running()
        samples = [self._last] if include_current and self._last is not None else []
        samples.extend(self.step(float(u)) for u in duty)
        return Recording.from_samples(samples)

    # --- internals --------------------------------------------------------------------------
    def _check_running(self) -> None:
        if self._closed:
            raise RigError("LinearRig is closed", reason="closed")
        if self._k < 0:
            raise RigError("LinearRig.step called before start()", reason="not_started")

    def _sample(self, duty: float) -> Sample:
        self._last = self._make_sample(duty)
        return self._last

    def _make_sample(self, duty: float) -> Sample:
        force = float(self._x[1])
        y = force + self.noise_n * float(self._rng.standard_normal())
        if self.quantum_n > 0:
            y = self.quantum_n * round(y / self.quantum_n)
        position = force / self.stiffness_n_per_m if self.stiffness_n_per_m else 0.0
        return Sample(k=self._k, t_s=self._k * self._ts_s, duty=duty, force_n=y, pressure_a_pa=0.0,
                      pressure_b_pa=0.0, current_a=0.0, speed_rad_s=0.0, position_m=position,
                      supply_power_w=0.0)
