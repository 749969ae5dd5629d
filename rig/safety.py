"""The safety supervisor: sits between any controller and any rig, and stops safely.

:class:`SafetySupervisor` wraps a :class:`~workbench.rig.base.Rig` and is itself a ``Rig``. Every
command and every sample is checked; on a breach it commands duty 0 on the wrapped rig (the *safe
stop*: one more period held at duty 0), records an event and raises
:class:`~workbench.rig.base.SafetyAbort`. Once tripped it stays tripped: every later ``step``
raises the same abort again (a safety stop is never swallowed by the supervisor; a runner may turn
it into ``Recording.aborted`` for the caller to act on, see :mod:`workbench.rig.loop`).

Reason codes (``SafetyAbort.reason`` and the event ``kind``):

========================  ================================================================
``force_limit``           load-cell force above ``force_max_n`` (or below ``force_min_n``)
``pressure_limit``        ``pressure_a_pa`` or ``pressure_b_pa`` above ``pressure_max_pa``
``stroke_limit``          ``position_m`` outside [``stroke_min_m``, ``stroke_max_m``]
``watchdog``              no command within ``watchdog_s`` of wall time after the last sample
``non_finite``            a NaN/inf duty command or a NaN/inf value in a sample
========================  ================================================================

The watchdog guards real-time rigs against a stalled controller. It acts in two places: when the
next command arrives late (the late command is *not* forwarded: duty 0 is commanded instead), and,
with ``monitor=True`` (default), from a small daemon thread that commands duty 0 as soon as the
watchdog expires, even if the controller never returns. The thread and ``step`` share a lock, so
the rig is never driven from two threads at once, and the thread never fires while a ``step`` is
in progress. It is armed by ``start`` and disarmed by :meth:`SafetySupervisor.disarm` (the
runners call it when a run ends), by ``close`` and by a trip. On a lockstep simulation the
watchdog measures the controller's computation time, so leave it off there.
"""

from __future__ import annotations

import functools
import logging
import math
import numbers
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

from workbench.rig.base import (
    CountsSamples,
    HasEquilibrium,
    Rig,
    RigError,
    RigParamError,
    SafetyAbort,
    Sample,
    SelfPaced,
)

logger = logging.getLogger(__name__)

_CHECKED_CHANNELS = ("t_s", "duty", "force_n", "pressure_a_pa", "pressure_b_pa", "current_a",
                     "speed_rad_s", "position_m", "supply_power_w")


@dataclass(frozen=True)
class SafetyLimits:
    """Limits of the supervisor, SI. ``inf`` (or -inf for minima) switches a check off.

    ``force_min_n`` is optional (e.g. to stop on loss of contact); ``watchdog_s`` None disables the
    watchdog.
    """

    force_max_n: float = math.inf
    pressure_max_pa: float = math.inf
    stroke_min_m: float = -math.inf
    stroke_max_m: float = math.inf
    watchdog_s: float | None = None
    force_min_n: float = -math.inf

    def __post_init__(self) -> None:
        for f in ("force_max_n", "pressure_max_pa", "stroke_min_m", "stroke_max_m", "force_min_n"):
            value = getattr(self, f)
            if not isinstance(value, numbers.Real) or math.isnan(value):
                raise RigParamError(f, value, "a number (inf switches the check off)")
        if self.stroke_min_m >= self.stroke_max_m:
            raise RigParamError("stroke_min_m", self.stroke_min_m, f"< stroke_max_m = {self.stroke_max_m}", "m")
        if self.force_min_n >= self.force_max_n:
            raise RigParamError("force_min_n", self.force_min_n, f"< force_max_n = {self.force_max_n}", "N")
        if self.watchdog_s is not None and not (math.isfinite(self.watchdog_s) and self.watchdog_s > 0):
            raise RigParamError("watchdog_s", self.watchdog_s, "None or a finite number > 0", "s")

    @classmethod
    def from_mapping(cls, values: Mapping[str, float | None]) -> SafetyLimits:
        """Build from a dict (e.g. a campaign file), rejecting unknown keys by name."""
        known = {f.name for f in fields(cls)}
        for key in values:
            if key not in known:
                raise RigParamError(key, values[key], f"one of the safety limits {sorted(known)}")
        kwargs: dict[str, Any] = dict(values)
        return cls(**kwargs)


def as_limits(limits: SafetyLimits | Mapping[str, float | None]) -> SafetyLimits:
    """Accept a :class:`SafetyLimits` or a mapping of its fields."""
    return limits if isinstance(limits, SafetyLimits) else SafetyLimits.from_mapping(limits)


