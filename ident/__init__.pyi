"""Type stub of :mod:`workbench.ident`: the public names, each loaded from its submodule on first use."""

from .checks import ResidualTest as ResidualTest
from .checks import fit_percent as fit_percent
from .checks import residual_test as residual_test
from .crb import CramerRao as CramerRao
from .crb import PrbsPreview as PrbsPreview
from .crb import crb_p2 as crb_p2
from .crb import preview_prbs as preview_prbs
from .crb import steady_state_x0 as steady_state_x0
from .errors import IdentDataError as IdentDataError
from .errors import IdentificationError as IdentificationError
from .family import Family as Family
from .family import FamilyMember as FamilyMember
from .family import MergeResult as MergeResult
from .family import merge_models as merge_models
from .family import p2_tf as p2_tf
from .frf import Consistency as Consistency
from .frf import FrfResult as FrfResult
from .frf import check_consistency as check_consistency
from .frf import frf_prbs as frf_prbs
from .process import ProcessModel as ProcessModel
from .process import fit_joint as fit_joint
from .process import fit_p2 as fit_p2
from .process import select_structure as select_structure
from .structures import DiscreteModel as DiscreteModel
from .structures import ModelStructure as ModelStructure
from .structures import align_rig_convention as align_rig_convention
from .structures import discretise_zoh as discretise_zoh
from .tracking import PlantTrack as PlantTrack
from .tracking import SmoothedForce as SmoothedForce
from .tracking import smooth_force as smooth_force
from .tracking import track_plant as track_plant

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
