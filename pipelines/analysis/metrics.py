"""Per-step metrics of a closed-loop recording (the validation table).

For every set-point step of a scenario: overshoot, 2 % settling time, 10-90 % rise time,
steady-state error, IAE, duty RMS and peak, time saturated, peak pressure, electrical energy, the
QFT envelope check (the response inside the step responses of Tl and Tu scaled to the step, for
steps that do not saturate), pass/fail against the spec, and a flag with the binding limit on steps
that the actuator cannot follow linearly (duty saturation, the relief valve, the end of the
stroke). Limited steps are reported, never hidden, and not counted as failures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.design.timeresp import step_metrics

#: Settling allowance after the fastest possible transit when the spec gives none (s).
DEFAULT_SETTLE_S = 1.5
#: Envelope tolerance, as a fraction of the step size (the issue's 2 %).
ENVELOPE_TOL = 0.02
#: Samples of the centred moving average applied before the envelope check (load-cell noise).
ENVELOPE_SMOOTH_SAMPLES = 5
#: The final part of a step window over which the steady-state error is averaged.
SSE_WINDOW_S = 0.5


@dataclass(frozen=True)
class Limits:
    duty_min: float
    duty_max: float
    relief_pressure_pa: float
    stroke_m: float
    overshoot_max: float = 0.10
    sse_max: float = 0.01


def smooth(y: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return y
    kernel = np.ones(n) / n
    pad = n // 2
    yp = np.pad(y, pad, mode="edge")
    return np.convolve(yp, kernel, mode="valid")[: len(y)]


def envelope_responses(tl, tu, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit step responses of Tl and Tu on the time axis ``t_s`` (from the step instant)."""
    import control

    _, yl = control.step_response(tl, T=t_s)
    _, yu = control.step_response(tu, T=t_s)
    return np.asarray(yl, dtype=float).ravel(), np.asarray(yu, dtype=float).ravel()


