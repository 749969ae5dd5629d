"""Validation scenarios: set-point ladders and steps at given environment stiffnesses.

Built in:

* ``paper`` — the seed paper's section 5: the ladder 200 -> 400 -> 600 -> 800 daN (2 -> 8 kN) with
  a step every 5 s at 30, 50 and 75 kN/m; a small-step ladder around the 5 kN operating point
  that does not saturate the duty, at 30, 40, 50, 60 and 75 kN/m (40 and 60 were not used in
  identification), where the QFT promise (the step response inside the Tl/Tu envelope) is
  checked.
* ``short`` — one ladder and two small-step runs, for CI.

A scenarios TOML has a ``[[scenario]]`` array of tables with the fields of :class:`Scenario`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

from workbench import paper
from workbench.pipelines.config.fields import check_fields, field, from_mapping, load_toml
from workbench.pipelines.errors import CampaignError

if TYPE_CHECKING:  # numpy is imported where a set-point is built (not on a cache hit)
    import numpy as np


@dataclass(frozen=True)
class Scenario:
    """A set-point sequence at one stiffness: hold ``preload_n`` for ``lead_s``, then each level
    for ``step_duration_s``."""

    name: str
    stiffness_n_per_m: float = field(50e3, range=(1e3, 1e7), unit="N/m")
    preload_n: float = field(1000.0, range=(0.0, 2e4), unit="N")
    levels_n: tuple[float, ...] = field((2000.0,), range=(0.0, 2e4), unit="N")
    step_duration_s: float = field(5.0, range=(0.5, 120.0), unit="s")
    lead_s: float = field(1.0, range=(0.0, 60.0), unit="s")
    kind: str = field("ladder", choices=("ladder", "small_steps", "step"))
    envelope_check: bool = False
    noise: bool = True
    seed: int = field(0, range=(0, 2**32 - 1))

    def __post_init__(self) -> None:
        if not self.name or any(c in self.name for c in "/\\ ") or ".." in self.name:
            raise CampaignError(f"scenario name {self.name!r} must be non-empty without '/', '\\\\', spaces or '..'")
        if not self.levels_n:
            raise CampaignError(f"scenario {self.name}: levels_n must list at least one level")
        check_fields(self, f"scenario {self.name}")

    def setpoint(self, ts_s: float) -> tuple[np.ndarray, list[tuple[int, float, float]]]:
        """The set-point per sample (N) and the steps as (start sample, from N, to N)."""
        import numpy as np

        n_lead = int(round(self.lead_s / ts_s))
        n_step = int(round(self.step_duration_s / ts_s))
        r = [np.full(n_lead, self.preload_n)]
        steps = []
        prev = self.preload_n
        for i, level in enumerate(self.levels_n):
            steps.append((n_lead + i * n_step, prev, level))
            r.append(np.full(n_step, level))
            prev = level
        return np.concatenate(r), steps


def _paper_ladder(k: float) -> Scenario:
    return Scenario(
        name=f"ladder_{k / 1e3:g}kN",
        stiffness_n_per_m=k,
        preload_n=100.0 * paper.PAPER_FORCE_UNIT_N,
        levels_n=paper.PAPER_LADDER_N,
        step_duration_s=paper.PAPER_LADDER_STEP_S,
        kind="ladder",
    )


def _small_steps(k: float, seed: int = 0) -> Scenario:
    op = paper.PAPER_PRELOAD_N
    return Scenario(
        name=f"small_{k / 1e3:g}kN",
        stiffness_n_per_m=k,
        preload_n=op,
        levels_n=(op + 300.0, op, op - 300.0, op),
        step_duration_s=5.0,
        kind="small_steps",
        envelope_check=True,
        seed=seed,
    )


def paper_scenarios() -> tuple[Scenario, ...]:
    ladders = tuple(_paper_ladder(k) for k in paper.PAPER_STIFFNESSES_N_PER_M)
    small = tuple(_small_steps(k) for k in (30e3, 40e3, 50e3, 60e3, 75e3))
    return ladders + small


def short_scenarios() -> tuple[Scenario, ...]:
    lad = _paper_ladder(50e3)
    lad = dataclasses.replace(lad, levels_n=lad.levels_n[:2], step_duration_s=4.0)
    small = [dataclasses.replace(_small_steps(k), levels_n=_small_steps(k).levels_n[:2]) for k in (30e3, 75e3)]
    return (lad, *small)


BUILTIN = {"paper": paper_scenarios, "short": short_scenarios}


def load_scenarios(ref: str) -> tuple[Scenario, ...]:
    """Built-in scenario set by name, or a TOML file with ``[[scenario]]`` tables."""
    if ref in BUILTIN:
        return BUILTIN[ref]()
    data = load_toml(ref)
    unknown = set(data) - {"scenario"}
    if unknown:
        raise CampaignError(f"{ref}: unknown key(s) {sorted(unknown)}; expected [[scenario]] tables")
    items = data.get("scenario", [])
    if not items:
        raise CampaignError(f"{ref}: no [[scenario]] tables")
    out = tuple(from_mapping(Scenario, d, where=f"scenario[{i}]") for i, d in enumerate(items))
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        raise CampaignError(f"{ref}: scenario names repeat: {names}")
    return out
