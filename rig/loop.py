"""Open- and closed-loop runners: drive any rig, always behind the safety supervisor.

Both runners return a :class:`~workbench.rig.base.Recording` of ``n + 1`` rows for ``n`` periods
(row 0 is the sample at the start, then one row per period). **They do not raise on a safety stop
or a rig failure mid-experiment**: the samples received so far are kept, ``Recording.aborted``
holds the reason code (``force_limit``, ``pressure_limit``, ``stroke_limit``, ``watchdog``,
``non_finite`` from the supervisor, or the ``RigError.reason`` such as ``connection_lost``,
``bad_frame``, ``oversized_frame``) and ``Recording.events`` the supervisor's events plus a
``rig_error`` event. When the supervisor tripped and the rig answered the safe stop, its sample
(duty 0) is the last row. **The caller must check** ``aborted`` and decide (a pipeline stores the
recording as an incomplete version and exits non-zero; it never continues the campaign as if the
experiment had completed). Errors in the arguments (bad shapes, mismatched Ts) and failures at
``start`` that leave no sample still raise.

Any other exception (a controller bug, ``KeyboardInterrupt``) is re-raised after a best-effort
duty-0 command on the rig.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable, Mapping

import numpy as np

from workbench.rig.base import (
    Controller,
    CountsSamples,
    ExportsStateSpace,
    Recording,
    ReportsUnsaturated,
    Rig,
    RigError,
    RigParamError,
    SafetyAbort,
    Sample,
    SupportsCompiledLoop,
    SupportsOpenLoop,
)
from workbench.rig.safety import SafetyLimits, SafetySupervisor

logger = logging.getLogger(__name__)

ProgressCallback = Callable[[int, int], None]


def _progress_every(n: int) -> int:
    return max(1, n // 200)


def _supervise(rig: Rig, limits: SafetyLimits | Mapping | SafetySupervisor | None) -> SafetySupervisor:
    """The supervisor to use: ``rig`` itself if it is one, a given one, or one built from limits.

    ``None`` gives a supervisor with every limit off except the non-finite check.
    """
    if isinstance(limits, SafetySupervisor):
        if limits.rig is not rig and rig is not limits:
            raise RigParamError("supervisor", limits, "a SafetySupervisor wrapping the rig passed")
        return limits
    if isinstance(rig, SafetySupervisor):
        if limits is not None:
            raise RigParamError("supervisor_limits", limits, "None when the rig is already supervised")
        return rig
    return SafetySupervisor.from_limits(rig, SafetyLimits() if limits is None else limits)


def _safe_zero(rig: Rig) -> None:
    try:
        rig.step(0.0)
    except Exception as exc:  # best effort while another exception propagates
        logger.error("could not command duty 0 while aborting: %s", exc)


def _abort_samples(sup: SafetySupervisor) -> list[Sample]:
    """The breaching sample (if a sample breached) and the safe-stop sample (if the rig answered)."""
    return [s for s in (sup.breach_sample, sup.stop_sample) if s is not None]


def _rig_error_event(exc: RigError, samples: list[Sample], ts_s: float) -> dict:
    k = samples[-1].k + 1 if samples else 0
    t = samples[-1].t_s + ts_s if samples else 0.0
    return {"k": int(k), "t_s": float(t), "kind": "rig_error", "reason": exc.reason, "detail": str(exc)}


def _counts(rig: Rig) -> dict[str, int]:
    if isinstance(rig, CountsSamples):
        return {"n_late": int(rig.n_late), "n_missing": int(rig.n_missing)}
    return {"n_late": 0, "n_missing": 0}


def _unsat_reader(controller: Controller) -> Callable[[float], float]:
    """The controller's last unsaturated output if it reports one, else the returned duty."""
    if isinstance(controller, ReportsUnsaturated):
        reporting = controller
        return lambda u: float(reporting.duty_unsat)
    return lambda u: u


