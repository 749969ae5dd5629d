"""SIGKILL in the middle of a publish: the catalog stays intact, nothing is half visible, gc cleans up."""

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest

from workbench.datasets import Store, UnknownIdError

CHILD = textwrap.dedent("""
    import os, sys, time
    import numpy as np, pandas as pd
    from workbench.datasets import Store
    from workbench.datasets import store as store_module

    root, kill_at, ready = sys.argv[1], sys.argv[2], sys.argv[3]

    def signal_and_wait(where):
        if where == kill_at:
            with open(ready, "w") as f:
                f.write(where)
            time.sleep(120)  # the parent kills us here

    store_module._phase = signal_and_wait
    store = Store(root)
    rng = np.random.default_rng(1)
    with store.draft("acquire", {"n_mb": 24, "seed": 1}, [], "crash-test") as d:
        n = 200_000
        d.write_table("samples", pd.DataFrame({"t_ns": np.arange(n, dtype=np.int64),
                                               "force_n": rng.normal(size=n)}), units={"force_n": "N"})
        with open(d.new_path("big.bin"), "wb") as f:
            for i in range(24):
                f.write(rng.bytes(1 << 20))
                if i == 12:
                    f.flush()
                    signal_and_wait("writing")
    print(d.id)
""")

PARAMS = {"n_mb": 24, "seed": 1}


def _run_child(tmp_path, kill_at):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    ready = tmp_path / f"ready-{kill_at}"
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path / "store"), kill_at, str(ready)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if kill_at == "never":
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        return out.strip()
    deadline = time.monotonic() + 300
    while not ready.exists():
        if proc.poll() is not None:
            pytest.fail(f"child ended before reaching {kill_at}: {proc.stderr.read()}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"child never reached {kill_at}")
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    return None


@pytest.mark.slow
@pytest.mark.parametrize("kill_at", ["writing", "files-synced", "objects-in-place", "rows-inserted"])
def test_sigkill_during_publish(tmp_path, kill_at):
    _run_child(tmp_path, kill_at)
    root = tmp_path / "store"
    db = sqlite3.connect(root / "catalog.sqlite")
    assert db.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
    assert db.execute("SELECT count(*) FROM versions").fetchone() == (0,)
    assert db.execute("SELECT count(*) FROM artefacts").fetchone() == (0,)
    db.close()

    store = Store(root)
    expected_id = store.version_id("acquire", PARAMS, [], "crash-test")
    assert store.catalog().empty
    with pytest.raises(UnknownIdError):
        store.resolve(expected_id)
    leftovers = list((root / "tmp").iterdir()) + [p for p in (root / "objects").rglob("*") if p.is_file()]
    assert leftovers  # the killed publisher did leave something behind ...
    report = store.gc()
    assert report.temp  # ... its draft ...
    if kill_at in ("objects-in-place", "rows-inserted"):
        assert len(report.objects) == 3  # samples.parquet, big.bin, manifest.json were renamed in
    assert list((root / "tmp").iterdir()) == []
    assert [p for p in (root / "objects").rglob("*") if p.is_file()] == []
    assert store.verify().ok

    published = _run_child(tmp_path, "never")
    assert published == expected_id
    store = Store(root)
    assert store.catalog()["id"].tolist() == [expected_id]
    assert store.load(expected_id).files["big.bin"].stat().st_size == 24 << 20
    assert store.verify().ok
    assert store.gc().objects == []
