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

Submodules load on first use (Scientific Python SPEC 1: ``lazy_loader`` with the
``__init__.pyi`` stub beside this file, which type checkers read), so ``from workbench.rig import RigParams`` does not pay
for compiling or loading the numba kernels; a cached ``workbench run`` stays fast.
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
