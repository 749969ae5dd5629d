# The public interface of workbench.design (read by lazy_loader at run time and by type checkers).
from . import (
    errors,
    export,
    family,
    family_text,
    loopshape_objective,
    loopshape_search,
    loopshape_structure,
    paper,
    pid,
    spec,
    timeresp,
)
from ._bounds import Bounds, bounds, merge_bounds
from ._check import CheckGrid, CheckReport, CheckRow, check, tf_coeffs
from ._loopshape import LoopshapeResult, loopshape
from ._prefilter import PrefilterResult, prefilter
from ._starts import default_workers, run_starts
from ._templates import Templates, templates
from .discrete import DiscreteFilter, QftController, controller_dict, discretise_filter, filter_from_dict
from .errors import DesignError, DesignInfeasibleError, SpecError
from .family import (
    FrfFamily,
    FrfPlantFamily,
    ParametricFamily,
    ParametricPlantFamily,
    PlantFamily,
    integrator_lag_family,
    is_frf,
    is_parametric,
    p2_family,
    second_order_zero_family,
)
from .loopshape_objective import FeedbackCost
from .loopshape_structure import CONTROLLER_STRUCTURES, ControllerStructure, ShapeParams, controller_tf
from .pid import PidController, PidParamError
from .spec import Spec, Tracking, Weight, synthesise_tracking
from .timeresp import StepMetrics, inside_envelope, step_metrics

__all__ = [
    "CONTROLLER_STRUCTURES", "Bounds", "CheckGrid", "CheckReport", "CheckRow", "ControllerStructure",
    "DesignError", "DesignInfeasibleError", "DiscreteFilter", "FeedbackCost", "FrfFamily", "FrfPlantFamily",
    "LoopshapeResult", "ParametricFamily", "ParametricPlantFamily", "PidController", "PidParamError",
    "PlantFamily", "PrefilterResult", "QftController", "ShapeParams", "Spec", "SpecError", "StepMetrics",
    "Templates", "Tracking", "Weight", "bounds", "check", "controller_dict", "controller_tf",
    "default_workers", "discretise_filter", "errors", "export", "family", "family_text", "filter_from_dict", "inside_envelope", "integrator_lag_family",
    "is_frf", "is_parametric", "loopshape", "loopshape_objective", "loopshape_search", "loopshape_structure",
    "merge_bounds", "p2_family", "paper", "pid", "prefilter", "run_starts", "second_order_zero_family", "spec",
    "step_metrics", "synthesise_tracking", "templates", "tf_coeffs", "timeresp",
]
