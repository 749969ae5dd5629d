"""Test-wide settings: a deterministic hypothesis profile, the Agg backend, single-threaded BLAS.

Single-threaded BLAS, as the CLI uses (see ``workbench.pipelines.cli.app``): the matrices are small and
the machine has 2 cores, so threads only slow the fits down. Set before numpy is imported.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import settings  # noqa: E402

settings.register_profile("workbench", derandomize=True, deadline=None, print_blob=True)
settings.load_profile("workbench")
