"""The background compilation of the design's kernels on a first run (cold numba cache)."""

from __future__ import annotations

import os
import signal

from workbench.pipelines.stages import warmup


def test_a_cold_cache_is_filled_in_the_background_and_then_seen_as_warm(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert warmup.cache_is_cold()
    assert warmup.start()           # a real process compiling the bound kernels into the empty cache
    assert warmup.start()           # already running: not a second one
    assert warmup.wait("design") > 0 and warmup.wait("design") == 0.0   # the design's kernels first
    names = {p.name.split("-")[0] for p in (tmp_path / "numba").rglob("*.nbi")}
    assert {"_bounds._quad_kernel", "_bounds._tracking_kernel", "loopshape_objective._stable_rows",
            "loopshape_objective._first_stable"} <= names
    warmup.wait("validate")         # then the rest: the process has ended
    assert warmup.wait() == 0.0 and warmup._proc is None
    names = {p.name.split("-")[0] for p in (tmp_path / "numba").rglob("*.nbi")}
    assert {f"{m.rsplit('.', 1)[1]}.{k}" for m, ks in warmup.KERNELS.items() for k in ks} <= names
    assert not warmup.cache_is_cold()
    assert not warmup.start()       # warm: nothing launched


def test_an_index_older_than_its_source_is_cold_and_stop_ends_a_running_compilation(tmp_path, monkeypatch):
    import importlib.util
    from pathlib import Path

    cache = tmp_path / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))
    cache.mkdir()
    files = []
    for module, kernels in warmup.KERNELS.items():
        source = Path(importlib.util.find_spec(module).origin)
        for k in kernels:
            f = cache / f"{source.stem}.{k}-1.py311.nbi"
            f.write_bytes(b"")
            old = source.stat().st_mtime - 60
            os.utime(f, (old, old))
            files.append(f)
    assert warmup.cache_is_cold()   # stale: numba would recompile
    for f in files:
        os.utime(f, None)
    assert not warmup.cache_is_cold()
    files[-1].unlink()              # one kernel missing
    assert warmup.cache_is_cold()
    assert warmup.start()
    proc = warmup._proc
    warmup.stop()                   # terminated, not waited for to the end
    assert proc is not None and proc.returncode == -signal.SIGTERM and warmup.wait() == 0.0


def test_an_unknown_phase_is_refused():
    import pytest

    with pytest.raises(ValueError, match="one of design, validate"):
        warmup.wait("report")
