"""Energy: the hybrid actuator against a valve-controlled system (the seed paper's section 3).

Both systems push the same cylinder against the same 10 kN/m spring and 10 kg load under the
paper's PID gains (Table 2), on three 40 s force references (``rig/ENERGY.md``; the valve model is
``rig/MODEL.md``, "Valve-controlled rig"), and their energy is integrated under the named
accountings of :mod:`workbench.rig.energy` (``hybrid_no_regen``, ``hybrid_regen_net``,
``valve_fixed_pump``, ``valve_on_demand``), where the integrals and their exactness are
documented. This module runs the tests and tabulates; every saving carries the names of the two
accountings it compares.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from workbench.paper import PAPER_ENERGY_LOAD_KG, PAPER_ENERGY_STIFFNESS_N_PER_M
from workbench.rig.base import Controller, RigError
from workbench.rig.energy import (
    ACCOUNTING_DEFINITIONS,
    HYBRID_ACCOUNTINGS,
    VALVE_ACCOUNTINGS,
    electrical_energy_j,
    fixed_pump_energy_j,
    on_demand_energy_j,
    saving_percent,
)
from workbench.rig.loop import run_closed_loop
from workbench.rig.params import RigParams
from workbench.rig.sim import SimulatedRig
from workbench.rig.valve import CylinderLoad, ValveParams, ValveRig

logger = logging.getLogger(__name__)

#: The three references of section 3, in this order.
TEST_NAMES: tuple[str, ...] = ("step", "sine", "saw")
#: Length of every test, s.
TEST_DURATION_S: float = 40.0
#: Environment stiffness and load of the paper's Table 2.
ENERGY_STIFFNESS_N_PER_M: float = PAPER_ENERGY_STIFFNESS_N_PER_M
ENERGY_MASS_KG: float = PAPER_ENERGY_LOAD_KG

#: The test references in the paper's force unit (daN); converted only via workbench.design.paper.
_STEP_PAPER = (50.0, 150.0, 1.0)  # from, to, at t [s]
_SINE_PAPER = (100.0, 50.0, 0.05)  # mean, amplitude, frequency [Hz]
_SAW_PAPER = (50.0, 150.0, 10.0)  # from, to, period [s]

class EnergyTestError(ValueError):
    """A test reference the rig cannot follow (e.g. beyond the stroke), or an unknown test.

    ``test`` names it, ``requested_n`` is the largest force asked for and ``limit_n`` the limit
    ((L_s − x_c)·k for the stroke).
    """

    def __init__(self, message: str, *, test: str, requested_n: float = math.nan,
                 limit_n: float = math.nan) -> None:
        super().__init__(message)
        self.test = test
        self.requested_n = requested_n
        self.limit_n = limit_n


# --- test references ----------------------------------------------------------------------------

def describe_test(test: str) -> str:
    """``test``'s reference in words, in N (e.g. ``step 500 → 1500 N at t = 1 s``)."""
    from workbench.design.paper import force_paper_to_n

    def n(x: float) -> str:
        return f"{float(force_paper_to_n(x)):g}"

    if test == "step":
        lo, hi, t_step = _STEP_PAPER
        return f"step {n(lo)} → {n(hi)} N at t = {t_step:g} s"
    if test == "sine":
        mean, amp, f_hz = _SINE_PAPER
        return f"sine {n(mean)} + {n(amp)} sin(2π·{f_hz:g} t) N"
    if test == "saw":
        lo, hi, period = _SAW_PAPER
        return f"saw {n(lo)} → {n(hi)} N, {period:g} s period"
    return test


