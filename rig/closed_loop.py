"""The compiled closed loop: a whole experiment (controller + rig + safety limits) in one numba kernel.

:func:`workbench.rig.run_closed_loop` steps any rig from Python, one sample at a time. When the rig
is an in-process :class:`~workbench.rig.sim.SimulatedRig` (it implements
:class:`~workbench.rig.base.SupportsCompiledLoop`) and the controller exports its discrete
realisation (:class:`~workbench.rig.base.ExportsStateSpace`), the runner hands the loop to
:func:`run_compiled` instead, which gives the same :class:`~workbench.rig.base.Recording`: same
samples, same noise (drawn from the rig's generator in the same order), same safety stop, events
and rig state after.

Every ``.`` product below is summed in index order from 0 with each product and each sum
rounded on its own (no fused multiply-add), which is how the stepped controllers sum theirs
(``workbench.design.discrete.ordered_dot``: never BLAS, whose ``ddot`` kernel and its rounding
depend on the CPU), and each output is split into the groups its difference equation sums
separately. So a direct-form realisation (the QFT controller's) gives the stepped path's numbers
bit for bit on any machine; the PID, whose Python arithmetic is not a dot product, agrees to
~1e-14 of each channel's scale. This matters: the prefilter's poles sit near z = 1 (sum(a) ~ 2e-5
at Ts = 10 ms), where its direct form turns a one-ulp change of the summation order into ~1e-8 N
of prefilter output and ~6e-9 of the pressure's scale over a 20 s ladder.

Each period ``k`` the kernel does what the stepped runner does, in the same order::

    prefilter   r_f = (d_f r[k] + c_f[0] . x_f) - c_f[1] . x_f
                x_f <- A_f x_f + b_f r[k] + e_f r_f
    controller  w = (r_f, y[k], e = r_f - y[k])
                v = ((d . w + c[0] . x) - c[1] . x) + c[2] . x         u = min(max(v, lo), hi)
                x <- A x + B w + b_v v + b_u u + b_aw (u - v)   (anti-windup: observer form or
                back-calculation); rows with ``hold`` keep their value when u != v and e pushes
                further into the saturation (conditional integration); then x is clipped to
                [x_min, x_max]
    delay       the rig receives the command of d samples ago (u0, the equilibrium duty, before)
    rig         duty clipped to the rig's limits; one period of RK4 (``model._period``); a
                non-finite state ends the run (``diverged``, like ``SimulatedRig.step``)
    load cell   y = F + sigma_n z[k], then q * rint(y / q)  (z pre-drawn from the rig's generator)
    supervisor  a non-finite command or a sample outside the limits ends the kernel; the breach
                itself (event, safe stop at duty 0, ``SafetyAbort``) is then played by the real
                :class:`~workbench.rig.safety.SafetySupervisor` on the real rig, so it is the
                stepped path's by construction.

:func:`run_closed_loop_batch` runs many (rig variant, controller, scenario) cases at once, the
kernels in parallel (numba ``prange``), each case giving what :func:`run_closed_loop` would.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from workbench.rig import model
from workbench.rig.base import (
    ExportsStateSpace,
    Recording,
    RigError,
    RigParamError,
    SafetyAbort,
    Sample,
    SupportsCompiledLoop,
)
from workbench.rig.params import RigParams
from workbench.rig.safety import SafetyLimits, SafetySupervisor

__all__ = ["ControllerStateSpace", "PlantSnapshot", "LoopCase", "feedforward", "run_compiled",
           "run_closed_loop_batch"]

log = logging.getLogger(__name__)

# kernel status codes
_OK, _BREACH, _DIVERGED, _BAD_DUTY = 0, 1, 2, 3
#: columns of the kernel's output rows
_COLS = ("duty", "force_n", "pressure_a_pa", "pressure_b_pa", "current_a", "speed_rad_s", "position_m",
         "supply_power_w", "duty_unsat")
_N_COLS = len(_COLS)


def _array(name: str, value: Any, shape: tuple[int, ...], *, allow_inf: bool = False) -> np.ndarray:
    a = np.array(value, dtype=float)
    if a.shape != shape:
        raise RigParamError(name, f"shape {a.shape}", f"an array of shape {shape}")
    if np.isnan(a).any() if allow_inf else not np.isfinite(a).all():
        raise RigParamError(name, "non-finite values", "finite values" + (" (or +-inf)" if allow_inf else ""))
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ControllerStateSpace:
    """A discrete two-degree-of-freedom controller as state-space blocks, for the compiled loop.

    Prefilter F (``n_f`` states, input r, output r_f) and feedback controller K (``n`` states,
    inputs w = (r_f, y, e = r_f - y), output v, saturated duty u), as in the module doc.
    Arrays: ``f_a`` (n_f, n_f), ``f_b``, ``f_e`` (n_f,), ``f_c`` (2, n_f), ``f_d`` scalar (so
    C_f = c_f[0] - c_f[1]); ``a`` (n, n), ``b`` (n, 3), ``c`` (3, n) (C = c[0] - c[1] + c[2]),
    ``d`` (3,), ``b_v``, ``b_u``, ``b_aw`` (n,); ``hold`` (n,) bool; ``x_min``, ``x_max`` (n,)
    (+-inf: no limit).

    Bumpless start (the controller's ``reset(r0, y0, u0)``): with u0c = u0 clipped to the duty
    limits, ``x_f = f_x0 * r0`` and ``x = x0[:, 0] r0 + x0[:, 1] y0 + x0[:, 2] u0c``.

    Build it from a controller's ``to_state_space()`` mapping with :meth:`from_mapping` (which
    rejects unknown or missing keys and bad shapes by name).
    """

    ts_s: float
    duty_min: float
    duty_max: float
    f_a: np.ndarray
    f_b: np.ndarray
    f_c: np.ndarray
    f_d: float
    f_e: np.ndarray
    f_x0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    b_v: np.ndarray
    b_u: np.ndarray
    b_aw: np.ndarray
    x0: np.ndarray
    hold: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray

    def __post_init__(self) -> None:
        for name in ("ts_s", "duty_min", "duty_max", "f_d"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not math.isfinite(value):
                raise RigParamError(name, value, "a finite number")
            object.__setattr__(self, name, float(value))
        if not self.ts_s > 0:
            raise RigParamError("ts_s", self.ts_s, "a period > 0", "s")
        if not self.duty_min < self.duty_max:
            raise RigParamError("duty_min", self.duty_min, f"< duty_max = {self.duty_max}")
        if np.ndim(self.f_b) != 1:
            raise RigParamError("f_b", f"shape {np.shape(self.f_b)}", "a 1-D array")
        if np.ndim(self.b_v) != 1:
            raise RigParamError("b_v", f"shape {np.shape(self.b_v)}", "a 1-D array")
        nf = int(np.shape(self.f_b)[0])
        n = int(np.shape(self.b_v)[0])
        shapes = {"f_a": (nf, nf), "f_b": (nf,), "f_c": (2, nf), "f_e": (nf,), "f_x0": (nf,), "a": (n, n),
                  "b": (n, 3), "c": (3, n), "d": (3,), "b_v": (n,), "b_u": (n,), "b_aw": (n,), "x0": (n, 3)}
        for name, shape in shapes.items():
            object.__setattr__(self, name, _array(name, getattr(self, name), shape))
        for name in ("x_min", "x_max"):
            object.__setattr__(self, name, _array(name, getattr(self, name), (n,), allow_inf=True))
        hold = np.array(self.hold)
        if hold.shape != (n,) or hold.dtype != np.bool_:
            raise RigParamError("hold", f"shape {hold.shape}, dtype {hold.dtype}", f"a bool array of shape {(n,)}")
        hold.setflags(write=False)
        object.__setattr__(self, "hold", hold)
        if (self.x_min > self.x_max).any():
            raise RigParamError("x_min", self.x_min.tolist(), "<= x_max element-wise")

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> ControllerStateSpace:
        """From the plain arrays of a controller's ``to_state_space()``; every field is required."""
        known = cls.field_names()
        for key in values:
            if key not in known:
                raise RigParamError(key, "given", f"one of the state-space fields {list(known)}")
        missing = [k for k in known if k not in values]
        if missing:
            raise RigParamError(missing[0], "missing", "every state-space field to be given")
        return cls(**dict(values))

    @property
    def n_states(self) -> int:
        return int(self.b_v.shape[0])

    @property
    def n_prefilter_states(self) -> int:
        return int(self.f_b.shape[0])

    def initial_state(self, r0_n: float, y0_n: float, u0: float) -> tuple[np.ndarray, np.ndarray]:
        """(x_f, x) of the bumpless start at set-point ``r0_n``, measured ``y0_n`` (N), duty ``u0``."""
        u0c = min(max(float(u0), self.duty_min), self.duty_max)
        xf = self.f_x0 * r0_n
        x = self.x0[:, 0] * r0_n + self.x0[:, 1] * y0_n + self.x0[:, 2] * u0c
        return xf, x


