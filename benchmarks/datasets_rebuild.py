"""Cost of the store's safety nets: rebuilding a lost catalog, verify's unreferenced-object scan,
and a cache-hit publish that re-hashes the version's objects (the repair check).

Run: python benchmarks/datasets_rebuild.py  → benchmarks/results/datasets_rebuild.json
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from workbench.datasets import Store

RESULTS = Path(__file__).resolve().parent / "results" / "datasets_rebuild.json"
N_VERSIONS = 1000
PREFIXES = {"acquire": "acq", "identify": "idn"}


def main() -> None:
    rng = np.random.default_rng(0)
    out: dict = {
        "what": "workbench.datasets rebuild / verify / repair-check timings",
        "machine": {"platform": platform.platform(), "python": sys.version.split()[0],
                    "cpu_count": os.cpu_count(), "loadavg_at_start": os.getloadavg()},
        "n_versions": N_VERSIONS,
    }
    with tempfile.TemporaryDirectory(dir=os.environ.get("BENCH_TMP")) as tmp:
        root = Path(tmp) / "store"
        store = Store(root, stage_prefixes=PREFIXES)
        ids = []
        for i in range(N_VERSIONS):
            inputs = [ids[-1]] if i % 10 else []
            with store.draft("identify" if inputs else "acquire", {"i": i}, inputs, "bench") as d:
                d.write_bytes("data.bin", rng.bytes(4096))
                d.write_json("meta", {"i": i})
            ids.append(d.id)
        for i in range(0, N_VERSIONS, 50):
            store.tag(ids[i], f"t{i}")
        blob = rng.bytes(10 * 2**20)
        with store.draft("acquire", {"blob": True}, [], "bench") as d:
            d.write_bytes("blob.bin", blob)
        t0 = time.perf_counter()
        with store.draft("acquire", {"blob": True}, [], "bench") as again:
            again.write_bytes("blob.bin", blob)
        out["cache_hit_publish_10MB_with_repair_check_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        report = store.verify()
        out["verify_all_s"] = time.perf_counter() - t0
        assert report.ok and not report.unreferenced
        before = store.catalog()["id"].tolist()
        store.close()
        n_objects = sum(1 for p in (root / "objects").rglob("*") if p.is_file())
        for suffix in ("", "-wal", "-shm"):
            (root / f"catalog.sqlite{suffix}").unlink(missing_ok=True)
        t0 = time.perf_counter()
        rebuilt = Store.rebuild(root, stage_prefixes=PREFIXES)
        out["rebuild_s"] = time.perf_counter() - t0
        out["n_objects"] = n_objects
        assert rebuilt.ok and Store.open(root).catalog()["id"].tolist() == before
        assert len(rebuilt.tags) == N_VERSIONS // 50
    out["loadavg_at_end"] = os.getloadavg()
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
