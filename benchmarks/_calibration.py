"""The benchmarks' measure of the machine's speed of the moment.

This project's machines are shared virtual ones whose speed varies by tens of percent from one
minute to the next, whatever the load average says. The benchmarks time this fixed pure-Python
loop beside what they measure and record it, so that a number can be read against the speed the
machine gave then (about 0.35 s in the fast phases of this project's 2-core machine, 0.6-0.7 s in
its slow ones).
"""

from __future__ import annotations

import subprocess
import sys

#: The loop, run as a fresh interpreter's top-level code (its own timer, no start-up in the time).
LOOP = "import time\nt=time.perf_counter()\ns=0\nfor i in range(3_000_000): s+=i*i\nprint(time.perf_counter()-t)"


def calibration_loop_s() -> float:
    """Seconds of :data:`LOOP` in a fresh interpreter."""
    return float(subprocess.run([sys.executable, "-c", LOOP], capture_output=True, text=True, check=True).stdout)
