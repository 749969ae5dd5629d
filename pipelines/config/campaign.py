"""What a campaign is: acquisition plan, identification, design and validation options.

The default campaign reproduces the seed paper: PRBS identification experiments at 30, 50 and
75 kN/m (register length 8, +/-50 % duty, bit period 0.3 s, 3 periods, about a 0.45 duty
operating point at a 5 kN preload), a P2 family, the paper's QFT spec, and validation on the
paper's ladder against the paper's PID baselines. ``short_campaign()`` is the same pipeline with
shorter experiments, for CI.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench import paper
from workbench.pipelines.config.fields import check_fields, field, from_mapping, load_toml, to_mapping


@dataclass(frozen=True)
class PrbsPlan:
    """A PRBS duty excitation (``workbench.rig.signals.prbs``)."""

    n_bits: int = field(paper.PAPER_PRBS_N_BITS, range=(3, 16), help="register length of the m-sequence")
    amplitude: float = field(paper.PAPER_PRBS_AMPLITUDE, range=(0.0, 1.0), unit="duty", help="bit magnitude")
    bit_period_s: float = field(0.3, range=(0.01, 10.0), unit="s")
    n_periods: int = field(3, range=(1, 20), help="sequence periods (the first is discarded in the FRF)")
    offset: float = field(0.45, range=(-1.0, 1.0), unit="duty", help="operating-point duty")


@dataclass(frozen=True)
class AcquirePlan:
    """One or more PRBS experiments, one per stiffness."""

    stiffnesses_n_per_m: tuple[float, ...] = field(
        paper.PAPER_STIFFNESSES_N_PER_M, range=(1e3, 1e7), unit="N/m")
    preload_n: float = field(paper.PAPER_PRELOAD_N, range=(0.0, 2e4), unit="N")
    prbs: PrbsPlan = field(default_factory=PrbsPlan)
    seed: int = field(0, range=(0, 2**32 - 1))
    noise: bool = True
    rig: str = field("sim", help="sim | tcp://HOST:PORT | replay:FILE.mcap")
    rig_params: str = field("", help="TOML file of RigParams overrides ('' = defaults)")


@dataclass(frozen=True)
class IdentifyOptions:
    structure: str = field("P2", choices=("P1", "P2", "P2D", "P2Z", "P2U"))
    confidence: float = field(0.95, range=(0.5, 0.9999))


@dataclass(frozen=True)
class DesignOptions:
    spec: str = field("paper", help="'paper' or a spec TOML file")
    structure: str = field("paper", help="loop-shaping structure name")
    seed: int = field(0, range=(0, 2**32 - 1))
    min_decay_rate_1_s: float | None = field(None, range=(0.0, 1e4), unit="1/s",
                                             help="closed-loop decay-rate intent of the loop shaping (default "
                                                  "4.95 / the spec's settling time; 0: none)")


@dataclass(frozen=True)
class ValidateOptions:
    scenarios: str = field("paper", help="'paper', 'short' or a scenarios TOML file")
    baselines: tuple[str, ...] = field(("paper", "pid75", "pid30"))


@dataclass(frozen=True)
class Campaign:
    name: str = "paper"
    acquire: AcquirePlan = field(default_factory=AcquirePlan)
    identify: IdentifyOptions = field(default_factory=IdentifyOptions)
    design: DesignOptions = field(default_factory=DesignOptions)
    validate: ValidateOptions = field(default_factory=ValidateOptions)

    def __post_init__(self) -> None:
        check_fields(self)

    def to_dict(self) -> dict[str, Any]:
        return to_mapping(self)


def default_campaign() -> Campaign:
    """The seed paper's campaign (section 4.1 identification, section 5 validation)."""
    return Campaign()


def short_campaign() -> Campaign:
    """The same pipeline with a shorter PRBS and fewer validation steps (CI, quick looks)."""
    return Campaign(
        name="short",
        acquire=AcquirePlan(prbs=PrbsPlan(n_bits=7, bit_period_s=0.3, n_periods=3)),
        validate=ValidateOptions(scenarios="short", baselines=("pid75",)),
    )


BUILTIN_CAMPAIGNS = {"paper": default_campaign, "short": short_campaign}


def load_campaign(ref: str | Path | None) -> Campaign:
    """A built-in campaign by name (``paper``, ``short``) or a campaign TOML file."""
    if ref is None:
        return default_campaign()
    if str(ref) in BUILTIN_CAMPAIGNS:
        return BUILTIN_CAMPAIGNS[str(ref)]()
    data = load_toml(ref)
    return from_mapping(Campaign, data)


def with_overrides(campaign: Campaign, **changes: Any) -> Campaign:
    return dataclasses.replace(campaign, **changes)
