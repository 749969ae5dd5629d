"""QFT design engine: specs, plant families, templates, exact bounds, automatic loop shaping,
prefilter, verification over the family, discretisation with anti-windup, step metrics.

SI inside: plants in N per duty, controllers in duty per N, prefilters unit-free. The paper's
force unit (10 N) is converted only in :mod:`workbench.design.paper`.

Submodules load on first use (PEP 562): importing ``workbench.design.paper`` or one name does not
pay for control, scipy.signal and the numba kernels of every other module.
"""

import sys
import types
from importlib import import_module

_LAZY = {
    "workbench.design.bounds": ('Bounds', 'bounds', 'merge_bounds'),
    "workbench.design.check": ('CheckReport', 'CheckRow', 'check'),
    "workbench.design.discrete": ('DiscreteFilter', 'QftController', 'controller_dict', 'discretise', 'filter_from_dict'),
    "workbench.design.errors": ('DesignError', 'DesignInfeasibleError', 'SpecError'),
    "workbench.design.family": ('FrfFamily', 'ParametricFamily', 'integrator_lag_family', 'p2_family', 'second_order_zero_family'),
    "workbench.design.loopshape": ('STRUCTURES', 'FeedbackCost', 'LoopshapeResult', 'Structure', 'controller_tf', 'loopshape'),
    "workbench.design.prefilter": ('PrefilterResult', 'prefilter'),
    "workbench.design.spec": ('Spec', 'Tracking', 'Weight', 'synthesise_tracking'),
    "workbench.design.templates": ('Templates', 'templates'),
    "workbench.design.timeresp": ('StepMetrics', 'inside_envelope', 'step_metrics'),
    "workbench.design.pid": ("PidController", "PidParamError"),
}
_WHERE = {name: module for module, names in _LAZY.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'workbench.design' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)


class _Package(types.ModuleType):
    """Keeps ``workbench.design.bounds`` (and ``check``, ``templates``, ...) the *functions*.

    Importing a submodule makes the import system set it as an attribute of the package; where a
    submodule shares its name with the function it defines, that would replace the function
    (``from workbench.design import check`` would give a module). Submodules stay reachable as
    ``sys.modules["workbench.design.check"]`` and through ``from workbench.design.check import ...``.
    """

    def __setattr__(self, name, value):
        if isinstance(value, types.ModuleType) and name in _WHERE:
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
