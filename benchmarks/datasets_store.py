"""Store speed: publish a 10 MB artefact, list 1000 versions as a DataFrame, a cache-hit lookup,
plus MCAP recording throughput and the flush policy's cost.

Run: python benchmarks/datasets_store.py  → benchmarks/results/datasets_store.json
Goals (DESIGN): listing 1000 versions < 50 ms, cache-hit lookup < 1 ms.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from workbench.datasets import McapRecorder, Store, read_mcap

RESULTS = Path(__file__).resolve().parent / "results" / "datasets_store.json"


def _timed(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return {"median_ms": 1e3 * statistics.median(times), "min_ms": 1e3 * min(times),
            "max_ms": 1e3 * max(times), "n": repeat}


def main() -> None:
    rng = np.random.default_rng(0)
    out: dict = {
        "what": "workbench.datasets Store and MCAP I/O timings",
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "python": sys.version.split()[0], "cpu_count": os.cpu_count()},
        "goals_ms": {"list_1000_versions": 50.0, "cache_hit_lookup": 1.0},
    }
    with tempfile.TemporaryDirectory(dir=os.environ.get("BENCH_TMP")) as tmp:
        store = Store(Path(tmp) / "store")
        blob = rng.bytes(10 * 2**20)

        def publish_blob(i=[0]):  # noqa: B006 - a counter, so every publish is new work
            i[0] += 1
            with store.draft("acquire", {"bench": "blob", "i": i[0]}, [], "bench") as d:
                d.write_bytes("blob.bin", blob)

        out["publish_10MB_bytes"] = _timed(publish_blob, 5)

        n = 10 * 2**20 // 16  # 10 MB of two float64 columns ≈ 655k rows
        df = pd.DataFrame({"t_ns": np.arange(n, dtype=np.int64) * 1_000_000, "force_n": rng.normal(size=n)})

        def publish_table(i=[0]):  # noqa: B006
            i[0] += 1
            with store.draft("acquire", {"bench": "table", "i": i[0]}, [], "bench") as d:
                d.write_table("samples", df, units={"force_n": "N"})

        out["publish_10MB_parquet_table"] = _timed(publish_table, 3)

        t0 = time.perf_counter()
        for i in range(1000 - 8):
            with store.draft("identify", {"bench": "many", "i": i}, [], "bench") as d:
                d.write_json("family", {"i": i})
        out["fill_992_small_versions_s"] = time.perf_counter() - t0
        assert len(store.catalog()) == 1000
        out["list_1000_versions_catalog"] = _timed(store.catalog, 20)
        out["list_1000_versions_catalog"]["n_versions"] = 1000
        params = {"bench": "many", "i": 500}
        assert store.find_cached("identify", params, [], "bench") is not None
        out["cache_hit_lookup_find_cached"] = _timed(lambda: store.find_cached("identify", params, [], "bench"),
                                                     200)
        prefix = store.catalog()["id"].iloc[0][:8]
        out["resolve_prefix"] = _timed(lambda: store.resolve(prefix), 50)
        out["verify_whole_store"] = _timed(lambda: store.verify(), 1)

        n_msg = 20_000
        path = Path(tmp) / "rec.mcap"
        for name, interval_ns in (("flush_every_0.2s", 200_000_000), ("flush_every_0.05s", 50_000_000),
                                  ("flush_every_1s", 1_000_000_000)):
            t0 = time.perf_counter()
            with McapRecorder(path, flush_interval_ns=interval_ns) as rec:
                for i in range(n_msg):
                    rec.write("/rig/load_cell/force", i * 1_000_000, {"force_n": float(i), "pressure_a_pa": 1e5})
            dt = time.perf_counter() - t0
            out[f"mcap_write_{name}"] = {"messages_per_s": n_msg / dt, "n_messages": n_msg,
                                         "n_flushes": rec.n_flushes, "file_bytes": path.stat().st_size}
        t0 = time.perf_counter()
        data = read_mcap(path)
        dt = time.perf_counter() - t0
        out["mcap_read_validated"] = {"messages_per_s": sum(data.message_counts.values()) / dt,
                                      "n_messages": sum(data.message_counts.values())}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
