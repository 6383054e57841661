"""jaxmotion: differentiable, batched G1 quartic rational spline motions in JAX.

Quaternions are scalar first (w, x, y, z) throughout; see :func:`wxyz_from_xyzw`.
"""

from importlib.metadata import PackageNotFoundError as _PackageNotFoundError
from importlib.metadata import version as _version

from ._contact import Crossings as Crossings
from ._contact import crossings as crossings
from ._contact import crossings_moving_plane as crossings_moving_plane
from ._contact import first_contact as first_contact
from ._contact import first_contact_moving_plane as first_contact_moving_plane
from ._diagnostics import G1Check as G1Check
from ._diagnostics import g1_check as g1_check
from ._diagnostics import interpolation_error as interpolation_error
from ._estimate import BesselPositions as BesselPositions
from ._estimate import LogBessel as LogBessel
from ._estimate import PositionEstimator as PositionEstimator
from ._estimate import ProjectedBessel as ProjectedBessel
from ._estimate import QuaternionEstimator as QuaternionEstimator
from ._formats import Poses as Poses
from ._formats import read_csv as read_csv
from ._formats import read_euroc as read_euroc
from ._formats import read_kitti as read_kitti
from ._formats import read_tum as read_tum
from ._formats import write_csv as write_csv
from ._formats import write_euroc as write_euroc
from ._formats import write_kitti as write_kitti
from ._formats import write_tum as write_tum
from ._interpolate import interpolate as interpolate
from ._motion import Motion as Motion
from ._objectives import AccelerationEnergy as AccelerationEnergy
from ._objectives import AdmissibilityBarrier as AdmissibilityBarrier
from ._objectives import AngularAcceleration as AngularAcceleration
from ._objectives import G2Defect as G2Defect
from ._objectives import Objective as Objective
from ._objectives import TangentCloseness as TangentCloseness
from ._objectives import TuningState as TuningState
from ._precision import PrecisionWarning as PrecisionWarning
from ._precision import precision_estimate as precision_estimate
from ._quaternion import multiply as quaternion_multiply
from ._quaternion import rotation_matrix as rotation_matrix
from ._quaternion import wxyz_from_xyzw as wxyz_from_xyzw
from ._quaternion import xyzw_from_wxyz as xyzw_from_wxyz
from ._resample import resample as resample
from ._retime import TimedMotion as TimedMotion
from ._retime import knot_factors as knot_factors
from ._retime import retime as retime
from ._status import PairStatus as PairStatus
from ._status import describe_status as describe_status
from ._storage import StoredMotion as StoredMotion
from ._storage import read_motion as read_motion
from ._storage import write_motion as write_motion
from ._tune import TuningReport as TuningReport
from ._tune import default_objectives as default_objectives
from ._tune import default_solver as default_solver
from ._tune import tune as tune
from ._validate import repeated_poses as repeated_poses

__all__ = [
    # construction
    "interpolate",
    "Motion",
    "PairStatus",
    "describe_status",
    "BesselPositions",
    "LogBessel",
    "PositionEstimator",
    "ProjectedBessel",
    "QuaternionEstimator",
    # tuning
    "tune",
    "TuningReport",
    "TuningState",
    "default_objectives",
    "default_solver",
    "Objective",
    "AccelerationEnergy",
    "AdmissibilityBarrier",
    "AngularAcceleration",
    "G2Defect",
    "TangentCloseness",
    # time
    "retime",
    "TimedMotion",
    "knot_factors",
    # diagnostics and precision
    "g1_check",
    "G1Check",
    "interpolation_error",
    "repeated_poses",
    "precision_estimate",
    "PrecisionWarning",
    # collision queries
    "crossings",
    "crossings_moving_plane",
    "first_contact",
    "first_contact_moving_plane",
    "Crossings",
    # files
    "Poses",
    "read_csv",
    "read_euroc",
    "read_kitti",
    "read_tum",
    "write_csv",
    "write_euroc",
    "write_kitti",
    "write_tum",
    "resample",
    "StoredMotion",
    "read_motion",
    "write_motion",
    # quaternions
    "quaternion_multiply",
    "rotation_matrix",
    "wxyz_from_xyzw",
    "xyzw_from_wxyz",
]

try:
    __version__ = _version("jaxmotion")
except _PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0"