def run_open_loop(rig: Rig, duty: np.ndarray, *, preload_n: float,
                  supervisor_limits: SafetyLimits | Mapping | None = None,
                  progress: ProgressCallback | None = None, compiled: bool | None = None) -> Recording:
    """Start ``rig`` at ``preload_n`` (N) and hold each ``duty[i]`` for one period.

    Parameters
    ----------
    rig : Rig
        Any rig. If it has a fast path (:class:`~workbench.rig.base.SupportsOpenLoop`: like
        :class:`~workbench.rig.sim.SimulatedRig`: it runs the whole sequence on the started rig and
        returns a Recording whose row 0 is the current sample) and no supervisor is asked for,
        the runner calls ``start`` then the fast path (it must give the same samples as stepping).
    duty : array (n,)
        Duty commands, fraction; must be finite.
    preload_n : float
        Contact force at the start, N.
    supervisor_limits : SafetyLimits or mapping, optional
        Run behind a :class:`SafetySupervisor` with these limits; a breach ends the run (see the
        module doc: the recording is returned with ``aborted`` set).
    progress : callable (k, n), optional
        Called about 200 times over the run and at the end (once, at the end, when compiled).
    compiled : bool, optional
        Behind a supervisor, run the whole sequence in one numba kernel (the compiled closed loop
        of :mod:`workbench.rig.closed_loop` with :func:`~workbench.rig.closed_loop.feedforward`,
        which passes the duty through: the same samples, noise, safety stop and events as
        stepping). ``None`` (default) does so whenever the supervised rig supports it
        (:class:`~workbench.rig.base.SupportsCompiledLoop`) and the supervisor has no watchdog;
        ``False`` steps sample by sample.

    Returns
    -------
    Recording
        ``n + 1`` rows if the run completed, fewer (plus ``aborted``) otherwise.
    """
    duty = np.asarray(duty, dtype=float)
    if duty.ndim != 1:
        raise RigParamError("duty", f"shape {duty.shape}", "a 1-D array")
    if not np.all(np.isfinite(duty)):
        raise RigParamError("duty", "non-finite values", "finite duty commands")
    n = len(duty)
    if supervisor_limits is None and not isinstance(rig, SafetySupervisor) and isinstance(rig, SupportsOpenLoop):
        rig.start(preload_n)
        rec = rig.run_open_loop(duty, include_current=True)
        if progress is not None:
            progress(n, n)
        return rec
    sup = _supervise(rig, supervisor_limits)
    if (compiled is not False and n and sup.limits.watchdog_s is None and sup.tripped is None
            and isinstance(sup.rig, SupportsCompiledLoop)):
        # the whole run behind the supervisor in one kernel call: the compiled closed loop with a
        # controller that passes the duty through (same samples, noise, safety stop and events)
        from workbench.rig.closed_loop import feedforward, run_compiled

        rec = run_compiled(sup, feedforward(sup.ts_s), duty, preload_n=preload_n)
        if progress is not None:
            progress(len(rec) - 1, n)
        cols = {name: values for name, values in rec.columns.items() if name not in ("setpoint_n", "duty_unsat")}
        return Recording(columns=cols, events=rec.events, aborted=rec.aborted, n_late=rec.n_late,
                         n_missing=rec.n_missing)
    samples: list[Sample] = []
    aborted: str | None = None
    extra_events: list[dict] = []
    every = _progress_every(n)
    try:
        samples.append(sup.start(preload_n))
        for i in range(n):
            samples.append(sup.step(float(duty[i])))
            if progress is not None and (i + 1) % every == 0:
                progress(i + 1, n)
    except SafetyAbort as abort:
        aborted = abort.reason
        samples.extend(_abort_samples(sup))
    except RigError as exc:
        if not samples:
            raise
        aborted = exc.reason
        extra_events.append(_rig_error_event(exc, samples, sup.ts_s))
        logger.error("open-loop run ended early after %d samples: %s", len(samples), exc)
    except BaseException:
        _safe_zero(sup.rig)
        raise
    finally:
        sup.disarm()
    if progress is not None:
        progress(len(samples) - 1, n)
    return Recording.from_samples(samples, events=tuple(sup.events) + tuple(extra_events),
                                  aborted=aborted, **_counts(sup))


