"""Benchmark of the TCP rig protocol over loopback.

Measures, with a LinearRig served by ``ServerThread`` on 127.0.0.1 (protocol v2: the server runs
its own safety supervisor on every sample, with finite limits here so that every check runs):
* lockstep: round-trip time of one period (client ``step`` = command frame out, sample frame back),
  percentiles, and samples/s;
* the cost of the server-side supervisor per period (``SafetySupervisor`` + the ramp-capable
  actuator around the rig, against stepping the rig directly), as a fraction of the round trip;
* the handshake time of a correct client alone and with 100 idle connections open;
* the C reference rig side (``rig/c``, built with make if ``cc`` is there): its lockstep round trip;
* frame sizes of the JSON command and sample frames, and what a fixed binary struct would take,
  with the encode+decode cost of each (the reason for the JSON choice);
* realtime pace: held (late) and missing counts for a client that keeps up, and the pacing error.

Writes benchmarks/results/rig_net.json. Run: ``python benchmarks/rig_net.py``.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import socket
import struct
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from workbench.rig.base import Sample
from workbench.rig.linear import LinearRig
from workbench.rig.net import (
    NetworkRig,
    ServerThread,
    _Actuator,
    decode_payload,
    encode_frame,
    sample_message,
)
from workbench.rig.safety import SafetyLimits, SafetySupervisor

N_LOCKSTEP = 5000
N_REALTIME = 300
K, T1, T2 = 11310.0, 0.13, 6.8


#: Finite limits far from the experiment: every check runs, none trips.
LIMITS = SafetyLimits(force_max_n=1e6, force_min_n=-1e6, pressure_max_pa=1e9, stroke_min_m=-1.0, stroke_max_m=1.0)


def factory(setup: dict) -> LinearRig:
    return LinearRig(K, T1, T2, seed=int(setup.get("seed", 0)))


def _rtt(url: str, n: int) -> np.ndarray:
    rig = NetworkRig(url, setup={"seed": 1})
    rig.start(5000.0)
    duty = 0.44 + 0.05 * np.sin(np.arange(n) / 10.0)
    rtt = np.empty(n)
    for i, u in enumerate(duty):
        t0 = time.perf_counter()
        rig.step(float(u))
        rtt[i] = time.perf_counter() - t0
    rig.close()
    return rtt * 1e6


def _pct(us: np.ndarray) -> dict:
    return {"median": float(np.median(us)), "p90": float(np.percentile(us, 90)),
            "p99": float(np.percentile(us, 99)), "max": float(us.max()), "mean": float(us.mean())}


def supervisor_cost(n: int = 20000) -> dict:
    """Per-period cost of the server-side supervisor: supervised stepping minus bare stepping."""
    duty = 0.44 + 0.05 * np.sin(np.arange(n) / 10.0)
    bare = LinearRig(K, T1, T2, seed=1)
    bare.start(5000.0)
    t0 = time.perf_counter()
    for u in duty:
        bare.step(float(u))
    t_bare = (time.perf_counter() - t0) / n
    act = _Actuator(LinearRig(K, T1, T2, seed=1), 0.1)
    sup = SafetySupervisor(act, force_max_n=LIMITS.force_max_n, pressure_max_pa=LIMITS.pressure_max_pa,
                           stroke_min_m=LIMITS.stroke_min_m, stroke_max_m=LIMITS.stroke_max_m,
                           force_min_n=LIMITS.force_min_n, monitor=False)
    act.supervisor = sup
    sup.start(5000.0)
    t0 = time.perf_counter()
    for u in duty:
        sup.step(float(u))
    t_sup = (time.perf_counter() - t0) / n
    return {"n_periods": n, "bare_step_us": t_bare * 1e6, "supervised_step_us": t_sup * 1e6,
            "supervisor_us": (t_sup - t_bare) * 1e6}


def handshakes(n_idle: int = 100, n: int = 20) -> dict:
    """Handshake (connect + hello + welcome) time of a correct client, alone and beside idle connections."""
    out = {}
    with ServerThread(factory) as srv:
        for label, idle_n in (("alone", 0), (f"with_{n_idle}_idle", n_idle)):
            idle = [socket.create_connection((srv.host, srv.port)) for _ in range(idle_n)]
            times = []
            for _ in range(n):
                t0 = time.perf_counter()
                rig = NetworkRig(srv.url, timeout_s=5.0)
                times.append(time.perf_counter() - t0)
                rig.close()
            for sock in idle:
                sock.close()
            out[label] = {"median_ms": float(np.median(times) * 1e3), "max_ms": float(np.max(times) * 1e3)}
    out["n_idle"] = n_idle
    return out


def c_rig(n: int) -> dict:
    source = Path(__file__).resolve().parents[1] / "rig" / "c"
    if shutil.which("cc") is None or shutil.which("make") is None:
        return {"skipped": "no cc/make"}
    with tempfile.TemporaryDirectory() as tmp:
        for f in source.iterdir():
            if f.suffix in (".c", ".h") or f.name == "Makefile":
                shutil.copy(f, tmp)
        subprocess.run(["make", "-C", tmp], check=True, capture_output=True)
        proc = subprocess.Popen([str(Path(tmp) / "workbench-rig"), "--port", "0"], stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True)
        try:
            url = proc.stdout.readline().strip() if proc.stdout else ""
            us = _rtt(url, n)
        finally:
            proc.terminate()
            proc.wait(10)
    return {"n_periods": n, "rtt_us": _pct(us), "samples_per_s": 1e6 / float(us.mean())}


def lockstep() -> dict:
    with ServerThread(factory, limits=LIMITS) as srv:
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
    with ServerThread(factory, pace="realtime", limits=LIMITS) as srv:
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
        "what": "TCP rig protocol v2 over loopback (127.0.0.1), LinearRig served by ServerThread in-process "
                "with the server-side safety supervisor on (finite limits)",
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "processor": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
                    "load_avg_start": os.getloadavg()},
        "lockstep": lockstep(),
        "supervisor": supervisor_cost(),
        "frames": frames(),
        "realtime": realtime(),
        "handshake": handshakes(),
        "c_rig_lockstep": c_rig(N_LOCKSTEP),
    }
    sup = result["supervisor"]
    sup["fraction_of_rtt_median"] = sup["supervisor_us"] / result["lockstep"]["rtt_us"]["median"]
    result["machine"]["load_avg_end"] = os.getloadavg()
    out = Path(__file__).resolve().parent / "results" / "rig_net.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(out)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