#: Duty bound of :func:`feedforward` (finite, as the fields must be; the rig clips to its own limits).
_FEEDFORWARD_DUTY_BOUND = 1e300


def feedforward(ts_s: float) -> ControllerStateSpace:
    """The "controller" of an open-loop run: no states, its duty is the set-point input itself
    (F = 1, v = r_f exactly, no saturation of its own), so ``run_compiled(sup, feedforward(ts),
    duty, ...)`` holds ``duty[k]`` over period k, as stepping ``sup.step(duty[k])`` does (the rig
    clips to its duty limits in both)."""
    return ControllerStateSpace(
        ts_s=ts_s, duty_min=-_FEEDFORWARD_DUTY_BOUND, duty_max=_FEEDFORWARD_DUTY_BOUND,
        f_a=np.zeros((0, 0)), f_b=np.zeros(0), f_c=np.zeros((2, 0)), f_d=1.0, f_e=np.zeros(0), f_x0=np.zeros(0),
        a=np.zeros((0, 0)), b=np.zeros((0, 3)), c=np.zeros((3, 0)), d=np.array([1.0, 0.0, 0.0]), b_v=np.zeros(0),
        b_u=np.zeros(0), b_aw=np.zeros(0), x0=np.zeros((0, 3)), hold=np.zeros(0, dtype=bool), x_min=np.zeros(0),
        x_max=np.zeros(0))


