"""Compile the design's numba kernels in the background of a first ``workbench run``.

numba compiles a kernel the first time it is called and keeps the machine code in its on-disk
cache; on a fresh clone the first ``workbench run`` pays every compilation, and the QFT bound
kernels (two parallel ones among them) are most of it: about 20 s of CPU. They are needed only
when the design stage starts, after the acquisition and the identification, which keep one core
busy. So :func:`start` launches, when their cache is empty, one background process (the script
:data:`COMPILER`) that compiles them by computing the bounds of a small problem: the same
kernels with the same argument types as a real design, written to the same cache. The campaign
has the design and the validate stage call :func:`wait` for their phase before they compute
(they then load the kernels from the cache instead of compiling them a second time; a cache hit
does not wait) and calls :func:`stop` at its end. No stage imports this module: its strings name the rig's closed loop,
which the provenance scanner counts as an import, and the design's code version must not cover
the rig.

Whether the cache is empty is read from numba's index files next to the module (or under
``NUMBA_CACHE_DIR``), without importing numba: a warm start pays nothing for the check. The
check errs towards "warm" (no background process, the behaviour without this module).
"""

from __future__ import annotations

import importlib.util
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

log = logging.getLogger(__name__)

#: The kernels whose cache decides, by module: the two parallel bound kernels (the longest to
#: compile) and the parallel closed-loop batch kernel the validate stage runs its scenarios in.
KERNELS: dict[str, tuple[str, ...]] = {"workbench.design._bounds": ("_quad_kernel", "_tracking_kernel"),
                                       "workbench.rig.closed_loop": ("_run_batch",)}

#: The script the background process runs (named, not imported: the design stage's code version,
#: which covers what this module imports, must not include the rig's closed loop it compiles).
COMPILER = "workbench.pipelines.stages._compile_kernels"

#: The phases of the background compilation, in its order: the script prints each name when
#: that phase's kernels are in the cache.
PHASES = ("design", "validate")

_proc: subprocess.Popen | None = None
_done: set[str] = set()   # the phases the running compilation has reported


def _index_files(source: Path, kernel: str) -> list[Path]:
    """numba's index files of ``kernel``: under ``NUMBA_CACHE_DIR`` when it is set, else in the
    ``__pycache__`` next to the source or, where that is not writable, in the user-wide cache."""
    pattern = f"{source.stem}.{kernel}-*.nbi"
    cache_dir = os.environ.get("NUMBA_CACHE_DIR")
    if cache_dir:
        return list(Path(cache_dir).rglob(pattern)) if Path(cache_dir).is_dir() else []
    found = list((source.parent / "__pycache__").glob(pattern))
    user_wide = Path.home() / ".cache" / "numba"
    if not found and user_wide.is_dir():
        found = list(user_wide.rglob(pattern))
    return found


def cache_is_cold() -> bool:
    """True when some kernel of :data:`KERNELS` has no cache index newer than its source file."""
    for module, kernels in KERNELS.items():
        spec = importlib.util.find_spec(module)
        if spec is None or not spec.origin:
            return False
        source = Path(spec.origin)
        try:
            mtime = source.stat().st_mtime
            if any(not any(f.stat().st_mtime >= mtime for f in _index_files(source, k)) for k in kernels):
                return True
        except OSError:
            return False
    return False


def start() -> bool:
    """Launch the background compilation if the kernels' cache is cold; True if launched."""
    global _proc, _done
    if _proc is not None and _proc.poll() is None:
        return True
    if not cache_is_cold():
        return False
    _done = set()
    _proc = subprocess.Popen([sys.executable, "-m", COMPILER], stdin=subprocess.DEVNULL,
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    log.info("numba cache cold: compiling the design's kernels in the background (pid %d)", _proc.pid)
    return True


def wait(phase: str = "validate") -> float:
    """Wait until the kernels of ``phase`` (:data:`PHASES`; the last one: all of them) of a
    background compilation started by :func:`start` are compiled (nothing to wait for if none
    runs); seconds waited."""
    global _proc
    if phase not in PHASES:
        raise ValueError(f"phase {phase!r}: one of {', '.join(PHASES)}")
    if _proc is None or phase in _done:
        return 0.0
    t0 = time.perf_counter()
    assert _proc.stdout is not None
    while phase not in _done:
        line = _proc.stdout.readline()
        if not line:   # the script ended
            break
        _done.add(line.strip())
    if phase in _done and phase != PHASES[-1]:
        waited = time.perf_counter() - t0
        log.info("waited %.1f s for the background compilation of the %s kernels", waited, phase)
        return waited
    code = _proc.wait()
    _proc = None
    waited = time.perf_counter() - t0
    if code:
        log.warning("the background compilation of the kernels failed (exit %d); the stages compile "
                    "them themselves", code)
    else:
        log.info("waited %.1f s for the background compilation of the %s kernels", waited, phase)
    return waited


def stop() -> None:
    """End a background compilation that is still running (nothing is lost: numba writes each
    kernel to its cache whole, and a kernel not written yet compiles when it is needed)."""
    global _proc
    if _proc is not None and _proc.poll() is None:
        _proc.terminate()
        try:
            _proc.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover
            _proc.kill()
            _proc.wait()
    _proc = None
