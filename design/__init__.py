"""QFT design engine: specs, plant families, templates, exact bounds, automatic loop shaping,
prefilter, verification over the family, discretisation with anti-windup, step metrics.

SI inside: plants in N per duty, controllers in duty per N, prefilters unit-free. The paper's
force unit (10 N) is converted only in :mod:`workbench.design.paper`.
"""

from workbench.design.bounds import Bounds, bounds, merge_bounds
from workbench.design.check import CheckReport, CheckRow, check
from workbench.design.discrete import (
    DiscreteFilter,
    QftController,
    controller_dict,
    discretise,
    filter_from_dict,
)
from workbench.design.errors import DesignError, DesignInfeasibleError, SpecError
from workbench.design.family import (
    FrfFamily,
    ParametricFamily,
    integrator_lag_family,
    p2_family,
    second_order_zero_family,
)
from workbench.design.loopshape import (
    STRUCTURES,
    FeedbackCost,
    LoopshapeResult,
    Structure,
    controller_tf,
    loopshape,
)
from workbench.design.prefilter import PrefilterResult, prefilter
from workbench.design.spec import Spec, Tracking, Weight, synthesise_tracking
from workbench.design.templates import Templates, templates
from workbench.design.timeresp import StepMetrics, inside_envelope, step_metrics

__all__ = [
    "Bounds", "bounds", "merge_bounds",
    "CheckReport", "CheckRow", "check",
    "DiscreteFilter", "QftController", "controller_dict", "discretise", "filter_from_dict",
    "DesignError", "DesignInfeasibleError", "SpecError",
    "FrfFamily", "ParametricFamily", "integrator_lag_family", "p2_family", "second_order_zero_family",
    "STRUCTURES", "FeedbackCost", "LoopshapeResult", "Structure", "controller_tf", "loopshape",
    "PrefilterResult", "prefilter",
    "Spec", "Tracking", "Weight", "synthesise_tracking",
    "Templates", "templates",
    "StepMetrics", "inside_envelope", "step_metrics",
]