def as_state_space(controller: ControllerStateSpace | ExportsStateSpace) -> ControllerStateSpace:
    """A :class:`ControllerStateSpace` as is, or the validated export of a controller."""
    if isinstance(controller, ControllerStateSpace):
        return controller
    return ControllerStateSpace.from_mapping(controller.to_state_space())


@dataclass(frozen=True)
class PlantSnapshot:
    """What the kernel needs of a started simulated rig (see ``SimulatedRig.compiled_plant``).

    ``z`` holds the next ``len(z)`` standard normals of the rig's generator (zeros without
    noise); the generator itself is left where it was until ``commit_compiled``.
    """

    params: np.ndarray
    n_substeps: int
    dt_s: float
    ts_s: float
    duty_min: float
    duty_max: float
    noise_n: float
    quantum_n: float
    noisy: bool
    x: np.ndarray
    k: int
    z: np.ndarray


# --- the kernel ---------------------------------------------------------------------------------

@nb.njit(cache=True, inline="always", error_model="numpy")
def _dot(row, x, acc):
    # acc + row . x in index order, each product and sum rounded on its own (no FMA): the
    # arithmetic of the stepped controllers (workbench.design.discrete.ordered_dot) on any CPU
    for i in range(x.shape[0]):
        acc = acc + row[i] * x[i]
    return acc


