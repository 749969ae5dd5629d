"""Type stub of :mod:`workbench.rig`: the public names, each loaded from its submodule on first use."""

from .base import CHANNEL_UNITS as CHANNEL_UNITS
from .base import Controller as Controller
from .base import CountsSamples as CountsSamples
from .base import ExportsStateSpace as ExportsStateSpace
from .base import HasEquilibrium as HasEquilibrium
from .base import Recording as Recording
from .base import ReportsUnsaturated as ReportsUnsaturated
from .base import Rig as Rig
from .base import RigError as RigError
from .base import RigParamError as RigParamError
from .base import SafetyAbort as SafetyAbort
from .base import Sample as Sample
from .base import SelfPaced as SelfPaced
from .base import SupportsCompiledLoop as SupportsCompiledLoop
from .base import SupportsOpenLoop as SupportsOpenLoop
from .closed_loop import ControllerStateSpace as ControllerStateSpace
from .closed_loop import LoopCase as LoopCase
from .closed_loop import PlantSnapshot as PlantSnapshot
from .closed_loop import run_closed_loop_batch as run_closed_loop_batch
from .closed_loop import run_compiled as run_compiled
from .energy import ACCOUNTING_DEFINITIONS as ACCOUNTING_DEFINITIONS
from .energy import HYBRID_ACCOUNTINGS as HYBRID_ACCOUNTINGS
from .energy import VALVE_ACCOUNTINGS as VALVE_ACCOUNTINGS
from .energy import electrical_energy_j as electrical_energy_j
from .energy import fixed_pump_energy_j as fixed_pump_energy_j
from .energy import on_demand_energy_j as on_demand_energy_j
from .energy import saving_percent as saving_percent
from .linear import (
    LinearRig as LinearRig,
)
from .loop import run_closed_loop as run_closed_loop
from .loop import run_open_loop as run_open_loop
from .net import NetworkRig as NetworkRig
from .net import RigObserver as RigObserver
from .net import RigServer as RigServer
from .net import ServerConfig as ServerConfig
from .net import ServerThread as ServerThread
from .params import DEFAULT_TOML_PATH as DEFAULT_TOML_PATH
from .params import PARAM_GROUPS as PARAM_GROUPS
from .params import RigParams as RigParams
from .replay import ReplayRig as ReplayRig
from .replay import metadata_mismatches as metadata_mismatches
from .safety import SafetyLimits as SafetyLimits
from .safety import SafetySupervisor as SafetySupervisor
from .signals import PrbsInfo as PrbsInfo
from .signals import SignalError as SignalError
from .signals import chirp as chirp
from .signals import ladder as ladder
from .signals import prbs as prbs
from .signals import prbs_info as prbs_info
from .signals import saw as saw
from .signals import sine as sine
from .signals import step as step
from .sim import OperatingPoint as OperatingPoint
from .sim import SimulatedRig as SimulatedRig
from .sim import measure_force as measure_force
from .sim import operating_point as operating_point
from .sim import simulate_batch as simulate_batch
from .small_signal import LinearModel as LinearModel
from .small_signal import linearize as linearize
from .small_signal import p2_from_params as p2_from_params
from .small_signal import p2_tf_from_params as p2_tf_from_params
from .small_signal import sliding_params as sliding_params
from .valve import CylinderLoad as CylinderLoad
from .valve import ValveParams as ValveParams
from .valve import ValveRig as ValveRig
from .valve import valve_equilibrium as valve_equilibrium

__all__ = [
    "ACCOUNTING_DEFINITIONS",
    "CHANNEL_UNITS",
    "Controller",
    "ControllerStateSpace",
    "CountsSamples",
    "CylinderLoad",
    "DEFAULT_TOML_PATH",
    "ExportsStateSpace",
    "HYBRID_ACCOUNTINGS",
    "HasEquilibrium",
    "LinearModel",
    "LinearRig",
    "LoopCase",
    "NetworkRig",
    "OperatingPoint",
    "PARAM_GROUPS",
    "PlantSnapshot",
    "PrbsInfo",
    "Recording",
    "ReplayRig",
    "ReportsUnsaturated",
    "Rig",
    "RigError",
    "RigObserver",
    "RigParamError",
    "RigParams",
    "RigServer",
    "SafetyAbort",
    "SafetyLimits",
    "SafetySupervisor",
    "Sample",
    "SelfPaced",
    "ServerConfig",
    "ServerThread",
    "SignalError",
    "SimulatedRig",
    "SupportsCompiledLoop",
    "SupportsOpenLoop",
    "VALVE_ACCOUNTINGS",
    "ValveParams",
    "ValveRig",
    "chirp",
    "electrical_energy_j",
    "fixed_pump_energy_j",
    "ladder",
    "linearize",
    "measure_force",
    "metadata_mismatches",
    "on_demand_energy_j",
    "operating_point",
    "p2_from_params",
    "p2_tf_from_params",
    "prbs",
    "prbs_info",
    "run_closed_loop",
    "run_closed_loop_batch",
    "run_compiled",
    "run_open_loop",
    "saving_percent",
    "saw",
    "simulate_batch",
    "sine",
    "sliding_params",
    "step",
    "valve_equilibrium",
]
