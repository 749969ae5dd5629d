"""Type stub of :mod:`workbench.ident`: the public names, each loaded from its submodule on first use."""

from .checks import (
    ResidualTest as ResidualTest,
    fit_percent as fit_percent,
    residual_test as residual_test,
)
from .crb import (
    CramerRao as CramerRao,
    PrbsPreview as PrbsPreview,
    crb_p2 as crb_p2,
    preview_prbs as preview_prbs,
    steady_state_x0 as steady_state_x0,
)
from .errors import (
    IdentDataError as IdentDataError,
    IdentificationError as IdentificationError,
)
from .family import (
    Family as Family,
    FamilyMember as FamilyMember,
    MergeResult as MergeResult,
    merge_models as merge_models,
    p2_tf as p2_tf,
)
from .frf import (
    Consistency as Consistency,
    FrfResult as FrfResult,
    check_consistency as check_consistency,
    frf_prbs as frf_prbs,
)
from .process import (
    ProcessModel as ProcessModel,
    fit_joint as fit_joint,
    fit_p2 as fit_p2,
    select_structure as select_structure,
)
from .structures import (
    DiscreteModel as DiscreteModel,
    ModelStructure as ModelStructure,
    align_rig_convention as align_rig_convention,
    discretise_zoh as discretise_zoh,
)
from .tracking import (
    PlantTrack as PlantTrack,
    SmoothedForce as SmoothedForce,
    smooth_force as smooth_force,
    track_plant as track_plant,
)

__all__ = [
    "Consistency",
    "CramerRao",
    "DiscreteModel",
    "Family",
    "FamilyMember",
    "FrfResult",
    "IdentDataError",
    "IdentificationError",
    "MergeResult",
    "ModelStructure",
    "PlantTrack",
    "PrbsPreview",
    "ProcessModel",
    "ResidualTest",
    "SmoothedForce",
    "align_rig_convention",
    "check_consistency",
    "crb_p2",
    "discretise_zoh",
    "fit_joint",
    "fit_p2",
    "fit_percent",
    "frf_prbs",
    "merge_models",
    "p2_tf",
    "preview_prbs",
    "residual_test",
    "select_structure",
    "smooth_force",
    "steady_state_x0",
    "track_plant",
]