@nb.njit(cache=True, error_model="numpy")
def _run_one(x, P, n_sub, dt, ts, r, n, u0, delay, rig_lo, rig_hi, z, sigma, quantum, noisy, y0,
             fa, fb, fc, fd, fe, xf, a, b, c, d, bv, bu, baw, hold, xlo, xhi, xk, lo, hi, limits, out):
    """Run ``n`` periods in place on the plant state ``x`` and the controller states ``xf``, ``xk``.

    Writes one row per period into ``out`` (columns ``_COLS``); returns (rows written, status).
    On ``_BAD_DUTY`` the rejected command is left in ``out[rows, 0]``.
    """
    nx = x.shape[0]
    nf = xf.shape[0]
    nk = xk.shape[0]
    xfn = np.empty(nf)
    xkn = np.empty(nk)
    w = np.empty(3)
    nd = delay if delay > 0 else 1
    buf_u = np.full(nd, u0)
    buf_v = np.full(nd, u0)
    ptr = 0
    fmax, fmin, pmax, smin, smax = limits[0], limits[1], limits[2], limits[3], limits[4]
    y = y0
    for k in range(n):
        rk = r[k]
        # prefilter
        rf = _dot(fc[0], xf, fd * rk) - _dot(fc[1], xf, 0.0)
        for j in range(nf):
            xfn[j] = _dot(fa[j], xf, fb[j] * rk) + fe[j] * rf
        for j in range(nf):
            xf[j] = xfn[j]
        # controller, saturation, anti-windup
        w[0] = rf
        w[1] = y
        w[2] = rf - y
        v = (_dot(c[0], xk, _dot(d, w, 0.0)) - _dot(c[1], xk, 0.0)) + _dot(c[2], xk, 0.0)
        m = lo if lo > v else v
        u = hi if hi < m else m
        e = w[2]
        freeze = u != v and ((v > hi and e > 0.0) or (v < lo and e < 0.0))
        for j in range(nk):
            acc = _dot(a[j], xk, _dot(b[j], w, 0.0)) + bv[j] * v + bu[j] * u + baw[j] * (u - v)
            if hold[j] and freeze:
                acc = xk[j]
            if acc < xlo[j]:
                acc = xlo[j]
            elif acc > xhi[j]:
                acc = xhi[j]
            xkn[j] = acc
        for j in range(nk):
            xk[j] = xkn[j]
        # compute delay
        if delay > 0:
            ua = buf_u[ptr]
            va = buf_v[ptr]
            buf_u[ptr] = u
            buf_v[ptr] = v
            ptr += 1
            if ptr == delay:
                ptr = 0
        else:
            ua = u
            va = v
        if not math.isfinite(ua):
            out[k, 0] = ua
            return k, _BAD_DUTY
        # rig
        uc = ua
        if uc < rig_lo:
            uc = rig_lo
        if uc > rig_hi:
            uc = rig_hi
        model._period(x, uc, P, n_sub, dt)
        for j in range(nx):
            if not math.isfinite(x[j]):
                return k, _DIVERGED
        force = model.env_force(x[4], x[5], P)
        y = force
        if noisy:
            y = force + sigma * z[k]
            if quantum > 0.0:
                y = quantum * np.rint(y / quantum)
        power = x[6] / ts
        out[k, 0] = uc
        out[k, 1] = y
        out[k, 2] = x[2]
        out[k, 3] = x[3]
        out[k, 4] = x[0]
        out[k, 5] = x[1]
        out[k, 6] = x[4]
        out[k, 7] = power
        out[k, 8] = va
        # supervisor (the same tests as SafetySupervisor._violation)
        if not (math.isfinite(y) and math.isfinite(power)):
            return k + 1, _BREACH
        if y > fmax or y < fmin or x[2] > pmax or x[3] > pmax or not (smin <= x[4] <= smax):
            return k + 1, _BREACH
    return n, _OK


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _run_batch(X, PM, NSUB, DT, TS, R, N, U0, DELAY, RLO, RHI, Z, SIG, Q, NOISY, Y0,
               FA, FB, FC, FD, FE, XF, A, B, C, D, BV, BU, BAW, HOLD, XLO, XHI, XK, LO, HI, LIM, OUT, ROWS, STATUS):
    for t in nb.prange(X.shape[0]):
        m, st = _run_one(X[t], PM[t], NSUB[t], DT[t], TS[t], R[t], N[t], U0[t], DELAY[t], RLO[t], RHI[t], Z[t],
                         SIG[t], Q[t], NOISY[t], Y0[t], FA[t], FB[t], FC[t], FD[t], FE[t], XF[t], A[t], B[t], C[t],
                         D[t], BV[t], BU[t], BAW[t], HOLD[t], XLO[t], XHI[t], XK[t], LO[t], HI[t], LIM[t], OUT[t])
        ROWS[t] = m
        STATUS[t] = st


def _limits_vector(lim: SafetyLimits) -> np.ndarray:
    return np.array([lim.force_max_n, lim.force_min_n, lim.pressure_max_pa, lim.stroke_min_m, lim.stroke_max_m])


# --- one run: begin (Python), kernel, finish (Python) --------------------------------------------