def energy_setpoint_n(test: str, t_s: np.ndarray) -> np.ndarray:
    """The force reference of ``test`` at the times ``t_s`` (s), in N.

    ``step``: 50 → 150 daN at t = 1 s; ``sine``: 100 + 50 sin(2π·0.05 t) daN; ``saw``: 50 → 150 daN
    over each 10 s period with instant flyback. Raises :class:`EnergyTestError` for another name.
    """
    from workbench.design.paper import force_paper_to_n

    t = np.asarray(t_s, dtype=float)
    if test == "step":
        lo, hi, t_step = _STEP_PAPER
        paper = np.where(t < t_step, lo, hi)
    elif test == "sine":
        mean, amp, f_hz = _SINE_PAPER
        paper = mean + amp * np.sin(2.0 * np.pi * f_hz * t)
    elif test == "saw":
        lo, hi, period = _SAW_PAPER
        paper = lo + (hi - lo) * np.mod(t, period) / period
    else:
        raise EnergyTestError(f"unknown energy test {test!r}: expected one of {list(TEST_NAMES)}", test=test)
    return np.asarray(force_paper_to_n(paper), dtype=float)


def stroke_force_limit_n(stroke_m: float, contact_m: float, stiffness_n_per_m: float) -> float:
    """The largest spring force the stroke allows, (L_s − x_c)·k, N."""
    return (stroke_m - contact_m) * stiffness_n_per_m


def check_reachable(test: str, setpoint_n: np.ndarray, limit_n: float) -> None:
    """Raise :class:`EnergyTestError` if the reference leaves (0, limit_n]."""
    r = np.asarray(setpoint_n, dtype=float)
    peak = float(np.max(r))
    if peak > limit_n:
        raise EnergyTestError(
            f"test {test!r} asks for {peak:.0f} N but the stroke limits the force to "
            f"(L_s - x_c)*k = {limit_n:.0f} N", test=test, requested_n=peak, limit_n=limit_n)
    if float(np.min(r)) <= 0.0:
        raise EnergyTestError(f"test {test!r} asks for {float(np.min(r)):.0f} N: the rod must stay in contact "
                              "(force > 0)", test=test, requested_n=float(np.min(r)), limit_n=limit_n)


# --- results ------------------------------------------------------------------------------------

