"""Monte-Carlo sweep definitions: controllers x scenarios x a sample of rig physics.

A sweep TOML names the controllers, the validation scenarios, the distributions of any
:class:`~workbench.rig.RigParams` field (and of the compute delay), the number of samples, the
sampler and the spec each run is judged against::

    name = "leakage-study"
    samples = 200
    sampler = "sobol"              # sobol | lhs | random (scipy.stats.qmc), seeded by `seed`
    seed = 0
    controllers = ["paper", "pid75", "latest:design"]   # paper, pid75, pid30 or a design version ref
    scenarios = ["ladder_50kN", "rig-b.toml"]  # built-in validation scenario names, scenario files ...
    # [[scenario]]                 # ... and/or inline scenario tables (the fields of Scenario)

    [spec]                         # optional
    source = "paper"               # "design" (the first design controller's spec), "paper" or a spec TOML
    overshoot_max = 0.10           # optional overrides of the spec's time-domain intent
    steady_state_error_max = 0.01
    settling_time_s = 1.5

    [params.stiffness_n_per_m]     # one table per sampled quantity
    dist = "uniform"               # uniform(low, high)
    low = 20e3
    high = 90e3
    [params.moving_mass_kg]
    dist = "normal"                # normal(mean, std) truncated to [low, high] (default: the field's range)
    mean = 10.0
    std = 1.0
    [params.internal_leakage_m3_per_s_pa]
    dist = "lognormal"             # median * exp(sigma * N(0, 1)), truncated like normal
    median = 3.2e-12
    sigma = 0.5
    [params.compute_delay_samples]
    dist = "choice"                # one of `values`, equally likely
    values = [0, 1, 2]
    [params.load_cell_noise_n]
    value = 3.0                    # fixed

A scenario file is a scenarios TOML as ``workbench validate --scenarios`` takes (``[[scenario]]``
tables); every scenario in it joins the sweep. A relative path is relative to the folder of the
sweep TOML. The file is read and checked with the definition (a missing file, a bad field or a
repeated scenario name is an error naming it); its scenarios, not its path, are part of the
sweep's parameters, so editing the file makes a new sweep.

Every sampled quantity takes one dimension of the sampler's unit cube; a value u in [0, 1) becomes
a parameter through the inverse CDF of its (truncated) distribution, so Sobol and LHS keep their
space-filling properties. Sample ``i`` also gets its own noise seed (from ``seed`` and ``i``), so
the results never depend on how the samples are cut into chunks. Unknown keys, unknown fields and
values outside a field's range are :class:`~workbench.pipelines.errors.CampaignError` naming the
field, raised by :func:`load_sweep` before anything runs; :func:`SweepDef.samples_table` also
builds the ``RigParams`` of every sample so that a relation between fields (breakaway below
Coulomb friction) is refused before the first run.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.pipelines.config.fields import from_mapping, load_toml
from workbench.pipelines.config.scenarios import Scenario, load_scenarios, paper_scenarios, short_scenarios
from workbench.pipelines.errors import CampaignError

if TYPE_CHECKING:
    import pandas as pd

    from workbench.rig import RigParams

SAMPLERS = ("sobol", "lhs", "random")
DISTRIBUTIONS = ("uniform", "normal", "lognormal", "choice", "fixed")
BASELINE_CONTROLLERS = ("paper", "pid75", "pid30")
#: The non-RigParams quantities a sweep may vary: name -> (range, unit).
EXTRA_QUANTITIES: dict[str, tuple[tuple[float, float], str]] = {"compute_delay_samples": ((0.0, 50.0), "samples")}
#: Fields that would invalidate the controllers' discretisation: never sampled.
FROZEN_FIELDS = ("ts_s", "dt_s")
MAX_SAMPLES = 10_000_000

_DIST_KEYS = {"uniform": {"dist", "low", "high"}, "normal": {"dist", "mean", "std", "low", "high"},
              "lognormal": {"dist", "median", "sigma", "low", "high"}, "choice": {"dist", "values"},
              "fixed": {"dist", "value"}}


def quantity_info(name: str) -> tuple[tuple[float, float], str]:
    """(allowed range, unit) of a sweepable quantity; an unknown name is an error naming the closest."""
    from workbench.rig import RigParams

    info = RigParams.field_info()
    if name in FROZEN_FIELDS:
        raise CampaignError(f"params.{name} cannot be swept: the controllers are discretised at the rig's "
                            "sample period")
    if name in info:
        lo, hi = info[name]["range"]
        return (float(lo), float(hi)), str(info[name]["unit"])
    if name in EXTRA_QUANTITIES:
        return EXTRA_QUANTITIES[name]
    names = [n for n in info if n not in FROZEN_FIELDS] + list(EXTRA_QUANTITIES)
    close = difflib.get_close_matches(name, names, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise CampaignError(f"params.{name} is not a RigParams field nor compute_delay_samples{hint}")


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise CampaignError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _in_range(where: str, value: float, rng: tuple[float, float], unit: str) -> None:
    lo, hi = rng
    if not lo <= value <= hi:
        raise CampaignError(f"{where} = {value!r} is out of range: expected {lo:g} to {hi:g}"
                            + (f" {unit}" if unit else ""))


@dataclass(frozen=True)
class Distribution:
    """How one quantity varies over the samples (see the module doc for the kinds).

    ``low``/``high`` bound every kind (for ``normal``/``lognormal`` they are the truncation, by
    default the field's range); ``values`` are the ``choice`` options, ``value`` the fixed value.
    """

    name: str
    dist: str
    low: float = math.nan
    high: float = math.nan
    mean: float = math.nan
    std: float = math.nan
    median: float = math.nan
    sigma: float = math.nan
    values: tuple[float, ...] = ()
    value: float = math.nan

    @classmethod
    def from_mapping(cls, name: str, d: Any) -> Distribution:
        where = f"params.{name}"
        rng, unit = quantity_info(name)
        if not isinstance(d, dict):
            d = {"dist": "fixed", "value": d}  # `field = 3.0` is a fixed value
        d = dict(d)
        if "dist" not in d:
            if set(d) == {"value"}:
                d["dist"] = "fixed"
            else:
                raise CampaignError(f"{where}: give dist = one of {', '.join(DISTRIBUTIONS)} (or value = ...)")
        kind = d["dist"]
        if kind not in DISTRIBUTIONS:
            raise CampaignError(f"{where}.dist = {kind!r} is not one of {', '.join(DISTRIBUTIONS)}")
        allowed = _DIST_KEYS[kind]
        for key in d:
            if key not in allowed:
                raise CampaignError(f"unknown key {where}.{key!r} for dist = {kind!r}; valid keys: "
                                    f"{', '.join(sorted(allowed))}")
        missing = sorted((allowed - {"dist", "low", "high"}) - set(d)) if kind in ("normal", "lognormal") \
            else sorted(allowed - {"dist"} - set(d))
        if missing:
            raise CampaignError(f"{where}: dist = {kind!r} needs {', '.join(missing)}")
        kw: dict[str, Any] = {"name": name, "dist": kind}
        if kind == "choice":
            vals = d["values"]
            if not isinstance(vals, list) or not vals:
                raise CampaignError(f"{where}.values must be a non-empty list, got {vals!r}")
            kw["values"] = tuple(_number(f"{where}.values[{i}]", v) for i, v in enumerate(vals))
            for i, v in enumerate(kw["values"]):
                _in_range(f"{where}.values[{i}]", v, rng, unit)
        elif kind == "fixed":
            kw["value"] = _number(f"{where}.value", d["value"])
            _in_range(f"{where}.value", kw["value"], rng, unit)
        else:
            for key in allowed - {"dist"}:
                if key in d:
                    kw[key] = _number(f"{where}.{key}", d[key])
            kw.setdefault("low", rng[0])
            kw.setdefault("high", rng[1])
            _in_range(f"{where}.low", kw["low"], rng, unit)
            _in_range(f"{where}.high", kw["high"], rng, unit)
            if not kw["low"] < kw["high"]:
                raise CampaignError(f"{where}: low = {kw['low']!r} must be < high = {kw['high']!r}")
            if kind == "normal":
                _in_range(f"{where}.mean", kw["mean"], (kw["low"], kw["high"]), unit)
                if not kw["std"] > 0:
                    raise CampaignError(f"{where}.std = {kw['std']!r} must be > 0")
            if kind == "lognormal":
                _in_range(f"{where}.median", kw["median"], (kw["low"], kw["high"]), unit)
                if not kw["median"] > 0:
                    raise CampaignError(f"{where}.median = {kw['median']!r} must be > 0")
                if not kw["sigma"] > 0:
                    raise CampaignError(f"{where}.sigma = {kw['sigma']!r} must be > 0")
        return cls(**kw)

    @property
    def is_random(self) -> bool:
        return self.dist != "fixed"

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """The quantity at unit-cube coordinates ``u`` in [0, 1) (the inverse of its truncated CDF)."""
        from scipy import stats

        u = np.asarray(u, dtype=float)
        if self.dist == "fixed":
            return np.full(u.shape, self.value)
        if self.dist == "choice":
            idx = np.minimum((u * len(self.values)).astype(np.int64), len(self.values) - 1)
            return np.asarray(self.values)[idx]
        if self.dist == "uniform":
            return self.low + u * (self.high - self.low)
        frozen = (stats.norm(self.mean, self.std) if self.dist == "normal"
                  else stats.lognorm(self.sigma, scale=self.median))
        c_lo, c_hi = frozen.cdf(self.low), frozen.cdf(self.high)
        x = frozen.ppf(c_lo + u * (c_hi - c_lo))
        return np.clip(x, self.low, self.high)  # rounding at the ends of the truncation

    def to_dict(self) -> dict[str, Any]:
        keep = _DIST_KEYS[self.dist] - {"dist"}
        out: dict[str, Any] = {"dist": self.dist}
        for key in sorted(keep):
            v = getattr(self, key)
            out[key] = list(v) if isinstance(v, tuple) else v
        return out


@dataclass(frozen=True)
class SpecChoice:
    """The spec each run is judged against: a source and optional overrides of its time-domain intent."""

    source: str = "design"
    overshoot_max: float | None = None
    steady_state_error_max: float | None = None
    settling_time_s: float | None = None

    def __post_init__(self) -> None:
        for name, lo, hi in (("overshoot_max", 0.0, 1.0), ("steady_state_error_max", 0.0, 1.0),
                             ("settling_time_s", 0.0, 1e3)):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and lo < v <= hi):
                raise CampaignError(f"spec.{name} = {v!r} is out of range: expected ({lo:g}, {hi:g}]")
        if self.source not in ("design", "paper") and not self.source.endswith(".toml"):
            raise CampaignError(f"spec.source = {self.source!r}: expected 'design', 'paper' or a spec TOML file")


@dataclass(frozen=True)
class SweepDef:
    """A validated sweep definition (see the module doc)."""

    name: str
    controllers: tuple[str, ...]
    scenarios: tuple[Scenario, ...]
    params: tuple[Distribution, ...] = ()
    samples: int = 100
    sampler: str = "sobol"
    seed: int = 0
    spec: SpecChoice = SpecChoice()

    def __post_init__(self) -> None:
        if not self.controllers:
            raise CampaignError("controllers must list at least one controller")
        if len(set(self.controllers)) != len(self.controllers):
            raise CampaignError(f"controllers repeat: {list(self.controllers)}")
        if not self.scenarios:
            raise CampaignError("scenarios must list at least one scenario")
        names = [s.name for s in self.scenarios]
        if len(set(names)) != len(names):
            raise CampaignError(f"scenario names repeat: {names}")
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or not 1 <= self.samples <= MAX_SAMPLES:
            raise CampaignError(f"samples = {self.samples!r} is out of range: expected 1 to {MAX_SAMPLES}")
        if self.sampler not in SAMPLERS:
            raise CampaignError(f"sampler = {self.sampler!r} is not one of {', '.join(SAMPLERS)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**32:
            raise CampaignError(f"seed = {self.seed!r} is out of range: expected 0 to {2**32 - 1}")
        pnames = [p.name for p in self.params]
        if len(set(pnames)) != len(pnames):
            raise CampaignError(f"params repeat: {pnames}")

    @property
    def design_refs(self) -> tuple[str, ...]:
        """The controllers that are store references to design versions (not the baselines)."""
        return tuple(c for c in self.controllers if c not in BASELINE_CONTROLLERS)

    def with_samples(self, n: int | None) -> SweepDef:
        return self if n is None else dataclasses.replace(self, samples=n)

    def to_dict(self) -> dict[str, Any]:
        """The plain form (the stage's parameters: what the results depend on)."""
        return {
            "name": self.name, "controllers": list(self.controllers),
            "scenarios": [dataclasses.asdict(s) for s in self.scenarios],
            "params": {p.name: p.to_dict() for p in self.params},
            "samples": self.samples, "sampler": self.sampler, "seed": self.seed,
            "spec": dataclasses.asdict(self.spec),
        }

    def unit_samples(self) -> np.ndarray:
        """(samples, number of random quantities) points of the seeded sampler in [0, 1)."""
        from scipy.stats import qmc

        d = sum(p.is_random for p in self.params)
        if d == 0:
            return np.zeros((self.samples, 0))
        if self.sampler == "random":
            return np.random.default_rng(self.seed).random((self.samples, d))
        engine: qmc.QMCEngine = (qmc.Sobol(d, scramble=True, rng=self.seed) if self.sampler == "sobol"
                                 else qmc.LatinHypercube(d, rng=self.seed))
        with warnings.catch_warnings():  # Sobol's balance warning for n not a power of 2
            warnings.simplefilter("ignore", UserWarning)
            return engine.random(self.samples)

    def samples_table(self, base: RigParams | None = None) -> pd.DataFrame:
        """One row per sample: ``sample``, its noise ``seed`` and every swept quantity.

        Builds each sample's RigParams (on ``base``, default the rig's defaults) so that a sample
        the model refuses is an error naming the sample and the field before anything runs.
        """
        import pandas as pd

        from workbench.rig import RigParamError, RigParams

        u = self.unit_samples()
        cols: dict[str, Any] = {"sample": np.arange(self.samples, dtype=np.int64), "seed": sample_seeds(self.seed, self.samples)}
        j = 0
        for p in self.params:
            if p.is_random:
                cols[p.name] = p.ppf(u[:, j])
                j += 1
            else:
                cols[p.name] = p.ppf(np.zeros(self.samples))
        if "compute_delay_samples" in cols:
            cols["compute_delay_samples"] = np.rint(cols["compute_delay_samples"]).astype(np.int64)
        df = pd.DataFrame(cols)
        base = base or RigParams()
        fields = [p.name for p in self.params if p.name not in EXTRA_QUANTITIES]
        for i, row in enumerate(df[fields].itertuples(index=False) if fields else ()):
            try:
                dataclasses.replace(base, **dict(zip(fields, (float(v) for v in row), strict=True)))
            except RigParamError as exc:
                raise CampaignError(f"sample {i} of the sweep is not a valid rig: {exc}") from None
        return df


def sample_seeds(seed: int, n: int) -> np.ndarray:
    """The noise seed of samples 0..n-1: a function of (seed, index) only, never of the chunking."""
    return np.array([np.random.SeedSequence([seed, i]).generate_state(1)[0] for i in range(n)], dtype=np.int64)


def builtin_scenarios() -> dict[str, Scenario]:
    """Every built-in validation scenario by name (the ``paper`` and ``short`` sets)."""
    out = {s.name: s for s in paper_scenarios()}
    for s in short_scenarios():
        out.setdefault(f"short_{s.name}", s)
    return out


_TOP_KEYS = ("name", "controllers", "scenarios", "scenario", "params", "samples", "sampler", "seed", "spec")


def _is_scenario_file(entry: str) -> bool:
    return entry.endswith(".toml") or "/" in entry or "\\" in entry


def sweep_from_mapping(data: dict[str, Any], where: str = "sweep", base_dir: str | Path | None = None) -> SweepDef:
    """Validate a parsed sweep TOML (see the module doc); relative scenario files are looked up
    in ``base_dir`` (the sweep file's folder; default the working directory)."""
    for key in data:
        if key not in _TOP_KEYS:
            close = difflib.get_close_matches(key, _TOP_KEYS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise CampaignError(f"{where}: unknown key {key!r}{hint}; valid keys: {', '.join(_TOP_KEYS)}")
    controllers = data.get("controllers", list(BASELINE_CONTROLLERS))
    if not isinstance(controllers, list) or not all(isinstance(c, str) and c for c in controllers):
        raise CampaignError(f"{where}: controllers must be a list of names, got {controllers!r}")
    known = builtin_scenarios()
    scenarios: list[Scenario] = []
    names = data.get("scenarios", [])
    if not isinstance(names, list):
        raise CampaignError(f"{where}: scenarios must be a list of scenario names, got {names!r}")
    for i, n in enumerate(names):
        if not isinstance(n, str) or not n:
            raise CampaignError(f"{where}: scenarios[{i}] = {n!r} must be a scenario name or a scenarios TOML file")
        if n in known:
            scenarios.append(known[n])
            continue
        if _is_scenario_file(n):
            path = Path(n) if Path(n).is_absolute() or base_dir is None else Path(base_dir) / n
            if not path.is_file():
                raise CampaignError(f"{where}: scenarios[{i}] = {n!r}: no such scenario file ({path})")
            try:
                scenarios.extend(load_scenarios(str(path)))
            except CampaignError as exc:
                raise CampaignError(f"{where}: scenarios[{i}]: {exc}") from None
            continue
        close = difflib.get_close_matches(n, list(known), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise CampaignError(f"{where}: scenarios[{i}] = {n!r} is not a built-in scenario{hint} nor a scenarios "
                            f"TOML file (*.toml); built in: {', '.join(known)}")
    inline = data.get("scenario", [])
    if not isinstance(inline, list):
        raise CampaignError(f"{where}: [[scenario]] must be an array of tables")
    scenarios.extend(from_mapping(Scenario, d, where=f"scenario[{i}]") for i, d in enumerate(inline))
    params = data.get("params", {})
    if not isinstance(params, dict):
        raise CampaignError(f"{where}: [params] must be a table of quantity tables")
    dists = tuple(Distribution.from_mapping(k, v) for k, v in params.items())
    spec = data.get("spec", {})
    if not isinstance(spec, dict):
        raise CampaignError(f"{where}: [spec] must be a table")
    spec_choice = from_mapping(SpecChoice, spec, where="spec")
    if "source" not in spec:
        refs = [c for c in controllers if c not in BASELINE_CONTROLLERS]
        spec_choice = dataclasses.replace(spec_choice, source="design" if refs else "paper")
    try:
        return SweepDef(name=str(data.get("name", "sweep")), controllers=tuple(controllers),
                        scenarios=tuple(scenarios), params=dists, samples=data.get("samples", 100),
                        sampler=data.get("sampler", "sobol"), seed=data.get("seed", 0), spec=spec_choice)
    except TypeError as exc:
        raise CampaignError(f"{where}: {exc}") from None


def paper_sweep() -> SweepDef:
    """The paper's question at scale: the default campaign's QFT design (``latest:design``) against
    the published G/F and both PIDs on the paper's 20 s ladder, 1000 Sobol samples.

    Spreads (around the rig's defaults, ``rig/MODEL.md``): environment stiffness uniform over
    20-90 kN/m (the paper's design range 30-75 kN/m and beyond); internal leakage log-normal
    around 3.2e-12 m^3/(s Pa) (sigma 0.5: a worn pump leaks a few times more); air fraction
    uniform 0.1-2 %; seal Coulomb friction 30-70 N and breakaway 80-120 N; moving mass normal
    10 +/- 1.5 kg; bulk modulus 1.0-1.8 GPa (temperature).
    """
    ladder = next(s for s in paper_scenarios() if s.kind == "ladder")
    ladder = dataclasses.replace(ladder, name="ladder")
    params = {
        "stiffness_n_per_m": {"dist": "uniform", "low": 20e3, "high": 90e3},
        "internal_leakage_m3_per_s_pa": {"dist": "lognormal", "median": 3.2e-12, "sigma": 0.5,
                                         "low": 0.0, "high": 3e-11},
        "air_fraction": {"dist": "uniform", "low": 0.001, "high": 0.02},
        "seal_coulomb_n": {"dist": "uniform", "low": 30.0, "high": 70.0},
        "seal_breakaway_n": {"dist": "uniform", "low": 80.0, "high": 120.0},
        "moving_mass_kg": {"dist": "normal", "mean": 10.0, "std": 1.5, "low": 5.0, "high": 15.0},
        "bulk_modulus_pa": {"dist": "uniform", "low": 1.0e9, "high": 1.8e9},
    }
    return SweepDef(name="paper", controllers=("latest:design", "paper", "pid75", "pid30"), scenarios=(ladder,),
                    params=tuple(Distribution.from_mapping(k, v) for k, v in params.items()), samples=1000,
                    sampler="sobol", seed=0, spec=SpecChoice(source="design"))


BUILTIN_SWEEPS = {"paper": paper_sweep}


def load_sweep(ref: str | Path) -> SweepDef:
    """A built-in sweep by name (``paper``) or a sweep TOML file, validated before anything runs."""
    if str(ref) in BUILTIN_SWEEPS:
        return BUILTIN_SWEEPS[str(ref)]()
    return sweep_from_mapping(load_toml(ref), where=str(ref), base_dir=Path(ref).parent)