class _Job:
    """One closed-loop run on a supervised compiled-loop rig, with the stepped runner's semantics."""

    def __init__(self, sup: SafetySupervisor, ss: ControllerStateSpace, r: np.ndarray, preload_n: float,
                 delay: int) -> None:
        self.sup = sup
        self.ss = ss
        self.r = r
        self.preload_n = preload_n
        self.delay = delay
        self.head: list[Sample] = []
        self.unsat_head: list[float] = []
        self.block = np.zeros((0, _N_COLS))
        self.block_k0 = 0
        self.tail: list[Sample] = []
        self.unsat_tail: list[float] = []
        self.aborted: str | None = None
        self.extra_events: list[dict] = []
        self.ready = False
        self.out = np.zeros((0, _N_COLS))
        self.snap: PlantSnapshot | None = None
        self.xf = np.zeros(0)
        self.xk = np.zeros(0)
        self.u0 = 0.0
        self.breach_unsat = 0.0

    @functools.cached_property
    def rig(self) -> SupportsCompiledLoop:
        rig = self.sup.rig
        if not isinstance(rig, SupportsCompiledLoop):
            raise RigParamError("rig", type(rig).__name__, "a rig that supports the compiled loop")
        return rig

    def begin(self) -> None:
        from workbench.rig.loop import _safe_zero

        try:
            s0 = self.sup.start(self.preload_n)
            self.head.append(s0)
            try:
                self.u0 = float(self.sup.equilibrium_duty)
            except (AttributeError, RigError):
                self.u0 = 0.0
            self.unsat_head.append(self.u0)
            self.snap = self.rig.compiled_plant(len(self.r))
            self.xf, self.xk = self.ss.initial_state(float(self.r[0]), s0.force_n, self.u0)
            self.out = np.empty((len(self.r), _N_COLS))
            self.ready = True
        except SafetyAbort as abort:
            self._abort(abort)
        except RigError:
            self.sup.disarm()
            raise  # nothing recorded yet (start failed)
        except BaseException:
            _safe_zero(self.sup.rig)
            self.sup.disarm()
            raise

    def _sample(self, j: int) -> Sample:
        assert self.snap is not None
        row = self.out[j]
        k = self.snap.k + 1 + j
        return Sample(k=k, t_s=k * self.snap.ts_s, duty=float(row[0]), force_n=float(row[1]),
                      pressure_a_pa=float(row[2]), pressure_b_pa=float(row[3]), current_a=float(row[4]),
                      speed_rad_s=float(row[5]), position_m=float(row[6]), supply_power_w=float(row[7]))

    def finish(self, x: np.ndarray, rows: int, status: int) -> None:
        """Take the kernel's result: commit the rig, replay the end through the supervisor."""
        from workbench.rig.loop import _rig_error_event, _safe_zero

        assert self.snap is not None
        sup = self.sup
        try:
            self.block_k0 = self.snap.k + 1
            if status == _BREACH:
                breach = self._sample(rows - 1)
                self.block = self.out[:rows - 1]
                self.breach_unsat = float(self.out[rows - 1, 8])
                self.rig.commit_compiled(self.snap, x, rows, breach)
                sup.accept(breach)  # trips: event, safe stop on the real rig, SafetyAbort
                raise RuntimeError(f"the compiled loop stopped at sample {breach.k} but the supervisor accepts it")
            self.block = self.out[:rows]
            last = self._sample(rows - 1) if rows else self.head[-1]
            self.rig.commit_compiled(self.snap, x, rows, last)
            if rows:
                sup.accept(last)
            if status == _DIVERGED:
                raise RigError(f"simulation diverged at sample {last.k + 1}", reason="diverged")
            if status == _BAD_DUTY:
                sup.step(float(self.out[rows, 0]))  # trips on the non-finite command
                raise RuntimeError("the supervisor accepted a non-finite duty command")
        except SafetyAbort as abort:
            self._abort(abort)
        except RigError as exc:
            self.aborted = exc.reason
            last = self._sample(len(self.block) - 1) if len(self.block) else self.head[-1]
            self.extra_events.append(_rig_error_event(exc, [last], self.snap.ts_s))
            log.error("closed-loop run ended early after %d samples: %s", len(self.head) + len(self.block), exc)
        except BaseException:
            _safe_zero(sup.rig)
            raise
        finally:
            sup.disarm()

    def _abort(self, abort: SafetyAbort) -> None:
        from workbench.rig.loop import _abort_samples

        self.aborted = abort.reason
        sup = self.sup
        self.tail = _abort_samples(sup)
        if sup.breach_sample is not None:
            self.unsat_tail.append(self.breach_unsat)
        if sup.stop_sample is not None:
            self.unsat_tail.append(0.0)
        sup.disarm()

    def recording(self) -> Recording:
        from workbench.rig.loop import _counts

        n = len(self.r)
        ts = self.sup.ts_s
        m = len(self.block)
        nrow = len(self.head) + m + len(self.tail)
        k_block = self.block_k0 + np.arange(m, dtype=np.int64)
        cols: dict[str, np.ndarray] = {}
        cols["k"] = np.concatenate([np.array([s.k for s in self.head], dtype=np.int64), k_block,
                                    np.array([s.k for s in self.tail], dtype=np.int64)])
        cols["t_s"] = np.concatenate([np.array([s.t_s for s in self.head], dtype=float), k_block * ts,
                                      np.array([s.t_s for s in self.tail], dtype=float)])
        for j, name in enumerate(_COLS[:-1]):
            cols[name] = np.concatenate([np.array([getattr(s, name) for s in self.head], dtype=float),
                                         self.block[:, j],
                                         np.array([getattr(s, name) for s in self.tail], dtype=float)])
        rows = np.minimum(np.arange(nrow), n - 1)
        cols["setpoint_n"] = self.r[rows] if nrow else np.zeros(0)
        cols["duty_unsat"] = np.concatenate([np.array(self.unsat_head, dtype=float), self.block[:, 8],
                                             np.array(self.unsat_tail, dtype=float)])[:nrow]
        return Recording(columns=cols, events=tuple(self.sup.events) + tuple(self.extra_events),
                         aborted=self.aborted, **_counts(self.sup))