def _readonly(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = {}
    for name, values in columns.items():
        arr = np.array(values, dtype=float)
        arr.setflags(write=False)
        out[name] = arr
    return out


@dataclass(frozen=True)
class SystemRun:
    """One system on one test.

    ``columns`` (read-only, one row per sample k = 0..N): ``t_s``, ``setpoint_n``, ``force_n``
    (load cell), ``duty``, ``pressure_a_pa``, ``pressure_b_pa``, ``supply_power_w``, ``flow_m3_s``
    (hybrid: pump displacement flow D_p·ω; valve: supply flow, mean over the period),
    ``cylinder_flow_m3_s`` (A1·dx/dt from the position) and for the valve ``relief_flow_m3_s``
    and ``spool_position``. ``energy_j`` maps this system's accountings to joules.
    ``rms_error_n`` is the rms of setpoint − load-cell force over all samples.
    ``supply_deficit_m3`` (valve only) is the volume the valve drew beyond the pump flow, where
    holding p_s is an idealisation that flatters the valve system (0 when the pump sufficed).
    """

    system: str
    test: str
    columns: dict[str, np.ndarray]
    energy_j: dict[str, float]
    rms_error_n: float
    supply_deficit_m3: float = 0.0

    def __post_init__(self) -> None:
        if self.system not in ("hybrid", "valve"):
            raise ValueError(f"system must be 'hybrid' or 'valve', got {self.system!r}")
        object.__setattr__(self, "columns", _readonly(self.columns))


@dataclass(frozen=True)
class CaseComparison:
    """The two systems on one test, and the saving for every pair of accountings.

    ``savings_percent[(hybrid_accounting, valve_accounting)]`` is Eq. (1) with that pair.
    """

    test: str
    hybrid: SystemRun
    valve: SystemRun
    savings_percent: dict[tuple[str, str], float] = field(default_factory=dict)

    def saving(self, hybrid_accounting: str = "hybrid_no_regen",
               valve_accounting: str = "valve_fixed_pump") -> float:
        return self.savings_percent[(hybrid_accounting, valve_accounting)]


@dataclass(frozen=True)
class EnergyComparison:
    """The result of :func:`compare_energy`: one :class:`CaseComparison` per test, plus the
    assumptions (noise, derivative filter, seed, accountings, efficiencies, ...) as a dict."""

    tests: tuple[CaseComparison, ...]
    assumptions: dict

    def __getitem__(self, test: str) -> CaseComparison:
        for tc in self.tests:
            if tc.test == test:
                return tc
        raise KeyError(test)

    def table(self) -> list[dict]:
        """One flat row per test (J, %, N), for JSON or a markdown table."""
        rows = []
        for tc in self.tests:
            row: dict = {"test": tc.test}
            for acc in HYBRID_ACCOUNTINGS:
                row[f"{acc}_j"] = tc.hybrid.energy_j[acc]
            for acc in VALVE_ACCOUNTINGS:
                row[f"{acc}_j"] = tc.valve.energy_j[acc]
            for (h, v), s in tc.savings_percent.items():
                row[f"saving_{h}_vs_{v}_percent"] = s
            row["rms_error_hybrid_n"] = tc.hybrid.rms_error_n
            row["rms_error_valve_n"] = tc.valve.rms_error_n
            row["valve_supply_deficit_m3"] = tc.valve.supply_deficit_m3
            rows.append(row)
        return rows


# --- closed loop --------------------------------------------------------------------------------

def _cylinder_flow(position_m: np.ndarray, area_m2: float, ts_s: float) -> np.ndarray:
    x = np.asarray(position_m, dtype=float)
    q = np.zeros_like(x)
    q[1:] = area_m2 * np.diff(x) / ts_s
    return q


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


# --- the comparison -----------------------------------------------------------------------------

def energy_rig_params(params: RigParams | None = None) -> RigParams:
    """The hybrid's :class:`~workbench.rig.RigParams` at the paper's Table 2 set-up
    (k = 10 kN/m, m = 10 kg); ``params`` defaults to ``RigParams()``."""
    base = RigParams() if params is None else params
    return dataclasses.replace(base, stiffness_n_per_m=ENERGY_STIFFNESS_N_PER_M,
                               moving_mass_kg=ENERGY_MASS_KG)


def paper_pid(system: str, ts_s: float, derivative_filter_s: float | None, *,
              anti_windup: str | None = "clamp", derivative_on: str = "error"):
    """The paper's Table 2 PID for ``system`` ('hybrid' or 'valve'), acting on newtons.

    Gains per daN converted by :meth:`workbench.design.paper.PaperPid.gains_si`. The paper does
    not say how its PID handles saturation; conditional integration (``"clamp"``) is the default
    here because with Kp/Ki = 135 s back-calculation parks the integrator at −Kp·e during the
    saturated transit of a 1 kN step and the force then stops ~500 N short for minutes. The
    derivative acts on the error, as in a textbook (and AMESim) PID; ``"measurement"`` avoids the
    one-sample kick at the step.
    """
    from workbench.design.pid import PidController
    from workbench.paper import PAPER_PIDS

    if system not in ("hybrid", "valve"):
        raise ValueError(f"system must be 'hybrid' or 'valve', got {system!r}")
    kp, ki, kd = PAPER_PIDS[{"hybrid": "energy_hybrid", "valve": "energy_valve"}[system]].gains_si()
    return PidController(kp, ki, kd, ts_s=ts_s, duty_limits=(-1.0, 1.0), derivative_filter_s=derivative_filter_s,
                         anti_windup=anti_windup, derivative_on=derivative_on)


def compare_energy(
    tests: Sequence[str] = TEST_NAMES,
    *,
    noise: bool = False,
    derivative_filter_s: float | None = None,
    seed: int = 0,
    params: RigParams | None = None,
    valve: ValveParams | None = None,
    duration_s: float = TEST_DURATION_S,
    anti_windup: str | None = "clamp",
    derivative_on: str = "error",
    controller_factory: Callable[[str, float, float | None], Controller] | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> EnergyComparison:
    """Run both systems on each test and account their energy (pure: no I/O, seeded).

    ``params`` is the hybrid's :class:`~workbench.rig.RigParams` (default ``RigParams()``); its
    stiffness and mass are set to 10 kN/m and 10 kg. ``valve`` a
    :class:`~workbench.rig.valve.ValveParams` (default ``ValveParams()``). ``noise`` switches the
    load-cell noise of both rigs; test i uses seed ``seed + i`` for both systems.
    ``derivative_filter_s`` (None = the paper's unfiltered D-term), ``anti_windup`` and
    ``derivative_on`` go to both PIDs (:func:`paper_pid`).
    ``controller_factory(system, ts_s, derivative_filter_s)`` replaces the paper's PIDs.
    ``progress(run, fraction)``, when given, is called through each run (``run`` is
    ``"<test> <system>"``, ``fraction`` from 0 to 1).

    Raises :class:`EnergyTestError` for an unknown test or a reference the stroke cannot reach,
    :class:`~workbench.rig.RigParamError` for bad parameters, :class:`~workbench.rig.RigError`
    if a run stops early (a truncated run has no meaningful energy).

    Example::

        result = compare_energy(("step",), noise=False)
        result["step"].saving("hybrid_no_regen", "valve_fixed_pump")
    """
    if isinstance(tests, str):
        tests = (tests,)
    tests = tuple(tests)
    if not tests:
        raise EnergyTestError("no energy test given", test="")
    if len(set(tests)) != len(tests):
        raise EnergyTestError(f"energy tests repeat: {list(tests)}", test=",".join(tests))
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise EnergyTestError(f"duration_s must be finite and > 0, got {duration_s!r}", test=",".join(tests))
    if derivative_filter_s is not None and not (math.isfinite(derivative_filter_s) and derivative_filter_s > 0):
        raise ValueError(f"derivative_filter_s must be None or > 0 s, got {derivative_filter_s!r}")
    rig_params = energy_rig_params(params)
    valve_params = ValveParams() if valve is None else valve
    load = CylinderLoad.from_rig_params(rig_params)
    ts = load.ts_s
    n_steps = int(round(duration_s / ts))
    t = np.arange(n_steps + 1) * ts
    limit_n = stroke_force_limit_n(load.stroke_m, load.contact_m, load.stiffness_n_per_m)
    setpoints = {}
    for name in tests:
        r = energy_setpoint_n(name, t)
        check_reachable(name, r, limit_n)
        setpoints[name] = r
    def make_controller(system: str, ts_s: float, tf_s: float | None) -> Controller:
        if controller_factory is not None:
            return controller_factory(system, ts_s, tf_s)
        return paper_pid(system, ts_s, tf_s, anti_windup=anti_windup, derivative_on=derivative_on)
    displacement = float(rig_params.pump_displacement_m3_per_rad)

    comparisons = []
    for i, name in enumerate(tests):
        r = setpoints[name]
        preload = float(r[0])
        runs = {}
        for system in ("hybrid", "valve"):
            rig: SimulatedRig | ValveRig
            if system == "hybrid":
                rig = SimulatedRig(rig_params, seed=seed + i, noise=noise)
            else:
                rig = ValveRig(rig_params, valve_params, seed=seed + i, noise=noise)
            controller = make_controller(system, ts, derivative_filter_s)
            cb = None
            if progress is not None:
                label = f"{name} {system}"
                progress(label, 0.0)

                def cb(done: int, total: int, label: str = label) -> None:
                    progress(label, done / total if total else 1.0)
            try:
                rec = run_closed_loop(rig, controller, r[:-1], preload_n=preload, progress=cb)
                extra = rig.extra_channels() if isinstance(rig, ValveRig) else {}
            finally:
                rig.close()
            if rec.aborted is not None:
                raise RigError(f"energy test {name!r} on the {system} system stopped early at "
                               f"t = {float(rec['t_s'][-1]):.2f} s: {rec.aborted}", reason=rec.aborted)
            cols = {c: np.asarray(rec[c], dtype=float) for c in
                    ("t_s", "setpoint_n", "force_n", "duty", "pressure_a_pa", "pressure_b_pa",
                     "supply_power_w")}
            cols["cylinder_flow_m3_s"] = _cylinder_flow(rec["position_m"], load.area_a_m2, ts)
            if system == "hybrid":
                cols["flow_m3_s"] = displacement * np.asarray(rec["speed_rad_s"], dtype=float)
                cols["current_a"] = np.asarray(rec["current_a"], dtype=float)
                energy = {"hybrid_no_regen": electrical_energy_j(rec["supply_power_w"], ts, regeneration=False),
                          "hybrid_regen_net": electrical_energy_j(rec["supply_power_w"], ts, regeneration=True)}
            else:
                cols["flow_m3_s"] = extra["supply_flow_m3_s"]
                cols["relief_flow_m3_s"] = extra["relief_flow_m3_s"]
                cols["spool_position"] = extra["spool_position"]
                supply_volume = float(extra["supply_volume_m3"][-1] - extra["supply_volume_m3"][0])
                vp = valve_params
                energy = {"valve_fixed_pump": fixed_pump_energy_j(vp.supply_pressure_pa, vp.pump_flow_m3_s,
                                                                  n_steps * ts, vp.pump_efficiency),
                          "valve_on_demand": on_demand_energy_j(vp.supply_pressure_pa, supply_volume,
                                                                vp.pump_efficiency)}
            deficit = float(extra["supply_deficit_m3"][-1]) if system == "valve" else 0.0
            if deficit > 0.01 * valve_params.pump_flow_m3_s * n_steps * ts:
                logger.warning("energy test %s: the valve drew %.3g m^3 more than the pump delivers; "
                               "the held supply pressure flatters the valve system", name, deficit)
            runs[system] = SystemRun(system=system, test=name, columns=cols, energy_j=energy,
                                     rms_error_n=_rms(cols["setpoint_n"] - cols["force_n"]),
                                     supply_deficit_m3=deficit)
        savings = {(h, v): saving_percent(runs["valve"].energy_j[v], runs["hybrid"].energy_j[h])
                   for h in HYBRID_ACCOUNTINGS for v in VALVE_ACCOUNTINGS}
        comparisons.append(CaseComparison(test=name, hybrid=runs["hybrid"], valve=runs["valve"],
                                          savings_percent=savings))
        logger.info("energy test %s: hybrid %.0f J, valve %.0f J (fixed pump) / %.0f J (on demand)", name,
                    runs["hybrid"].energy_j["hybrid_no_regen"], runs["valve"].energy_j["valve_fixed_pump"],
                    runs["valve"].energy_j["valve_on_demand"])

    assumptions = {
        "tests": list(tests),
        "duration_s": n_steps * ts,
        "ts_s": ts,
        "stiffness_n_per_m": load.stiffness_n_per_m,
        "mass_kg": load.mass_kg,
        "stroke_force_limit_n": limit_n,
        "noise": bool(noise),
        "noise_std_n": load.noise_std_n if noise else 0.0,
        "load_cell_quantum_n": load.quantum_n,
        "derivative_filter_s": derivative_filter_s,
        "seed": seed,
        "controllers": "paper Table 2 PIDs, duty limits +/-1" if controller_factory is None
                       else "custom controller_factory",
        "anti_windup": anti_windup if controller_factory is None else None,
        "derivative_on": derivative_on if controller_factory is None else None,
        "supply_pressure_pa": valve_params.supply_pressure_pa,
        "pump_flow_m3_s": valve_params.pump_flow_m3_s,
        "pump_efficiency": valve_params.pump_efficiency,
        "hybrid_drive": "lossless H-bridge; supply power V_m i",
        "power_integration": "zero-order hold: sum over k >= 1 of p_k Ts",
        "accountings": dict(ACCOUNTING_DEFINITIONS),
        "rms_error": "setpoint - load-cell force, all samples, N",
    }
    return EnergyComparison(tests=tuple(comparisons), assumptions=assumptions)


__all__ = [
    "ACCOUNTING_DEFINITIONS", "ENERGY_MASS_KG", "ENERGY_STIFFNESS_N_PER_M", "EnergyComparison",
    "EnergyTestError", "HYBRID_ACCOUNTINGS", "SystemRun", "TEST_DURATION_S", "TEST_NAMES",
    "CaseComparison", "VALVE_ACCOUNTINGS", "check_reachable", "compare_energy", "electrical_energy_j",
    "energy_rig_params", "fixed_pump_energy_j", "on_demand_energy_j", "paper_pid", "saving_percent",
    "stroke_force_limit_n", "energy_setpoint_n",
]
