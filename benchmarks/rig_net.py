"""Benchmark of the TCP rig protocol over loopback.

Measures, with a LinearRig served by ``ServerThread`` on 127.0.0.1:
* lockstep: round-trip time of one period (client ``step`` = command frame out, sample frame back),
  percentiles, and samples/s;
* frame sizes of the JSON command and sample frames, and what a fixed binary struct would take,
  with the encode+decode cost of each (the reason for the JSON choice);
* realtime pace: held (late) and missing counts for a client that keeps up, and the pacing error.

Writes benchmarks/results/rig_net.json. Run: ``python benchmarks/rig_net.py``.
"""

from __future__ import annotations

import json
import os
import platform
import struct
import time
from pathlib import Path

import numpy as np

from workbench.rig.base import Sample
from workbench.rig.linear import LinearRig
from workbench.rig.net import NetworkRig, ServerThread, decode_payload, encode_frame, sample_message

N_LOCKSTEP = 5000
N_REALTIME = 300
K, T1, T2 = 11310.0, 0.13, 6.8


def factory(setup: dict) -> LinearRig:
    return LinearRig(K, T1, T2, seed=int(setup.get("seed", 0)))


def lockstep() -> dict:
    with ServerThread(factory) as srv:
        rig = NetworkRig(srv.url, setup={"seed": 1})
        rig.start(5000.0)
        duty = 0.44 + 0.05 * np.sin(np.arange(N_LOCKSTEP) / 10.0)
        rtt = np.empty(N_LOCKSTEP)
        t_all = time.perf_counter()
        for i, u in enumerate(duty):
            t0 = time.perf_counter()
            rig.step(float(u))
            rtt[i] = time.perf_counter() - t0
        total = time.perf_counter() - t_all
        rig.close()
    local = LinearRig(K, T1, T2, seed=1)
    local.start(5000.0)
    t0 = time.perf_counter()
    for u in duty:
        local.step(float(u))
    t_local = (time.perf_counter() - t0) / N_LOCKSTEP
    us = rtt * 1e6
    return {"n_periods": N_LOCKSTEP, "rtt_us": {"median": float(np.median(us)), "p90": float(np.percentile(us, 90)),
                                               "p99": float(np.percentile(us, 99)), "max": float(us.max()),
                                               "mean": float(us.mean())},
            "samples_per_s": N_LOCKSTEP / total, "in_process_step_us": t_local * 1e6}


def frames() -> dict:
    s = Sample(k=123456, t_s=1234.56, duty=0.4489980439187755, force_n=5000.5, pressure_a_pa=4128675.0236995732,
               pressure_b_pa=199735.2618695867, current_a=8.23071983037041, speed_rad_s=187.09162804756122,
               position_m=0.12000000000000001, supply_power_w=88.69385049311495)
    sample_frame = encode_frame(sample_message(s))
    command_frame = encode_frame({"type": "command", "k": 123456, "duty": 0.4489980439187755})
    binary = struct.Struct(">IBqB9d")  # length, type, k, held, 9 float64 channels
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        decode_payload(encode_frame(sample_message(s))[4:])
    t_json = (time.perf_counter() - t0) / n
    vals = [getattr(s, c) for c in Sample.field_names()[1:]]
    t0 = time.perf_counter()
    for _ in range(n):
        binary.unpack(binary.pack(binary.size - 4, 2, s.k, 0, *vals))
    t_bin = (time.perf_counter() - t0) / n
    return {"sample_frame_bytes_json": len(sample_frame), "command_frame_bytes_json": len(command_frame),
            "sample_frame_bytes_binary_struct": binary.size,
            "sample_encode_decode_us_json": t_json * 1e6, "sample_encode_decode_us_binary_struct": t_bin * 1e6}


def realtime() -> dict:
    with ServerThread(factory, pace="realtime") as srv:
        rig = NetworkRig(srv.url)
        rig.start(5000.0)
        arrivals = np.empty(N_REALTIME)
        t0 = time.perf_counter()
        for i in range(N_REALTIME):
            rig.step(0.45)
            arrivals[i] = time.perf_counter() - t0
        rig.close()
    period = np.diff(arrivals) * 1e3
    return {"n_periods": N_REALTIME, "ts_s": 0.01, "n_late": rig.n_late, "n_missing": rig.n_missing,
            "server_stats": rig.server_stats, "period_ms": {"mean": float(period.mean()), "std": float(period.std()),
                                                           "min": float(period.min()), "max": float(period.max())}}


def main() -> None:
    result = {
        "benchmark": "rig_net",
        "what": "TCP rig protocol v1 over loopback (127.0.0.1), LinearRig served by ServerThread in-process",
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "processor": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
                    "load_avg": os.getloadavg()},
        "lockstep": lockstep(),
        "frames": frames(),
        "realtime": realtime(),
    }
    out = Path(__file__).resolve().parent / "results" / "rig_net.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(out)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
