"""Store speed: publish a 10 MB artefact, list 1000 versions as a DataFrame, a cache-hit lookup,
plus MCAP recording throughput (column channels in bulk, per-message JSON and its flush policy).

Run: python benchmarks/datasets_store.py  → benchmarks/results/datasets_store.json
Goals (DESIGN): listing 1000 versions < 50 ms, cache-hit lookup < 1 ms; MCAP write and read of
1 million samples on 3 channels (3 M messages, CRCs on) >= 200 000 messages/s each way.
``BENCH_MCAP_ONLY=1`` runs only the MCAP part. The machine load (``os.getloadavg``) is recorded.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from workbench.datasets import McapRecorder, Store, open_mcap, read_mcap

RESULTS = Path(__file__).resolve().parent / "results" / "datasets_store.json"
JS_DIR = Path(__file__).resolve().parents[1] / "tests" / "js"


def mcap_columns(tmp: Path, n_samples: int = 1_000_000) -> dict:
    """Write and read 1 M samples on 3 channels (force, duty, a 6-field state) from columns, CRCs on."""
    rng = np.random.default_rng(1)
    t0 = time.time_ns()
    t_ns = t0 + np.arange(n_samples, dtype=np.int64) * 1_000_000
    force = rng.normal(size=n_samples) * 1e4
    duty = np.clip(rng.normal(size=n_samples) * 0.3, -1, 1)
    state = {name: rng.normal(size=n_samples) for name in ("pressure_a_pa", "pressure_b_pa", "current_a",
                                                           "speed_rad_s", "position_m", "supply_power_w")}
    path = tmp / "columns.mcap"
    load_before = os.getloadavg()
    t_start = time.perf_counter()
    with McapRecorder(path, session={"bench": "columns"}, start_ns=t0) as rec:
        n = rec.write_columns("/rig/load_cell/force", t_ns, {"force_n": force}, units={"force_n": "N"})
        n += rec.write_columns("/rig/command/duty", t_ns, {"duty": duty}, units={"duty": "1"})
        n += rec.write_columns("/rig/actuator/state", t_ns, state)
    write_s = time.perf_counter() - t_start
    t_start = time.perf_counter()
    opened = open_mcap(path)
    open_s = time.perf_counter() - t_start
    frames = {topic: opened[topic] for topic in opened}
    read_s = time.perf_counter() - t_start
    assert all(len(df) == n_samples for df in frames.values())
    assert np.array_equal(frames["/rig/load_cell/force"]["force_n"].to_numpy(), force)
    t_start = time.perf_counter()
    one = open_mcap(path)["/rig/load_cell/force"]
    one_s = time.perf_counter() - t_start
    out = {
        "n_samples": n_samples, "n_channels": 3, "n_messages": n, "file_bytes": path.stat().st_size,
        "n_chunks": opened.n_chunks, "crcs": "chunk + data section + summary (written and checked)",
        "write_s": write_s, "write_messages_per_s": n / write_s,
        "read_all_s": read_s, "read_messages_per_s": n / read_s, "open_and_check_s": open_s,
        "read_one_topic_s": one_s, "read_one_topic_messages_per_s": len(one) / one_s,
        "goal_messages_per_s": 200_000, "loadavg_before": load_before, "loadavg_after": os.getloadavg(),
    }
    node = shutil.which("node")
    if node and (JS_DIR / "node_modules" / "@mcap" / "core").is_dir():
        run = subprocess.run([node, str(JS_DIR / "read_mcap.mjs"), str(path)], capture_output=True, text=True,
                             timeout=600, cwd=JS_DIR)
        result = json.loads(run.stdout or "{}")
        indexed = result.get("indexed", {})
        out["npm_mcap_core_check"] = {"ok": bool(result.get("ok")), "error": result.get("error"),
                                      "messages": sum(indexed.get("messages_per_topic", {}).values()),
                                      "log_times_absolute": indexed.get("log_times_absolute"),
                                      "duplicate_schemas": indexed.get("duplicate_schemas")}
    return out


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
        out["mcap_columns_1M_samples_3_channels"] = mcap_columns(Path(tmp))
        if os.environ.get("BENCH_MCAP_ONLY"):  # update that entry of the last full results
            merged = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
            merged.update(out)
            RESULTS.parent.mkdir(parents=True, exist_ok=True)
            RESULTS.write_text(json.dumps(merged, indent=2) + "\n")
            print(json.dumps(out, indent=2))
            return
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
        first = store.catalog()["id"].iloc[0]
        prefix = first[: first.index("-") + 7]  # the stage prefix and 6 hex digits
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
                                         "n_flushes": rec.n_flushes, "file_bytes": path.stat().st_size,
                                         "encoding": "json, one message at a time"}
        t0 = time.perf_counter()
        data = read_mcap(path)
        dt = time.perf_counter() - t0
        out["mcap_read_validated"] = {"messages_per_s": sum(data.message_counts.values()) / dt,
                                      "n_messages": sum(data.message_counts.values())}
        out["loadavg_end"] = os.getloadavg()
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
