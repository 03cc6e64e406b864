"""Runtime force monitoring of a 3-RPS parallel mechanism by screw-theory force decoupling."""

from rps_force_monitor.config import MechanismConfig
from rps_force_monitor.errors import (
    BelowBaseError,
    BeyondStrokeError,
    ConfigError,
    ForwardKinematicsError,
    InputError,
    KinematicsError,
    PoseOutOfRangeError,
    RpsForceMonitorError,
    SingularPoseError,
    UnreachableLengthsError,
    UnreachablePoseError,
)
from rps_force_monitor.mechanism import Mechanism
from rps_force_monitor.results import BatchSolution, SampleStatus, Solution

__all__ = [
    'BatchSolution',
    'BelowBaseError',
    'BeyondStrokeError',
    'ConfigError',
    'ForwardKinematicsError',
    'InputError',
    'KinematicsError',
    'Mechanism',
    'MechanismConfig',
    'PoseOutOfRangeError',
    'RpsForceMonitorError',
    'SampleStatus',
    'SingularPoseError',
    'Solution',
    'UnreachableLengthsError',
    'UnreachablePoseError',
]
