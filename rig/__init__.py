"""The hybrid actuator: physics model, simulated rig, excitation signals, small-signal models.

Public names: :class:`RigParams` (all parameters), :class:`SimulatedRig` (implements :class:`Rig`),
:func:`simulate_batch`, :func:`operating_point`, the signals (:func:`prbs`, :func:`ladder`, ...)
and the small-signal models (:func:`p2_from_params`, :func:`linearize`), plus everything of
:mod:`workbench.rig.base`.
"""

from workbench.rig.base import (
    CHANNEL_UNITS,
    Controller,
    Recording,
    Rig,
    RigError,
    RigParamError,
    SafetyAbort,
    Sample,
)
from workbench.rig.linear import LinearRig
from workbench.rig.linearize import LinearModel, linearize, p2_from_params, p2_tf, sliding_params
from workbench.rig.loop import run_closed_loop, run_open_loop
from workbench.rig.params import DEFAULT_TOML_PATH, PARAM_GROUPS, RigParams
from workbench.rig.replay import ReplayRig
from workbench.rig.safety import SafetyLimits, SafetySupervisor
from workbench.rig.signals import PrbsInfo, SignalError, chirp, ladder, prbs, prbs_info, saw, sine, step
from workbench.rig.sim import OperatingPoint, SimulatedRig, measure_force, operating_point, simulate_batch
from workbench.rig.valve import CylinderLoad, ValveParams, ValveRig, valve_equilibrium

__all__ = [
    "CHANNEL_UNITS", "Controller", "Recording", "Rig", "RigError", "RigParamError", "SafetyAbort", "Sample",
    "LinearModel", "linearize", "p2_from_params", "p2_tf", "sliding_params",
    "DEFAULT_TOML_PATH", "PARAM_GROUPS", "RigParams",
    "PrbsInfo", "SignalError", "chirp", "ladder", "prbs", "prbs_info", "saw", "sine", "step",
    "OperatingPoint", "SimulatedRig", "measure_force", "operating_point", "simulate_batch",
    "LinearRig", "SafetyLimits", "SafetySupervisor", "run_closed_loop", "run_open_loop", "ReplayRig",
    "CylinderLoad", "ValveParams", "ValveRig", "valve_equilibrium",
]
# The network rig (workbench.rig.net: NetworkRig, serve, ServerThread) is imported on demand.
