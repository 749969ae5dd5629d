"""Identification: P2 process models with calibrated uncertainty, FRF, several experiments, the family.

Pure library: arrays, frozen dataclasses and ``control.TransferFunction`` in and out; no file
I/O, no printing. Naming: ``t1_s <= t2_s`` (T1 the fast pole, T2 the slow one). pandas is
imported only inside :meth:`Family.models_table` / :meth:`Family.frf_table`.
"""

from .checks import ResidualTest, fit_percent, residual_test
from .crb import CramerRao, PrbsPreview, crb_p2, preview_prbs, steady_state_x0
from .errors import IdentDataError, IdentificationError
from .family import Family, FamilyMember, MergeResult, merge_models, p2_tf
from .frf import Consistency, FrfResult, check_consistency, frf_prbs
from .process import ProcessModel, fit_joint, fit_p2, select_structure
from .structures import DiscreteModel, ModelStructure, align_rig_convention, discretise_zoh
from .tracking import PlantTrack, SmoothedForce, smooth_force, track_plant

__all__ = [
    "Consistency", "CramerRao", "DiscreteModel", "Family", "FamilyMember", "FrfResult", "IdentDataError",
    "IdentificationError", "MergeResult", "PlantTrack", "PrbsPreview", "ProcessModel", "ResidualTest",
    "SmoothedForce", "ModelStructure", "align_rig_convention", "check_consistency", "crb_p2", "discretise_zoh",
    "fit_joint", "fit_p2", "fit_percent", "frf_prbs", "merge_models", "p2_tf", "preview_prbs",
    "residual_test", "select_structure", "smooth_force", "steady_state_x0", "track_plant",
]