def run_closed_loop(rig: Rig, controller: Controller, setpoint_n: np.ndarray, *, preload_n: float,
                    compute_delay_samples: int = 0, realtime: bool = False,
                    supervisor: SafetyLimits | Mapping | SafetySupervisor | None = None,
                    progress: ProgressCallback | None = None, compiled: bool | None = None) -> Recording:
    """Run ``controller`` on ``rig`` for ``len(setpoint_n)`` periods, behind the supervisor.

    At each sample k the controller gets (r[k], y[k]) and returns u[k], which the rig holds over
    the period k -> k + 1 (with ``compute_delay_samples = d``, the rig holds u[k - d] instead,
    u[<0] = u0). Bumpless start: ``controller.reset(r[0], y[0], u0)`` with u0 the rig's
    ``equilibrium_duty`` when it has one, else 0.

    Parameters
    ----------
    rig : Rig
        Any rig; lockstep (as fast as possible) unless ``realtime``.
    controller : Controller
        Its ``ts_s`` must equal the rig's. If it has a ``duty_unsat`` attribute (the last
        unsaturated output), it is recorded.
    setpoint_n : array (n,)
        Force set-point, N, one per period.
    preload_n : float
        Contact force at the start, N.
    compute_delay_samples : int
        Computation delay in periods (>= 0).
    realtime : bool
        Pace the loop at 1/Ts of wall time. A rig that paces itself (``paced`` true, e.g. a
        :class:`~workbench.rig.net.NetworkRig` on a real-time server) is not paced again.
    supervisor : SafetyLimits, mapping or SafetySupervisor, optional
        The limits (or a supervisor wrapping ``rig``); ``None`` checks only non-finite values.
    progress : callable (k, n), optional
    compiled : bool, optional
        Run the whole loop in one numba kernel (:mod:`workbench.rig.closed_loop`: the same
        Recording, samples equal to ~1e-15 relative, the same noise, stop and events). ``None``
        (default) does so whenever it can: the (supervised) rig supports it
        (:class:`~workbench.rig.base.SupportsCompiledLoop`, e.g. ``SimulatedRig``), the controller
        exports its realisation (:class:`~workbench.rig.base.ExportsStateSpace`), ``realtime`` is
        off and the supervisor has no watchdog. ``False`` forces the stepped loop; ``True``
        raises :class:`RigParamError` when the compiled loop cannot be used. With the compiled
        loop the controller object itself is not stepped (its state stays as it was).

    Returns
    -------
    Recording
        Columns of :class:`~workbench.rig.base.Sample` plus ``setpoint_n`` (r at each row; the
        last row repeats r[n - 1]) and ``duty_unsat`` (the controller's unsaturated output for the
        command held over the period ending at that row; u0 at row 0, 0 for a safe stop). A
        safety stop or rig failure ends the run early with ``aborted`` set (module doc).
    """
    r = np.asarray(setpoint_n, dtype=float)
    if r.ndim != 1 or len(r) == 0:
        raise RigParamError("setpoint_n", f"shape {r.shape}", "a non-empty 1-D array")
    if not np.all(np.isfinite(r)):
        raise RigParamError("setpoint_n", "non-finite values", "finite set-points")
    if not isinstance(compute_delay_samples, int) or compute_delay_samples < 0:
        raise RigParamError("compute_delay_samples", compute_delay_samples, "an integer >= 0")
    if not math.isclose(controller.ts_s, rig.ts_s, rel_tol=1e-9):
        raise RigParamError("controller.ts_s", controller.ts_s, f"the rig's Ts = {rig.ts_s} s", "s")
    n = len(r)
    sup = _supervise(rig, supervisor)
    ts = sup.ts_s
    pace = realtime and not sup.paced
    exporting = controller if isinstance(controller, ExportsStateSpace) else None
    can_compile = (not pace and sup.limits.watchdog_s is None and sup.tripped is None
                   and isinstance(sup.rig, SupportsCompiledLoop) and exporting is not None)
    if compiled and not can_compile:
        raise RigParamError("compiled", compiled, "False or None unless the rig supports the compiled loop, the "
                            "controller has to_state_space(), realtime is off and there is no watchdog")
    if can_compile and compiled is not False and exporting is not None:
        from workbench.rig.closed_loop import run_compiled

        rec = run_compiled(sup, exporting, r, preload_n=preload_n, compute_delay_samples=compute_delay_samples)
        if progress is not None:
            progress(len(rec) - 1, n)
        return rec
    samples: list[Sample] = []
    unsat: list[float] = []
    aborted: str | None = None
    extra_events: list[dict] = []
    every = _progress_every(n)
    unsat_apply = 0.0
    unsat_of = _unsat_reader(controller)
    try:
        s = sup.start(preload_n)
        samples.append(s)
        try:
            u0 = float(sup.equilibrium_duty)
        except (AttributeError, RigError):
            u0 = 0.0
        unsat.append(u0)
        controller.reset(float(r[0]), s.force_n, u0)
        pending: deque[tuple[float, float]] = deque([(u0, u0)] * compute_delay_samples)
        t0 = time.monotonic()
        for k in range(n):
            u = float(controller.step(float(r[k]), s.force_n))
            u_unsat = unsat_of(u)
            pending.append((u, u_unsat))
            u_apply, unsat_apply = pending.popleft()
            if pace:
                wait = t0 + (k + 1) * ts - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            s = sup.step(u_apply)
            samples.append(s)
            unsat.append(unsat_apply)
            if progress is not None and (k + 1) % every == 0:
                progress(k + 1, n)
    except SafetyAbort as abort:
        aborted = abort.reason
        tail = _abort_samples(sup)
        if sup.breach_sample is not None:
            unsat.append(unsat_apply)
        if sup.stop_sample is not None:
            unsat.append(0.0)
        samples.extend(tail)
    except RigError as exc:
        if not samples:
            raise
        aborted = exc.reason
        extra_events.append(_rig_error_event(exc, samples, ts))
        logger.error("closed-loop run ended early after %d samples: %s", len(samples), exc)
    except BaseException:
        _safe_zero(sup.rig)
        raise
    finally:
        sup.disarm()
    if progress is not None:
        progress(len(samples) - 1, n)
    rec = Recording.from_samples(samples)
    cols = dict(rec.columns)
    rows = np.minimum(np.arange(len(samples)), n - 1)
    cols["setpoint_n"] = r[rows] if len(samples) else np.zeros(0)
    cols["duty_unsat"] = np.asarray(unsat[:len(samples)], dtype=float)
    return Recording(columns=cols, events=tuple(sup.events) + tuple(extra_events), aborted=aborted,
                     **_counts(sup))