class SafetySupervisor:
    """Wrap ``rig`` and check every command and sample against the limits; see the module doc.

    Parameters
    ----------
    rig : Rig
        The wrapped rig.
    force_max_n, pressure_max_pa, stroke_min_m, stroke_max_m : float
        Limits in N, Pa (gauge), m; ``inf`` / ``-inf`` switch a check off.
    watchdog_s : float or None
        Maximum wall time between a sample being returned and the next command.
    force_min_n : float
        Optional lower force limit, N.
    clock : callable
        Monotonic clock in s (injected for tests).
    monitor : bool
        Run the watchdog thread (only when ``watchdog_s`` is set).

    Attributes
    ----------
    events : list of dict
        One dict per notable event: ``k``, ``t_s``, ``kind``, ``detail`` (plus ``duty`` for the
        safe stop). Put them on ``/rig/events`` and into the manifest.
    tripped : SafetyAbort or None
        The abort once the supervisor has tripped.
    breach_sample : Sample or None
        The sample that violated a limit (the runner never receives it from ``step``).
    stop_sample : Sample or None
        The sample at the end of the safe-stop period (duty 0), if the rig answered.
    """

    def __init__(self, rig: Rig, *, force_max_n: float, pressure_max_pa: float, stroke_min_m: float,
                 stroke_max_m: float, watchdog_s: float | None = None, force_min_n: float = -math.inf,
                 clock: Callable[[], float] = time.monotonic, monitor: bool = True) -> None:
        self.limits = SafetyLimits(force_max_n=force_max_n, pressure_max_pa=pressure_max_pa,
                                   stroke_min_m=stroke_min_m, stroke_max_m=stroke_max_m,
                                   watchdog_s=watchdog_s, force_min_n=force_min_n)
        self.rig = rig
        self.events: list[dict] = []
        self.tripped: SafetyAbort | None = None
        self.stop_sample: Sample | None = None
        self.breach_sample: Sample | None = None
        self._clock = clock
        self._last_sample: Sample | None = None
        self._last_time: float | None = None
        self._monitor = monitor and watchdog_s is not None
        self._lock = threading.RLock()
        self._armed = threading.Event()
        self._thread: threading.Thread | None = None

    @classmethod
    def from_limits(cls, rig: Rig, limits: SafetyLimits | Mapping[str, float | None], *,
                    clock: Callable[[], float] = time.monotonic, monitor: bool = True) -> SafetySupervisor:
        lim = as_limits(limits)
        return cls(rig, force_max_n=lim.force_max_n, pressure_max_pa=lim.pressure_max_pa,
                   stroke_min_m=lim.stroke_min_m, stroke_max_m=lim.stroke_max_m,
                   watchdog_s=lim.watchdog_s, force_min_n=lim.force_min_n, clock=clock, monitor=monitor)

    # --- Rig protocol -----------------------------------------------------------------------
    @property
    def ts_s(self) -> float:
        return self.rig.ts_s

    @property
    def rig_id(self) -> str:
        return self.rig.rig_id

    @property
    def equilibrium_duty(self) -> float:
        """The wrapped rig's equilibrium duty (AttributeError if it has none)."""
        if not isinstance(self.rig, HasEquilibrium):
            raise AttributeError(f"{type(self.rig).__name__} has no equilibrium_duty")
        return self.rig.equilibrium_duty

    # What the wrapped rig implements, checked once: a runtime protocol check costs 5-10 us on
    # Python 3.11 (every member looked up on the instance) and a run asks several times.
    @functools.cached_property
    def _counting_rig(self) -> CountsSamples | None:
        return self.rig if isinstance(self.rig, CountsSamples) else None

    @functools.cached_property
    def _self_paced_rig(self) -> SelfPaced | None:
        return self.rig if isinstance(self.rig, SelfPaced) else None

    @property
    def n_late(self) -> int:
        rig = self._counting_rig
        return 0 if rig is None else int(rig.n_late)

    @property
    def n_missing(self) -> int:
        rig = self._counting_rig
        return 0 if rig is None else int(rig.n_missing)

    @property
    def paced(self) -> bool:
        rig = self._self_paced_rig
        return False if rig is None else bool(rig.paced)

    def start(self, preload_n: float) -> Sample:
        with self._lock:
            if self.tripped is not None:
                raise self.tripped
            self._last_time = None
            sample = self.rig.start(preload_n)
            self._accept(sample)
            self._arm()
            return sample

    def step(self, duty: float) -> Sample:
        with self._lock:
            if self.tripped is not None:
                raise self.tripped
            self._check_watchdog()
            if not math.isfinite(duty):
                self._trip("non_finite", f"duty command {duty!r} is not finite", self._k_next())
            sample = self.rig.step(duty)
            self._accept(sample)
            return sample

    def accept(self, sample: Sample) -> None:
        """Check a sample the wrapped rig produced outside :meth:`step` (the compiled closed loop
        ran on it) exactly as :meth:`step` checks its samples: on a breach, trip (event, safe stop
        at duty 0 on the wrapped rig, :class:`SafetyAbort`)."""
        with self._lock:
            if self.tripped is not None:
                raise self.tripped
            self._accept(sample)

    def disarm(self) -> None:
        """Stop the watchdog thread (no more commands are expected); ``start`` re-arms it."""
        self._armed.clear()

    def close(self) -> None:
        self.disarm()
        self.rig.close()

    # --- internals --------------------------------------------------------------------------
    def _k_next(self) -> int:
        return self._last_sample.k + 1 if self._last_sample is not None else 0

    def _check_watchdog(self) -> None:
        """Trip if no command came within ``watchdog_s`` of the last sample (caller holds the lock)."""
        if self.limits.watchdog_s is None or self._last_time is None:
            return
        waited = self._clock() - self._last_time
        if waited > self.limits.watchdog_s:
            self._trip("watchdog", f"no command for {waited:.3f} s (watchdog {self.limits.watchdog_s} s)",
                       self._k_next())

    def _arm(self) -> None:
        if not self._monitor:
            return
        self._armed.set()
        if self._thread is None or not self._thread.is_alive():
            self._thread = threading.Thread(target=self._watch, name="safety-watchdog", daemon=True)
            self._thread.start()

    def _watch(self) -> None:
        """Watchdog thread: poll at a quarter of ``watchdog_s``; trip (duty 0) once it expires."""
        if self.limits.watchdog_s is None:
            return
        period = self.limits.watchdog_s / 4
        while self._armed.is_set() and self.tripped is None:
            time.sleep(period)
            if not self._lock.acquire(blocking=False):
                continue  # a step is in progress: not stalled
            try:
                if self._armed.is_set() and self.tripped is None:
                    self._check_watchdog()
            except SafetyAbort:
                pass  # recorded in tripped/events; the controller's next step raises it
            finally:
                self._lock.release()

    def _accept(self, sample: Sample) -> None:
        reason = self._violation(sample)
        self._last_sample = sample
        if reason is not None:
            self.breach_sample = sample
            self._trip(reason[0], reason[1], sample.k, t_s=sample.t_s)
        self._last_time = self._clock()

    def _violation(self, s: Sample) -> tuple[str, str] | None:
        lim = self.limits
        bad = [c for c in _CHECKED_CHANNELS if not math.isfinite(getattr(s, c))]
        if bad:
            return "non_finite", f"sample {s.k} has non-finite {', '.join(bad)}"
        if s.force_n > lim.force_max_n:
            return "force_limit", f"force {s.force_n:.1f} N > {lim.force_max_n:.1f} N"
        if s.force_n < lim.force_min_n:
            return "force_limit", f"force {s.force_n:.1f} N < {lim.force_min_n:.1f} N"
        p = max(s.pressure_a_pa, s.pressure_b_pa)
        if p > lim.pressure_max_pa:
            side = "A" if s.pressure_a_pa >= s.pressure_b_pa else "B"
            return "pressure_limit", f"pressure {side} {p:.4g} Pa > {lim.pressure_max_pa:.4g} Pa"
        if not lim.stroke_min_m <= s.position_m <= lim.stroke_max_m:
            return ("stroke_limit",
                    f"position {s.position_m:.4f} m outside [{lim.stroke_min_m}, {lim.stroke_max_m}] m")
        return None

    def _trip(self, reason: str, detail: str, k: int, *, t_s: float | None = None) -> None:
        """Safe stop: command duty 0 on the wrapped rig, record the event, raise SafetyAbort."""
        if t_s is None:
            t_s = self._last_sample.t_s + self.ts_s if self._last_sample is not None else 0.0
        logger.warning("safety stop at sample %d: %s: %s", k, reason, detail)
        event = {"k": int(k), "t_s": float(t_s), "kind": reason, "detail": detail}
        self.events.append(event)
        abort = SafetyAbort(reason, detail, int(k))
        self.tripped = abort
        self._armed.clear()
        try:
            stop_sample = self.rig.step(0.0)
            self.stop_sample = stop_sample
            self.events.append({"k": int(stop_sample.k), "t_s": float(stop_sample.t_s), "kind": "safe_stop",
                                "detail": f"duty 0 commanded after {reason}", "duty": 0.0})
        except (RigError, OSError) as exc:  # the rig may already be gone; the abort still stands
            logger.error("safe stop could not command duty 0: %s", exc)
            self.events.append({"k": int(k), "t_s": float(t_s), "kind": "safe_stop_failed",
                                "detail": f"duty 0 could not be commanded: {exc}", "duty": 0.0})
        raise abort