def _kernel_args(job: _Job) -> tuple:
    snap, ss = job.snap, job.ss
    assert snap is not None
    return (snap.params, snap.n_substeps, snap.dt_s, snap.ts_s, job.r, len(job.r), job.u0, job.delay,
            snap.duty_min, snap.duty_max, snap.z, snap.noise_n, snap.quantum_n, snap.noisy, job.head[0].force_n,
            ss.f_a, ss.f_b, ss.f_c, ss.f_d, ss.f_e, job.xf, ss.a, ss.b, ss.c, ss.d, ss.b_v, ss.b_u, ss.b_aw,
            ss.hold, ss.x_min, ss.x_max, job.xk, ss.duty_min, ss.duty_max, _limits_vector(job.sup.limits), job.out)


def _check(sup: SafetySupervisor, ss: ControllerStateSpace, r: np.ndarray, delay: int) -> None:
    if not isinstance(sup.rig, SupportsCompiledLoop):
        raise RigParamError("rig", type(sup.rig).__name__, "a rig that supports the compiled loop (SimulatedRig)")
    if sup.limits.watchdog_s is not None:
        raise RigParamError("watchdog_s", sup.limits.watchdog_s, "None for the compiled loop (no wall clock)", "s")
    if not math.isclose(ss.ts_s, sup.ts_s, rel_tol=1e-9):
        raise RigParamError("controller.ts_s", ss.ts_s, f"the rig's Ts = {sup.ts_s} s", "s")
    if r.ndim != 1 or len(r) == 0 or not np.all(np.isfinite(r)):
        raise RigParamError("setpoint_n", f"shape {r.shape}", "a non-empty 1-D array of finite set-points")
    if not isinstance(delay, int) or delay < 0:
        raise RigParamError("compute_delay_samples", delay, "an integer >= 0")


def run_compiled(sup: SafetySupervisor, controller: ControllerStateSpace | ExportsStateSpace,
                 setpoint_n: np.ndarray, *, preload_n: float, compute_delay_samples: int = 0) -> Recording:
    """:func:`~workbench.rig.loop.run_closed_loop` on the supervised compiled-loop rig ``sup.rig``, in
    one kernel call (lockstep; the supervisor's watchdog must be off). Same arguments and result."""
    ss = as_state_space(controller)
    r = np.ascontiguousarray(setpoint_n, dtype=float)
    _check(sup, ss, r, compute_delay_samples)
    job = _Job(sup, ss, r, float(preload_n), compute_delay_samples)
    job.begin()
    if job.ready:
        assert job.snap is not None
        x = job.snap.x.copy()
        rows, status = _run_one(x, *_kernel_args(job))
        job.finish(x, int(rows), int(status))
    return job.recording()


