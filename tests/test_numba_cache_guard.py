"""The test session drops numba's cached kernels of a package whose sources changed (tests/conftest.py).

numba keys a cached function on its own file only: a kernel of ``rig/model.py`` that inlined
``rig/hydraulics.py`` is loaded from the cache even after ``hydraulics.py`` changed, and the tests
would pass against the old code. The guard stamps each kernel package's sources next to its cache.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest


def _guard():
    spec = importlib.util.spec_from_file_location("workbench_tests_conftest", Path(__file__).parent / "conftest.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_cache_is_dropped_when_a_source_of_its_package_changes(tmp_path) -> None:
    guard = _guard()
    pkg = tmp_path / "pkg"
    cache = pkg / "__pycache__"
    cache.mkdir(parents=True)
    (pkg / "hydraulics.py").write_text("LIMIT = 22.0\n")
    (pkg / "model.py").write_text("def f(): ...\n")
    nbi, nbc, pyc = cache / "model.f-1.py311.nbi", cache / "model.f-1.py311.1.nbc", cache / "model.cpython-311.pyc"
    for f in (nbi, nbc, pyc):
        f.write_bytes(b"cached")
    # no stamp: the cache's sources are unknown, so it goes (the byte-code stays)
    assert guard.drop_stale_numba_cache(pkg) is True
    assert not nbi.exists() and not nbc.exists() and pyc.exists()
    nbi.write_bytes(b"cached")
    assert guard.drop_stale_numba_cache(pkg) is False and nbi.exists()   # same sources: kept
    (pkg / "hydraulics.py").write_text("LIMIT = 15.0\n")                   # another module changed
    assert guard.drop_stale_numba_cache(pkg) is True and not nbi.exists()
    assert guard.drop_stale_numba_cache(pkg) is False                      # stamped again


@pytest.mark.skipif(bool(os.environ.get("NUMBA_CACHE_DIR")), reason="the cache is elsewhere and not guarded")
def test_this_session_stamped_the_kernel_packages() -> None:
    guard = _guard()
    for name in guard.NUMBA_PACKAGES:
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.origin is not None
        pkg = Path(spec.origin).parent
        stamp = pkg / "__pycache__" / "workbench-numba-sources.sha256"
        assert stamp.read_text().strip() == guard.sources_stamp(pkg)