def step_rows(rec, steps, *, ts_s: float, limits: Limits, tl=None, tu=None, envelope_check: bool = False,
              base: dict | None = None, min_transit_s: list[float] | None = None,
              settle_s: float = DEFAULT_SETTLE_S, envelope=None) -> list[dict]:
    """One dict per step of ``steps`` = [(start sample, from N, to N), ...] in recording ``rec``.

    ``min_transit_s[i]`` is the shortest time in which the actuator can bring the force from the
    step's start to its target at all (full duty from rest, see
    ``workbench.pipelines.stages.validate.min_transit_time_s``). A step whose window is shorter than
    that transit plus the spec's settling time ``settle_s`` cannot physically be completed within
    its duration; if the response indeed did not settle, the step is slew-limited: its metrics are
    reported with the reason and it is not counted as a failure. A step that settled, or whose duty
    saturated only for part of the transit, is counted.

    ``envelope(t_s) -> (yl, yu)`` gives the unit step responses of Tl and Tu on ``t_s``
    (default :func:`envelope_responses` of ``tl`` and ``tu``; a sweep passes precomputed ones).
    """
    force = np.asarray(rec["force_n"], dtype=float)
    duty = np.asarray(rec["duty"], dtype=float)
    p_a = np.asarray(rec["pressure_a_pa"], dtype=float)
    p_b = np.asarray(rec["pressure_b_pa"], dtype=float)
    pos = np.asarray(rec["position_m"], dtype=float)
    power = np.asarray(rec["supply_power_w"], dtype=float)
    n = len(force)
    rows = []
    for i, (start, r_from, r_to) in enumerate(steps):
        stop = steps[i + 1][0] if i + 1 < len(steps) else n
        stop = min(stop, n)
        if start + 2 >= stop:  # the run ended (safety stop) before this step
            continue
        # sample k holds the duty applied over the period that ends at k: the step acts from k = start + 1
        sl = slice(start, stop)
        t = (np.arange(stop - start)) * ts_s
        y = force[sl]
        m = step_metrics(t, y, r_from, r_to, band=0.02)
        n_tail = max(1, int(round(SSE_WINDOW_S / ts_s)))
        sse_n = float(np.mean(y[-n_tail:]) - r_to)
        d = duty[start + 1:stop]
        at_limit = (d >= limits.duty_max - 1e-9) | (d <= limits.duty_min + 1e-9)
        t_sat = float(at_limit.sum() * ts_s)
        window_s = (stop - start) * ts_s
        transit = float("nan") if min_transit_s is None else float(min_transit_s[i])
        reasons = []
        # excused only when the physics forbids completing the step and the response indeed did not
        # settle within the window; a step that settled is always counted (and must pass)
        if transit + settle_s > window_s and not m.settling_time_s < window_s:
            reasons.append(f"slew-limited: full duty needs {transit:.2f} s to get there, + {settle_s:g} s to "
                           f"settle > the {window_s:.1f} s step")
        if np.nanmax(np.maximum(p_a[sl], p_b[sl])) >= 0.97 * limits.relief_pressure_pa:
            reasons.append("relief valve reached")
        if np.nanmax(pos[sl]) >= limits.stroke_m - 1e-3:
            reasons.append("end of stroke reached")
        limited = bool(reasons)
        step_n = r_to - r_from
        row = dict(base or {})
        row.update({
            "step": i,
            "t_start_s": float(rec["t_s"][start]),
            "from_n": float(r_from),
            "to_n": float(r_to),
            "step_n": float(step_n),
            "overshoot": m.overshoot,
            "settling_time_s": m.settling_time_s,
            "rise_time_s": m.rise_time_s,
            "sse_n": sse_n,
            "sse_rel": sse_n / abs(step_n) if step_n else float("nan"),
            "iae_n_s": m.iae,
            "duty_rms": float(np.sqrt(np.mean(d**2))),
            "duty_peak": float(np.max(np.abs(d))),
            "time_saturated_s": t_sat,
            "min_transit_s": transit,
            "peak_pressure_pa": float(np.nanmax(p_a[sl])),
            "energy_j": float(np.sum(np.maximum(power[start + 1:stop], 0.0)) * ts_s),
            "limited": limited,
            "limit_reason": "; ".join(reasons),
        })
        have_envelope = envelope is not None or (tl is not None and tu is not None)
        env_checked = bool(envelope_check and have_envelope and not limited)
        inside, worst = None, float("nan")
        if env_checked:
            yl, yu = envelope(t) if envelope is not None else envelope_responses(tl, tu, t)
            lo = r_from + step_n * np.minimum(yl, yu) if step_n > 0 else r_from + step_n * np.maximum(yl, yu)
            hi = r_from + step_n * np.maximum(yl, yu) if step_n > 0 else r_from + step_n * np.minimum(yl, yu)
            # the same positive averaging kernel on the response and on both bounds: lo <= y <= hi
            # pointwise implies it for the averages, so the check only removes sensor noise
            ys = smooth(y, ENVELOPE_SMOOTH_SAMPLES)
            lo, hi = smooth(lo, ENVELOPE_SMOOTH_SAMPLES), smooth(hi, ENVELOPE_SMOOTH_SAMPLES)
            tol = ENVELOPE_TOL * abs(step_n)
            excess = np.maximum(lo - ys, 0.0) + np.maximum(ys - hi, 0.0)
            worst = float(excess.max())
            inside = bool(worst <= tol)
        row["envelope_checked"] = env_checked
        row["inside_envelope"] = inside if inside is not None else False
        row["envelope_excess_n"] = worst
        fails = []
        if not limited:
            if not (m.overshoot <= limits.overshoot_max):
                fails.append(f"overshoot {100 * m.overshoot:.1f} % > {100 * limits.overshoot_max:.0f} %")
            if not (abs(row["sse_rel"]) <= limits.sse_max):
                fails.append(f"steady-state error {100 * abs(row['sse_rel']):.2f} % > {100 * limits.sse_max:.0f} %")
            if env_checked and not inside:
                fails.append(f"outside the Tl/Tu envelope by {worst:.1f} N")
        row["passed"] = (not limited) and not fails
        row["fail_reason"] = "; ".join(fails)
        rows.append(row)
    return rows
