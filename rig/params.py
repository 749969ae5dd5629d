"""Every physical and numerical parameter of the simulated hybrid actuator, in one frozen dataclass.

The equations, the values and the reason for each value are in ``rig/MODEL.md`` (section
"Parameters"); the defaults below are those values, in SI units (gauge pressures in Pa, flows in m^3/s).
Each field carries its unit and its allowed (inclusive) range as ``dataclasses.field`` metadata;
``__post_init__`` checks every field and a few relations between fields and raises
:class:`~workbench.rig.base.RigParamError` naming the field, the allowed range and the value.

>>> import dataclasses
>>> p = dataclasses.replace(RigParams(), stiffness_n_per_m=30e3)
>>> p.stiffness_n_per_m
30000.0
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.rig.base import RigParamError

#: RK4's stability interval on the negative real axis is |lambda dt| <= 2.785 (rounded down)
RK4_STABILITY_BOUND = 2.78

__all__ = ["RigParams", "PARAM_GROUPS", "DEFAULT_TOML_PATH"]

#: The packaged defaults file (the same values as ``RigParams()``, commented with units).
DEFAULT_TOML_PATH: Path = Path(__file__).with_name("defaults") / "hybrid.toml"


def _p(default: float, unit: str, lo: float, hi: float, group: str, doc: str) -> Any:
    return dataclasses.field(default=default,
                             metadata={"unit": unit, "range": (lo, hi), "group": group, "doc": doc})


_PISTON_DIAMETER_M = 0.040
_ROD_DIAMETER_M = 0.020


@dataclass(frozen=True)
class RigParams:
    """Parameters of the PWM motor / gear pump / cylinder / spring rig (``rig/MODEL.md``, "Parameters").

    All fields are floats in SI units (the unit is in the name and in ``field.metadata["unit"]``).
    Build variants with ``dataclasses.replace``; load and save with :meth:`from_toml`,
    :meth:`from_dict`, :meth:`to_dict`, :meth:`to_toml`. :meth:`digest` identifies a parameter set.

    Raises:
        RigParamError: a field is not a finite number, lies outside its range, or two fields
            contradict each other (e.g. ``duty_min >= duty_max``, ``ts_s`` not a multiple of ``dt_s``).
    """

    # --- motor and drive -------------------------------------------------------------------
    supply_voltage_v: float = _p(24.0, "V", 1.0, 1000.0, "motor", "supply Vs; V_m = Vs*sat(u)")
    armature_resistance_ohm: float = _p(0.40, "ohm", 1e-4, 100.0, "motor",
                                        "armature + brushes + H-bridge + cabling R")
    armature_inductance_h: float = _p(0.30e-3, "H", 1e-7, 1.0, "motor", "armature inductance L")
    torque_constant_n_m_per_a: float = _p(0.040, "N*m/A", 1e-4, 10.0, "motor", "torque constant Kt")
    back_emf_constant_v_s_per_rad: float = _p(0.040, "V*s/rad", 1e-4, 10.0, "motor", "back-EMF constant Ke")
    rotor_inertia_kg_m2: float = _p(5.5e-4, "kg*m^2", 1e-7, 1.0, "motor",
                                    "rotor + coupling + gears J (sets Tp1 = J R / (Kt Ke))")
    motor_viscous_friction_n_m_s_per_rad: float = _p(1.0e-5, "N*m*s/rad", 0.0, 1.0, "motor",
                                                     "bearings and windage b")
    motor_coulomb_torque_n_m: float = _p(0.030, "N*m", 0.0, 10.0, "motor", "Coulomb friction Tc")
    motor_breakaway_torque_n_m: float = _p(0.050, "N*m", 0.0, 10.0, "motor",
                                           "static (breakaway) friction Ts >= Tc")
    motor_stribeck_speed_rad_s: float = _p(5.0, "rad/s", 1e-3, 1e4, "motor", "Stribeck speed w_s")
    motor_friction_reg_speed_rad_s: float = _p(0.5, "rad/s", 1e-4, 1e3, "motor",
                                               "tanh regularisation speed w_eps")
    # --- pump and leakage ------------------------------------------------------------------
    pump_friction_coeff: float = _p(0.06, "1", 0.0, 1.0, "pump",
                                    "pressure-proportional Coulomb loss c_hm of the gear pump")
    pump_displacement_m3_per_rad: float = _p(7.14e-8, "m^3/rad", 1e-10, 1e-4, "pump", "displacement Dp")
    internal_leakage_m3_per_s_pa: float = _p(3.2e-12, "m^3/(s*Pa)", 0.0, 1e-9, "pump",
                                             "internal cross-port leakage C_i")
    external_leakage_m3_per_s_pa: float = _p(0.2e-12, "m^3/(s*Pa)", 0.0, 1e-9, "pump",
                                             "external leakage per port to the tank C_e")
    piston_leakage_m3_per_s_pa: float = _p(0.0, "m^3/(s*Pa)", 0.0, 1e-9, "pump",
                                           "piston-seal leakage A -> B C_c (acts like C_i)")
    # --- valves ----------------------------------------------------------------------------
    tank_pressure_pa: float = _p(0.2e6, "Pa", 0.0, 5e6, "valves", "charged reservoir pressure p_T")
    makeup_check_coeff_m3_per_s_sqrt_pa: float = _p(1.5e-7, "m^3/(s*Pa^0.5)", 0.0, 1e-4, "valves",
                                                    "make-up check flow coefficient K_cv")
    makeup_check_crack_pa: float = _p(0.01e6, "Pa", 0.0, 5e6, "valves", "make-up check cracking p_cv")
    pocv_coeff_m3_per_s_sqrt_pa: float = _p(2.1e-7, "m^3/(s*Pa^0.5)", 0.0, 1e-4, "valves",
                                            "pilot-operated check (self-support) coefficient K_po")
    pocv_pilot_crack_pa: float = _p(0.3e6, "Pa", 0.0, 5e7, "valves", "POCV pilot opening differential p_po")
    pocv_pilot_span_pa: float = _p(0.3e6, "Pa", 1.0, 5e7, "valves",
                                   "POCV pilot differential from cracked to fully open dp_po")
    relief_pressure_pa: float = _p(7.4e6, "Pa", 1e5, 1e8, "valves", "relief setting p_rv")
    relief_coeff_m3_per_s_pa: float = _p(1e-10, "m^3/(s*Pa)", 0.0, 1e-6, "valves",
                                         "relief flow gain K_rv")
    orifice_transition_pa: float = _p(5e3, "Pa", 1.0, 1e6, "valves", "laminar core p_tr of the orifices")
    valve_smoothing_pa: float = _p(0.05e6, "Pa", 1.0, 1e6, "valves",
                                   "width of the smooth max(., 0) of the valve openings")
    # --- oil and volumes -------------------------------------------------------------------
    bulk_modulus_pa: float = _p(1.4e9, "Pa", 1e7, 1e10, "oil", "oil bulk modulus with hoses beta")
    air_fraction: float = _p(0.005, "1", 0.0, 0.5, "oil", "entrained air volume fraction alpha")
    polytropic_index: float = _p(1.4, "1", 1.0, 2.0, "oil", "polytropic index n of the air")
    atmospheric_pressure_pa: float = _p(101325.0, "Pa", 5e4, 2e5, "oil", "atmospheric pressure p_atm")
    dead_volume_a_m3: float = _p(2.0e-5, "m^3", 1e-7, 1e-2, "oil", "dead volume of line A V_A0")
    dead_volume_b_m3: float = _p(2.0e-5, "m^3", 1e-7, 1e-2, "oil", "dead volume of line B V_B0")
    # --- cylinder --------------------------------------------------------------------------
    piston_area_m2: float = _p(math.pi * _PISTON_DIAMETER_M**2 / 4.0, "m^2", 1e-5, 1.0, "cylinder",
                               "cap-side area A1 (diameter 40 mm)")
    annulus_area_m2: float = _p(math.pi * (_PISTON_DIAMETER_M**2 - _ROD_DIAMETER_M**2) / 4.0, "m^2",
                                1e-6, 1.0, "cylinder", "rod-side area A2 (rod 20 mm), < A1")
    stroke_m: float = _p(0.300, "m", 1e-3, 10.0, "cylinder", "stroke L_s")
    moving_mass_kg: float = _p(10.0, "kg", 1e-3, 1e4, "cylinder", "piston + rod + table + load cell m")
    seal_coulomb_n: float = _p(50.0, "N", 0.0, 1e5, "cylinder", "seal Coulomb friction Fc")
    seal_breakaway_n: float = _p(80.0, "N", 0.0, 1e5, "cylinder", "seal static friction Fs >= Fc")
    seal_stribeck_speed_m_s: float = _p(5e-3, "m/s", 1e-6, 10.0, "cylinder", "seal Stribeck speed v_s")
    seal_reg_speed_m_s: float = _p(1e-3, "m/s", 1e-6, 1.0, "cylinder", "seal tanh regularisation v_eps")
    seal_viscous_n_s_per_m: float = _p(1500.0, "N*s/m", 0.0, 1e7, "cylinder", "viscous seal friction sigma")
    end_stop_stiffness_n_per_m: float = _p(5e7, "N/m", 1e3, 1e10, "cylinder", "end-stop stiffness k_st")
    end_stop_damping_n_s_per_m: float = _p(5e3, "N*s/m", 0.0, 1e8, "cylinder", "end-stop damping c_st")
    # --- environment -----------------------------------------------------------------------
    stiffness_n_per_m: float = _p(50e3, "N/m", 1e2, 1e9, "environment", "environment spring k")
    env_damping_n_s_per_m: float = _p(100.0, "N*s/m", 0.0, 1e7, "environment",
                                      "spring damping c_env (seen by the load cell)")
    contact_position_m: float = _p(0.020, "m", 0.0, 10.0, "environment",
                                   "piston position of first contact x_c (< stroke)")
    # --- load cell -------------------------------------------------------------------------
    load_cell_noise_n: float = _p(2.0, "N", 0.0, 1e4, "load_cell", "white noise sigma_n (rms)")
    load_cell_quantum_n: float = _p(0.5, "N", 0.0, 1e3, "load_cell", "quantisation step q (0: none)")
    # --- timing and drive limits -----------------------------------------------------------
    ts_s: float = _p(0.01, "s", 1e-4, 1.0, "timing", "sample period Ts (duty held over it)")
    dt_s: float = _p(0.01 / 50.0, "s", 1e-7, 0.1, "timing", "RK4 integration step (Ts / integer)")
    duty_min: float = _p(-1.0, "1", -1.0, 1.0, "timing", "lowest duty the drive accepts")
    duty_max: float = _p(1.0, "1", -1.0, 1.0, "timing", "highest duty the drive accepts")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            lo, hi = f.metadata["range"]
            unit = f.metadata["unit"]
            allowed = f"a finite number in [{lo:g}, {hi:g}]"
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise RigParamError(f.name, value, allowed, unit)
            value = float(value)
            if not math.isfinite(value) or not lo <= value <= hi:
                raise RigParamError(f.name, value, allowed, unit)
            object.__setattr__(self, f.name, value)
        # relations between fields
        if self.motor_breakaway_torque_n_m < self.motor_coulomb_torque_n_m:
            raise RigParamError("motor_breakaway_torque_n_m", self.motor_breakaway_torque_n_m,
                                f">= motor_coulomb_torque_n_m = {self.motor_coulomb_torque_n_m:g}", "N*m")
        if self.seal_breakaway_n < self.seal_coulomb_n:
            raise RigParamError("seal_breakaway_n", self.seal_breakaway_n,
                                f">= seal_coulomb_n = {self.seal_coulomb_n:g}", "N")
        if self.annulus_area_m2 >= self.piston_area_m2:
            raise RigParamError("annulus_area_m2", self.annulus_area_m2,
                                f"< piston_area_m2 = {self.piston_area_m2:g}", "m^2")
        if self.contact_position_m >= self.stroke_m:
            raise RigParamError("contact_position_m", self.contact_position_m,
                                f"< stroke_m = {self.stroke_m:g}", "m")
        if self.duty_min >= self.duty_max:
            raise RigParamError("duty_min", self.duty_min, f"< duty_max = {self.duty_max:g}", "1")
        if self.relief_pressure_pa <= self.tank_pressure_pa:
            raise RigParamError("relief_pressure_pa", self.relief_pressure_pa,
                                f"> tank_pressure_pa = {self.tank_pressure_pa:g}", "Pa")
        ratio = self.ts_s / self.dt_s
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise RigParamError("dt_s", self.dt_s, f"ts_s / an integer >= 1 (ts_s = {self.ts_s:g} s)", "s")

    # --- derived ---------------------------------------------------------------------------
    @property
    def n_substeps(self) -> int:
        """RK4 steps per sample period (``ts_s / dt_s``)."""
        return int(round(self.ts_s / self.dt_s))

    @property
    def stiction_rate_1_s(self) -> float:
        """F_s / (m v_eps), 1/s: the rate of the regularised seal-stiction mode, the fastest
        mode of the model near zero speed (``rig/MODEL.md``, "Integration")."""
        return self.seal_breakaway_n / (self.moving_mass_kg * self.seal_reg_speed_m_s)

    @property
    def rk4_stable(self) -> bool:
        """Whether ``dt_s`` keeps RK4 stable on the stiction mode (rate x dt_s <= 2.78)."""
        return self.stiction_rate_1_s * self.dt_s <= RK4_STABILITY_BOUND

    def with_stable_step(self, margin: float = 0.5) -> RigParams:
        """These parameters, with ``dt_s`` shortened to ``ts_s / n`` (the smallest integer n with
        rate x dt_s <= ``margin`` x 2.78) when the stiction mode would make RK4 unstable at the
        given ``dt_s``; the same object when it is stable. The physics is unchanged: only the
        integration step. Monte-Carlo sweeps draw light, high-friction rigs for which the
        default step of Ts/50 is unstable. The default margin gives such a rig about the
        accuracy the default rig has at its own step (rate x dt_s = 1.6 there)."""
        if self.rk4_stable:
            return self
        n = math.ceil(self.ts_s * self.stiction_rate_1_s / (margin * RK4_STABILITY_BOUND))
        return dataclasses.replace(self, dt_s=self.ts_s / n)

    # --- (de)serialisation -----------------------------------------------------------------
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def field_info(cls) -> dict[str, dict[str, Any]]:
        """Name -> {unit, range, group, doc, default} of every field."""
        return {f.name: {**f.metadata, "default": f.default} for f in dataclasses.fields(cls)}

    def to_dict(self) -> dict[str, float]:
        """Flat ``{field: value}`` (floats, SI)."""
        return {name: getattr(self, name) for name in self.field_names()}

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, base: RigParams | None = None) -> RigParams:
        """Build from a flat mapping; missing fields keep the defaults (or ``base``'s values).

        Raises:
            RigParamError: an unknown key (the message suggests the closest field name) or a bad value.
        """
        names = cls.field_names()
        for key in d:
            if key not in names:
                close = difflib.get_close_matches(str(key), names, n=1)
                hint = f"a field of RigParams (did you mean {close[0]!r}?)" if close else "a field of RigParams"
                raise RigParamError(str(key), d[key], hint)
        if base is None:
            return cls(**d)
        return dataclasses.replace(base, **d)

    @classmethod
    def from_toml(cls, path_or_text: str | Path) -> RigParams:
        """Read a TOML file (a ``Path``, or a one-line ``str`` without ``=``) or TOML text.

        Keys may sit at top level or inside the group tables of :data:`PARAM_GROUPS`
        (``[motor]``, ``[pump]``, ...); each key must belong to its table's group.

        Raises:
            RigParamError: unknown table or key, a key in the wrong table, a repeated key, a bad value.
        """
        looks_like_path = isinstance(path_or_text, Path) or (
            "\n" not in path_or_text and "=" not in path_or_text and path_or_text.strip() != "")
        if looks_like_path:
            path = Path(path_or_text)
            if not path.is_file():
                raise RigParamError("toml", str(path), "an existing TOML file or TOML text")
            text = path.read_text(encoding="utf-8")
        else:
            text = str(path_or_text)
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise RigParamError("toml", str(exc), "valid TOML") from exc
        info = cls.field_info()
        flat: dict[str, Any] = {}
        for key, value in raw.items():
            if isinstance(value, dict):
                if key not in PARAM_GROUPS:
                    close = difflib.get_close_matches(key, PARAM_GROUPS, n=1)
                    hint = f" (did you mean [{close[0]}]?)" if close else ""
                    raise RigParamError(f"[{key}]", "table", f"one of the tables {list(PARAM_GROUPS)}{hint}")
                for sub, subval in value.items():
                    if sub in info and info[sub]["group"] != key:
                        raise RigParamError(sub, subval, f"in table [{info[sub]['group']}], not [{key}]")
                    if sub in flat:
                        raise RigParamError(sub, subval, "given once")
                    flat[sub] = subval
            else:
                if key in flat:
                    raise RigParamError(key, value, "given once")
                flat[key] = value
        return cls.from_dict(flat)

    def to_toml(self) -> str:
        """TOML text with one table per group, each value commented with its unit; round-trips."""
        info = self.field_info()
        lines = ["# Hybrid actuator rig parameters (SI units; pressures gauge). See rig/MODEL.md, Parameters."]
        for group in PARAM_GROUPS:
            lines.append("")
            lines.append(f"[{group}]")
            for name, meta in info.items():
                if meta["group"] == group:
                    lines.append(f"{name} = {getattr(self, name)!r}  # [{meta['unit']}] {meta['doc']}")
        return "\n".join(lines) + "\n"

    def digest(self) -> str:
        """sha256 (hex) of the canonical JSON of :meth:`to_dict` (sorted keys, ``repr`` floats)."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()


#: The TOML tables, in file order.
PARAM_GROUPS: tuple[str, ...] = ("motor", "pump", "valves", "oil", "cylinder", "environment", "load_cell",
                                 "timing")
