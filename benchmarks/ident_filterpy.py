"""Does filterpy earn its place? (a) KF + RTS smoothing of a low-SNR load cell, (b) drift tracking.

(a) Low-SNR record: the rig P2 (K 1.1e4, T1 0.13 s, T2 6.8 s), PRBS 8 bits, 0.3 s bits, 3 periods,
    but only +/-0.02 duty (output swing ~ +/-220 N) and 100 N rms load-cell noise. Per seed:
    rms error of the force signal (raw, KF-filtered, RTS-smoothed) against the noise-free force,
    and the parameter errors of fit_p2 on the raw and on the smoothed signal, with the reported
    sd (z = error / reported sd shows whether the reported uncertainty is honest).
(b) Drift: T2 jumps 6.8 -> 4.5 s (50 -> 75 kN/m) at mid-run; constant plants at 4.5, 6.8, 11.3 s.
    Detection rate, delay after the change and false alarms of track_plant over seeds.

Run: python benchmarks/ident_filterpy.py [--seeds 12]
Writes benchmarks/results/ident_filterpy.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from workbench.ident import discretise_zoh, fit_p2, smooth_force, steady_state_x0, track_plant
from workbench.ident.structures import ModelStructure, denominator, numerator
from workbench.rig.signals import prbs

TS = 0.01
K, T1 = 1.1e4, 0.13


def clean_force(u: np.ndarray, t2: float) -> np.ndarray:
    dm = discretise_zoh(numerator(K), denominator(ModelStructure.parse("P2"), {"t1_s": T1, "t2_s": t2}), TS)
    return dm.forced(u) + dm.free(steady_state_x0(K, T1, t2, float(np.mean(u))), u.size)


def switch_force(u: np.ndarray, t2a: float, t2b: float, n_sw: int) -> np.ndarray:
    P = ModelStructure.parse("P2")
    da = discretise_zoh(numerator(K), denominator(P, {"t1_s": T1, "t2_s": t2a}), TS)
    db = discretise_zoh(numerator(K), denominator(P, {"t1_s": T1, "t2_s": t2b}), TS)
    x = steady_state_x0(K, T1, t2a, 0.45)
    y = np.empty(u.size)
    for k in range(u.size):
        y[k] = x[0]
        d = da if k < n_sw else db
        x = d.phi @ x + d.g0 * u[k]
    return y


def part_a(seeds: int) -> dict:
    u = prbs(amplitude=0.02, ts_s=TS)
    t2 = 6.8
    y0 = clean_force(u, t2)
    noise = 100.0
    rows = []
    q = None
    for s in range(seeds):
        y = y0 + noise * np.random.default_rng(100 + s).standard_normal(u.size)
        t0 = time.perf_counter()
        sm = smooth_force(y, TS, meas_std=noise, rate_noise_psd=q)
        t_sm = time.perf_counter() - t0
        q = sm.rate_noise_psd  # maximum-likelihood value of the first seed, reused
        raw = fit_p2(u, y, TS)
        smo = fit_p2(u, sm.smoothed, TS)
        row = {"seed": s, "smooth_time_s": t_sm,
               "rms_raw_n": float(np.sqrt(np.mean((y - y0) ** 2))),
               "rms_filtered_n": float(np.sqrt(np.mean((sm.filtered - y0)[200:] ** 2))),
               "rms_smoothed_n": float(np.sqrt(np.mean((sm.smoothed - y0)[200:] ** 2)))}
        for tag, m in (("raw", raw), ("smoothed", smo)):
            for n, true in (("k", K), ("t1_s", T1), ("t2_s", t2)):
                row[f"{tag}_{n}_relerr"] = float((m.params[n] - true) / true)
                row[f"{tag}_{n}_z"] = float((m.params[n] - true) / m.std[n])
            row[f"{tag}_fit_percent"] = m.fit_percent
            row[f"{tag}_resid_white"] = m.residual.auto_passed
        rows.append(row)
    summ = {"snr_note": "output swing +/-220 N, noise 100 N rms", "seeds": seeds, "rate_noise_psd": q}
    for key in ("rms_raw_n", "rms_filtered_n", "rms_smoothed_n", "smooth_time_s"):
        summ[key] = float(np.mean([r[key] for r in rows]))
    for tag in ("raw", "smoothed"):
        for n in ("k", "t1_s", "t2_s"):
            errs = np.array([r[f"{tag}_{n}_relerr"] for r in rows])
            zs = np.array([r[f"{tag}_{n}_z"] for r in rows])
            summ[f"{tag}_{n}_rms_relerr"] = float(np.sqrt(np.mean(errs**2)))
            summ[f"{tag}_{n}_rms_z"] = float(np.sqrt(np.mean(zs**2)))
        summ[f"{tag}_resid_white_rate"] = float(np.mean([r[f"{tag}_resid_white"] for r in rows]))
    return {"summary": summ, "rows": rows}


def part_b(seeds: int) -> dict:
    u = prbs(ts_s=TS)
    n_sw = u.size // 2
    t_sw = n_sw * TS
    out: dict = {"change_time_s": t_sw, "switch": [], "constant": {}}
    y_sw = switch_force(u, 6.8, 4.5, n_sw)
    for s in range(seeds):
        y = y_sw + 2.0 * np.random.default_rng(200 + s).standard_normal(u.size)
        t0 = time.perf_counter()
        tr = track_plant(u, y, TS)
        out["switch"].append({"seed": s, "detected": tr.drift_detected, "delay_s": tr.drift_time_s - t_sw,
                              "time_s": time.perf_counter() - t0})
    for t2 in (4.5, 6.8, 11.3):
        y0 = switch_force(u, t2, t2, u.size)
        alarms = 0
        for s in range(seeds):
            tr = track_plant(u, y0 + 2.0 * np.random.default_rng(300 + s).standard_normal(u.size), TS)
            alarms += int(tr.drift_detected)
        out["constant"][str(t2)] = {"false_alarms": alarms, "runs": seeds}
    det = [r for r in out["switch"] if r["detected"]]
    out["summary"] = {"detection_rate": len(det) / seeds,
                      "mean_delay_s": float(np.mean([r["delay_s"] for r in det])) if det else None,
                      "max_delay_s": float(np.max([r["delay_s"] for r in det])) if det else None,
                      "false_alarm_rate": sum(v["false_alarms"] for v in out["constant"].values()) / (3 * seeds),
                      "mean_track_time_s": float(np.mean([r["time_s"] for r in out["switch"]]))}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=12)
    args = ap.parse_args()
    t0 = time.perf_counter()
    res = {"what": "filterpy: KF+RTS load-cell conditioning at low SNR, and ARX-KF drift tracking",
           "machine": {"platform": platform.platform(), "processor": platform.processor(),
                       "python": platform.python_version(), "cpu_count": os.cpu_count(),
                       "load_avg": os.getloadavg()},
           "a_smoothing": part_a(args.seeds), "b_drift": part_b(args.seeds)}
    res["wall_time_s"] = time.perf_counter() - t0
    path = Path(__file__).parent / "results" / "ident_filterpy.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=2, default=float))
    print(json.dumps({"a": res["a_smoothing"]["summary"], "b": res["b_drift"]["summary"]}, indent=2))


if __name__ == "__main__":
    main()
