"""Independent starts of a local optimiser, side by side in forked processes.

The loop-shaping search and the prefilter design polish their best few sample points with
Nelder-Mead, one start after the other; the starts share nothing but the (read-only) problem,
so :func:`run_starts` runs them in ``workers`` processes at once and returns their results in
the order of the starts. The caller reduces them in that order, so the result is the same
for any number of workers (the same code on the same numbers, only in another process).

The processes are forked (``concurrent.futures`` with the ``fork`` start method): a child
inherits the problem, the imported modules and the numba functions already loaded instead of
importing and unpickling them again (about 2 s per process on this project's 2-core machines,
against a few seconds of work per start). The problem is handed over as a module global set
just before the pool forks; only the start's arguments and its result cross the pipe. Where
``fork`` does not exist, with one worker, or with a single start, the starts run in this process.
The report and the validate stage draw their figures with it too
(``workbench.pipelines.figures.png.render_all``). It is for a handful of independent pieces of
a few seconds each inside one process; work that outgrows one process (the Monte-Carlo sweeps)
runs on Dask.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

R = TypeVar("R")

#: The problem the forked workers read (set only while a pool runs).
_PROBLEM: Any = None


def default_workers() -> int:
    """The CPUs this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover  (platforms without affinity)
        return max(1, os.cpu_count() or 1)


def _call(task: Callable[..., R], args: tuple) -> R:
    return task(_PROBLEM, *args)


def run_starts(task: Callable[..., R], problem: Any, starts: Sequence[tuple], *, workers: int = 1,
               done: Callable[[int], None] | None = None) -> list[R]:
    """``[task(problem, *args) for args in starts]``, in up to ``workers`` forked processes.

    ``task`` must be a module-level function (it is sent to the workers by name); ``done(n)``
    is called in this process after each finished start with the number finished so far.
    """
    global _PROBLEM
    n_workers = min(int(workers), len(starts))
    if n_workers <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        out = []
        for i, args in enumerate(starts, 1):
            out.append(task(problem, *args))
            if done is not None:
                done(i)
        return out
    _PROBLEM = problem
    try:
        with ProcessPoolExecutor(max_workers=n_workers, mp_context=multiprocessing.get_context("fork")) as pool:
            futures = [pool.submit(_call, task, tuple(args)) for args in starts]
            for i, _ in enumerate(as_completed(futures), 1):
                if done is not None:
                    done(i)
            return [f.result() for f in futures]
    finally:
        _PROBLEM = None
