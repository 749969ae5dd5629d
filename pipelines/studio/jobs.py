"""Long computations of the studio as background jobs: progress while they run, and cancel.

"Shape automatically from here" runs the design stage's loop-shaping search
(:func:`workbench.design.loopshape`, the same call as :mod:`workbench.pipelines.stages.design`
makes) from the page's current G: its integrators, zeros and poles become the search's
structure and its starting shape (:func:`workbench.pipelines.studio.problem.shape_start`). The
search reports its progress through its ``progress`` callback; cancelling makes that callback
raise, which abandons the search at its next report (the Sobol sample, each Nelder-Mead start).
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from workbench.pipelines.errors import PipelineError

#: Search budgets: ``full`` is the design stage's own search; ``quick`` a reduced one that
#: finishes in seconds (a small Sobol sample, one Nelder-Mead start, one round, the extra
#: bounds between the design frequencies left out).
BUDGETS: dict[str, dict[str, Any]] = {
    "full": {},
    "quick": {"method": "sobol_nm", "n_init": 64, "n_starts": 1, "maxfev": 150, "n_extra_omega": 0,
              "max_rounds": 1},
}
#: finished jobs kept for their results
KEEP_JOBS = 16


class Cancelled(Exception):  # noqa: N818 - what happened, not an error of the caller
    """Raised inside a job's progress callback once the job was cancelled."""


class JobBusyError(PipelineError):
    """A job is running already (one at a time: the machine has few cores)."""


class UnknownJobError(PipelineError):
    """No job of that id."""


@dataclass
class Job:
    id: str
    kind: str
    state: str = "running"  # running, done, failed, cancelled
    step: str = "starting"
    fraction: float = 0.0
    started: float = field(default_factory=time.monotonic)
    elapsed_s: float = 0.0
    result: dict[str, Any] | None = None
    error: str | None = None
    cancel: threading.Event = field(default_factory=threading.Event)

    def to_dict(self) -> dict[str, Any]:
        elapsed = self.elapsed_s if self.state != "running" else time.monotonic() - self.started
        return {"id": self.id, "kind": self.kind, "state": self.state, "step": self.step,
                "fraction": self.fraction, "elapsed_s": elapsed, "result": self.result, "error": self.error}


class Jobs:
    """The studio's background jobs (at most one running)."""

    def __init__(self, domain_errors: Callable[[], tuple[type[BaseException], ...]]) -> None:
        self._lock = threading.Lock()
        self._jobs: dict[str, Job] = {}
        self._domain_errors = domain_errors

    def start(self, kind: str, work: Callable[[Callable[[str, float], None]], dict[str, Any]]) -> Job:
        """Run ``work(progress)`` in a thread; ``progress(step, fraction)`` records where it is and
        raises :class:`Cancelled` once the job is cancelled."""
        with self._lock:
            busy = [j for j in self._jobs.values() if j.state == "running"]
            if busy:
                raise JobBusyError(f"job {busy[0].id} ({busy[0].kind}) is running: wait for it or cancel it")
            job = Job(secrets.token_hex(6), kind)
            self._jobs[job.id] = job
            done = [k for k, j in self._jobs.items() if j.state != "running"]
            for k in done[: max(0, len(self._jobs) - KEEP_JOBS)]:
                del self._jobs[k]

        def progress(step: str, fraction: float) -> None:
            if job.cancel.is_set():
                raise Cancelled()
            job.step, job.fraction = step, float(fraction)

        def run() -> None:
            try:
                result = work(progress)
                if job.cancel.is_set():
                    raise Cancelled()
                job.result, job.state, job.fraction, job.step = result, "done", 1.0, "done"
            except Cancelled:
                job.state, job.step = "cancelled", "cancelled"
            except self._domain_errors() as exc:
                job.state, job.error = "failed", str(exc)
            except Exception as exc:  # a job's thread must not die silently
                job.state, job.error = "failed", f"internal error: {type(exc).__name__}"
            finally:
                job.elapsed_s = time.monotonic() - job.started

        threading.Thread(target=run, name=f"studio-job-{job.id}", daemon=True).start()
        return job

    def get(self, job_id: str) -> Job:
        job = self._jobs.get(job_id)
        if job is None:
            raise UnknownJobError(f"no job {job_id!r}")
        return job

    def cancel_all(self) -> None:
        for job in list(self._jobs.values()):
            job.cancel.set()

    def cancel(self, job_id: str) -> Job:
        job = self.get(job_id)
        job.cancel.set()
        return job


def auto_shape(problem: Any, elements: list[dict[str, Any]], budget: str, seed: int,
               progress: Callable[[str, float], None]) -> dict[str, Any]:
    """The loop-shaping search from ``elements`` over ``problem``'s bounds; G of the result as
    elements, its cost and the search's own dense check."""
    from workbench.design import loopshape
    from workbench.pipelines.studio.problem import shape_start

    if budget not in BUDGETS:
        raise PipelineError(f"budget {budget!r}: one of {', '.join(BUDGETS)}")
    st, sp = shape_start(elements)
    res = loopshape(problem.bounds, problem.family, problem.spec, structure=st, seed=seed, start=sp,
                    progress=progress, **BUDGETS[budget])
    g: list[dict[str, Any]] = [{"kind": "gain", "k": res.gain}]
    if st.n_integrators:
        g.append({"kind": "integrator", "n": st.n_integrators})
    g += [{"kind": "real_zero", "w": w} for w in res.shape.real_zeros]
    g += [{"kind": "complex_zero", "wn": wn, "zeta": z} for wn, z in res.shape.complex_zeros]
    g += [{"kind": "real_pole", "w": w} for w in res.shape.real_poles]
    g += [{"kind": "complex_pole", "wn": wn, "zeta": z} for wn, z in res.shape.complex_poles]
    return {"G": g, "budget": budget, "noise_rms_gain_duty_per_n": res.cost, "hf_gain_duty_per_n": res.hf_gain,
            "passed": None if res.check is None else res.check.passed,
            "failed_specs": [] if res.check is None else [r.spec for r in res.check.failed()],
            "n_evals": res.n_evals, "rounds": res.rounds, "search_s": res.elapsed_s}
