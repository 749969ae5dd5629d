"""The small interfaces every rig and every controller implements.

A *rig* takes a duty command, holds it (zero-order hold) over one sample period ``ts_s`` and
returns the sample measured at the end of that period. Three implementations share this protocol:
the in-process simulation (:class:`workbench.rig.SimulatedRig`), the TCP client of a rig
controller (:class:`workbench.rig.NetworkRig`) and the replay of a recording
(:class:`workbench.rig.ReplayRig`). A controller sits on top of any of them through
:func:`workbench.rig.run_closed_loop`, always behind the :class:`workbench.rig.SafetySupervisor`.

Units are SI throughout: force in N, pressure in Pa (gauge), current in A, speed in rad/s,
position in m, power in W, duty as a fraction in [-1, 1].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:  # the compiled loop's types (numba kernels load only when a loop runs); numpy for annotations
    import numpy as np

    from workbench.rig.closed_loop import PlantSnapshot

#: Channels every rig sample carries, in this order, with their SI unit.
CHANNEL_UNITS: dict[str, str] = {
    "t_s": "s",
    "duty": "1",
    "force_n": "N",
    "pressure_a_pa": "Pa",
    "pressure_b_pa": "Pa",
    "current_a": "A",
    "speed_rad_s": "rad/s",
    "position_m": "m",
    "supply_power_w": "W",
}


class RigError(RuntimeError):
    """A rig could not do what was asked (bad state, lost connection, protocol violation)."""

    def __init__(self, message: str, *, reason: str = "error") -> None:
        super().__init__(message)
        self.reason = reason


class RigParamError(ValueError):
    """A rig parameter is missing, unknown or outside its physical range.

    ``field``, ``value`` and ``allowed`` name what was wrong, so the CLI can print one line.
    """

    def __init__(self, field: str, value: object, allowed: str, unit: str = "") -> None:
        unit_txt = f" {unit}" if unit else ""
        super().__init__(f"{field} = {value!r}{unit_txt} is not allowed: expected {allowed}")
        self.field = field
        self.value = value
        self.allowed = allowed


class SafetyAbort(RuntimeError):
    """The safety supervisor stopped the experiment (duty set to 0). Never caught and continued.

    ``reason`` is a short machine-readable code (``force_limit``, ``pressure_limit``,
    ``stroke_limit``, ``watchdog``, ``connection_lost``, ...), ``detail`` a sentence for people,
    ``k`` the sample index at which the stop happened.
    """

    def __init__(self, reason: str, detail: str, k: int) -> None:
        super().__init__(f"safety stop at sample {k}: {reason}: {detail}")
        self.reason = reason
        self.detail = detail
        self.k = k


@dataclass(frozen=True, slots=True)
class Sample:
    """One measurement at the end of a sample period.

    ``k`` is the sample index (0 is the state at the start, before any command), ``duty`` the
    command that was held over the period that ends here (for k = 0 the duty that holds the rig
    at its starting equilibrium, e.g. ``SimulatedRig.equilibrium_duty``).
    """

    k: int
    t_s: float
    duty: float
    force_n: float
    pressure_a_pa: float
    pressure_b_pa: float
    current_a: float
    speed_rad_s: float
    position_m: float
    supply_power_w: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


@runtime_checkable
class Rig(Protocol):
    """What every rig offers. ``start`` then ``step`` repeatedly, then ``close``.

    Optional capabilities, each a protocol of its own (tested with ``isinstance``):
    :class:`HasEquilibrium` (``equilibrium_duty``, for a bumpless start), :class:`CountsSamples`
    (``n_late``, ``n_missing``), :class:`SelfPaced` (``paced``), :class:`SupportsOpenLoop` (a
    whole duty sequence in one call) and :class:`SupportsCompiledLoop` (the compiled closed loop).
    """

    @property
    def ts_s(self) -> float:
        """Sample period in s (the duty is held over it)."""
        ...

    @property
    def rig_id(self) -> str:
        """A stable identifier of the rig (simulation parameters digest, or the hardware's id)."""
        ...

    def start(self, preload_n: float) -> Sample:
        """Bring the rig to rest at ``preload_n`` of contact force; return sample k = 0."""
        ...

    def step(self, duty: float) -> Sample:
        """Hold ``duty`` over one period and return the sample at its end."""
        ...

    def close(self) -> None:
        """Release the rig (the duty goes to 0)."""
        ...


# --- optional rig capabilities --------------------------------------------------------------
# Small protocols a rig may implement on top of :class:`Rig`; callers test them with
# ``isinstance(rig, HasEquilibrium)`` (structural: no inheritance needed). Python 3.11's
# ``isinstance`` reads each member (``hasattr``), so a property that raises before ``start``
# (e.g. ``equilibrium_duty``) must be tested after ``start``.

@runtime_checkable
class HasEquilibrium(Protocol):
    """A rig that knows the duty holding its starting equilibrium (for a bumpless start)."""

    @property
    def equilibrium_duty(self) -> float:
        """Duty that holds the preload of ``start`` (known after ``start``)."""
        ...


@runtime_checkable
class CountsSamples(Protocol):
    """A rig that counts samples that arrived late or never (a network rig)."""

    @property
    def n_late(self) -> int: ...

    @property
    def n_missing(self) -> int: ...


@runtime_checkable
class SelfPaced(Protocol):
    """A rig that may pace the loop itself (``paced`` true: a runner must not pace it again)."""

    @property
    def paced(self) -> bool: ...


@runtime_checkable
class SupportsOpenLoop(Protocol):
    """A rig with a fast path for a whole open-loop duty sequence (same samples as stepping)."""

    def run_open_loop(self, duty: np.ndarray, *, include_current: bool = True) -> Recording:
        """Apply ``duty`` (n,) on the started rig; ``include_current`` prepends the last sample."""
        ...


@runtime_checkable
class SupportsCompiledLoop(Protocol):
    """An in-process rig whose plant the compiled closed loop (:mod:`workbench.rig.closed_loop`)
    can run: it hands out a snapshot of its plant and state and takes the state back."""

    def compiled_plant(self, n_periods: int) -> PlantSnapshot:
        """The started rig's kernel parameters and state, with ``n_periods`` pre-drawn noise values."""
        ...

    def commit_compiled(self, snapshot: PlantSnapshot, x: np.ndarray, n_steps: int, last: Sample) -> None:
        """Take over the state after ``n_steps`` periods run by the kernel on ``snapshot``."""
        ...


@runtime_checkable
class Controller(Protocol):
    """A discrete controller run at the rig's sample period.

    ``reset`` initialises the internal states at equilibrium so that a zero error gives ``u0``
    (bumpless start); ``step`` takes the set-point and the measured force (both N) and returns
    the duty command, already limited to the controller's duty limits, with anti-windup handled
    inside the controller.
    """

    @property
    def ts_s(self) -> float: ...

    def reset(self, r_n: float, y_n: float, u0: float) -> None: ...

    def step(self, r_n: float, y_n: float) -> float: ...


@runtime_checkable
class ReportsUnsaturated(Protocol):
    """A controller that exposes its last unsaturated output (recorded as ``duty_unsat``)."""

    @property
    def duty_unsat(self) -> float: ...


@runtime_checkable
class ExportsStateSpace(Protocol):
    """A controller that can hand its discrete realisation to the compiled loop.

    ``to_state_space()`` returns plain arrays keyed by the fields of
    :class:`workbench.rig.closed_loop.ControllerStateSpace` (the controller's package does not
    import the rig), which validates them.
    """

    @property
    def ts_s(self) -> float: ...

    def to_state_space(self) -> Mapping[str, Any]: ...


@dataclass(frozen=True)
class Recording:
    """Samples of one experiment as read-only column arrays (``k`` plus :data:`CHANNEL_UNITS`).

    ``events`` lists safety stops and other notable events as dicts with ``k``, ``kind`` and
    ``detail``; ``n_late`` / ``n_missing`` count samples that arrived late or never (network
    rig); they are never interpolated.
    """

    columns: dict[str, np.ndarray]
    events: tuple[dict, ...] = ()
    n_late: int = 0
    n_missing: int = 0
    aborted: str | None = None

    def __post_init__(self) -> None:
        lengths = {len(v) for v in self.columns.values()}
        if len(lengths) > 1:
            raise ValueError(f"recording columns differ in length: {sorted(lengths)}")
        import numpy as np  # here, not at the top: the protocols and errors load without numpy

        for name, values in self.columns.items():
            arr = np.asarray(values)
            arr.setflags(write=False)
            self.columns[name] = arr

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @classmethod
    def from_samples(cls, samples: list[Sample], **kwargs) -> Recording:
        import numpy as np

        names = Sample.field_names()
        cols = {n: np.array([getattr(s, n) for s in samples], dtype=np.int64 if n == "k" else float)
                for n in names}
        return cls(columns=cols, **kwargs)