@dataclass(frozen=True)
class LoopCase:
    """One closed-loop experiment of a batch: ``SimulatedRig(params, seed=seed, noise=noise)`` driven
    by ``controller`` through ``setpoint_n`` (N, one per period) from rest at ``preload_n``."""

    params: RigParams
    controller: ControllerStateSpace | ExportsStateSpace
    setpoint_n: np.ndarray
    preload_n: float
    seed: int = 0
    noise: bool = True
    compute_delay_samples: int = 0
    limits: SafetyLimits | Mapping[str, float | None] | None = None


def _stack(arrays: Sequence[np.ndarray], shape: tuple[int, ...], fill: float | bool = 0.0,
           dtype: type = float) -> np.ndarray:
    out: np.ndarray = np.full((len(arrays), *shape), fill, dtype=dtype)
    for t, a in enumerate(arrays):
        idx: tuple[int | slice, ...] = (t, *[slice(0, s) for s in a.shape])
        out[idx] = a
    return out


def run_closed_loop_batch(cases: Sequence[LoopCase]) -> list[Recording]:
    """Run every case, the kernels in parallel (numba ``prange`` over the cases).

    Each Recording equals ``run_closed_loop(SimulatedRig(case.params, seed=case.seed,
    noise=case.noise), controller, case.setpoint_n, preload_n=case.preload_n,
    compute_delay_samples=..., supervisor=case.limits)``, safety stops included. Controllers of
    different orders and set-points of different lengths are zero-padded (exact: a padded state
    stays 0 and adds exact zeros).
    """
    from workbench.rig.sim import SimulatedRig

    jobs: list[_Job] = []
    for case in cases:
        rig = SimulatedRig(case.params, seed=case.seed, noise=case.noise)
        sup = SafetySupervisor.from_limits(rig, SafetyLimits() if case.limits is None else case.limits)
        ss = as_state_space(case.controller)
        r = np.ascontiguousarray(case.setpoint_n, dtype=float)
        _check(sup, ss, r, case.compute_delay_samples)
        job = _Job(sup, ss, r, float(case.preload_n), case.compute_delay_samples)
        job.begin()
        jobs.append(job)
    ready = [j for j in jobs if j.ready]
    if ready:
        args = [_kernel_args(j) for j in ready]
        nmax = max(len(j.r) for j in ready)
        nf = max(j.ss.n_prefilter_states for j in ready)
        nk = max(j.ss.n_states for j in ready)
        col = list(zip(*args, strict=True))

        def vec(i: int, dtype: type = float) -> np.ndarray:
            return np.array(col[i], dtype=dtype)

        X = np.array([j.snap.x for j in ready if j.snap is not None])
        PM = np.array(col[0])
        OUT = np.empty((len(ready), nmax, _N_COLS))
        ROWS = np.zeros(len(ready), dtype=np.int64)
        STATUS = np.zeros(len(ready), dtype=np.int64)
        # one case per chunk: the threads take the next case when done (cases differ in length and
        # a safety stop ends one early), instead of a fixed half of the list each
        old_chunk = nb.set_parallel_chunksize(1)
        try:
            _run_batch(X, PM, vec(1, np.int64), vec(2), vec(3), _stack(col[4], (nmax,)), vec(5, np.int64), vec(6),
                       vec(7, np.int64), vec(8), vec(9), _stack(col[10], (nmax,)), vec(11), vec(12), vec(13, np.bool_),
                       vec(14), _stack(col[15], (nf, nf)), _stack(col[16], (nf,)), _stack(col[17], (2, nf)), vec(18),
                       _stack(col[19], (nf,)), _stack(col[20], (nf,)), _stack(col[21], (nk, nk)),
                       _stack(col[22], (nk, 3)), _stack(col[23], (3, nk)), _stack(col[24], (3,)),
                       _stack(col[25], (nk,)), _stack(col[26], (nk,)), _stack(col[27], (nk,)),
                       _stack(col[28], (nk,), False, np.bool_), _stack(col[29], (nk,), -np.inf),
                       _stack(col[30], (nk,), np.inf), _stack(col[31], (nk,)), vec(32), vec(33), np.array(col[34]),
                       OUT, ROWS, STATUS)
        finally:
            nb.set_parallel_chunksize(old_chunk)
        for t, job in enumerate(ready):
            job.out = OUT[t, :len(job.r)]
            job.finish(X[t], int(ROWS[t]), int(STATUS[t]))
    recs = [job.recording() for job in jobs]
    for job in jobs:
        job.sup.rig.close()
    return recs
