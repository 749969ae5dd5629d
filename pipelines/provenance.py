"""Code versions for cache keys: a digest of the source a stage's result depends on.

A stage is a cache hit only when its inputs, parameters *and code* are unchanged. The code part
is the sha256 of the Python sources of the packages the stage runs (plus the distribution
version), so editing the identification code re-runs identification and everything after it,
while editing the README re-runs nothing.
"""

from __future__ import annotations

import functools
import hashlib
import platform
from importlib import import_module
from importlib.metadata import version as dist_version
from pathlib import Path

from workbench.pipelines.cli import DIST_NAME

#: Packages whose source each stage's result depends on.
STAGE_PACKAGES: dict[str, tuple[str, ...]] = {
    "acquire": ("workbench.rig",),
    "identify": ("workbench.ident",),
    "design": ("workbench.design",),
    "validate": ("workbench.rig", "workbench.design"),
    "energy": ("workbench.rig", "workbench.design"),
    "report": ("workbench.pipelines",),
}


#: Pipeline modules (besides ``stage_<name>.py``) whose code changes a stage's results.
STAGE_FILES: dict[str, tuple[str, ...]] = {
    "validate": ("metrics.py", "scenarios.py"),
    "energy": ("energy.py",),
}


@functools.cache
def package_digest(package: str) -> str:
    """sha256 over the (relative path, bytes) of every ``.py`` file of ``package``."""
    mod = import_module(package)
    root = Path(mod.__file__).parent
    h = hashlib.sha256()
    for path in sorted(root.glob("*.py")):
        h.update(path.name.encode())
        h.update(b"\0")
        h.update(path.read_bytes())
    for path in sorted(root.glob("defaults/*.toml")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


@functools.cache
def code_version(stage: str) -> str:
    """``<dist version>+<12 hex of the stage's source digest>``, plus the stage's own module."""
    h = hashlib.sha256()
    for pkg in STAGE_PACKAGES[stage]:
        h.update(package_digest(pkg).encode())
    here = Path(__file__).parent
    for name in (f"stage_{stage}.py", *STAGE_FILES.get(stage, ())):
        if (here / name).exists():
            h.update((here / name).read_bytes())
    return f"{dist_version(DIST_NAME)}+{h.hexdigest()[:12]}"


def environment() -> dict[str, str]:
    """Versions of what computed a result, for manifests (not part of the cache key)."""
    out = {"python": platform.python_version(), "machine": platform.machine()}
    for name in ("numpy", "scipy", "control", "numba", "pandas", "pyarrow", "mcap"):
        try:
            out[name] = dist_version(name)
        except Exception:  # noqa: BLE001 - optional
            pass
    return out
