"""The hybrid actuator: physics model, simulated rig, excitation signals, small-signal models.

Public names: :class:`RigParams` (all parameters), :class:`SimulatedRig` (implements :class:`Rig`),
:func:`simulate_batch`, :func:`operating_point`, the signals (:func:`prbs`, :func:`ladder`, ...),
the small-signal models (:func:`p2_from_params`, :func:`linearize`), the energy accounting
(:func:`electrical_energy_j`, :func:`fixed_pump_energy_j`, :func:`on_demand_energy_j`,
:func:`saving_percent`), the other rigs
(:class:`LinearRig`, :class:`ReplayRig`, :class:`ValveRig`; the network rig is
:mod:`workbench.rig.net`), the :class:`SafetySupervisor` and the runners
(:func:`run_open_loop`, :func:`run_closed_loop`; the compiled loop and its batch
:func:`run_closed_loop_batch`), plus everything of :mod:`workbench.rig.base` (the protocols, the
optional rig capabilities, the errors).

Submodules load on first use (PEP 562), so ``from workbench.rig import RigParams`` does not pay
for compiling or loading the numba kernels; a cached ``workbench run`` stays fast.
"""

from importlib import import_module

from workbench.rig.base import (
    CHANNEL_UNITS,
    Controller,
    CountsSamples,
    ExportsStateSpace,
    HasEquilibrium,
    Recording,
    ReportsUnsaturated,
    Rig,
    RigError,
    RigParamError,
    SafetyAbort,
    Sample,
    SelfPaced,
    SupportsCompiledLoop,
    SupportsOpenLoop,
)

_LAZY = {
    "workbench.rig.energy": ("ACCOUNTING_DEFINITIONS", "HYBRID_ACCOUNTINGS", "VALVE_ACCOUNTINGS", "electrical_energy_j",
                             "fixed_pump_energy_j", "on_demand_energy_j", "saving_percent"),
    "workbench.rig.closed_loop": ("ControllerStateSpace", "LoopCase", "PlantSnapshot", "run_closed_loop_batch",
                                  "run_compiled"),
    "workbench.rig.linear": ("LinearRig",),
    "workbench.rig.linearize": ("LinearModel", "linearize", "p2_from_params", "p2_tf", "sliding_params"),
    "workbench.rig.loop": ("run_closed_loop", "run_open_loop"),
    "workbench.rig.net": ("NetworkRig", "RigObserver", "RigServer", "ServerConfig", "ServerThread"),
    "workbench.rig.params": ("DEFAULT_TOML_PATH", "PARAM_GROUPS", "RigParams"),
    "workbench.rig.replay": ("ReplayRig", "metadata_mismatches"),
    "workbench.rig.safety": ("SafetyLimits", "SafetySupervisor"),
    "workbench.rig.signals": ("PrbsInfo", "SignalError", "chirp", "ladder", "prbs", "prbs_info", "saw", "sine",
                              "step"),
    "workbench.rig.sim": ("OperatingPoint", "SimulatedRig", "measure_force", "operating_point", "simulate_batch"),
    "workbench.rig.valve": ("CylinderLoad", "ValveParams", "ValveRig", "valve_equilibrium"),
}
_WHERE = {name: module for module, names in _LAZY.items() for name in names}

__all__ = ["CHANNEL_UNITS", "Controller", "CountsSamples", "ExportsStateSpace", "HasEquilibrium", "Recording",
           "ReportsUnsaturated", "Rig", "RigError", "RigParamError", "SafetyAbort", "Sample", "SelfPaced",
           "SupportsCompiledLoop", "SupportsOpenLoop", *_WHERE]


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'workbench.rig' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)
