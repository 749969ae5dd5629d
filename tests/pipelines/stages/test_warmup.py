"""The background compilation of the design's kernels on a first run (cold numba cache)."""

from __future__ import annotations

import os
import time

from workbench.pipelines.stages import warmup


def test_a_cold_cache_is_filled_in_the_background_and_then_seen_as_warm(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert warmup.cache_is_cold()
    assert warmup.start()           # a real process compiling the bound kernels into the empty cache
    assert warmup.start()           # already running: not a second one
    waited = warmup.wait()
    assert waited > 0 and warmup.wait() == 0.0
    names = {p.name.split("-")[0] for p in (tmp_path / "numba").rglob("*.nbi")}
    assert {f"_bounds.{k}" for k in warmup.KERNELS} <= names
    assert not warmup.cache_is_cold()
    assert not warmup.start()       # warm: nothing launched


def test_an_index_older_than_its_source_is_cold_and_stop_ends_a_running_compilation(tmp_path, monkeypatch):
    import importlib.util
    from pathlib import Path

    cache = tmp_path / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))
    source = Path(importlib.util.find_spec(warmup.MODULE).origin)
    cache.mkdir()
    for k in warmup.KERNELS:
        f = cache / f"{source.stem}.{k}-1.py311.nbi"
        f.write_bytes(b"")
        old = source.stat().st_mtime - 60
        os.utime(f, (old, old))
    assert warmup.cache_is_cold()   # stale: numba would recompile
    for f in cache.iterdir():
        os.utime(f, None)
    assert not warmup.cache_is_cold()
    (cache / f"{source.stem}.{warmup.KERNELS[0]}-1.py311.nbi").unlink()
    assert warmup.cache_is_cold()
    assert warmup.start()
    t0 = time.perf_counter()
    warmup.stop()                   # terminated at once, not waited for
    assert time.perf_counter() - t0 < 10 and warmup.wait() == 0.0
